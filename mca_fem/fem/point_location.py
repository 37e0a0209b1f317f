"""Which cells of an affine simplex mesh (P1 triangles, tetrahedra) hold given points.

dolfinx's bounding-box tree gives the candidate cells of each point; the exact test of a
candidate is done here, vectorised over all (point, candidate) pairs: barycentric coordinates,
and for a point outside the simplex its exact distance to the simplex's facets. A cell
*collides* with a point within :data:`COLLISION_TOL` of it, the tolerance of dolfinx's own
``compute_colliding_cells`` (a GJK distance per pair, in a loop that costs ~13 µs per
candidate: the bulk of a coupled scene's set-up before this module).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

if TYPE_CHECKING:
    import dolfinx.mesh

__all__ = ["COLLISION_TOL", "colliding_cells", "facet_distance", "simplex_distance"]

#: a cell collides with a point at most this far from it [m] (absolute, as dolfinx's test)
COLLISION_TOL = 1e-6


def facet_distance(p: np.ndarray, xf: np.ndarray) -> np.ndarray:
    """Distance (K,) [m] of points p (K, dim) to facets xf (K, dim, dim) (segments in 2D,
    triangles in 3D), row by row (exact; :func:`mca_fem.fem.facet_kernels.pair_distance`)."""
    from mca_fem.fem.facet_kernels import pair_distance

    if p.shape[0] == 0:
        return np.zeros(0)
    return pair_distance(np.ascontiguousarray(p, np.float64),
                         np.ascontiguousarray(xf, np.float64))


def simplex_distance(mesh: dolfinx.mesh.Mesh, cells: np.ndarray, points: np.ndarray
                     ) -> np.ndarray:
    """Exact distance (N,) [m] of each point (N, dim) to its affine simplex cell (N,): 0 inside,
    else the distance to the nearest facet of the cell (one Numba kernel,
    :func:`mca_fem.fem.facet_kernels.simplex_distance_rows`)."""
    from mca_fem.fem.facet_kernels import simplex_distance_rows

    dim = mesh.topology.dim
    if len(points) == 0:
        return np.zeros(0)
    cx = mesh.geometry.x[mesh.geometry.dofmaps[0][cells]][:, :, :dim]  # (N, dim+1, dim)
    return simplex_distance_rows(np.ascontiguousarray(cx),
                                 np.ascontiguousarray(points, np.float64))


def _tree(mesh: dolfinx.mesh.Mesh, entities: np.ndarray, padding: float = 0.0):
    """The bounding-box tree of ``entities`` of ``mesh``, kept on the mesh object for the
    next search of the same cells (a coupled scene's set-up searches its FE mesh ~8 times;
    the mesh geometry never moves: displacements live in FE functions)."""
    import hashlib

    import dolfinx.geometry as dgeo

    ents = np.ascontiguousarray(entities, np.int32)
    key = (ents.size, hashlib.sha1(ents.tobytes()).hexdigest(), float(padding))
    trees = mesh.__dict__.setdefault("_mca_fem_bb_trees", {})
    if key not in trees:
        if len(trees) >= 4:
            trees.clear()
        trees[key] = dgeo.bb_tree(mesh, mesh.topology.dim, entities=ents, padding=padding)
    return trees[key]


#: dolfinx's relative tolerance of a point in a bounding box (``point_in_bbox``)
BOX_RTOL = 1e-14


@numba.njit(cache=True)
def _box_pairs_kernel(x: np.ndarray, dofs: np.ndarray, ents: np.ndarray, p: np.ndarray,
                      padding: float, rtol: float, count_only: bool, rows: np.ndarray,
                      cols: np.ndarray) -> int:  # pragma: no cover - compiled
    n, dim = p.shape
    nv = dofs.shape[1]
    plo = np.empty(dim)
    phi = np.empty(dim)
    for d in range(dim):
        plo[d] = p[:, d].min()
        phi[d] = p[:, d].max()
    side = max(1, int(np.ceil(n ** (1.0 / dim))))
    step = np.empty(dim)
    for d in range(dim):
        step[d] = max(phi[d] - plo[d], 1e-300) / side
    # the points binned on a grid of side^dim cells (CSR by bin)
    nb = side**dim
    bin_of = np.empty(n, np.int64)
    for i in range(n):
        b = 0
        for d in range(dim):
            k = min(side - 1, int((p[i, d] - plo[d]) / step[d]))
            b = b * side + k
        bin_of[i] = b
    start = np.zeros(nb + 1, np.int64)
    for i in range(n):
        start[bin_of[i] + 1] += 1
    for b in range(nb):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[bin_of[i]]] = i
        fill[bin_of[i]] += 1
    lo = np.empty(dim)
    hi = np.empty(dim)
    k0 = np.empty(dim, np.int64)
    k1 = np.empty(dim, np.int64)
    kk = np.empty(dim, np.int64)
    found = 0
    for e in range(ents.size):
        c = ents[e]
        skip = False
        for d in range(dim):
            a = x[dofs[c, 0], d]
            b = a
            for v in range(1, nv):
                t = x[dofs[c, v], d]
                a = min(a, t)
                b = max(b, t)
            a -= padding
            b += padding
            eps = rtol * (b - a)
            lo[d] = a - eps
            hi[d] = b + eps
            if hi[d] < plo[d] or lo[d] > phi[d]:
                skip = True
                break
            k0[d] = max(0, min(side - 1, int(np.floor((lo[d] - plo[d]) / step[d]))))
            k1[d] = max(0, min(side - 1, int(np.floor((hi[d] - plo[d]) / step[d]))))
        if skip:
            continue
        for d in range(dim):
            kk[d] = k0[d]
        while True:
            b = 0
            for d in range(dim):
                b = b * side + kk[d]
            for m in range(start[b], start[b + 1]):
                i = members[m]
                inside = True
                for d in range(dim):
                    if not (lo[d] <= p[i, d] and p[i, d] <= hi[d]):
                        inside = False
                        break
                if inside:
                    if not count_only:
                        rows[found] = i
                        cols[found] = c
                    found += 1
            d = dim - 1
            while d >= 0:
                kk[d] += 1
                if kk[d] <= k1[d]:
                    break
                kk[d] = k0[d]
                d -= 1
            if d < 0:
                break
    return found


def _box_candidates(mesh: dolfinx.mesh.Mesh, points: np.ndarray, entities: np.ndarray,
                    padding: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (N+1,), cells) of the ``entities`` whose box padded by ``padding`` [m] holds
    each point (N, 3), by dolfinx's own box test (the box, padded, widened by
    :data:`BOX_RTOL` of its extent), each point's cells in ascending order: one compiled pass
    over the cells' boxes against the points binned on a grid (a few hundred points: ~1 ms
    where dolfinx's padded tree of every cell of a 23,506-cell mesh is ~25 ms)."""
    dim = mesh.topology.dim
    ents = np.ascontiguousarray(entities, np.int32)
    p = np.ascontiguousarray(points[:, :dim], np.float64)
    if p.shape[0] == 0 or ents.size == 0:
        return np.zeros(p.shape[0] + 1, np.int64), np.zeros(0, np.int32)
    x = np.ascontiguousarray(mesh.geometry.x[:, :dim], np.float64)
    dofs = np.ascontiguousarray(mesh.geometry.dofmaps[0], np.int32)
    args = (x, dofs, ents, p, float(padding), BOX_RTOL)
    empty = np.zeros(0, np.int64)
    count = _box_pairs_kernel(*args, True, empty, empty.astype(np.int32))
    rows, cols = np.empty(count, np.int64), np.empty(count, np.int32)
    _box_pairs_kernel(*args, False, rows, cols)
    order = np.lexsort((cols, rows))
    counts = np.bincount(rows, minlength=p.shape[0])
    return np.concatenate([[0], np.cumsum(counts)]), cols[order]


def colliding_cells(mesh: dolfinx.mesh.Mesh, points: np.ndarray, entities: np.ndarray,
                    padding: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The cells among ``entities`` (int32) that collide with each point (N, 3) [m]: CSR
    (offsets (N+1,), cells) in the bounding-box tree's candidate order, as dolfinx's
    ``compute_colliding_cells`` returns them. The boxes are exact (``padding`` 0): a point
    outside a cell's box is not a candidate even within the tolerance, as in dolfinx;
    ``padding`` [m] (at most :data:`COLLISION_TOL`) widens them, so that a point a round-off
    outside an axis-aligned boundary face (a node of a refined edge) finds its cell. With
    ``padding`` > 0 the same cells, in ascending order (:func:`_box_candidates`: no
    dolfinx tree; its callers score the candidates, ``coupling.cells.locate_cells``): a
    growing zone's rebuild locates a few hundred new nodes in the old continuum so, where a
    padded tree of its every cell cost ~10 ms."""
    import dolfinx.geometry as dgeo

    if padding > 0:
        off, links = _box_candidates(mesh, points, entities, padding)
    else:
        cand = dgeo.compute_collisions_points(_tree(mesh, entities, padding), points)
        off, links = np.asarray(cand.offsets), np.asarray(cand.array)
    if links.size == 0:
        return np.zeros(len(points) + 1, np.int64), links
    rows = np.repeat(np.arange(len(points)), np.diff(off))
    dim = mesh.topology.dim
    keep = simplex_distance(mesh, links, points[rows, :dim]) <= COLLISION_TOL
    counts = np.bincount(rows[keep], minlength=len(points))
    return np.concatenate([[0], np.cumsum(counts)]), links[keep]
