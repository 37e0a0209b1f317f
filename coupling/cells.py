"""Points in the cells of a P1 mesh: the cell that holds each point (a geometric rule that
serial and distributed runs agree on) and the P1 basis values and gradients there.

Points: (N, dim) arrays; dolfinx's point location gets them padded to (N, 3). Used by the layer
map and the weight rules (:mod:`.layer`, :mod:`.segment`, :mod:`.consistency`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.fem
    import dolfinx.mesh


#: a generic direction: a point on a face or edge shared by several cells is given to the cell
#: that holds it moved by a tiny step along this direction (see :func:`locate_cells`)
NUDGE = np.array([0.5377, 0.1835, 0.8233])


def nudged(mesh: dolfinx.mesh.Mesh, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) moved by 1e-6 of the mesh's extent along :data:`NUDGE` (above the
    collision tolerance of the cell search, far below an automaton radius)."""
    x = mesh.geometry.x
    scale = float(np.ptp(x, axis=0).max()) if x.size else 1.0
    pts = np.zeros((len(points), 3))
    pts[:, : points.shape[1]] = points
    return pts + 1e-6 * scale * NUDGE / np.linalg.norm(NUDGE)


def _colliding(mesh, pts: np.ndarray, entities: np.ndarray):
    import dolfinx.geometry as dgeo

    tdim = mesh.topology.dim
    tree = dgeo.bb_tree(mesh, tdim, entities=entities)
    coll = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
    return np.asarray(coll.offsets), np.asarray(coll.array)


def locate_cells(mesh: dolfinx.mesh.Mesh, points: np.ndarray, owned_only: bool = False,
                 with_score: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Cell (N,) int32 holding each point (N, dim) [m], −1 where none (local cells incl. ghosts;
    ``owned_only``: the rank's owned cells). ``with_score``: also the score (N,) of the cell
    taken (−inf where none), for :func:`mca_fem.coupling.distributed.cell_owners`.

    The cell search reports every cell within its tolerance of the point (measured: cells the
    point lies 0.2 % of a cell size outside of), and a point on a face, edge or vertex belongs to
    several cells whose P1 values agree but whose gradients (the ½ curl rows of the layer map)
    do not. The cell taken is the candidate with the largest smallest barycentric coordinate of
    the point moved by a tiny step along a fixed generic direction (:func:`nudged`): the cell
    that holds the point, and for a point on a shared face the one on the nudge's side. A
    geometric rule, so serial and distributed runs (whatever their cell numbering) tie each
    automaton to the same cell."""
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    ncell = imap.size_local + (0 if owned_only else imap.num_ghosts)
    pts = np.zeros((len(points), 3))
    pts[:, : points.shape[1]] = points
    off, links = _colliding(mesh, pts, np.arange(ncell, dtype=np.int32))
    cells = np.full(len(points), -1, np.int32)
    score = np.full(len(points), -np.inf)
    counts = np.diff(off)
    if links.size:
        rows = np.repeat(np.arange(len(points)), counts)
        vals, _ = barycentric(mesh, links.astype(np.int32),
                              nudged(mesh, pts)[rows][:, :tdim])
        cand_score = vals.min(axis=1)
        order = np.lexsort((-cand_score, rows))  # by point, best candidate first
        first = order[np.unique(rows[order], return_index=True)[1]]
        cells[rows[first]] = links[first]
        score[rows[first]] = cand_score[first]
    return (cells, score) if with_score else cells


def barycentric(mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
                points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P1 values (N, dim+1) and physical gradients (N, dim+1, dim) of the vertex basis of each
    point's (affine simplex) cell, in the order of the cell's geometry nodes."""
    dim = mesh.topology.dim
    x = mesh.geometry.x[:, :dim]
    cx = x[mesh.geometry.dofmaps[0][cells]]  # (N, dim+1, dim)
    J = np.transpose(cx[:, 1:] - cx[:, :1], (0, 2, 1))  # columns x_k - x_0
    lam = np.linalg.solve(J, (points - cx[:, 0])[..., None])[..., 0]  # (N, dim)
    vals = np.column_stack([1.0 - lam.sum(axis=1), lam])
    ginv = np.linalg.inv(J)  # rows: gradients of lambda_1..dim
    grads = np.concatenate([-ginv.sum(axis=1, keepdims=True), ginv], axis=1)
    return vals, grads


def interpolate_p1(space: dolfinx.fem.FunctionSpace, mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
                   points: np.ndarray, nodal: np.ndarray) -> np.ndarray:
    """Value (N,) of the scalar P1 field with dof values ``nodal`` at points (N, dim) in cells;
    0 where cells == −1 (outside the mesh)."""
    out = np.zeros(len(points))
    inside = cells >= 0
    if not inside.any():
        return out
    vals, _ = barycentric(mesh, cells[inside], points[inside])
    dofs = space.dofmap.list[cells[inside]]
    out[inside] = (vals * nodal[dofs]).sum(axis=1)
    return out
