"""Handshake layers given by gmsh cell groups (any shape): the MCA zone group, the layer group
around it, the continuum beyond.

The FE model of a coupled scene covers the layer and the continuum (the zone cut out,
:func:`mca_fem.fem.geometry.restrict`). Its energy weight α is the P1 field with nodal values

    α(x) = d_in(x) / (d_in(x) + d_out(x))   on nodes of layer cells only,   α = 1 elsewhere,

with d_in the distance to the *inner* interface (facets between zone and layer cells) and d_out
to the *outer* one (layer / continuum): 0 on the zone boundary, 1 where the layer meets the
continuum, a linear ramp across a layer of constant width (a box ring, the ring around a hole)
and a smooth partition of unity in the corners. Nodes on the outer interface belong to both
kinds of cells and get 1 either way. Automata outside the FE mesh (the pure zone) keep w = 1.

The interfaces need both cells of each facet on this rank: a distributed coupled run builds
the zone from the whole mesh loaded on every rank (:func:`mca_fem.coupled_run.build_coupled`);
:meth:`GroupZone.nodal_alpha` works on a distributed FE model (its value at a node does not
depend on which cells of the node a rank holds).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np


if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry
    from mca_fem.fem.model import ElasticModel

__all__ = ["GroupZone", "interface_facets"]


def _cell_group_codes(geo, names: list[str]) -> np.ndarray:
    """Per local cell (incl. ghosts) the index into ``names`` of its group, −1 for others."""
    imap = geo.mesh.topology.index_map(geo.dim)
    code = np.full(imap.size_local + imap.num_ghosts, -1, np.int32)
    for k, name in enumerate(names):
        code[geo.entities(name)[1]] = k
    return code


def interface_facets(geo: Geometry, a: list[str], b: list[str]) -> np.ndarray:
    """Vertex coordinates (F, dim, dim) [m] of the facets with a cell of groups ``a`` on one
    side and a cell of groups ``b`` on the other."""
    import dolfinx.mesh as dm

    tdim = geo.dim
    mesh = geo.mesh
    code = _cell_group_codes(geo, list(a) + list(b))
    side = np.where(code < 0, -1, np.where(code < len(a), 0, 1))
    mesh.topology.create_connectivity(tdim - 1, tdim)
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    off, links = f2c.offsets, f2c.array
    two = np.flatnonzero(np.diff(off) == 2)
    c0, c1 = links[off[two]], links[off[two] + 1]
    s0, s1 = side[c0], side[c1]
    hit = two[((s0 == 0) & (s1 == 1)) | ((s0 == 1) & (s1 == 0))].astype(np.int32)
    if hit.size == 0:
        return np.zeros((0, tdim, tdim))
    nodes = dm.entities_to_geometry(mesh, tdim - 1, hit)
    return mesh.geometry.x[nodes][:, :tdim, :tdim]


def distance_to_facets(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Exact distance (N,) [m] of points (N, dim) to the nearest of the facets (F, dim, dim):
    a bounding-volume tree of the facets (:func:`mca_fem.fem.facet_kernels.nearest_distance`,
    the brute-force minimum bit for bit; 7.5x faster than the k-nearest-centres search of
    :func:`mca_fem.mca.geometry_fill.nearest_facet_distance` on a 3D zone's 7,700 cell centres
    against its 792 inner facets, whose deep points needed many centres)."""
    from mca_fem.fem.facet_kernels import nearest_distance

    p = np.ascontiguousarray(points, dtype=np.float64)
    f = np.ascontiguousarray(facets, dtype=np.float64)
    if p.ndim != 2 or f.ndim != 3 or f.shape[1:] != (p.shape[1], p.shape[1]):
        raise ValueError(f"points must be (N, dim) and facets (F, dim, dim), got {p.shape} "
                         f"and {f.shape}")
    return nearest_distance(p, f)


@dataclass
class GroupZone:
    """The zone / layer / continuum split of a scene.

    Attributes:
        zone, layer: the cell-group names of the pure MCA zone and of the handshake layer.
        inner (Fi, dim, dim), outer (Fo, dim, dim): interface facets [m] (zone | layer and
            layer | continuum).
        width_min, width_max: the layer width [m]: smallest and largest distance from the
            outer interface's vertices to the inner interface.
    """

    zone: str
    layer: str
    inner: np.ndarray
    outer: np.ndarray
    width_min: float
    width_max: float

    @classmethod
    def create(cls, geo: Geometry, zone: str, layer: str) -> "GroupZone":
        """Find the interfaces of the cell groups ``zone`` and ``layer`` in the whole scene's
        ``geo``; clear errors when the layer does not separate the zone from the continuum."""
        cells = [n for n, (d, _) in geo.groups.items() if d == geo.dim]
        rest = [n for n in cells if n not in (zone, layer)]
        for name, what in ((zone, "mca.zone"), (layer, "mca.layer")):
            if name not in cells:
                raise ValueError(f"{what}: cell group {name!r} not found in {geo.source}; the "
                                 f"mesh has {geo.describe_groups()}")
            if geo.num_entities_global(name) == 0:
                raise ValueError(f"{what}: cell group {name!r} of {geo.source} has no cells")
        if not rest:
            raise ValueError(f"coupled mode: {geo.source} has no continuum cell group besides "
                             f"{zone!r} and {layer!r}; the FE region would be the layer alone")
        inner = interface_facets(geo, [zone], [layer])
        outer = interface_facets(geo, [layer], rest)
        if inner.shape[0] == 0:
            raise ValueError(f"mca.layer: cell group {layer!r} does not touch the zone {zone!r} "
                             f"in {geo.source}: the handshake layer must surround the zone")
        if outer.shape[0] == 0:
            raise ValueError(f"mca.layer: cell group {layer!r} does not touch the continuum "
                             f"{rest} in {geo.source}")
        rest_inner = interface_facets(geo, [zone], rest)
        if rest_inner.shape[0] > 0:
            raise ValueError(f"mca.zone: cell group {zone!r} touches the continuum {rest} "
                             f"directly ({rest_inner.shape[0]} facets) in {geo.source}; the "
                             f"layer {layer!r} must separate them everywhere")
        verts = outer.reshape(-1, geo.dim)
        width = distance_to_facets(verts, inner)
        return cls(zone, layer, inner, outer, float(width.min()), float(width.max()))

    def nodal_alpha(self, fe_model: ElasticModel) -> np.ndarray:
        """Nodal values (n_nodes,) of α on the FE model's P1 α space (module docstring)."""
        space = fe_model.alpha.function_space
        geo = fe_model.geometry
        dim = geo.dim
        coords = space.tabulate_dof_coordinates()[:, :dim]
        code = _cell_group_codes(geo, [self.layer])
        dofs = space.dofmap.list
        in_layer = np.zeros(coords.shape[0], bool)
        in_layer[dofs[code == 0].ravel()] = True  # (no np.unique: a flag set twice is set)
        in_other = np.zeros(coords.shape[0], bool)
        in_other[dofs[code != 0].ravel()] = True
        alpha = np.ones(coords.shape[0])
        ramp = np.flatnonzero(in_layer & ~in_other)
        if ramp.size:
            d_in = distance_to_facets(coords[ramp], self.inner)
            d_out = distance_to_facets(coords[ramp], self.outer)
            alpha[ramp] = d_in / np.maximum(d_in + d_out, 1e-300)
        return alpha
