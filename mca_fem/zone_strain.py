"""The continuum approaching failure: the automata's own strength criterion on the FE strain.

A growing zone (:mod:`mca_fem.zone_growth`) must also take continuum cells that are about to
break before any crack reaches them (a spall at a free face, a bending plate at its supports).
Each FE cell's strain (a P1 displacement: one strain per cell) is judged by the criterion of
the cell's material exactly as the automata judge it: a *probe* of lattice sites (every site
within two neighbour distances of a centre site, so that the centre's pairs and their first
neighbours have full neighbourhoods) is put in the cell's affine state, the displacement
gradient scaled by ``1 / fraction``, through :func:`mca_fem.mca.conversion.adopt_affine_state`,
and its force pass marks the pairs that meet the criterion (strain, stress or Drucker–Prager,
with the material's constants). A cell whose probe centre has a marked pair is over
``fraction`` of its strength (every criterion is homogeneous of degree one in the strain of an
elastic affine state). All probes of one check are disjoint copies in one model: one kernel
call, no loop over cells.

For the strain criterion a cell is probed only when it can pass: a bound of every pair's
equivalent strain in its affine state (:func:`strain_bound`, with a margin) exceeds
``fraction`` × ε_crit, and then the same measure over the probe lattice's own bond directions
with an allowance for the terms of second order in the gradient (:func:`lattice_bound`,
:data:`SECOND_ORDER`) reaches it; other criteria probe every cell, at most
:data:`MAX_PROBES` (the most strained) per check.

What does not change between two checks of one coupled scene is built once and kept
(:func:`_geometry`: the cells, their centres, material and the P1 shape-function gradients,
rebuilt for a new coupled scene, i.e. after a growth event; :func:`_probe_model`: the probe
lattice and model, for a patch count rounded up to a power of two, the unused patches left
at rest). Measured on the main job's scene: docs/coupling.md, "The growth check's cost".

Under MPI each rank judges its owned cells; the candidates of all ranks are gathered on every
rank and probed there in one order (by cell centre, as serially), so every rank flags the same
cells.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from typing import TYPE_CHECKING

import numba
import numpy as np

if TYPE_CHECKING:
    from mca_fem.coupled_run import CoupledScene

__all__ = ["probe_failing", "failing_cells", "cell_gradients", "strain_bound",
           "lattice_bound", "bond_directions"]

#: probe centres are this many automaton radii apart (patches of radius 4 r: gaps > 2 r)
_SPACING = 14.0
#: at most this many cells are probed per check (the most strained first)
MAX_PROBES = 2000
#: the cheap bound's margin (:func:`strain_bound`; the probe is the criterion itself)
BOUND_FACTOR = 1.25
#: the allowance [-] of :func:`lattice_bound` for what the linear measure leaves out: the
#: kernels measure the pair's actual length and shear in the rotated configuration, whose
#: difference from the linear measure is of second order, ≤ SECOND_ORDER ‖g‖_F² for the
#: probe's gradient g (= the cell's / fraction). Measured ≤ 0.12 ‖g‖_F² (2D hex, 3D fcc and sc,
#: random gradients with rotations up to three times the strain, at the probe's threshold;
#: tests/coupling/test_zone_strain.py); the expansion of |(I + g) n| gives ½ ‖g‖².
SECOND_ORDER = 1.0


def _probe_packing(kind: str, radius: float, dim: int, count: int):
    """``count`` disjoint probe patches of the lattice ``kind``: (packing, the index (K,) of each
    patch's centre in it, the patch (N,) of every site)."""
    from scipy.spatial import cKDTree

    from mca_fem.mca.packing import fill_region

    r = radius
    side = int(np.ceil(count ** (1.0 / dim) - 1e-9))  # centres on a grid of side^dim
    lo = np.full(dim, -6.0 * r)
    hi = np.full(dim, _SPACING * r * (side - 1) + 6.0 * r)
    every = lambda p: np.ones(len(p), bool)  # noqa: E731
    x = np.asarray(fill_region(kind, r, every, lo, hi, origin=np.zeros(dim)).points)
    grid = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), axis=-1)
    want = _SPACING * r * grid.reshape(-1, dim)[:count].astype(float)
    _, centre = cKDTree(x).query(want, k=1)  # the lattice sites next to the wanted centres
    dist, patch = cKDTree(x[centre]).query(x, k=1)
    keep = dist <= 4.0 * r * (1.0 + 1e-6)
    # the same lattice again, kept where a patch is (fill_region keeps its order)
    pk = fill_region(kind, r, lambda p: keep, lo, hi, origin=np.zeros(dim))
    sites = np.flatnonzero(keep)
    if not np.array_equal(np.asarray(pk.points), x[sites]):
        raise RuntimeError("probe lattice: the second fill differs from the first")
    return pk, np.searchsorted(sites, centre), patch[sites]


def strain_bound(grad_u: np.ndarray) -> np.ndarray:
    """(K,) the spectral norm of A = ε − (tr ε / 3) I for displacement gradients (K, dim, dim):
    in an elastic affine state a pair along n has the deviatoric normal strain nᵀAn and the
    shear |(I − n nᵀ) A n|, so its equivalent strain is cal |A n| ≤ cal ‖A‖₂ (the strain
    criterion's calibration cal; docs/theory-mca.md). Used with :data:`BOUND_FACTOR`."""
    dim = grad_u.shape[1]
    eps = 0.5 * (grad_u + np.transpose(grad_u, (0, 2, 1)))
    tr = np.trace(eps, axis1=1, axis2=2)
    a = eps - (tr / 3.0)[:, None, None] * np.eye(dim)
    return np.abs(np.linalg.eigvalsh(a)).max(axis=1) if len(a) else np.zeros(0)


def lattice_bound(grad_u: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(K,) max over the bond directions ``dirs`` (B, dim) (unit) of |A n| for displacement
    gradients (K, dim, dim), A as in :func:`strain_bound`: the linear equivalent strain of
    the lattice's own pairs over the calibration cal (≤ :func:`strain_bound`, which bounds it
    over every direction)."""
    dim = grad_u.shape[1]
    eps = 0.5 * (grad_u + np.transpose(grad_u, (0, 2, 1)))
    tr = np.trace(eps, axis1=1, axis2=2)
    a = eps - (tr / 3.0)[:, None, None] * np.eye(dim)
    an = np.einsum("kij,bj->kbi", a, dirs)
    return np.sqrt((an * an).sum(axis=2)).max(axis=1) if len(a) else np.zeros(0)


def bond_directions(kind: str, radius: float, dim: int, materials: list,
                    c_moment: float = 0.25) -> np.ndarray:
    """Unit directions (B, dim) of the bonds of a probe patch's centre (the directions every
    probe centre's pairs have: :func:`probe_failing`'s lattice ``kind``, ``radius`` [m])."""
    model, pristine, centre, _ = _probe_model(materials, ("one", 0), kind, radius, dim, 8,
                                              c_moment)
    x0 = np.asarray(model.x0)
    nbr = pristine.nbr.reshape(model.n, model.capacity)[centre[0]]
    n = x0[nbr[nbr >= 0]] - x0[centre[0]]
    return n / np.sqrt((n * n).sum(axis=1))[:, None]


#: probe models kept (:func:`_probe_model`), the least recently used dropped first
_MODELS_KEPT = 8
_MODELS: OrderedDict = OrderedDict()


def _probe_model(materials: list, mid_key: tuple, kind: str, radius: float, dim: int,
                 capacity: int, c_moment: float):
    """(model, pristine state, the centre index (K,), the patch (N,) of every site) of
    ``capacity`` probe patches, built once per key and kept (:data:`_MODELS_KEPT`)."""
    import copy

    from mca_fem.mca.model import build_model
    from mca_fem.mca.state import initial_state

    key = (tuple(materials), mid_key, kind, float(radius), dim, capacity, float(c_moment))
    hit = _MODELS.get(key)
    if hit is not None:
        _MODELS.move_to_end(key)
        return hit
    pk, centre, patch = _probe_packing(kind, radius, dim, capacity)
    mid = np.asarray(mid_key[1], np.int32)[patch] if mid_key[0] == "per-patch" else \
        np.full(patch.shape[0], mid_key[1], np.int32)
    model = build_model(pk, list(materials), mid=mid, c_moment=c_moment)
    entry = (model, copy.deepcopy(initial_state(model)), centre, patch)
    _MODELS[key] = entry
    while len(_MODELS) > _MODELS_KEPT:
        _MODELS.popitem(last=False)
    return entry


def probe_failing(materials: list, which: np.ndarray, grad_u: np.ndarray, kind: str,
                  radius: float, fraction: float, c_moment: float = 0.25) -> np.ndarray:
    """(K,) bool: the affine states of displacement gradient ``grad_u`` (K, dim, dim) (each of
    the material ``materials[which[k]]``) that are over ``fraction`` of the material's strength
    by its automata criterion (module docstring); ``kind``, ``radius`` [m]: the lattice.
    The probe model of 2^⌈log2 K⌉ patches is kept between calls (:func:`_probe_model`); the
    patches beyond K stay at rest."""
    import copy

    from mca_fem.mca import params as P
    from mca_fem.mca.conversion import adopt_affine_state
    from mca_fem.mca.solver import MCASolver

    count, dim = grad_u.shape[0], grad_u.shape[1]
    if count == 0:
        return np.zeros(0, bool)
    which = np.asarray(which, np.int64)
    capacity = max(8, 1 << int(count - 1).bit_length())
    if np.all(which == which[0]):  # one material: one model for every call of this size
        mid_key = ("one", int(which[0]))
    else:
        padded = np.full(capacity, which[0], np.int64)
        padded[:count] = which
        mid_key = ("per-patch", tuple(int(w) for w in padded))
    model, pristine, centre, patch = _probe_model(materials, mid_key, kind, radius, dim,
                                                  capacity, c_moment)
    solver = MCASolver(model, dt=1e-30, dt_crit=1.0, state=copy.deepcopy(pristine))
    sites = np.flatnonzero(patch < count)  # the patches in use; the others stay at rest
    x0 = np.asarray(model.x0)
    g = grad_u[patch[sites]] / fraction
    local = x0[sites] - x0[centre][patch[sites]]
    u = np.einsum("nij,nj->ni", g, local)
    adopt_affine_state(solver, sites, u, np.zeros_like(u), g, np.zeros_like(g),
                       evaluate=False)
    # the force pass of adopt_affine_state's ``evaluate`` (no orientation increment), without
    # its energies before and after and the slots it puts back: only the marks are read
    solver.state.rot_prev[:] = solver.state.rot
    solver.compute_forces()
    st = solver.state.st.reshape(model.n, model.capacity)[centre[:count]]
    nbr = solver.state.nbr.reshape(model.n, model.capacity)[centre[:count]]
    return np.any((nbr >= 0) & (st != P.LINKED), axis=1)


def cell_gradients(fe, cells: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Displacement gradient (C, dim, dim) of the P1 continuum in each of its ``cells`` (one per
    cell), from the cells' own nodes (no point search)."""
    nodes, grads = _shape_gradients(fe, cells, centres)
    return _gradients(fe, nodes, grads)


def _shape_gradients(fe, cells: np.ndarray, centres: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(node blocks (C, dim+1), P1 shape-function gradients (C, dim+1, dim) [1/m]) of
    ``cells``, in the cells' vertex order."""
    from mca_fem.coupling.cells import p1_gradients

    if fe.model.degree != 1:
        raise ValueError("judging the continuum's strain needs P1 elements, the model has "
                         f"degree {fe.model.degree}")
    grads = p1_gradients(fe.model.mesh, cells)  # (C, dim+1, dim): barycentric's, no solve
    return fe.model.V.dofmap.list[cells], grads


def _gradients(fe, nodes: np.ndarray, grads: np.ndarray) -> np.ndarray:
    dim = fe.model.dim
    u = fe.state.u.x.array.reshape(-1, dim)[nodes]  # (C, dim+1, dim)
    return np.matmul(np.swapaxes(u, 1, 2), grads)  # sum over the nodes k of u_ki g_kj


@numba.njit(cache=True)
def _screen_kernel(u: np.ndarray, nodes: np.ndarray, grads: np.ndarray, limit: np.ndarray
                   ) -> np.ndarray:  # pragma: no cover - compiled
    dim = grads.shape[2]
    keep = np.zeros(nodes.shape[0], np.bool_)
    g = np.empty((dim, dim))
    for c in range(nodes.shape[0]):
        if not limit[c] < np.inf:
            continue
        for i in range(dim):
            for j in range(dim):
                acc = 0.0
                for k in range(nodes.shape[1]):
                    acc += u[nodes[c, k] * dim + i] * grads[c, k, j]
                g[i, j] = acc
        tr = 0.0
        for i in range(dim):
            tr += g[i, i]
        f2 = 0.0
        for i in range(dim):
            for j in range(dim):
                a = 0.5 * (g[i, j] + g[j, i]) - (tr / 3.0 if i == j else 0.0)
                f2 += a * a
        keep[c] = np.sqrt(f2) > limit[c]
    return keep


def _screened(u: np.ndarray, nodes: np.ndarray, grads: np.ndarray, limit: np.ndarray
              ) -> np.ndarray:
    """Indices of the cells (C,) that may pass ``‖A‖_F > limit`` (:func:`_frobenius_deviator`;
    ``limit`` (C,), ``inf``: not asked): one compiled pass over the cells, with a margin of
    1e-9 on the limit for its own round-off, so that it keeps every cell the exact test keeps
    (``u``: the flat nodal displacement [m], ``nodes`` (C, dim+1), ``grads`` (C, dim+1, dim))."""
    return np.flatnonzero(_screen_kernel(u, nodes, grads, limit * (1.0 - 1e-9)))


def _frobenius_deviator(grad_u: np.ndarray) -> np.ndarray:
    """(K,) ‖A‖_F ≥ ‖A‖₂ of :func:`strain_bound`'s A: the cells below the bound with it are
    below it with the spectral norm too (no eigenvalues needed for them)."""
    dim = grad_u.shape[1]
    eps = 0.5 * (grad_u + np.transpose(grad_u, (0, 2, 1)))
    tr = np.trace(eps, axis1=1, axis2=2)
    a = eps - (tr / 3.0)[:, None, None] * np.eye(dim)
    return np.sqrt((a * a).sum(axis=(1, 2)))


class _Geometry:
    """What :func:`failing_cells` needs of one coupled scene's continuum that does not change
    while the scene lives: its owned cells (C,), their centres (C, dim) [m], material index
    (C,) (-1: none judged), node blocks and shape-function gradients, and per cell the strain
    criterion's threshold of the bound, ε_crit / (BOUND_FACTOR cal) (``inf``: another
    criterion, probed always; ``nan``: not judged)."""

    def __init__(self, cs, scene) -> None:
        import dolfinx.mesh as dm

        from mca_fem.fem.regroup import cell_group_of
        from mca_fem.mca.law import strain_calibration

        geo, fe = cs.geo_fe, cs.fe
        dim = geo.dim
        tag = cell_group_of(geo)
        ncell = geo.mesh.topology.index_map(dim).size_local
        names = sorted(n for n, (d, _) in geo.groups.items() if d == dim)
        # one index per distinct material (groups of one material share a probe model)
        self.mats: list = []
        index = np.full(int(tag.max(initial=0)) + 1, -1, np.int64)
        for n in names:
            m = scene.materials[n]
            if m not in self.mats:
                self.mats.append(m)
            index[geo.groups[n][1]] = self.mats.index(m)
        self.any = any(m.strength is not None for m in self.mats)
        which = index[tag[:ncell]]
        level = np.full(len(self.mats), np.nan)
        crit, cal = np.full(len(self.mats), np.nan), np.full(len(self.mats), np.nan)
        for k, m in enumerate(self.mats):
            if m.strength is None:
                continue
            if m.strength.kind == "strain":
                crit[k], cal[k] = m.strength.eps_crit, strain_calibration(dim, m.nu)
            level[k] = crit[k] / (BOUND_FACTOR * cal[k]) if m.strength.kind == "strain" \
                else np.inf
        judged = which >= 0
        judged[judged] &= ~np.isnan(level[which[judged]])
        cells = np.flatnonzero(judged).astype(np.int32)
        self.which = which[cells]
        self.level = level[self.which]
        self.crit, self.cal = crit[self.which], cal[self.which]  # (C,) strain criterion's
        self.centres = dm.compute_midpoints(geo.mesh, dim, cells)[:, :dim]
        self.nodes, self.grads = _shape_gradients(fe, cells, self.centres)


#: the cell geometry of the last coupled scene judged (:class:`_Geometry`)
_GEOMETRY: dict = {}


def _geometry(cs, scene) -> _Geometry:
    """:class:`_Geometry` of ``cs``, kept while ``cs`` lives and its scene's materials are the
    same (a growth event builds a new coupled scene: built again)."""
    key = id(cs)
    hit = _GEOMETRY.get(key)
    geo_key = (tuple(scene.materials.items()), id(cs.geo_fe), id(cs.fe))
    if hit is not None and hit[0]() is cs and hit[1] == geo_key:
        return hit[2]
    g = _Geometry(cs, scene)
    _GEOMETRY.clear()
    _GEOMETRY[key] = (weakref.ref(cs), geo_key, g)
    return g


def failing_cells(cs: CoupledScene, scene, fraction: float) -> np.ndarray:
    """Centres (C, dim) [m] of the FE cells whose strain is over ``fraction`` of their
    material's automata strength (module docstring); cells of materials without a strength are
    not judged. The cell geometry is kept for ``cs`` (:func:`_geometry`)."""
    g = _geometry(cs, scene)
    fe = cs.fe
    dim = cs.geo_fe.dim
    if not g.any:
        return np.zeros((0, dim))
    if cs.geo_fe.comm.size > 1:  # the ghost nodes' displacement, as their owners hold it
        fe.state.u.x.scatter_forward()
    # the strain criterion's cells over the bound: first by the Frobenius norm (≥ the
    # spectral; a compiled screen, then the exact test on the few it keeps), then the
    # spectral norm of the few left; other criteria: every cell
    over = g.level < np.inf
    cand = _screened(fe.state.u.x.array, g.nodes, g.grads, fraction * g.level)
    other = np.flatnonzero(~over)
    take = np.concatenate([cand, other])
    grad = np.zeros((g.which.shape[0], dim, dim))
    grad[take] = _gradients(fe, g.nodes[take], g.grads[take])
    keep = _frobenius_deviator(grad[cand]) > fraction * g.level[cand]
    cand = cand[keep]
    norm = np.zeros(g.which.shape[0])
    norm[cand] = strain_bound(grad[cand])
    if other.size:
        norm[other] = strain_bound(grad[other])
    judged = ~over
    judged[cand] = norm[cand] > fraction * g.level[cand]
    cand = cand[judged[cand]]
    if cand.size:  # the lattice's own directions, with the second-order allowance
        dirs = bond_directions(scene.mca.packing, scene.mca.radius, dim, g.mats[:1],
                               scene.mca.c_moment)
        gp = grad[cand] / fraction  # the probe's gradient
        reach = (g.cal[cand] * lattice_bound(gp, dirs)
                 + SECOND_ORDER * (gp * gp).sum(axis=(1, 2)))
        judged[cand] = reach >= g.crit[cand] * (1.0 - 1e-9)
    probe = np.flatnonzero(judged)
    centres, which, grad, norm = _whole_candidates(cs.geo_fe.comm, g.centres[probe],
                                                   g.which[probe], grad[probe], norm[probe])
    probe = np.arange(centres.shape[0])
    if probe.size > MAX_PROBES:  # (criteria without a cheap bound) the most strained cells
        probe = np.sort(np.argsort(-norm, kind="stable")[:MAX_PROBES])
    if probe.size == 0:
        return np.zeros((0, dim))
    hit = probe_failing(g.mats, which[probe], grad[probe], scene.mca.packing, scene.mca.radius,
                        fraction, scene.mca.c_moment)
    return centres[probe[hit]]


def _whole_candidates(comm, centres: np.ndarray, which: np.ndarray, grad: np.ndarray,
                      norm: np.ndarray) -> tuple[np.ndarray, ...]:
    """The candidate cells of every rank (collective under MPI: gathered on every rank), in
    one order that does not depend on the partition (by centre coordinates): every rank
    probes the same cells in the same order, as a serial run does, and takes the same
    decision. Centres (C, dim) [m], material index (C,), gradients (C, dim, dim), bounds (C,)."""
    if comm.size > 1:
        parts = comm.allgather((centres, which, grad, norm))
        centres, which, grad, norm = (np.concatenate([p[k] for p in parts]) for k in range(4))
    order = np.lexsort(centres.T[::-1])
    return centres[order], which[order], grad[order], norm[order]
