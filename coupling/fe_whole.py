"""The state of a distributed P1 continuum as a whole field on every rank, and carried onto
another distributed continuum inside it (a growing zone under MPI).

:func:`gather_fe` puts the owned nodal values of the distributed solver (u, v, the half-step
velocity) onto the whole FE region held on every rank (``COMM_SELF``, the region a serial run
has, node for node: matched by position), as dolfinx Functions on a P1 space of that mesh, so
that the serial samplers (:func:`mca_fem.coupling.fe_sample.sample_vector_p1`) read it there.
:func:`carry_fe_state_whole` gives every local node of the new distributed solver (owned and
ghost) the value a serial run gives it (:mod:`mca_fem.coupling.fe_transfer`): a node of the old
region keeps its value bit for bit, a node of a split edge takes the old P1 field at its
position (located in the whole old region, the same cell and weights as serially), so the
carried field does not depend on the partition.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.explicit import ExplicitSolver
    from mca_fem.fem.geometry import Geometry

__all__ = ["WholeFE", "gather_fe", "carry_fe_state_whole"]

#: the nodal fields carried: u, v and the half-step velocity
FIELDS = ("u", "v", "v_prev")


@dataclass
class WholeFE:
    """The whole FE region on this rank: ``mesh`` (``COMM_SELF``), ``V`` its P1 vector space,
    ``dim``, ``degree`` (1), ``x`` (n, dim) node positions [m] and ``fields``: name -> dolfinx
    Function on ``V`` (u [m], v and v_prev [m/s]). Has the attributes the serial samplers read
    of an ElasticModel (``mesh``, ``V``, ``dim``, ``degree``)."""

    mesh: object
    V: object
    dim: int
    degree: int
    x: np.ndarray
    fields: dict


def _match(x_from: np.ndarray, x_to: np.ndarray, extent: float) -> np.ndarray:
    """Index (n_to,) of each position ``x_to`` among ``x_from`` within 1e-9 of ``extent``
    [m]; −1 where none is."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(x_from).query(x_to, k=1)
    return np.where(dist <= 1e-9 * extent, idx, -1).astype(np.int64)


def _local_fields(fe: ExplicitSolver) -> dict[str, np.ndarray]:
    """The local (owned and ghost) nodal arrays (n_local, dim) of :data:`FIELDS`."""
    dim = fe.model.dim
    with fe.previous_velocity.localForm() as vp:
        prev = vp.array.copy()
    return {"u": fe.state.u.x.array.reshape(-1, dim), "v": fe.state.v.x.array.reshape(-1, dim),
            "v_prev": prev.reshape(-1, dim)}


def gather_fe(fe: ExplicitSolver, geo_fe_whole: Geometry) -> WholeFE:
    """The distributed solver ``fe``'s nodal state on the whole FE region ``geo_fe_whole``
    (the same region on ``COMM_SELF``; collective). RuntimeError when a node of the whole
    region is not among the distributed solver's nodes."""
    import dolfinx.fem as dfem

    if fe.model.degree != 1:
        raise ValueError("carrying the continuum's state needs P1 elements")
    comm, dim = fe.model.mesh.comm, fe.model.dim
    n_own = fe.model.V.dofmap.index_map.size_local
    xo = fe.model.V.tabulate_dof_coordinates()[:n_own, :dim]
    local = _local_fields(fe)
    parts = comm.allgather((xo, np.stack([local[k][:n_own] for k in FIELDS], axis=1)))
    x_all = np.concatenate([p[0] for p in parts])
    val_all = np.concatenate([p[1] for p in parts])  # (n, len(FIELDS), dim)
    V = dfem.functionspace(geo_fe_whole.mesh, ("Lagrange", 1, (dim,)))
    xw = V.tabulate_dof_coordinates()[:, :dim]
    extent = float(np.ptp(xw, axis=0).max())
    idx = _match(x_all, xw, extent)
    if np.any(idx < 0) or x_all.shape[0] != xw.shape[0]:
        raise RuntimeError(f"gather_fe: {int(np.sum(idx < 0))} of {xw.shape[0]} nodes of the "
                           f"whole FE region not found among the {x_all.shape[0]} distributed "
                           "nodes")
    funcs = {}
    for k, name in enumerate(FIELDS):
        f = dfem.Function(V)
        f.x.array[:] = val_all[idx, k].ravel()
        funcs[name] = f
    return WholeFE(geo_fe_whole.mesh, V, dim, 1, xw, funcs)


def _on_nodes(old: WholeFE, xn: np.ndarray) -> dict[str, np.ndarray]:
    """The whole old fields at the positions ``xn`` (n, dim): shared nodes by copy, the others
    by the old P1 interpolation (ValueError for a position outside the old region)."""
    from mca_fem.fem.point_location import COLLISION_TOL

    from .cells import barycentric, locate_cells

    dim = old.dim
    idx = _match(old.x, xn, float(np.ptp(old.x, axis=0).max()))
    missing = np.flatnonzero(idx < 0)
    out = {}
    for name, f in old.fields.items():
        vals = f.x.array.reshape(-1, dim)
        a = np.empty((xn.shape[0], dim))
        a[idx >= 0] = vals[idx[idx >= 0]]
        out[name] = a
    if missing.size:
        # a node of a split boundary edge can lie a round-off outside its old cell's box
        cells = locate_cells(old.mesh, xn[missing], padding=COLLISION_TOL)
        if np.any(cells < 0):
            raise ValueError(f"{int(np.sum(cells < 0))} node(s) of the new continuum lie "
                             "outside the old one")
        lam, _ = barycentric(old.mesh, cells, xn[missing])
        nodes = old.V.dofmap.list[cells]
        for name, f in old.fields.items():
            vals = f.x.array.reshape(-1, dim)
            out[name][missing] = np.einsum("nk,nki->ni", lam, vals[nodes])
    return out


def carry_fe_state_whole(old: WholeFE, old_fe: ExplicitSolver, new: ExplicitSolver) -> None:
    """Put the old continuum's state (its whole fields ``old``, its distributed solver
    ``old_fe`` for the step count, time and energy accounts) onto the distributed solver
    ``new`` (a region inside the old one, P1), as a serial run carries it
    (:func:`mca_fem.coupling.fe_transfer.carry_fe_state`); then the forces at t_n. A node
    outside the old region raises the same ValueError on every rank (collective)."""
    comm, dim = new.model.mesh.comm, new.model.dim
    if new.model.degree != 1:
        raise ValueError("carrying the continuum's state needs P1 elements")
    xn = new.model.V.tabulate_dof_coordinates()[:, :dim]
    err = None
    try:
        vals = _on_nodes(old, xn)
    except ValueError as e:
        err = str(e)
    errs = [e for e in comm.allgather(err) if e]
    if errs:
        raise ValueError(errs[0])
    sn, so = new.state, old_fe.state
    sn.u.x.array[:] = vals["u"].ravel()
    sn.v.x.array[:] = vals["v"].ravel()
    with new.previous_velocity.localForm() as vn:
        vn.array[:] = vals["v_prev"].ravel()
    sn.t, sn.step = so.t, so.step
    new.energies = replace(old_fe.energies)
    new.history = list(old_fe.history)
    new.initial_energy = old_fe.initial_energy
    new.compute_acceleration(sn.t, new.previous_velocity)
