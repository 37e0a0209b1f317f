"""The state of an explicit FE region carried onto another region inside it (a zone of automata
that grows takes cells from the continuum, and the mesh may have been refined there first):
displacement, velocity and the half-step velocity, the step count and time, the energy accounts
and history. Nodes the regions share keep their values bit for bit; a new node (on a split
edge) takes the old P1 field's value at its position, which on a nested refinement is exact."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.explicit import ExplicitSolver

__all__ = ["node_map", "carry_fe_state"]


def node_map(old: ExplicitSolver, new: ExplicitSolver, xn: np.ndarray | None = None
             ) -> np.ndarray:
    """Index (n_new,) of each local node of ``new`` among the local nodes of ``old`` (P1,
    matched by position within 1e-9 of the mesh extent); −1 for a node ``old`` lacks.
    ``xn`` (n_new, dim) [m]: ``new``'s node positions when the caller has them."""
    from scipy.spatial import cKDTree

    dim = new.model.dim
    xo = old.model.V.tabulate_dof_coordinates()[:, :dim]
    if xn is None:
        xn = new.model.V.tabulate_dof_coordinates()[:, :dim]
    tol = 1e-9 * float(np.ptp(xo, axis=0).max())
    dist, idx = cKDTree(xo).query(xn, k=1)
    return np.where(dist <= tol, idx, -1).astype(np.int64)


def _interpolation(old: ExplicitSolver, xn: np.ndarray, missing: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(old nodes (M, dim+1), P1 values (M, dim+1)) of the old cells holding the new nodes
    ``missing`` (positions ``xn`` [m]): one search for every field carried."""
    from mca_fem.fem.point_location import COLLISION_TOL

    from .cells import barycentric, locate_cells

    mesh = old.model.mesh
    # a node of a split boundary edge can lie a round-off outside its old cell's box
    cells = locate_cells(mesh, xn[missing], padding=COLLISION_TOL)
    if np.any(cells < 0):
        raise ValueError(f"{int(np.sum(cells < 0))} node(s) of the new continuum lie "
                         "outside the old one")
    lam, _ = barycentric(mesh, cells, xn[missing])
    return old.model.V.dofmap.list[cells], lam


def _carried(values: np.ndarray, dim: int, idx: np.ndarray, missing: np.ndarray,
             weights: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """A nodal vector field of ``old`` (n_old*dim,) on the new nodes: shared nodes by copy, the
    others (``missing``) by the old P1 interpolation ``weights`` (:func:`_interpolation`)."""
    out = np.empty((idx.size, dim))
    have = idx >= 0
    out[have] = values.reshape(-1, dim)[idx[have]]
    if missing.size:
        nodes, lam = weights
        out[missing] = np.einsum("nk,nki->ni", lam, values.reshape(-1, dim)[nodes])
    return out.ravel()


def carry_fe_state(old: ExplicitSolver, new: ExplicitSolver) -> np.ndarray:
    """Put ``old``'s state onto ``new`` (a region inside ``old``'s, P1, serial): u, v and the
    half-step velocity, t and the step count, the energy accounts, the history and the initial
    energy; then the forces at t_n. Returns the node map (−1: a new node)."""
    if old.model.degree != 1 or new.model.degree != 1:
        raise ValueError("carrying the continuum's state needs P1 elements")
    if old.model.mesh.comm.size > 1:
        raise NotImplementedError("the continuum's state is carried between regions on one "
                                  "rank only")
    dim = new.model.dim
    xn = new.model.V.tabulate_dof_coordinates()[:, :dim]
    idx = node_map(old, new, xn)
    missing = np.flatnonzero(idx < 0)
    weights = _interpolation(old, xn, missing) if missing.size else None
    so, sn = old.state, new.state
    sn.u.x.array[:] = _carried(so.u.x.array, dim, idx, missing, weights)
    sn.v.x.array[:] = _carried(so.v.x.array, dim, idx, missing, weights)
    with old.previous_velocity.localForm() as vo, new.previous_velocity.localForm() as vn:
        vn.array[:] = _carried(vo.array, dim, idx, missing, weights)
    sn.u.x.scatter_forward()
    sn.v.x.scatter_forward()
    sn.t, sn.step = so.t, so.step
    new.energies = replace(old.energies)
    new.history = list(old.history)
    new.initial_energy = old.initial_energy
    new.compute_acceleration(sn.t, new.previous_velocity)
    return idx
