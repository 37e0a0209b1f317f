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
False).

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

from .cells import barycentric, locate_cells, p1_gradients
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
    i, j = pairs[0], pairs[1]
    m = mca_model
    pg = pair_geometry(mca_model, pairs) if geometry is None else geometry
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
    npair = len(i)
    # column p: rows i·nd + (0..nd−1) then j·nd + (0..nd−1), no two alike, so CSC → CSR gives
    # the canonical arrays of the COO → CSR (the same entries, sorted) without its row sort
    data = np.empty((npair, 2, nd))
    data[:, 0, :dim], data[:, 1, :dim] = force, -force
    data[:, 0, dim:] = qi[:, None] * arm  # q_i n × Aτ on i, q_j n × Aτ on j: one sign
    data[:, 1, dim:] = (r0 - qi)[:, None] * arm
    idx = (np.stack([i, j], axis=1)[:, :, None] * nd + np.arange(nd)).ravel()
    Bp = sp.csc_matrix((data.ravel(), idx, np.arange(0, 2 * nd * npair + 1, 2 * nd)),
                       shape=(n_a * nd, npair)).tocsr()
    ebar = (np.bincount(i, e, n_a) + np.bincount(j, e, n_a)) / n_c
    fi = (area * 0.5 * dim * lam[i] * ebar[i])[:, None] * n  # automaton i's term on pair (i,j)
    fj = (area * 0.5 * dim * lam[j] * ebar[j])[:, None] * n  # automaton j's term
    rows, cols_, vals = [], [], []
    for c in range(dim):
        rows += [i * nd + c, j * nd + c, j * nd + c, i * nd + c]
        cols_ += [i, i, j, j]
        vals += [fi[:, c], -fi[:, c], -fj[:, c], fj[:, c]]
    Ba = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_))),
                       shape=(n_a * nd, n_a))
    return Bp, Ba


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
            the unknowns is assembled only until its rows exceed that (a lower bound of its
            rows; the ghost figures over those rows): it is not solved.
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


def _slaving_map(space, mesh, x0, overlap, cells, rscale) -> tuple[sp.csr_matrix, int, np.ndarray]:
    """Pᵀ-ready map (N·nd, n_gen) of the automata's forces and torques/r onto the generalized
    degrees of freedom: FE nodes · dim (slaved automata: N_I, ½ curl rows), then nd per free
    automaton. Returns (map, number of FE rows, free automata)."""
    n_a, dim = x0.shape
    nrot = 1 if dim == 2 else 3
    nd = dim + nrot
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    nfe = nnode * dim
    sl = np.flatnonzero(overlap)
    free = np.flatnonzero(~overlap)
    vals, grads = barycentric(mesh, cells[sl], x0[sl])
    nodes = space.dofmap.list[cells[sl]]  # (L, nv)
    nv = nodes.shape[1]
    a_rep = np.repeat(sl, nv)
    rows, cols, data = [], [], []
    for c in range(dim):
        rows.append(a_rep * nd + c)
        cols.append(nodes.ravel() * dim + c)
        data.append(vals.ravel())
    terms = [(0, 0, 1, 1.0), (0, 1, 0, -1.0)] if dim == 2 else [
        (0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 2, 0, 1.0), (1, 0, 2, -1.0),
        (2, 0, 1, 1.0), (2, 1, 0, -1.0)]
    for comp, jd, kd, sign in terms:  # ω_comp = ½ Σ sign ∂_j v_k; the torque row holds T / r
        rows.append(a_rep * nd + dim + comp)
        cols.append(nodes.ravel() * dim + kd)
        data.append(0.5 * sign * grads[:, :, jd].ravel() / rscale)
    fr = np.arange(free.size)
    for c in range(nd):
        rows.append(free * nd + c)
        cols.append(nfe + fr * nd + c)
        data.append(np.ones(free.size))
    Pm = sp.csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n_a * nd, nfe + free.size * nd))
    return Pm, nfe, free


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


def _surface_nodes(space, mesh, alpha, tol: float = 1e-9) -> np.ndarray:
    """FE nodes (bool (n_nodes,)) on exterior facets of the FE mesh other than the zone
    interface (where every node of the facet has α = 0, to ``tol``): the body's own surface."""
    import dolfinx.mesh as dm

    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    facets = dm.exterior_facet_indices(mesh.topology)
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    out = np.zeros(nnode, bool)
    if facets.size == 0:
        return out
    # facet -> nodes through a cell: the dofs of the cell's vertices on the facet
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    mesh.topology.create_connectivity(tdim, tdim - 1)
    c2f = mesh.topology.connectivity(tdim, tdim - 1).array.reshape(-1, tdim + 1)
    cell = f2c.array[f2c.offsets[facets]]
    local = np.argmax(c2f[cell] == facets[:, None], axis=1)  # facet k is opposite vertex k
    dofs = space.dofmap.list[cell]  # (F, nv)
    keep = np.arange(tdim + 1)[None, :] != local[:, None]
    fn = dofs[keep].reshape(len(facets), tdim)
    interface = (alpha[fn] <= tol).all(axis=1)
    out[fn[~interface].ravel()] = True
    return out


def _deep(mca_model, mca_state) -> np.ndarray:
    """Automata (bool (N,)) with a full lattice neighbourhood whose neighbours have one too."""
    cap, n_c = mca_model.capacity, mca_model.packing.n_c
    st = mca_state.st.reshape(mca_model.n, cap)
    nbr = mca_state.nbr.reshape(mca_model.n, cap)
    linked = st == P.LINKED
    full = linked.sum(axis=1) >= n_c
    return full & np.where(linked, full[np.maximum(nbr, 0)], True).all(axis=1)


def _body_surface(mesh, mca_model, mca_state, pairs) -> np.ndarray:
    """Automata (bool (N,)) on the body's own surface: a lattice neighbour is missing and its
    place lies outside the FE mesh (inside the mesh it is the layer's outer edge, where the
    continuum takes over; the zone itself is filled). The lattice directions are those of the
    bonds; a place counts as missing when no bond of the automaton points within 10° of it."""
    i, j = pairs[0], pairs[1]
    x0 = np.asarray(mca_model.x0)
    n_a, dim = x0.shape
    cap, n_c = mca_model.capacity, mca_model.packing.n_c
    st = mca_state.st.reshape(n_a, cap)
    incomplete = np.flatnonzero((st == P.LINKED).sum(axis=1) < n_c)
    out = np.zeros(n_a, bool)
    if incomplete.size == 0 or i.size == 0:
        return out
    bond = x0[j] - x0[i]
    blen = np.linalg.norm(bond, axis=1)
    length = float(np.median(blen))
    unit = bond / blen[:, None]
    both = np.vstack([unit, -unit])
    key = np.round(both * 8.0).astype(np.int64) + 8  # the lattice's bond directions, ±
    # one integer per rounded direction, in the rows' lexicographic order (np.unique over
    # rows, axis=0, took 61 ms a call on the main job's layer; this the same first rows)
    code = key @ (17 ** np.arange(dim - 1, -1, -1, dtype=np.int64))
    dirs = both[np.unique(code, return_index=True)[1]]
    # per incomplete automaton: which directions have a bond
    # (only the bonds of incomplete automata are looked at: the others' rows are not read)
    own = np.zeros((n_a, len(dirs)), bool)
    is_inc = np.zeros(n_a, bool)
    is_inc[incomplete] = True
    for side, sign in ((i, 1.0), (j, -1.0)):
        near = np.flatnonzero(is_inc[side])
        su = sign * unit[near]
        hit = np.argmax(su @ dirs.T, axis=1)
        ok = (su * dirs[hit]).sum(axis=1) > np.cos(np.radians(10.0))
        own[side[near[ok]], hit[ok]] = True
    a_idx, d_idx = np.nonzero(~own[incomplete])
    if a_idx.size == 0:
        return out
    a_idx = incomplete[a_idx]
    places = x0[a_idx] + length * dirs[d_idx]
    outside = locate_cells(mesh, places) < 0
    out[a_idx[outside]] = True
    return out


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


def consistency_system(fe_model: ElasticModel, mca_model: MCAModel, mca_state: MCAState,
                       alpha: np.ndarray, overlap: np.ndarray,
                       cells: np.ndarray, wp: np.ndarray, wi: np.ndarray,
                       max_ratio: float | None = None) -> ConsistencySystem:
    """Assemble (2) for the estimates ``wp`` (per side) and ``wi`` (:func:`consistent_weights`).

    ``max_ratio``: stop after the first basis strains whose touched rows exceed ``max_ratio`` ×
    the unknowns (a system too tall to be solved; ``complete`` False: at h = d in 3D the rows
    are ~3 × the unknowns, so two of the six strains tell, a third of the assembly). None:
    every strain."""
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    x0 = np.asarray(mca_model.x0)
    dim = x0.shape[1]
    nd = dim + (1 if dim == 2 else 3)
    pairs = linked_pairs(mca_model, mca_state)
    i, j, k, m = pairs
    rscale = 1.0 / float(mca_model.rad.max())
    Pm, nfe, free = _slaving_map(space, mesh, x0, overlap, cells, rscale)
    PT = Pm.T.tocsr()
    if hasattr(fe_model, "lame"):
        mu, lam = fe_model.lame()
    else:  # the material of the first slaved automaton (the layer's)
        first = int(np.argmax(overlap))
        mu = float(mca_model.mat[mca_model.mid[first], P.G])
        lam = float(mca_model.mat[mca_model.mid[first], P.LAM])
    scale = mca_model.packing.contact_area * float(mca_model.mat[:, P.E].max())
    # rows left out: the body's own surface (FE nodes on its facets or touching automata on
    # it, free automata that are not deep inside the zone)
    surface = _surface_nodes(space, mesh, alpha)
    on_body = _body_surface(mesh, mca_model, mca_state, pairs) & overlap
    if on_body.any():
        surface[np.unique(space.dofmap.list[cells[on_body]])] = True
    deep_free = np.repeat(_deep(mca_model, mca_state)[free], nd)
    keep_row = np.concatenate([~np.repeat(surface, dim), deep_free])
    col_p = overlap[i] | overlap[j]
    col_a = np.flatnonzero(overlap)
    blocks, rhs = [], []
    geometry, terms = pair_geometry(mca_model, pairs), _fe_cell_terms(space, mesh, alpha)
    PTk = PT[keep_row]  # the kept rows once (the same entries as the product's rows)
    keep_a = np.zeros(mca_model.n, bool)
    keep_a[col_a] = True
    unknowns, rows, complete = int(col_p.sum()) + col_a.size, 0, True
    for g in _basis(dim):
        if max_ratio is not None and rows > max_ratio * unknowns:
            complete = False
            break
        Bp, Ba = affine_columns(mca_model, pairs, g, geometry)
        Mp = (PTk @ Bp).tocsr() / scale
        Ma = (PTk @ Ba).tocsr() / scale
        g0 = (np.concatenate([_fe_forces(space, mesh, alpha, mu, lam, g, terms),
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
                       dims: tuple[int, ...] = (2, 3), solver: str | None = None
                       ) -> tuple[np.ndarray, np.ndarray, ConsistencyReport]:
    """The consistent pair (per side, (N·cap,)) and pressure ((N,)) weights closest to the
    estimates ``wp``, ``wi`` (module docstring, (2)).

    The correction is kept only where (2) can be met: fewer rows than unknowns (an FE size of
    about two automaton diameters or more; at h ≈ d every FE node has too few pairs), the
    largest ghost force cut to ``accept`` × its value or below, and every weight inside
    ``bounds``. Otherwise the estimates are returned unchanged (``report.applied`` False).
    Only in the dimensions ``dims`` (both by default). The system is solved only when the rows
    are at most :data:`MAX_ROW_RATIO` × the unknowns (3D: 0.6; a near-square 3D system is
    neither met nor cheap to try, module docstring).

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
    """
    if np.asarray(mca_model.x0).shape[1] not in dims:
        return wp.copy(), wi.copy(), ConsistencyReport(float("nan"), float("nan"), 0, 0, 0.0,
                                                       0.0, 1.0, 1.0, False)
    dim = np.asarray(mca_model.x0).shape[1]
    system = consistency_system(fe_model, mca_model, mca_state, alpha, overlap, cells, wp, wi,
                                max_ratio=MAX_ROW_RATIO[dim])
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
