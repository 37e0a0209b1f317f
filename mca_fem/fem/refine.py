"""Refinement of marked cells (dolfinx's Plaza refinement of their edges, with the closure that
keeps the mesh conforming), the cell and facet groups carried to the refined mesh."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry

__all__ = ["cell_sizes", "refine_cells"]


def cell_sizes(geo: Geometry) -> np.ndarray:
    """Longest edge (C,) [m] of every local cell (owned then ghosts); kept on the mesh (a
    growing zone asks again at every event on the same, unmoved mesh). Read-only."""
    x = geo.mesh.geometry.x
    kept = geo.mesh.__dict__.get("_mca_fem_cell_sizes")
    if kept is not None and kept[0] == x.shape[0]:
        return kept[1]
    x = x[:, : geo.dim]
    cx = x[geo.mesh.geometry.dofmaps[0]]
    nv = cx.shape[1]
    edges = [np.linalg.norm(cx[:, a] - cx[:, b], axis=1) for a in range(nv) for b in range(a)]
    h = np.max(edges, axis=0)
    h.flags.writeable = False
    geo.mesh.__dict__["_mca_fem_cell_sizes"] = (x.shape[0], h)
    return h


def refine_cells(geo: Geometry, cells: np.ndarray) -> tuple[Geometry, np.ndarray]:
    """``geo`` with the local ``cells`` refined (their edges split); returns the refined
    Geometry (same group names; point groups are not carried) and the parent cell (C_new,) of
    each new cell. Serial or distributed (the refined cells stay on their parent's rank)."""
    import dolfinx.mesh as dm

    tdim, mesh = geo.dim, geo.mesh
    mesh.topology.create_entities(1)
    mesh.topology.create_connectivity(tdim, 1)
    edges = dm.compute_incident_entities(mesh.topology, np.asarray(cells, np.int32), tdim, 1)
    # serially no partitioner (None): the same mesh as the default's (which also builds the
    # ghost layer, of which a serial mesh has none) in ~0.65 of its time
    kw = {"partitioner": None} if mesh.comm.size == 1 else {}
    fine, parent_cell, parent_facet = dm.refine(
        mesh, edges, option=dm.RefinementOption.parent_cell_and_facet, **kw)
    for d in range(tdim + 1):
        fine.topology.create_connectivity(d, tdim)
    fine.topology.create_connectivity(tdim - 1, 0)
    cell_tags = dm.transfer_meshtag(geo.cell_tags, fine, parent_cell)
    facet_tags = (dm.transfer_meshtag(geo.facet_tags, fine, parent_cell, parent_facet)
                  if geo.facet_tags is not None else None)
    groups = {n: g for n, g in geo.groups.items() if g[0] in (tdim, tdim - 1)}
    refined = replace(geo, mesh=fine, cell_tags=cell_tags, facet_tags=facet_tags,
                      groups=groups, point_tags=None)
    # dolfinx gives the parents in the refined mesh's input order: put them in its local order
    order = np.asarray(fine.topology.original_cell_index, np.int64)
    return refined, np.asarray(parent_cell, np.int64)[order]
