"""The cell groups of a grown zone: the zone after some cells join it, and its handshake layer
moved outward with its width kept (:mod:`mca_fem.zone_growth`'s growth event).

Every other cell whose vertices all lie on zone cells joins the zone (:func:`close_pockets`);
every cell outside the zone with a vertex closer than the layer's width to the zone's boundary
facets (:func:`boundary_facets`) is layer, and the old layer outside the new zone stays layer
(:class:`NewZone`: one search of the nodes near the boundary for several widths).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry

__all__ = ["NewZone", "new_groups", "close_pockets", "boundary_facets"]


def new_groups(geo: Geometry, zone: str, layer: str, add: np.ndarray, width: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(zone cells, layer cells) after the cells ``add`` join the zone: the old layer outside
    the new zone stays layer, and every other cell whose centre lies within ``width`` [m] of the
    new zone's boundary joins the layer."""
    return NewZone(geo, zone, layer, add).groups([width])[0]


class NewZone:
    """The zone after the cells ``add`` join it (pockets closed) and its boundary facets, from
    which :meth:`groups` gives the layer of one or more widths with one search of the nodes
    near the boundary (the same cells as one :func:`new_groups` call per width)."""

    def __init__(self, geo: Geometry, zone: str, layer: str, add: np.ndarray):
        from mca_fem.fem.regroup import cell_group_of

        tag = cell_group_of(geo)
        zone_tag, layer_tag = geo.groups[zone][1], geo.groups[layer][1]
        in_zone = tag == zone_tag
        in_zone[add] = True
        close_pockets(geo.mesh.geometry.dofmaps[0], geo.mesh.geometry.x.shape[0], in_zone)
        self.facets = boundary_facets(geo, in_zone)
        self.x = geo.mesh.geometry.x[:, : geo.dim]
        self.cells = geo.mesh.geometry.dofmaps[0]
        self.in_zone, self.old_layer = in_zone, (tag == layer_tag) & ~in_zone

    def groups(self, widths: list[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(zone cells, layer cells)] for each layer width of ``widths`` [m]."""
        from mca_fem.coupling.zones import distance_to_facets

        x, facets, in_zone = self.x, self.facets, self.in_zone
        zone_cells = np.flatnonzero(in_zone)
        # only the nodes of the cells that may join the layer (outside the zone, not old
        # layer) are read below: each node's distance is its own, so the others are skipped
        free = ~in_zone & ~self.old_layer
        if facets.shape[0]:
            from scipy.spatial import cKDTree

            mid = facets.mean(axis=1)
            size = float(np.linalg.norm(facets[:, 1] - facets[:, 0], axis=1).max())
            nodes = np.zeros(x.shape[0], bool)
            nodes[self.cells[free].ravel()] = True
            nodes = np.flatnonzero(nodes)
            # the nearest facet centre of the nodes within reach of the widest layer (the
            # others get inf): the same distances as an unbounded search where they count
            bound = (max(widths) + size) * (1.0 + 1e-6)
            near = cKDTree(mid).query(x[nodes], k=1, distance_upper_bound=bound)[0]
            reach = np.flatnonzero(near < max(widths) + size)
            exact = distance_to_facets(x[nodes[reach]], facets)
        out = []
        for width in widths:
            # vertices closer than the width to the new zone: every cell with one of them is
            # layer, so the layer's outer edge (vertices of continuum cells only) is at least
            # the width away
            close = np.zeros(x.shape[0], bool)
            in_layer = self.old_layer.copy()
            if facets.shape[0]:
                sel = near[reach] < width + size
                close[nodes[reach[sel]]] = exact[sel] < width
                in_layer[free] |= close[self.cells[free]].any(axis=1)
            out.append((zone_cells, np.flatnonzero(in_layer)))
        return out


def close_pockets(cells: np.ndarray, n_nodes: int, in_zone: np.ndarray) -> None:
    """Put into the zone, in place, every other cell whose vertices all lie on zone cells: its
    continuum nodes would carry no mass (α = 0 at each of them). ``cells`` (C, nv): the cells'
    vertex (geometry node) indices, ``n_nodes`` the mesh's node count, ``in_zone`` (C,) bool."""
    while True:
        on_zone = np.zeros(n_nodes, bool)
        on_zone[cells[in_zone].ravel()] = True
        pocket = ~in_zone & on_zone[cells].all(axis=1)
        if not pocket.any():
            return
        in_zone |= pocket


def boundary_facets(geo: Geometry, inside: np.ndarray) -> np.ndarray:
    """Vertex coordinates (F, dim, dim) of the facets between cells ``inside`` and the rest
    (the body's outer boundary not included)."""
    import dolfinx.mesh as dm

    tdim, mesh = geo.dim, geo.mesh
    mesh.topology.create_connectivity(tdim - 1, tdim)
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    off, links = f2c.offsets, f2c.array
    two = np.flatnonzero(np.diff(off) == 2)
    c0, c1 = links[off[two]], links[off[two] + 1]
    hit = two[inside[c0] != inside[c1]].astype(np.int32)
    if hit.size == 0:
        return np.zeros((0, tdim, tdim))
    nodes = dm.entities_to_geometry(mesh, tdim - 1, hit)
    return mesh.geometry.x[nodes][:, :tdim, :tdim]
