"""The handshake layer: energy weights α (FE) and w = 1 − α (MCA), and the automaton → FE map.

Weights (docs/coupling.md, bridging domain method):

- α is the scalar P1 field the FE model carries inside its mass and stiffness integrals
  (``ElasticModel.alpha``). Its nodal values are a ramp of the distance d to the pure-MCA zone:
  α = clip(d / width, 0, 1): 0 on the zone boundary, 1 at one layer width and beyond.
- The MCA weights are read from the *same* P1 field: w_i = 1 − α_h(x_i) on automata
  (``model.wi``: mass and pressure term), w_p = 1 − α_h(midpoint) per pair side (``state.wp``:
  deviatoric, shear, moment), so α + w = 1 holds at those points. Automata outside the FE mesh
  keep w = 1; FE cells away from the zone keep α = 1. On a non-conforming layer (automata
  anywhere inside unstructured cells) these midpoint weights leave ghost forces of 0.07–0.3 of
  one pair's force; ``pair_rule="consistent"`` (the default) corrects the layer's pair and
  pressure weights so that a uniform strain has none (:mod:`mca_fem.coupling.consistency`,
  where the layer has enough automata per FE node, h ≳ 2d), keeping the mass weights.
- The floor. Automata on the layer's FE-side edge have w = 0: no energy (their missing
  neighbours on the FE side make their mean strain wrong, so their pressure term must carry
  weight 0) but also no mass. The floor therefore acts on the **mass weight only** and only in
  the overlap: ``model.wm = max(w, floor)`` for automata inside the FE mesh. The energy weights
  keep the exact partition of unity (a floor on them breaks α + w = 1 at the edge rows and gives
  O(floor) ghost forces; see :func:`compute_weights` ``floor_energy`` and the test). The FE side
  needs no floor as long as the FE mesh stops at the zone boundary: a node with α = 0 still has
  the mass ∫ α ρ φ_I > 0 from its neighbours (``ElasticModel.lumped_mass`` raises otherwise).

The map (:class:`LayerMap`) of each overlap automaton to its FE cell holds the P1 shape
function values N_I(x_i) and the ½ curl row (the continuum rotation) as sparse matrices on the
FE vector dofs (unrolled: node · dim + component). P1 only (the explicit region's element).

Points: (N, dim) arrays in this module; dolfinx's point location gets them padded to (N, 3).
Points outside this rank's cells map to no cell; a distributed run builds each automaton's row on
the rank that owns its cell (:mod:`.distributed`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

# the cell search and P1 evaluation live in .cells (the weight rules import them from there);
# re-exported here, where callers have always found them
from .cells import NUDGE, barycentric, interpolate_p1, locate_cells, nudged  # noqa: F401
from .consistency_mass import floor_compensated

if TYPE_CHECKING:
    import dolfinx.mesh
    
    from mca_fem.fem.explicit import ExplicitSolver
    from mca_fem.fem.geometry import Geometry
    from mca_fem.fem.model import ElasticModel
    from mca_fem.mca.model import MCAModel
    from mca_fem.mca.solver import MCASolver
    from mca_fem.mca.state import MCAState
    
    from .zones import GroupZone


@dataclass(frozen=True)
class BoxZone:
    """The pure-MCA zone: an axis-aligned box [lo, hi] (dim,) [m], and the overlap width [m]
    (the band around the box where α ramps from 0 on the box to 1)."""

    lo: np.ndarray
    hi: np.ndarray
    width: float

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Euclidean distance (N,) [m] of points x (N, dim) to the box (0 inside)."""
        d = np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0)
        return np.sqrt((d**2).sum(axis=1))

    def ramp(self, x: np.ndarray) -> np.ndarray:
        """α (N,) = clip(distance / width, 0, 1)."""
        return np.clip(self.distance(x) / self.width, 0.0, 1.0)


@dataclass
class LayerWeights:
    """Weights of one coupled configuration.

    Attributes:
        alpha (n_nodes,): nodal α of the FE model's P1 field.
        wi (N,): automaton energy weight (pressure term; the mass too unless ``wm`` differs),
            1 − α(x_i) (corrected by the "consistent" rule).
        wm (N,): automaton mass weight, 1 − α(x_i) floored in the overlap.
        wp (N·cap,): pair-side weight (slots without a neighbour: 1): 1 − α at the pair
            midpoint, or the rule ``pair_rule``.
        overlap (N,) bool: automata inside the FE mesh (the constrained ones).
        cells (N,) int32: FE cell of each automaton (−1 outside the FE mesh).
        pair_rule: how ``wp`` (and, for "consistent", the pressure part of ``wi``) were
            read from α (:func:`compute_weights`).
        report: :class:`mca_fem.coupling.consistency.ConsistencyReport` of the consistent
            rule (None for the others).
    """

    alpha: np.ndarray
    wi: np.ndarray
    wm: np.ndarray
    wp: np.ndarray
    overlap: np.ndarray
    cells: np.ndarray
    pair_rule: str = "midpoint"
    report: object = None


PAIR_RULES = ("midpoint", "segment", "consistent")
#: the rule :func:`compute_weights` uses when none is given (docs/coupling.md, weights)
DEFAULT_PAIR_RULE = "consistent"


def compute_weights(fe_model: ElasticModel | _AlphaCarrier, mca_model: MCAModel,
                    mca_state: MCAState, zone: BoxZone | GroupZone, floor: float = 1e-3,
                    floor_energy: bool = False, pair_rule: str | None = None) -> LayerWeights:
    """Weights of the FE model and the automata for the pure-MCA ``zone``.

    Args:
        fe_model: :class:`mca_fem.fem.model.ElasticModel` (P1 α field).
        mca_model, mca_state: the automata (reference positions ``x0``, slots ``nbr``).
        zone: pure-MCA zone and overlap width.
        floor: mass-weight floor ε of overlap automata (0 < ε < 1).
        floor_energy: also floor the energy weights, α ∈ [ε, 1 − ε] in the overlap (what
            docs/coupling.md warns against; kept to measure the ghost force it makes).
        pair_rule: how the pair weights are read from α (default :data:`DEFAULT_PAIR_RULE`):

            * ``"midpoint"``: w_p = 1 − α_h(½(x_i + x_j));
            * ``"segment"``: w_p = 1 − (1/|b_p|) ∫_{b_p} α_h ds, the exact mean along the bond
              b_p = [x_i, x_j] (pieces outside the FE mesh count α = 0);
            * ``"consistent"``: the midpoint weights plus the smallest change of the pair and
              pressure weights that makes the linearised ghost force of every uniform strain
              vanish (:mod:`mca_fem.coupling.consistency`), where that can be met (h ≳ 2d;
              else the midpoint weights, ``report.applied`` False); the mass weights stay
              1 − α_h(x_i), floored.
    """
    rule = DEFAULT_PAIR_RULE if pair_rule is None else pair_rule
    if rule not in PAIR_RULES:
        raise ValueError(f"pair_rule must be one of {PAIR_RULES}, got {pair_rule!r}")
    if not 0.0 < floor < 1.0:
        raise ValueError(f"floor must lie in (0, 1), got {floor!r}")
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    dim = mesh.topology.dim
    if hasattr(zone, "nodal_alpha"):  # a zone of gmsh groups (coupling.zones.GroupZone)
        alpha = zone.nodal_alpha(fe_model)
    else:
        alpha = zone.ramp(space.tabulate_dof_coordinates()[:, :dim])
    if floor_energy:
        alpha = np.clip(alpha, floor, 1.0 - floor)
    x0 = np.asarray(mca_model.x0)
    cells = locate_cells(mesh, x0)
    overlap = cells >= 0
    wi = 1.0 - interpolate_p1(space, mesh, cells, x0, alpha)
    wm = np.where(overlap, np.maximum(wi, floor), wi)
    wm = floor_compensated(wm, wi, mca_model.mass, x0, overlap)  # the floor's mass moved
    cap = mca_model.capacity
    nbr = mca_state.nbr
    rows = np.repeat(np.arange(mca_model.n), cap)
    used = nbr >= 0
    wp = np.ones(nbr.shape[0])
    report = None
    if rule == "segment":
        from .segment import segment_mean

        once = np.flatnonzero(used & (rows < nbr))  # each pair once, copied to its mirror
        wp[once] = 1.0 - segment_mean(space, mesh, alpha, x0[rows[once]], x0[nbr[once]])
        wp[mca_state.mir[once]] = wp[once]
    else:
        # each pair once (its midpoint is the same float either way), copied to its mirror
        once = np.flatnonzero(used & (rows < nbr))
        mid = 0.5 * (x0[rows[once]] + x0[nbr[once]])
        wp[once] = 1.0 - interpolate_p1(space, mesh, locate_cells(mesh, mid), mid, alpha)
        wp[mca_state.mir[once]] = wp[once]
    if rule == "consistent":
        from .consistency import consistent_weights

        wp, wi, report = consistent_weights(fe_model, mca_model, mca_state, alpha, overlap,
                                            cells, wp, wi)
    return LayerWeights(alpha, wi, wm, wp, overlap, cells, rule, report)


@dataclass(frozen=True)
class _AlphaCarrier:
    """The α field of a region given by its geometry only (no FE model): the P1 Function
    ``alpha`` on ``geometry.mesh``; no material (the consistent rule then takes the automata's
    own λ, G)."""

    alpha: object
    geometry: object

    @property
    def mesh(self) -> dolfinx.mesh.Mesh:
        return self.geometry.mesh


def compute_weights_on(geometry: Geometry, mca_model: MCAModel, mca_state: MCAState,
                       zone: BoxZone | GroupZone, floor: float = 1e-3,
                       floor_energy: bool = False, pair_rule: str | None = None) -> LayerWeights:
    """:func:`compute_weights` on the FE geometry directly, without an FE model: the α field is
    the P1 field on ``geometry.mesh`` (e.g. the whole mesh loaded on every rank of a
    distributed run, before the automata are distributed). The consistent rule takes the
    automata's own λ, G for the continuum's stress (there is no FE material here).

    Args:
        geometry: :class:`mca_fem.fem.geometry.Geometry` of the FE region (``mesh``, cell
            groups for a :class:`mca_fem.coupling.zones.GroupZone`).
        mca_model, mca_state, zone, floor, floor_energy, pair_rule: as :func:`compute_weights`.
    """
    import dolfinx.fem as dfem

    alpha = dfem.Function(dfem.functionspace(geometry.mesh, ("Lagrange", 1)))
    return compute_weights(_AlphaCarrier(alpha, geometry), mca_model, mca_state, zone, floor,
                           floor_energy, pair_rule)


def balance_inline_pairs(weights: LayerWeights, mca_model: MCAModel, mca_state: MCAState,
                         axis: int,
                         tol: float = 1e-6) -> None:
    """Torque-balanced weights for the pairs lying *along* an α kink line of a slab layer
    (α varying along ``axis`` only), in place on ``weights.wp``.

    With midpoint weights, an automaton on a kink column sees its diagonal pairs weighted
    w_L (towards −axis) and w_R (+axis) and its in-column pairs w_v with w_L + w_R ≠ 2 w_v, so
    under an affine shear its shear tractions leave a torque (measured: 0.096 S0 E ε r, a ghost
    force 2.8e-2 once the rotation is tied to the FE). Setting the in-column pairs to
    w_v = ½(w̄_L + w̄_R), a missing side counting 0 (the FE-side edge), cancels it; under
    affine strain the in-column pairs' forces cancel pairwise, so the force balance is unchanged
    (ghost ≤ 4e-8 for a general strain of 1e-7, measured). Conforming column layouts only;
    a general rule for curved or corner layers is TODO (docs/coupling.md).

    Weights the consistent rule has corrected (``weights.report.applied``) are left as they
    are: they have no ghost torque already, and averaging their in-column pairs would undo the
    correction."""
    if getattr(weights.report, "applied", False):
        return
    x0 = np.asarray(mca_model.x0)
    cap, nbr, wp = mca_model.capacity, mca_state.nbr, weights.wp
    tol = tol * float(mca_model.rad.max())
    rows = np.repeat(np.arange(mca_model.n), cap)
    used = nbr >= 0
    dx = np.zeros(nbr.shape[0])
    dx[used] = x0[nbr[used], axis] - x0[rows[used], axis]
    side = np.where(~used, 0, np.where(dx < -tol, -1, np.where(dx > tol, 1, 2)))  # 2: in-line
    per = side.reshape(mca_model.n, cap)
    w = wp.reshape(mca_model.n, cap)

    def mean_of(code: int) -> np.ndarray:
        sel = per == code
        return np.where(sel.any(axis=1), (w * sel).sum(axis=1) / np.maximum(sel.sum(axis=1), 1), 0.0)

    target = 0.5 * (mean_of(-1) + mean_of(1))  # per owner automaton
    inline = np.flatnonzero(side == 2)
    vals = 0.5 * (target[rows[inline]] + target[nbr[inline]])  # same value on both sides
    wp[inline] = vals


def apply_weights(weights: LayerWeights, fe_solver: ExplicitSolver,
                  mca_solver: MCASolver) -> None:
    """Put the weights into both regions: α into the FE model (K, M and Δt_crit rebuilt; the
    FE's own step check is skipped here, the coupled system's stability is the coupled
    solver's), w into the automata (inverse masses refreshed, forces re-evaluated)."""
    fe_solver.model.alpha.x.array[:] = weights.alpha
    fe_solver.model.alpha.x.scatter_forward()
    unsafe = fe_solver.allow_unsafe
    fe_solver.allow_unsafe = True
    try:
        fe_solver.reassemble()
    finally:
        fe_solver.allow_unsafe = unsafe
    mca_solver.set_weights(weights.wi, weights.wm, weights.wp)
    mca_solver.compute_forces()  # the engine's force pass at the current positions (new weights)


@dataclass
class LayerMap:
    """Kinematic map of the overlap automata onto the FE field.

    Attributes:
        automata (L,) int64: indices of the overlap automata.
        N (L·dim, ndof) CSR: v_i = Σ_I N_I(x_i) v_I, rows i·dim + k, FE unrolled dofs.
        R (L·nrot, ndof) CSR: ω_i = ½ curl v(x_i) (2D nrot = 1; 3D 3).
        nodes (L, dim + 1) int64 or None: the FE nodes of each automaton's cell (the rows'
            dofs are node·dim + c); shape (L, dim + 1): N_a(x_i); half_grad (L, dim + 1, dim):
            ½ ∇N_a [1/m]. The cell form of N and R (:mod:`.layer_p1`); None where a map was
            built from its matrices only.
    """

    automata: np.ndarray
    N: sp.csr_matrix
    R: sp.csr_matrix
    nodes: np.ndarray | None = None
    shape: np.ndarray | None = None
    half_grad: np.ndarray | None = None

    @property
    def G(self) -> sp.csr_matrix:
        """[N; R] stacked (L·(dim + nrot), ndof)."""
        return sp.vstack([self.N, self.R]).tocsr()


def build_layer_map(fe_model: ElasticModel, points: np.ndarray, automata: np.ndarray,
                    cells: np.ndarray) -> LayerMap:
    """Map the automata (indices ``automata``, positions ``points`` (L, dim) [m], FE ``cells``)."""
    if fe_model.degree != 1:
        raise ValueError("the layer map supports P1 FE models only")
    mesh, V = fe_model.mesh, fe_model.V
    dim = mesh.topology.dim
    nrot = 1 if dim == 2 else 3
    imap = V.dofmap.index_map
    ndof = (imap.size_local + imap.num_ghosts) * V.dofmap.index_map_bs
    vals, grads = barycentric(mesh, cells, points)
    nodes = V.dofmap.list[cells]  # (L, dim+1) block dofs, geometry-node order (P1)
    L, nv = nodes.shape
    rows = np.repeat(np.arange(L), nv)
    ni, nj, nvals = [], [], []
    for k in range(dim):
        ni.append(rows * dim + k)
        nj.append(nodes.ravel() * dim + k)
        nvals.append(vals.ravel())
    N = sp.csr_matrix((np.concatenate(nvals), (np.concatenate(ni), np.concatenate(nj))),
                      shape=(L * dim, ndof))
    # ½ curl: 2D ω = ½(∂v_y/∂x − ∂v_x/∂y); 3D ω_a = ½ ε_abc ∂_b v_c
    terms = [(0, 0, 1, 1.0), (0, 1, 0, -1.0)] if dim == 2 else [
        (0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 2, 0, 1.0), (1, 0, 2, -1.0),
        (2, 0, 1, 1.0), (2, 1, 0, -1.0)]
    ri, rj, rv = [], [], []
    for comp, j, k, sign in terms:
        ri.append(rows * nrot + comp)
        rj.append(nodes.ravel() * dim + k)
        rv.append(0.5 * sign * grads[:, :, j].ravel())
    R = sp.csr_matrix((np.concatenate(rv), (np.concatenate(ri), np.concatenate(rj))),
                      shape=(L * nrot, ndof))
    return LayerMap(np.asarray(automata, np.int64), N, R, np.asarray(nodes, np.int64),
                    np.asarray(vals, np.float64), 0.5 * np.asarray(grads, np.float64))
