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


def colliding_cells(mesh: dolfinx.mesh.Mesh, points: np.ndarray, entities: np.ndarray,
                    padding: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The cells among ``entities`` (int32) that collide with each point (N, 3) [m]: CSR
    (offsets (N+1,), cells) in the bounding-box tree's candidate order, as dolfinx's
    ``compute_colliding_cells`` returns them. The boxes are exact (``padding`` 0): a point
    outside a cell's box is not a candidate even within the tolerance, as in dolfinx;
    ``padding`` [m] (at most :data:`COLLISION_TOL`) widens them, so that a point a round-off
    outside an axis-aligned boundary face (a node of a refined edge) finds its cell."""
    import dolfinx.geometry as dgeo

    cand = dgeo.compute_collisions_points(_tree(mesh, entities, padding), points)
    off, links = np.asarray(cand.offsets), np.asarray(cand.array)
    if links.size == 0:
        return np.zeros(len(points) + 1, np.int64), links
    rows = np.repeat(np.arange(len(points)), np.diff(off))
    dim = mesh.topology.dim
    keep = simplex_distance(mesh, links, points[rows, :dim]) <= COLLISION_TOL
    counts = np.bincount(rows[keep], minlength=len(points))
    return np.concatenate([[0], np.cumsum(counts)]), links[keep]
