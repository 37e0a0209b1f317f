"""Automata from a gmsh geometry: fill cell groups, find the automata of boundary groups.

The mesh is a :class:`mca_fem.fem.geometry.Geometry` (serial: the MCA region of a scene is not
distributed yet). Points are (N, dim) [m] here; dolfinx takes (N, 3), padded inside.

* :func:`group_predicate` -- a vectorised predicate ``points (N, dim) -> bool (N,)``: the point
  lies in a cell of the given cell groups (``dolfinx.geometry`` bounding-box tree, then the exact
  cell collision of ``compute_colliding_cells``).
* :func:`fill_groups` -- a :class:`~mca_fem.mca.packing.Packing` of those groups and the group of
  each automaton (for its material).
* :func:`boundary_automata` -- the automata within a band of a boundary group's facets.
* :func:`boundary_samples` -- quadrature points on a boundary group (weights [m or m^2],
  outward normals), to turn tractions and pressures into forces on automata.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.mca.packing import Packing, fill_region

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry

__all__ = ["group_cells", "locate_in", "group_predicate", "fill_groups", "facet_coordinates",
           "boundary_automata", "boundary_samples", "nearest_shares"]


def group_cells(geo: Geometry, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Local cells (C,) int32 of the cell groups ``names`` and the index into ``names`` of each."""
    cells, which = [], []
    for k, name in enumerate(names):
        dim, ents = geo.entities(name)
        if dim != geo.dim:
            raise ValueError(f"{geo.source}: group {name!r} has dimension {dim}, not the cell "
                             f"dimension {geo.dim}")
        cells.append(ents)
        which.append(np.full(ents.size, k, np.int32))
    return np.concatenate(cells).astype(np.int32), np.concatenate(which)


def _locate(geo, cells: np.ndarray, points: np.ndarray) -> np.ndarray:
    """For each point (N, dim) the position in ``cells`` of a cell containing it, or -1."""
    from mca_fem.fem.point_location import colliding_cells

    mesh = geo.mesh
    p3 = np.zeros((points.shape[0], 3))
    p3[:, : points.shape[1]] = points
    offsets, hits = colliding_cells(mesh, p3, cells)
    first = np.full(points.shape[0], -1, np.int64)
    has = offsets[1:] > offsets[:-1]
    first[has] = hits[offsets[:-1][has]]
    pos = np.full(mesh.topology.index_map(geo.dim).size_local
                  + mesh.topology.index_map(geo.dim).num_ghosts, -1, np.int64)
    pos[cells] = np.arange(cells.size)
    return np.where(first >= 0, pos[np.maximum(first, 0)], -1)


def locate_in(geo: Geometry, cells: np.ndarray, points: np.ndarray) -> np.ndarray:
    """For each point (N, dim) [m] the position in ``cells`` (local cells) of the first cell
    containing it, or -1 (the test of :func:`fill_groups`, point by point)."""
    return _locate(geo, cells, np.asarray(points, float))


def group_predicate(geo: Geometry, names: Sequence[str]) -> Callable[[np.ndarray], np.ndarray]:
    """Vectorised predicate: points (N, dim) [m] -> (N,) bool, inside a cell of ``names``."""
    cells, _ = group_cells(geo, names)
    return lambda x: _locate(geo, cells, np.asarray(x, float)) >= 0


def fill_groups(geo: Geometry, names: Sequence[str], radius: float, kind: str,
                origin: Sequence[float] | None = None) -> tuple[Packing, np.ndarray]:
    """Fill the cell groups ``names`` with a ``kind`` packing of radius ``radius`` [m].

    The lattice starts at the lower corner of the groups' bounding box (or ``origin``), so a
    box-shaped body has automata centred on its lower faces.

    Returns:
        (packing, group) with group (N,) int32 the index into ``names`` of each automaton's cell.
    """
    cells, which = group_cells(geo, names)
    import dolfinx.mesh as dm

    nodes = dm.entities_to_geometry(geo.mesh, geo.dim, cells)
    x = geo.mesh.geometry.x[np.unique(nodes), : geo.dim]
    lo, hi = x.min(axis=0), x.max(axis=0)
    pad = 1e-9 * float((hi - lo).max())
    found = []  # the cell positions the predicate found (fill_region keeps x[keep], in order)

    def inside(x: np.ndarray) -> np.ndarray:
        pos = _locate(geo, cells, np.asarray(x, float))
        found.append(pos[pos >= 0])
        return pos >= 0

    pk = fill_region(kind, radius, inside, lo - pad, hi + pad,
                     origin=lo if origin is None else origin)
    return pk, which[found[-1]]


def facet_coordinates(geo: Geometry, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertex coordinates (F, dim, dim) [m] of the facets of boundary group ``name`` and their
    outward unit normals (F, dim) (away from the adjacent cell; for an interior facet, away
    from its first cell)."""
    import dolfinx.mesh as dm

    dim, facets = geo.entities(name)
    if dim != geo.dim - 1:
        raise ValueError(f"{geo.source}: group {name!r} has dimension {dim}, not the facet "
                         f"dimension {geo.dim - 1}")
    mesh, tdim = geo.mesh, geo.dim
    nodes = dm.entities_to_geometry(mesh, tdim - 1, facets.astype(np.int32))
    xf = mesh.geometry.x[nodes][:, :tdim, :tdim]
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    cell = np.array([f2c.links(f)[0] for f in facets], np.int32)
    mid = dm.compute_midpoints(mesh, tdim, cell)[:, :tdim]
    if tdim == 2:
        t = xf[:, 1] - xf[:, 0]
        n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    else:
        n = np.cross(xf[:, 1] - xf[:, 0], xf[:, 2] - xf[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    flip = np.einsum("fd,fd->f", xf.mean(axis=1) - mid, n) < 0
    n[flip] *= -1
    return xf, n


def nearest_facet_distance(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Exact distance (N,) [m] of points (N, dim) to the nearest of the facets (F, dim, dim).

    The same value, bit for bit, as the minimum of
    :func:`mca_fem.fem.point_location.facet_distance` over every facet:
    each point is measured against the facets whose centres are its ``k`` nearest (a k-d tree;
    the distances in one Numba kernel, :mod:`mca_fem.fem.facet_kernels`),
    and a point whose best distance could still be beaten by a facet further out (best >
    distance of its k-th centre − the largest facet radius) is measured again with twice as
    many, up to all of them."""
    from scipy.spatial import cKDTree

    from mca_fem.fem.facet_kernels import nearest_of_candidates

    points = np.ascontiguousarray(points, np.float64)
    facets = np.ascontiguousarray(facets, np.float64)
    n, nf = points.shape[0], facets.shape[0]
    out = np.full(n, np.inf)
    if n == 0 or nf == 0:
        return out
    centre = facets.mean(axis=1)
    reach = float(np.linalg.norm(facets - centre[:, None, :], axis=2).max())
    tree = cKDTree(centre)
    todo = np.arange(n)
    k = min(8, nf)
    while todo.size:
        dc, idx = tree.query(points[todo], k=k)
        dc, idx = dc.reshape(todo.size, k), idx.reshape(todo.size, k).astype(np.int64)
        out[todo] = nearest_of_candidates(points[todo], facets, idx)
        if k == nf:
            break
        # a facet beyond the k-th centre is at least (its centre distance − reach) away
        todo = todo[out[todo] > dc[:, -1] - reach]
        k = min(2 * k, nf)
    return out


def boundary_automata(geo: Geometry, name: str, points: np.ndarray, radius: float,
                      band: float = 1.0) -> np.ndarray:
    """Indices of the automata that a boundary group acts on.

    An automaton is taken when its distance to the group's facets is at most
    ``d_min + band * radius``, d_min being the distance of the nearest automaton (0 when the
    lattice has centres on the boundary), with a relative tolerance of 1e-6.

    Args:
        points: automaton centres (N, dim) [m].
        radius: automaton radius [m]; band: width in radii [-].
    """
    from scipy.spatial import cKDTree

    from mca_fem.fem.point_location import facet_distance

    xf, _ = facet_coordinates(geo, name)
    centre = xf.mean(axis=1)
    reach = np.linalg.norm(xf - centre[:, None, :], axis=2).max() + (band + 2.0) * radius
    lists = cKDTree(points).query_ball_point(centre, reach)
    fi = np.repeat(np.arange(len(lists)), [len(v) for v in lists])
    pi = np.concatenate([np.asarray(v, np.int64) for v in lists]) if fi.size else fi
    if pi.size == 0:
        raise ValueError(f"boundary group {name!r}: no automaton within {band + 2:g} radii of "
                         f"its facets")
    d = facet_distance(points[pi], xf[fi])
    dist = np.full(points.shape[0], np.inf)
    np.minimum.at(dist, pi, d)
    limit = (dist.min() + band * radius) * (1 + 1e-6) + 1e-12 * radius
    return np.flatnonzero(dist <= limit)


def boundary_samples(geo: Geometry, name: str, spacing: float) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """Quadrature points on boundary group ``name``, about ``spacing`` [m] apart.

    Returns:
        points (S, dim) [m], weights (S,) [m in 2D, m^2 in 3D] summing to the group's measure,
        outward normals (S, dim).
    """
    xf, n = facet_coordinates(geo, name)
    if xf.shape[1] == 2:
        length = np.linalg.norm(xf[:, 1] - xf[:, 0], axis=1)
        k = np.maximum(1, np.ceil(length / spacing).astype(np.int64))
        f = np.repeat(np.arange(xf.shape[0]), k)
        j = np.concatenate([np.arange(m) for m in k])
        s = ((j + 0.5) / k[f])[:, None]
        pts = xf[f, 0] * (1 - s) + xf[f, 1] * s
        return pts, (length / k)[f], n[f]
    area = 0.5 * np.linalg.norm(np.cross(xf[:, 1] - xf[:, 0], xf[:, 2] - xf[:, 0]), axis=1)
    k = int(max(1, np.ceil(np.sqrt(2 * area.max()) / spacing)))
    bary = [((i + 1 / 3) / k, (j + 1 / 3) / k) for i in range(k) for j in range(k - i)]
    bary += [((i + 2 / 3) / k, (j + 2 / 3) / k) for i in range(k) for j in range(k - 1 - i)]
    uv = np.array(bary)  # k^2 sub-triangle centroids, equal areas
    e1, e2 = xf[:, 1] - xf[:, 0], xf[:, 2] - xf[:, 0]
    pts = (xf[:, None, 0] + uv[None, :, 0, None] * e1[:, None] + uv[None, :, 1, None] * e2[:, None])
    w = np.repeat(area / uv.shape[0], uv.shape[0])
    return pts.reshape(-1, 3), w, np.repeat(n, uv.shape[0], axis=0)


def nearest_shares(points: np.ndarray, automata: np.ndarray, samples: np.ndarray,
                   values: np.ndarray) -> np.ndarray:
    """Sum ``values`` (S, k) of each sample onto the nearest of the listed automata (M,):
    returns (M, k). The total over the automata equals the total over the samples."""
    from scipy.spatial import cKDTree

    _, near = cKDTree(points[automata]).query(samples)
    out = np.zeros((automata.size, values.shape[1]))
    np.add.at(out, near, values)
    return out
