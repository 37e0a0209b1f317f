"""Geometry input: a gmsh ``.geo``/``.msh`` file, another mesh format (through meshio) or a
Python builder of a gmsh model → a distributed dolfinx mesh with named cell and facet groups.

The gmsh work and the checks run on one rank; dolfinx distributes the mesh over ``comm``.
Physical-group names are the contract (docs/physical-groups.md).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from mpi4py import MPI

if TYPE_CHECKING:
    import dolfinx.mesh

from . import gmsh_checks

Source = str | os.PathLike | Callable[[object], None]


@dataclass
class Geometry:
    """A distributed mesh with named groups.

    Attributes:
        mesh: dolfinx mesh (gdim = tdim = 2 or 3).
        cell_tags: dolfinx MeshTags of the cells (or None).
        facet_tags: dolfinx MeshTags of the facets (or None).
        groups: physical-group name -> (dim, tag).
        source: where it came from (a file name or the builder's name), for messages.
        point_tags: MeshTags of vertices (or None) for point groups.
    """

    mesh: object
    cell_tags: object | None
    facet_tags: object | None
    groups: dict[str, tuple[int, int]]
    source: str = "<mesh>"
    point_tags: object | None = None
    extra: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        """Topological (= geometric) dimension, 2 or 3."""
        return self.mesh.topology.dim

    @property
    def comm(self) -> MPI.Comm:
        return self.mesh.comm

    def require(self, names: Iterable[str]) -> None:
        """Raise ``ValueError`` listing the groups found if any of ``names`` is missing."""
        missing = [n for n in names if n not in self.groups]
        if missing:
            raise ValueError(
                f"{self.source}: physical group(s) {missing} not found; the mesh has "
                f"{self.describe_groups()}"
            )

    def describe_groups(self) -> str:
        return ", ".join(f"'{n}' (dim {d})" for n, (d, _) in sorted(self.groups.items())) or "none"

    def entities(self, name: str) -> tuple[int, np.ndarray]:
        """(dim, local entity indices incl. ghosts) of the group ``name``."""
        self.require([name])
        dim, tag = self.groups[name]
        tags = {self.dim: self.cell_tags, self.dim - 1: self.facet_tags, 0: self.point_tags}.get(dim)
        if tags is None:
            raise ValueError(f"{self.source}: group '{name}' has dimension {dim}, which is not "
                             f"read (cells {self.dim}, facets {self.dim - 1} and points 0 are)")
        return dim, tags.find(tag)

    def num_entities_global(self, name: str) -> int:
        """Number of mesh entities in group ``name`` over all ranks (owned ones counted once)."""
        dim, ents = self.entities(name)
        owned = self.mesh.topology.index_map(dim).size_local
        return self.comm.allreduce(int(np.sum(ents < owned)), op=MPI.SUM)


def load(
    source: Source,
    comm: MPI.Comm = MPI.COMM_WORLD,
    *,
    required: Iterable[str] = (),
    rank: int = 0,
    order: int = 1,
) -> Geometry:
    """Read or build a gmsh mesh and distribute it.

    Args:
        source: a ``.msh`` file, a ``.geo`` file (meshed here), a file meshio reads (``.inp``,
            ``.vtu``, ... converted with :func:`mca_fem.fem.convert.to_msh`), or a builder
            ``build(gmsh.model)`` that creates geometry, groups and size fields
            (see ``mca_fem.meshes``).
        comm: communicator the mesh is distributed over.
        required: group names that must exist (else ``ValueError`` listing those found).
        rank: the rank that runs gmsh.
        order: geometry order when meshing a ``.geo`` or a builder (1 or 2).

    Returns:
        The :class:`Geometry`.
    """
    import dolfinx.io.gmsh as dgmsh
    import gmsh

    name = _source_name(source)
    err, tdim = None, None
    own_gmsh = False
    if comm.rank == rank:
        own_gmsh = not gmsh.isInitialized()
        if own_gmsh:
            gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(f"mca_fem:{name}")
        try:
            _fill_model(gmsh, source, name, order)
            tdim = gmsh_checks.check_all(gmsh.model, name)
        except ValueError as e:
            err = str(e)
        except Exception as e:  # gmsh raises plain Exceptions for unreadable files
            err = f"{name}: cannot read or mesh ({e})"
            _flush_parser(gmsh)
    err, tdim = comm.bcast((err, tdim), root=rank)
    try:
        if err is not None:
            raise ValueError(err)
        data = dgmsh.model_to_mesh(gmsh.model, comm, rank, gdim=tdim)
    finally:
        if comm.rank == rank:
            gmsh.model.remove()
            if own_gmsh:
                gmsh.finalize()
    geo = _from_meshdata(data, name)
    geo.require(required)
    return geo


def _flush_parser(gmsh) -> None:
    """After a syntax error gmsh's file parser keeps a token of the bad file and fails on the
    next file it reads ("line 1: syntax error" on a good .geo, even after finalize and a new
    initialize): one throwaway parse (which reports that token) clears it."""
    with tempfile.TemporaryDirectory() as tmp:
        flush = Path(tmp) / "flush.geo"
        flush.write_text("// clears gmsh's parser after a syntax error\n")
        gmsh.model.add("mca_fem:flush")
        try:
            gmsh.open(str(flush))
        except Exception:  # the leftover token's error: expected
            pass
        gmsh.model.remove()


def _source_name(source: Source) -> str:
    if callable(source):
        return getattr(source, "__qualname__", repr(source))
    return str(source)


def _fill_model(gmsh, source: Source, name: str, order: int) -> None:
    """Build or read the gmsh model; mesh it if it has no elements yet."""
    if callable(source):
        source(gmsh.model)
        gmsh.model.occ.synchronize()
        _generate(gmsh, order)
        return
    path = Path(source)
    if not path.is_file():
        raise ValueError(f"{name}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".msh":
        gmsh.merge(str(path))
    elif suffix == ".geo":
        gmsh.open(str(path))
        _generate(gmsh, order)
    else:
        from .convert import to_msh

        with tempfile.TemporaryDirectory() as tmp:
            msh = to_msh(path, Path(tmp) / (path.stem + ".msh"))
            gmsh.merge(str(msh))


def _generate(gmsh, order: int) -> None:
    dims = [d for d in (3, 2) if gmsh.model.getEntities(d)]
    if not dims:
        raise ValueError("the gmsh model has no surfaces or volumes")
    if not any(len(gmsh.model.mesh.getElements(d)[0]) for d in (2, 3)):
        gmsh.model.mesh.generate(dims[0])
        if order > 1:
            gmsh.model.mesh.setOrder(order)


def _from_meshdata(data, name: str) -> Geometry:
    groups = {k: (int(v[0]), int(v[1])) for k, v in data.physical_groups.items()}
    mesh = data.mesh
    tdim = mesh.topology.dim
    points = data.peak_tags if tdim == 3 else data.ridge_tags
    for d in range(tdim + 1):
        mesh.topology.create_connectivity(d, tdim)
    return Geometry(mesh, data.cell_tags, data.facet_tags, groups, name, point_tags=points)


def from_dolfinx(
    mesh: dolfinx.mesh.Mesh,
    facet_groups: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None,
    source: str = "<dolfinx mesh>",
) -> Geometry:
    """Wrap a dolfinx mesh; boundary groups from locators ``f(x) -> bool`` with x of shape (3, N).

    All cells form the group 'domain'. Used for built-in meshes (benchmarks, MMS).
    """
    import dolfinx.mesh as dmesh

    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    ents, vals, groups = [], [], {}
    for i, (gname, locator) in enumerate((facet_groups or {}).items(), start=1):
        f = dmesh.locate_entities_boundary(mesh, tdim - 1, locator)
        ents.append(f)
        vals.append(np.full(len(f), i, dtype=np.int32))
        groups[gname] = (tdim - 1, i)
    e = np.concatenate(ents) if ents else np.zeros(0, np.int32)
    v = np.concatenate(vals) if vals else np.zeros(0, np.int32)
    order = np.argsort(e, kind="stable")
    facet_tags = dmesh.meshtags(mesh, tdim - 1, e[order].astype(np.int32), v[order])
    ncells = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
    cell_tags = dmesh.meshtags(mesh, tdim, np.arange(ncells, dtype=np.int32),
                               np.ones(ncells, dtype=np.int32))
    groups["domain"] = (tdim, 1)
    return Geometry(mesh, cell_tags, facet_tags, groups, source)


def box_faces(lo: np.ndarray | list, hi: np.ndarray | list, tol: float = 1e-10) -> dict:
    """Locators of the faces of the box [lo, hi]: 'left'/'right', 'bottom'/'top', 'back'/'front'."""
    names = (("left", "right"), ("bottom", "top"), ("back", "front"))
    out = {}
    for ax in range(len(lo)):
        out[names[ax][0]] = lambda x, a=ax, v=lo[ax]: np.isclose(x[a], v, atol=tol)
        out[names[ax][1]] = lambda x, a=ax, v=hi[ax]: np.isclose(x[a], v, atol=tol)
    return out


def restrict(geo: Geometry, cell_groups: Iterable[str]) -> Geometry:
    """The part of ``geo`` made of the cell groups ``cell_groups`` as its own mesh (a dolfinx
    submesh), with the cell groups and the facet groups carried over.

    A facet group keeps the facets that exist in the part (a group running along the whole body
    keeps its piece on the part); facet groups with no facet left on any rank are dropped. The
    group names are the same on every rank (collective): a group whose facets lie on some
    ranks only is kept on all, with an empty local part elsewhere. The facets between the part
    and the rest (the cut) get no group. Serial or distributed.
    """
    import dolfinx.mesh as dmesh

    names = list(cell_groups)
    geo.require(names)
    tdim, mesh = geo.dim, geo.mesh
    cells = np.unique(np.concatenate([geo.entities(n)[1] for n in names])).astype(np.int32)
    sub, cell_map, vertex_map, _ = dmesh.create_submesh(mesh, tdim, cells)
    for d in range(tdim + 1):
        sub.topology.create_connectivity(d, tdim)
    sub.topology.create_connectivity(tdim - 1, 0)
    imap = sub.topology.index_map(tdim)
    n_sub = imap.size_local + imap.num_ghosts
    parent_cells = cell_map.sub_topology_to_topology(np.arange(n_sub, dtype=np.int32), False)
    pmap = mesh.topology.index_map(tdim)
    tag_of = np.full(pmap.size_local + pmap.num_ghosts, -1, np.int32)
    tag_of[geo.cell_tags.indices] = geo.cell_tags.values
    ctag = tag_of[parent_cells]
    keep = np.flatnonzero(ctag >= 0).astype(np.int32)
    cell_tags = dmesh.meshtags(sub, tdim, keep, ctag[keep])
    facet_tags = _carry_facet_tags(geo, sub, vertex_map)
    groups = {}
    # a group exists on every rank or on none (empty local parts allowed): the ranks build the
    # same boundary-condition lists and enter the same collectives
    local_tags = np.unique(facet_tags.values).tolist()
    present_facets = set().union(*geo.comm.allgather(local_tags))
    for name, (d, tag) in geo.groups.items():
        if (d == tdim and name in names) or (d == tdim - 1 and tag in present_facets):
            groups[name] = (d, tag)
    return Geometry(sub, cell_tags, facet_tags, groups, f"{geo.source} [{', '.join(names)}]")


def _carry_facet_tags(geo: Geometry, sub, vertex_map):
    """Facet tags of ``geo`` on the submesh ``sub`` (matched by their parent vertices)."""
    import dolfinx.mesh as dmesh

    tdim = geo.dim
    fdim = tdim - 1
    ftags = geo.facet_tags
    fmap = sub.topology.index_map(fdim)
    n_sub = fmap.size_local + fmap.num_ghosts
    if ftags is None or ftags.indices.size == 0:
        return dmesh.meshtags(sub, fdim, np.zeros(0, np.int32), np.zeros(0, np.int32))
    geo.mesh.topology.create_connectivity(fdim, 0)
    pf2v = geo.mesh.topology.connectivity(fdim, 0).array.reshape(-1, tdim)
    parent_keys = np.sort(pf2v[ftags.indices], axis=1)
    sf2v = sub.topology.connectivity(fdim, 0).array.reshape(-1, tdim)[:n_sub]
    sub_vertices = vertex_map.sub_topology_to_topology(
        np.arange(sub.topology.index_map(0).size_local + sub.topology.index_map(0).num_ghosts,
                  dtype=np.int32), False)
    sub_keys = np.sort(sub_vertices[sf2v], axis=1)
    n = int(max(parent_keys.max(), sub_keys.max())) + 1
    if float(n) ** tdim < 2.0**62:  # each facet's sorted vertices as one integer
        weights = n ** np.arange(tdim - 1, -1, -1, dtype=np.int64)
        pcode, scode = parent_keys.astype(np.int64) @ weights, sub_keys.astype(np.int64) @ weights
        order = np.argsort(pcode, kind="stable")
        at = np.minimum(np.searchsorted(pcode[order], scode), order.size - 1)
        found = pcode[order][at] == scode
        tags = np.where(found, np.asarray(ftags.values, np.int64)[order][at], -1)
    else:
        both = np.concatenate([parent_keys, sub_keys])
        _, inverse = np.unique(both, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        code_tag = np.full(inverse.max() + 1, -1, np.int64)
        code_tag[inverse[: len(parent_keys)]] = ftags.values
        tags = code_tag[inverse[len(parent_keys):]]
    keep = np.flatnonzero(tags >= 0).astype(np.int32)
    return dmesh.meshtags(sub, fdim, keep, tags[keep].astype(np.int32))
