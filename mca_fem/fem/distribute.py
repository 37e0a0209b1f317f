"""A whole mesh held on every rank (``COMM_SELF``) distributed over a communicator.

A growing automata zone under MPI (:mod:`mca_fem.zone_growth`) regroups and refines the whole
mesh on every rank alike (deterministic, the same mesh cell for cell on every rank, as a
serial run has it) and then needs the distributed mesh of that whole mesh for the continuum.
:func:`distribute` hands rank 0's copy to dolfinx (``create_mesh`` with its default
partitioner, as :func:`mca_fem.fem.geometry.load` does for a gmsh model) and carries the cell,
facet and point groups over with ``distribute_entity_data``. The same whole mesh on the same
number of ranks gives the same distributed mesh (a restart of a grown run relies on it).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mpi4py import MPI

    from mca_fem.fem.geometry import Geometry

__all__ = ["distribute"]


def _tags_on(mesh, whole_mesh, tags, dim: int, root: bool):
    """``tags`` (MeshTags of ``whole_mesh``, entities of dimension ``dim``) on the distributed
    ``mesh`` whose input nodes are ``whole_mesh``'s geometry nodes (given by rank 0)."""
    import dolfinx.graph as dg
    import dolfinx.mesh as dm
    from dolfinx.io import distribute_entity_data

    nv = {0: 1}.get(dim, dim + 1)  # simplices: vertices per entity
    if root and tags is not None and tags.indices.size:
        ents = dm.entities_to_geometry(whole_mesh, dim, tags.indices.astype(np.int32))
        ents, values = ents.reshape(-1, nv).astype(np.int64), tags.values.astype(np.int32)
    else:
        ents, values = np.zeros((0, nv), np.int64), np.zeros(0, np.int32)
    mesh.topology.create_connectivity(dim, mesh.topology.dim)
    local, local_values = distribute_entity_data(mesh, dim, ents, values)
    return dm.meshtags_from_entities(mesh, dim, dg.adjacencylist(local),
                                     local_values.astype(np.int32, copy=False))


def _fixed_partitioner(dest: np.ndarray, cells: np.ndarray):
    """A dolfinx cell partitioner that sends the input cells ``cells`` (this rank's, in input
    order) to the ranks ``dest`` (no ghosts)."""
    from dolfinx.cpp.graph import AdjacencyList_int32

    def partition(comm, nparts, cell_types, given):
        got = np.concatenate([np.asarray(g) for g in given]) if given else np.zeros(0)
        if not np.array_equal(got.reshape(cells.shape), cells):
            raise RuntimeError("distribute: dolfinx passed the cells to the partitioner in "
                               "another order than given")
        return AdjacencyList_int32(np.ascontiguousarray(dest.reshape(-1, 1), np.int32))

    return partition


def strips(centres: np.ndarray, classes: np.ndarray, nparts: int) -> np.ndarray:
    """The rank (C,) int32 of every cell: the cells of each class (``classes`` (C,) int) sorted
    along the longest extent of the body (by their ``centres`` (C, dim) [m], ties by the other
    coordinates) and cut into ``nparts`` strips of equal count, so that every rank holds a share
    of every class (e.g. of the automata zone and of the continuum)."""
    dest = np.zeros(centres.shape[0], np.int32)
    axis = int(np.argmax(np.ptp(centres, axis=0))) if centres.shape[0] else 0
    keys = [centres[:, a] for a in range(centres.shape[1]) if a != axis][::-1]
    for c in np.unique(classes):
        sel = np.flatnonzero(classes == c)
        order = sel[np.lexsort((*[k[sel] for k in keys], centres[sel, axis]))]
        dest[order] = (np.arange(order.size) * nparts // max(order.size, 1)).astype(np.int32)
    return dest


def distribute(geo: Geometry, comm: MPI.Comm, classes: np.ndarray | None = None) -> Geometry:
    """The whole mesh ``geo`` (P1 simplices; the same on every rank, e.g. on ``COMM_SELF``)
    distributed over ``comm`` with its cell, facet and point groups (collective).
    ``classes`` (C,) int, one per cell of ``geo``: every class is split among all ranks by
    :func:`strips` instead of dolfinx's graph partitioner (a rank must hold both automata
    and continuum cells in a coupled scene). Raises ValueError for a mesh that is not first
    order or ``classes`` of the wrong length."""
    import dolfinx.mesh as dm

    whole = geo.mesh
    tdim = whole.topology.dim
    degree = whole.geometry.cmaps[0].degree
    if degree != 1:
        raise ValueError(f"distribute: the mesh must be of order 1, got geometry order "
                         f"{degree}")
    root = comm.rank == 0
    x = whole.geometry.x[:, :tdim]
    cells = np.asarray(whole.geometry.dofmaps[0], np.int64)
    partitioner = None
    if classes is not None and comm.size > 1:
        classes = np.asarray(classes).ravel()
        if classes.shape != (cells.shape[0],):
            raise ValueError(f"distribute: classes must give one class per cell "
                             f"({cells.shape[0]}), got shape {classes.shape}")
        dest = strips(x[cells].mean(axis=1), classes, comm.size)
        partitioner = _fixed_partitioner(dest if root else np.zeros(0, np.int32),
                                         cells if root else np.zeros((0, cells.shape[1])))
    if not root:
        x, cells = np.zeros((0, tdim)), np.zeros((0, cells.shape[1]), np.int64)
    mesh = dm.create_mesh(comm, cells, whole.ufl_domain(), np.ascontiguousarray(x),
                          partitioner=partitioner)
    for d in range(tdim + 1):
        mesh.topology.create_connectivity(d, tdim)
    mesh.topology.create_connectivity(tdim - 1, 0)
    cell_tags = _tags_on(mesh, whole, geo.cell_tags, tdim, root)
    facet_tags = (None if geo.facet_tags is None
                  else _tags_on(mesh, whole, geo.facet_tags, tdim - 1, root))
    point_tags = (None if geo.point_tags is None
                  else _tags_on(mesh, whole, geo.point_tags, 0, root))
    return replace(geo, mesh=mesh, cell_tags=cell_tags, facet_tags=facet_tags,
                   point_tags=point_tags)
