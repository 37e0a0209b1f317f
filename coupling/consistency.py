"""Quadrature-consistent weights of a handshake layer: the pair rules beyond the midpoint.

Why the midpoint weights leave ghost forces on a non-conforming layer
---------------------------------------------------------------------
Put a uniform strain ε on both regions, the overlap automata slaved to the P1 field
(v_i = Σ_I N_I(x_i) v_I, ω_i = ½ curl v(x_i)). The ghost force on a generalized degree of
freedom (a component of an FE node, or of a free automaton of the zone) is minus the gradient
of the coupled energy there, linear in the weights::

    g_I(ε) = − ∫ α σ(ε) · ∇φ_I dΩ  +  Σ_p w_p b_{p,I}(ε)  +  Σ_i w_i c_{i,I}(ε)         (1)

b_{p,I}: the force of pair p at unit weight (normal 2Ḡ e_p A n, shear A τ_p, their torques
q n × A τ_p) carried to I by the slaving map; c_{i,I}: that of automaton i's pressure term.
The unweighted lattice is in equilibrium, Σ_p b_{p,I} + Σ_i c_{i,I} = 0 in the interior, so
g = 0 asks the pairs to integrate the FE's share exactly: Σ_p (1 − w_p) b_{p,I} +
Σ_i (1 − w_i) c_{i,I} = −∫ α σ · ∇φ_I for every P1 test function. That is a quadrature
condition on the weights (the *integration constraint* of meshfree Galerkin methods, whose
variationally consistent integration corrects the quadrature the same way). Any rule that
reads 1 − α pair by pair misses it by O(d/W) (d automaton diameter, W layer width):

* the lattice samples the hat functions: with a linear α every automaton feels the body force
  −V0 σ ∇α, which node I collects as σ ∇α Σ_i V0 φ_I(x_i) instead of σ ∇α ∫ φ_I; on the
  unstructured mesh at h/d = 2.5 the lattice sum misses ∫ φ_I by up to 5.5 % (rms 1.6 %),
  which alone is a ghost of order 0.1 E ε A at W = 5d;
* the inner interface (α = 0) crosses lattice rows: the free automata next to it have pairs
  of weight below 1, and the FE's α > 0 between the interface and the first slaved row has no
  automata under it;
* the outer edge (α = 1): the lattice stops a fraction of d inside it, so the last automata
  have w > 0 and an incomplete neighbourhood (a wrong mean strain).

Measured (tests/coupling/test_patch_nonconforming.py, h/d = 2.5, W = 5d): midpoint weights
0.07–0.24 E ε A, halving when W doubles. The exact mean of 1 − α along each bond
(``pair_rule="segment"``, :mod:`mca_fem.coupling.segment`) differs from the midpoint only where
a bond crosses a kink of the P1 field and fixes none of the three (measured: 5–36 % larger on
the FE nodes, up to 1.9× on the free automata).
The per-element identity Σ_p w_p A |b_p ∩ e| n_p ⊗ n_p = (∫_e (1 − α)) I of the design note is
not the criterion in 2D: the unweighted lattice, which has no ghost force, misses it by
17–21 % rms per triangle (a triangle is not a union of lattice cells), the zero-ghost weights
below by 9 %.

The consistent rule (``pair_rule="consistent"``)
------------------------------------------------
Keep the midpoint weights as the estimate w⁰ and add the smallest change δ (Euclidean norm
over the pair and pressure weights) that makes (1) vanish for the strains of a basis (3 in 2D,
6 in 3D) on every constrained row::

    M δ = r,    r = −g(w⁰),    δ = lim Mᵀ (M Mᵀ + μ² I)⁻¹ r                               (2)

Rows: the FE node components and the free automata's forces and torques / r, per basis strain,
in units of E A per unit strain; columns: the pairs with a slaved end and the pressure weights
of the slaved automata. (2) is solved by iterated Tikhonov on one sparse factorisation
(:func:`~mca_fem.coupling.consistency_solve.tikhonov_solve`: SuperLU in 2D, MUMPS Cholesky
in 3D) to a ghost of 1e-6 E ε A. Rows left out: the body's own surface (FE nodes on exterior
facets other than the zone interface or touching slaved automata that miss a neighbour outside
the FE mesh; free automata that are not deep inside the zone), where an affine state is not an
equilibrium of either region. The correction
is kept only when (2) can be met: fewer rows than unknowns in 2D, which needs h ≳ 2d (at h ≈ d
every FE node has about four unknowns for six rows), at most 0.6 rows per unknown in 3D
(:data:`MAX_ROW_RATIO`: a tetrahedral node carries 18 rows, 3 components × 6 strains, and an
FCC automaton about 7 unknowns, 6 pairs and its pressure weight), the ghost cut at least
tenfold, the weights inside [−1, 2]; otherwise the midpoint weights stay (``report.applied``
False). The rows are counted before anything is assembled (:func:`count_rows`, exact,
:mod:`.consistency_rows`), and a system taller than that is never assembled (a growth event
of the main job: 1.2–1.5 rows per unknown).

3D (tests/coupling/test_patch_nonconforming_3d.py: tetrahedra of gmsh size 2.5d, mean longest
edge 3.7d, box ring 5d wide, 4,620 automata): ghost 0.26–0.65 E ε A with midpoint weights,
≤ 8.6e-7 with the consistent ones (weights −0.24 … 1.02, change 2.9 % rms), 9,867 rows for
28,995 unknowns, 6–9 s. Nearer square systems are not met: at gmsh size 1.5d (0.88 rows per
unknown) the ghost stays at 3.6e-2 with weights −9 … 11.

What it keeps and what it gives up: the mass weights are untouched, 1 − α_h(x_i) floored, so
the kinetic energy is split exactly; the zone's own pairs and automata keep w = 1; with no
ghost force the stored energy of a uniform strain is W(ε)|Ω| exactly (measured ≤ 1e-8,
against −0.5…−0.9e-3 with midpoint weights). The pointwise α + w = 1 of the energy weights is
given up: the change is 5–8 % rms at W = 5d (1.6 % at 10d), and the pressure weights of some
automata within 2d of the α = 1 edge (where the FE carries the energy) go below 0, down to
−0.16 (hole) and −0.63 (box) at h/d = 2.5, with α_h + w ≥ 0.33 everywhere; the coupled
stiffness stays positive definite (its lowest non-rigid eigenvalue moves by 0.06 %, 2D and
3D).

Shapes: points (N, dim) [m]; per-side arrays (N·cap,) as ``state.wp``. Serial.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from mca_fem.mca import params as P

from .cells import p1_gradients
from .consistency_rows import (body_surface, deep_automata, pair_ends, slaving_map, surface_nodes,
                               touched_rows)
from .consistency_solve import tikhonov_solve

if TYPE_CHECKING:
    from mca_fem.fem.model import ElasticModel
    from mca_fem.mca.model import MCAModel
    from mca_fem.mca.state import MCAState

__all__ = ["ConsistencyReport", "ConsistencySystem", "linked_pairs", "affine_columns",
           "PairGeometry", "pair_geometry",
           "consistency_system", "consistent_weights"]


# --------------------------------------------------------------------------- the linear law


def linked_pairs(mca_model: MCAModel,
                 mca_state: MCAState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linked pairs counted once: automata (i, j), i < j, and their slots (k on i, m on j)."""
    cap = mca_model.capacity
    nbr, st = mca_state.nbr, mca_state.st
    owner = np.repeat(np.arange(mca_model.n), cap)
    k = np.flatnonzero((nbr >= 0) & (st == P.LINKED))
    k = k[owner[k] < nbr[k]]
    return owner[k], nbr[k].astype(np.int64), k, mca_state.mir[k].astype(np.int64)


def _row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ_c a[:, c] b[:, c] (P,) of (P, dim) arrays, left to right: ``(a * b).sum(axis=1)``
    bit for bit (numpy adds a row shorter than 8 in order) without its slow short reduction."""
    out = a[:, 0] * b[:, 0]
    for c in range(1, a.shape[1]):
        out = out + a[:, c] * b[:, c]
    return out


def _cross(n: np.ndarray, v: np.ndarray) -> np.ndarray:
    """n × v per row: (P,) in 2D (the z component), (P, 3) in 3D."""
    if n.shape[1] == 2:
        return n[:, 0] * v[:, 1] - n[:, 1] * v[:, 0]
    return np.cross(n, v)


def affine_columns(mca_model: MCAModel,
                   pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                   grad: np.ndarray, geometry: PairGeometry | None = None
                   ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Generalized forces of the automata under the affine displacement u = grad·x (grad
    symmetric (dim, dim), no rotations), linearised, per unit weight.

    Returns (B_pair (N·nd, P), B_auto (N·nd, N)) with nd = dim + nrot rows per automaton
    (force [N or N/m], then torque / r [same units]): column p is the force of pair p at
    w_p = 1 (normal 2Ḡ e n, shear A τ, their torques q n × A τ), column i that of automaton i's
    pressure term at w_i = 1 (A (dim/2) λ_i ē_i n on i, the opposite on each neighbour). The
    MCA kernels give the same to O(ε²) (tests/coupling/test_patch_nonconforming.py).
    ``geometry``: the pairs' :func:`pair_geometry` when known (the same for every strain)."""
    pg = pair_geometry(mca_model, pairs) if geometry is None else geometry
    data, _, _, Ba = _column_values(mca_model, pairs, grad, pg)
    npair, nd = len(pairs[0]), pg.nd
    # column p: rows i·nd + (0..nd−1) then j·nd + (0..nd−1), no two alike, so CSC → CSR gives
    # the canonical arrays of the COO → CSR (the same entries, sorted) without its row sort
    idx = (np.stack([pairs[0], pairs[1]], axis=1)[:, :, None] * nd + np.arange(nd)).ravel()
    Bp = sp.csc_matrix((data.ravel(), idx, np.arange(0, 2 * nd * npair + 1, 2 * nd)),
                       shape=(pg.n_a * nd, npair)).tocsr()
    return Bp, Ba


def _column_values(mca_model: MCAModel,
                   pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                   grad: np.ndarray, pg: PairGeometry, auto_matrix: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, sp.csr_matrix | None]:
    """The values :func:`affine_columns`'s matrices hold: B_pair's entries (P, 2, nd)
    (column p: on i's rows ``[p, 0]``, on j's ``[p, 1]``), the pressure terms f_i, f_j
    (P, dim) of the pair's automata, and B_auto (N·nd, N) CSR (None unless ``auto_matrix``)."""
    i, j = pairs[0], pairs[1]
    m = mca_model
    n_a, dim, nrot, nd = pg.n_a, pg.dim, pg.nrot, pg.nd
    area, n_c = m.packing.contact_area, m.packing.n_c
    rscale = 1.0 / float(m.rad.max())
    lam = m.mat[m.mid, P.LAM]
    n, r0, qi = pg.n, pg.r0, pg.qi
    gn = n @ grad.T  # grad · n
    e = _row_dot(n, gn)
    tau = pg.kt_r0[:, None] * (gn - e[:, None] * n)  # (P, dim): A-free shear traction
    force = area * (pg.g_sum * e)[:, None] * n + area * tau  # on i at w_p = 1
    arm = _cross(n, area * tau).reshape(len(i), nrot) * rscale  # (n × Aτ) / r
    data = np.empty((len(i), 2, nd))
    data[:, 0, :dim], data[:, 1, :dim] = force, -force
    data[:, 0, dim:] = qi[:, None] * arm  # q_i n × Aτ on i, q_j n × Aτ on j: one sign
    data[:, 1, dim:] = (r0 - qi)[:, None] * arm
    ebar = (np.bincount(i, e, n_a) + np.bincount(j, e, n_a)) / n_c
    fi = (area * 0.5 * dim * lam[i] * ebar[i])[:, None] * n  # automaton i's term on pair (i,j)
    fj = (area * 0.5 * dim * lam[j] * ebar[j])[:, None] * n  # automaton j's term
    if not auto_matrix:
        return data, fi, fj, None
    rows, cols_, vals = [], [], []
    for c in range(dim):
        rows += [i * nd + c, j * nd + c, j * nd + c, i * nd + c]
        cols_ += [i, i, j, j]
        vals += [fi[:, c], -fi[:, c], -fj[:, c], fj[:, c]]
    Ba = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_))),
                       shape=(n_a * nd, n_a))
    return data, fi, fj, Ba


@dataclass(frozen=True)
class PairGeometry:
    """What :func:`affine_columns` needs of the pairs that no strain changes: automata
    ``n_a``, ``dim``, rotations ``nrot`` and rows per automaton ``nd``; per pair (P,): the
    unit direction ``n`` (P, dim), length ``r0`` [m], contact point's distance from i ``qi``
    [m], shear stiffness ``kt_r0`` [Pa] and ``g_sum`` = G_i + G_j [Pa]."""

    n_a: int
    dim: int
    nrot: int
    nd: int
    n: np.ndarray
    r0: np.ndarray
    qi: np.ndarray
    kt_r0: np.ndarray
    g_sum: np.ndarray


def pair_geometry(mca_model: MCAModel,
                  pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> PairGeometry:
    """The strain-free part of :func:`affine_columns` (computed once for the basis strains)."""
    i, j = pairs[0], pairs[1]
    m = mca_model
    x0 = np.asarray(m.x0)
    n_a, dim = x0.shape
    nrot = 1 if dim == 2 else 3
    G = m.mat[m.mid, P.G]
    dx = x0[j] - x0[i]
    r0 = np.linalg.norm(dx, axis=1)
    n = dx / r0[:, None]
    ri, rj = m.rad[i], m.rad[j]
    qi = r0 * ri / (ri + rj)
    Gi, Gj = G[i], G[j]
    kt_r0 = 2.0 * Gi * Gj * r0 / ((r0 - qi) * Gi + qi * Gj)  # traction per unit shear strain
    return PairGeometry(n_a, dim, nrot, dim + nrot, n, r0, qi, kt_r0, Gi + Gj)


# --------------------------------------------------------------------------- the correction


@dataclass
class ConsistencyReport:
    """What the consistent rule did (forces relative to E A per unit strain: the force of one
    pair side, contact area A, Young's modulus E, at strain 1).

    Attributes:
        ghost_before, ghost_after: largest linearised ghost force over the constrained rows
            and the basis strains, with the estimate w⁰ and with the corrected weights.
        rows, unknowns: size of the system (2). A system taller than :data:`MAX_ROW_RATIO` ×
            the unknowns is found so by counting its rows (:func:`count_rows`, exact) and is
            neither assembled nor solved; the count stops after the first basis strains whose
            rows exceed that (then a lower bound of the rows: the same figure as an assembly
            that stops there), and its ghost figures are NaN unless asked for
            (``tall_ghost``: over the rows counted).
        change_max, change_rms: the weight change δ (pair and pressure weights).
        w_min, w_max: the range of the corrected weights (below 0 only where the FE carries
            most of the energy; module docstring).
        applied: False when (2) could not be met and the estimates were kept
            (:func:`consistent_weights`; NaN ghost figures: a dimension outside ``dims``).
    """

    ghost_before: float
    ghost_after: float
    rows: int
    unknowns: int
    change_max: float
    change_rms: float
    w_min: float
    w_max: float
    applied: bool


def _basis(dim: int) -> list[np.ndarray]:
    """Unit symmetric strains (dim, dim): the normal ones, then the shears ε_ab = ε_ba = 1."""
    out = []
    for a in range(dim):
        e = np.zeros((dim, dim))
        e[a, a] = 1.0
        out.append(e)
    for a in range(dim):
        for b in range(a + 1, dim):
            e = np.zeros((dim, dim))
            e[a, b] = e[b, a] = 1.0
            out.append(e)
    return out


def _fe_cell_terms(space, mesh, alpha) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The strain-free part of :func:`_fe_forces`: per cell (C,) ∫_e α [m² or m³], the P1
    gradients (C, nv, dim) [1/m] and the cells' dofs (C, nv)."""
    tdim = mesh.topology.dim
    ncell = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
    cells = np.arange(ncell, dtype=np.int32)
    x = mesh.geometry.x[:, :tdim][mesh.geometry.dofmaps[0][cells]]
    vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / np.prod(np.arange(1, tdim + 1))
    grads = p1_gradients(mesh, cells)  # (C, nv, dim)
    dofs = space.dofmap.list[cells]
    return vol * alpha[dofs].mean(axis=1), grads, dofs


def _fe_forces(space, mesh, alpha, mu: float, lam: float, grad: np.ndarray,
               terms: tuple | None = None) -> np.ndarray:
    """FE internal force (n_nodes·dim,) [N or N/m] of u = grad·x: −Σ_e (∫_e α) σ ∇φ_I|_e
    (P1: ∇φ constant per cell, α linear, so ∫_e α = |e| · mean nodal α). ``terms``: the
    mesh's :func:`_fe_cell_terms` when known."""
    tdim = mesh.topology.dim
    w, grads, dofs = _fe_cell_terms(space, mesh, alpha) if terms is None else terms
    sig = 2.0 * mu * grad + lam * np.trace(grad) * np.eye(tdim)
    f = -(w[:, None, None] * (grads @ sig.T))  # (C, nv, dim): σ ∇φ per vertex
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    # per component the sums in the order of the cells' vertices, from 0: np.add.at's, bit
    # for bit, without its slow unbuffered loop
    flat = dofs.ravel()
    return np.column_stack([np.bincount(flat, f[:, :, c].ravel(), nnode)
                            for c in range(tdim)]).ravel()


#: the factorisation of (2) per dimension (:func:`.consistency_solve.tikhonov_solve`)
SOLVERS = {2: "splu", 3: "cholesky"}

#: (2) is solved only with rows ≤ this × unknowns, per dimension. 2D: fewer rows than unknowns
#: (h ≳ 2d). 3D, measured on the tetrahedral patch (W = 5d): 0.34 rows per unknown (gmsh size
#: 2.5d) ghost 8.6e-7; 0.51 (2d) 2.2e-5; 0.88 (1.5d) stuck at 3.6e-2 with weights −9 … 11
#: after a 104 s factorisation: not met, and too costly to try
MAX_ROW_RATIO = {2: 1.0, 3: 0.6}


@dataclass
class ConsistencySystem:
    """The linear system (2) of one configuration.

    Attributes:
        M (R, U) CSR: rows = constrained generalized components × basis strains, in units of
            E A per unit strain; columns = the unknown weights (pairs, then automata).
        r (R,): −(ghost force with the estimate w⁰), same units.
        w0 (U,): the estimate of the unknowns.
        alpha0 (U,): 1 − w⁰, the FE share where each unknown sits.
        sides (Pu,), mirrors (Pu,): the slots of the unknown pairs (both carry the weight).
        automata (Au,): the automata whose pressure weight is unknown.
        untouched: the largest |r| on rows no unknown reaches (not correctable).
        complete: False when the assembly stopped after the basis strains whose rows already
            outnumbered ``max_ratio`` × the unknowns (:func:`consistency_system`): M and r
            hold those strains' rows only.
    """

    M: sp.csr_matrix
    r: np.ndarray
    w0: np.ndarray
    alpha0: np.ndarray
    sides: np.ndarray
    mirrors: np.ndarray
    automata: np.ndarray
    untouched: float
    complete: bool = True

    def weights(self, delta: np.ndarray, wp: np.ndarray, wi: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(wp, wi) with the unknowns at w⁰ + δ (copies)."""
        wp, wi = wp.copy(), wi.copy()
        npu = self.sides.size
        wp[self.sides] = self.w0[:npu] + delta[:npu]
        wp[self.mirrors] = wp[self.sides]
        wi[self.automata] = self.w0[npu:] + delta[npu:]
        return wp, wi


def _keep_columns(A: sp.csr_matrix, keep: np.ndarray) -> sp.csr_matrix:
    """``A[:, keep]`` (``keep`` (n_cols,) bool) for a CSR matrix: the same entries in the same
    order, without scipy's general column indexing (a tenth of a rebuild's consistency
    system on the large plate)."""
    new_col = np.cumsum(keep) - 1
    sel = keep[A.indices]
    kept = np.zeros(sel.size + 1, np.int64)
    np.cumsum(sel, out=kept[1:])
    indptr = kept[A.indptr]  # kept entries before each row's start
    return sp.csr_matrix((A.data[sel], new_col[A.indices[sel]], indptr),
                         shape=(A.shape[0], int(keep.sum())))


@dataclass
class SystemLayout:
    """The rows and columns of (2) for one configuration (no strain in it): shared by the row
    count (:func:`count_rows`) and the assembly (:func:`consistency_system`).

    Attributes:
        pairs: :func:`linked_pairs`. geometry: their :func:`pair_geometry`.
        PT (n_gen, N·nd) CSR: the slaving map's transpose (FE node components, then nd per
            free automaton). keep_row (n_gen,) bool: the constrained rows (the body's surface
            left out). free (F,): the free automata.
        col_p (P,) bool, col_a (Au,), keep_a (N,) bool: the unknown pairs and automata.
        unknowns: their number. scale: E A [N or N/m per unit strain]. mu, lam: the
            continuum's Lamé constants [Pa].
    """

    pairs: tuple
    geometry: PairGeometry
    PT: sp.csr_matrix
    keep_row: np.ndarray
    free: np.ndarray
    col_p: np.ndarray
    col_a: np.ndarray
    keep_a: np.ndarray
    unknowns: int
    scale: float
    mu: float
    lam: float


def system_layout(fe_model: ElasticModel, mca_model: MCAModel, mca_state: MCAState,
                  alpha: np.ndarray, overlap: np.ndarray, cells: np.ndarray) -> SystemLayout:
    """The :class:`SystemLayout` of (2) (arguments as :func:`consistent_weights`)."""
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    x0 = np.asarray(mca_model.x0)
    dim = x0.shape[1]
    nd = dim + (1 if dim == 2 else 3)
    pairs = linked_pairs(mca_model, mca_state)
    rscale = 1.0 / float(mca_model.rad.max())
    Pm, nfe, free = slaving_map(space, mesh, x0, overlap, cells, rscale)
    if hasattr(fe_model, "lame"):
        mu, lam = fe_model.lame()
    else:  # the material of the first slaved automaton (the layer's)
        first = int(np.argmax(overlap))
        mu = float(mca_model.mat[mca_model.mid[first], P.G])
        lam = float(mca_model.mat[mca_model.mid[first], P.LAM])
    scale = mca_model.packing.contact_area * float(mca_model.mat[:, P.E].max())
    # rows left out: the body's own surface (FE nodes on its facets or touching automata on
    # it, free automata that are not deep inside the zone)
    surface = surface_nodes(space, mesh, alpha)
    on_body = body_surface(mesh, mca_model, mca_state, pairs) & overlap
    if on_body.any():
        surface[np.unique(space.dofmap.list[cells[on_body]])] = True
    deep_free = np.repeat(deep_automata(mca_model, mca_state)[free], nd)
    keep_row = np.concatenate([~np.repeat(surface, dim), deep_free])
    col_p = overlap[pairs[0]] | overlap[pairs[1]]
    col_a = np.flatnonzero(overlap)
    keep_a = np.zeros(mca_model.n, bool)
    keep_a[col_a] = True
    return SystemLayout(pairs, pair_geometry(mca_model, pairs), Pm.T.tocsr(), keep_row, free,
                        col_p, col_a, keep_a, int(col_p.sum()) + col_a.size, scale, mu, lam)


def count_rows(layout: SystemLayout, mca_model: MCAModel, max_ratio: float | None = None
               ) -> tuple[int, list]:
    """The rows of (2) as :func:`consistency_system` assembles them, counted without its
    products (:func:`.consistency_rows.touched_rows`, exact): (rows, the column values
    (B_pair's entries, f_i, f_j) of each strain counted). With ``max_ratio`` the count stops,
    as the assembly does, after the first basis strains whose rows exceed ``max_ratio`` × the
    unknowns (then fewer strains than the basis has)."""
    pg = layout.geometry
    ends = pair_ends(layout.pairs[0], layout.pairs[1], pg.n_a)
    own_sums = np.diff(ends[0]).max(initial=0) <= 8  # B_auto's sums without scipy's matrix
    kept = np.flatnonzero(layout.keep_row)
    rows, values = 0, []
    for g in _basis(pg.dim):
        if max_ratio is not None and rows > max_ratio * layout.unknowns:
            break
        data, fi, fj, Ba = _column_values(mca_model, layout.pairs, g, pg, not own_sums)
        rows += int(touched_rows(layout.PT, kept, pg.nd, layout.pairs, ends, layout.col_p,
                                 data, fi, fj, layout.keep_a, Ba).sum())
        values.append((data, fi, fj))
    return rows, values


def _ghost(fe_model, layout: SystemLayout, alpha, wp, wi, values: list) -> float:
    """Largest |g(w⁰)| (1) over the kept rows of the basis strains of ``values``
    (:func:`count_rows`), relative to E A (the ``ghost_before`` of a system not assembled):
    the forces of the weighted pairs and automata summed per automaton, then carried by Pᵀ
    (the assembled system's figure to round-off: its products sum in another order)."""
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    pg, (i, j, k, _) = layout.geometry, layout.pairs
    nd, dim, terms, out = pg.nd, pg.dim, _fe_cell_terms(space, mesh, alpha), 0.0
    idx = (np.stack([i, j], axis=1)[:, :, None] * nd + np.arange(nd)).ravel()
    ri, rj = (i[:, None] * nd + np.arange(dim)).ravel(), (j[:, None] * nd + np.arange(dim)).ravel()
    for g, (data, fi, fj) in zip(_basis(dim), values):
        fa = (fi * wi[i][:, None] + fj * wi[j][:, None]).ravel()  # the pressure terms on i
        f = (np.bincount(idx, (data * wp[k][:, None, None]).ravel(), pg.n_a * nd)
             + np.bincount(ri, fa, pg.n_a * nd) - np.bincount(rj, fa, pg.n_a * nd))
        g0 = (np.concatenate([_fe_forces(space, mesh, alpha, layout.mu, layout.lam, g, terms),
                              np.zeros(layout.free.size * nd)]) + layout.PT @ f)
        kept = g0[layout.keep_row]
        out = max(out, float(np.abs(kept).max()) / layout.scale if kept.size else 0.0)
    return out


def consistency_system(fe_model: ElasticModel, mca_model: MCAModel, mca_state: MCAState,
                       alpha: np.ndarray, overlap: np.ndarray,
                       cells: np.ndarray, wp: np.ndarray, wi: np.ndarray,
                       max_ratio: float | None = None,
                       layout: SystemLayout | None = None) -> ConsistencySystem:
    """Assemble (2) for the estimates ``wp`` (per side) and ``wi`` (:func:`consistent_weights`).

    ``max_ratio``: stop after the first basis strains whose touched rows exceed ``max_ratio`` ×
    the unknowns (a system too tall to be solved; ``complete`` False: at h = d in 3D the rows
    are ~3 × the unknowns, so two of the six strains tell, a third of the assembly). None:
    every strain. ``layout``: the configuration's :func:`system_layout` when known."""
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    lay = (system_layout(fe_model, mca_model, mca_state, alpha, overlap, cells)
           if layout is None else layout)
    i, j, k, m = lay.pairs
    nd, scale, free, keep_row = lay.geometry.nd, lay.scale, lay.free, lay.keep_row
    col_p, col_a, keep_a, unknowns = lay.col_p, lay.col_a, lay.keep_a, lay.unknowns
    blocks, rhs = [], []
    terms = _fe_cell_terms(space, mesh, alpha)
    PTk = lay.PT[keep_row]  # the kept rows once (the same entries as the product's rows)
    rows, complete = 0, True
    for g in _basis(lay.geometry.dim):
        if max_ratio is not None and rows > max_ratio * unknowns:
            complete = False
            break
        Bp, Ba = affine_columns(mca_model, lay.pairs, g, lay.geometry)
        Mp = (PTk @ Bp).tocsr() / scale
        Ma = (PTk @ Ba).tocsr() / scale
        g0 = (np.concatenate([_fe_forces(space, mesh, alpha, lay.mu, lay.lam, g, terms),
                              np.zeros(free.size * nd)])[keep_row] / scale
              + Mp @ wp[k] + Ma @ wi)
        blocks.append(sp.hstack([_keep_columns(Mp, col_p), _keep_columns(Ma, keep_a)]).tocsr())
        rhs.append(-g0)
        rows += int(np.count_nonzero(np.diff(blocks[-1].indptr)))
    M = sp.vstack(blocks).tocsr()
    r = np.concatenate(rhs)
    touched = np.diff(M.indptr) > 0
    untouched = float(np.abs(r[~touched]).max()) if (~touched).any() else 0.0
    w0 = np.concatenate([wp[k[col_p]], wi[col_a]])
    return ConsistencySystem(M[touched], r[touched], w0, 1.0 - w0, k[col_p], m[col_p], col_a,
                             untouched, complete)


def consistent_weights(fe_model: ElasticModel, mca_model: MCAModel, mca_state: MCAState,
                       alpha: np.ndarray, overlap: np.ndarray,
                       cells: np.ndarray, wp: np.ndarray, wi: np.ndarray, *,
                       damping: float = 1e-6, tol: float = 1e-6, iterations: int = 32,
                       accept: float = 0.1, bounds: tuple[float, float] = (-1.0, 2.0),
                       dims: tuple[int, ...] = (2, 3), solver: str | None = None,
                       tall_ghost: bool = False
                       ) -> tuple[np.ndarray, np.ndarray, ConsistencyReport]:
    """The consistent pair (per side, (N·cap,)) and pressure ((N,)) weights closest to the
    estimates ``wp``, ``wi`` (module docstring, (2)).

    The correction is kept only where (2) can be met: fewer rows than unknowns (an FE size of
    about two automaton diameters or more; at h ≈ d every FE node has too few pairs), the
    largest ghost force cut to ``accept`` × its value or below, and every weight inside
    ``bounds``. Otherwise the estimates are returned unchanged (``report.applied`` False).
    Only in the dimensions ``dims`` (both by default). The system is solved only when the rows
    are at most :data:`MAX_ROW_RATIO` × the unknowns (3D: 0.6; a near-square 3D system is
    neither met nor cheap to try, module docstring); its rows are counted first, exactly,
    without its products (:func:`count_rows`), and a system found too tall is not assembled.

    Args:
        fe_model: the FE model (its P1 ``alpha`` space and mesh; ``lame()`` for σ when it has
            one, else the automata's own λ, G: the plane-strain continuum they represent).
        alpha (n_nodes,): nodal α. overlap (N,) bool, cells (N,) int32: the slaved automata and
            their FE cells (:func:`mca_fem.coupling.layer.compute_weights`).
        damping, tol, iterations: of the solve (:func:`.consistency_solve.tikhonov_solve`);
            tol is the target of the largest linearised ghost force, relative to E A per
            unit strain.
        solver: "splu" or "cholesky" (default :data:`SOLVERS` of the dimension: SuperLU in
            2D, MUMPS Cholesky in 3D).
        accept, bounds, dims: when the correction is kept (above).
        tall_ghost: also give a system found too tall its ``ghost_before`` (= ``ghost_after``,
            over the rows counted, to round-off the assembled system's figure; :func:`_ghost`,
            about as costly as the count); default NaN.
    """
    if np.asarray(mca_model.x0).shape[1] not in dims:
        return wp.copy(), wi.copy(), ConsistencyReport(float("nan"), float("nan"), 0, 0, 0.0,
                                                       0.0, 1.0, 1.0, False)
    dim = np.asarray(mca_model.x0).shape[1]
    layout = system_layout(fe_model, mca_model, mca_state, alpha, overlap, cells)
    rows, values = count_rows(layout, mca_model, MAX_ROW_RATIO[dim])
    if rows > MAX_ROW_RATIO[dim] * layout.unknowns:  # too tall: not assembled, not solved
        ghost = _ghost(fe_model, layout, alpha, wp, wi, values) if tall_ghost else float("nan")
        w0 = np.concatenate([wp[layout.pairs[2][layout.col_p]], wi[layout.col_a]])
        return wp.copy(), wi.copy(), ConsistencyReport(
            ghost, ghost, rows, layout.unknowns, 0.0, 0.0, float(w0.min()) if w0.size else 1.0,
            float(w0.max()) if w0.size else 1.0, False)
    system = consistency_system(fe_model, mca_model, mca_state, alpha, overlap, cells, wp, wi,
                                max_ratio=MAX_ROW_RATIO[dim], layout=layout)
    M, r, w0 = system.M, system.r, system.w0
    before = max(float(np.abs(r).max()) if r.size else 0.0, system.untouched)
    solvable = system.complete and 0 < M.shape[0] <= MAX_ROW_RATIO[dim] * M.shape[1]
    solver = SOLVERS[dim] if solver is None else solver
    delta = (tikhonov_solve(M, r, damping, tol, iterations, solver) if solvable
             else np.zeros(M.shape[1]))
    after = max(float(np.abs(M @ delta - r).max()) if r.size else 0.0, system.untouched)
    w = w0 + delta
    applied = (solvable and after <= accept * before
               and bool(np.all((w >= bounds[0]) & (w <= bounds[1]))))
    if not applied:
        delta, w, after = np.zeros_like(delta), w0, before
    wp_new, wi_new = system.weights(delta, wp, wi)
    report = ConsistencyReport(before, after, int(M.shape[0]), int(M.shape[1]),
                               float(np.abs(delta).max()) if delta.size else 0.0,
                               float(np.sqrt((delta**2).mean())) if delta.size else 0.0,
                               float(w.min()) if w.size else 1.0,
                               float(w.max()) if w.size else 1.0, applied)
    return wp_new, wi_new, report
