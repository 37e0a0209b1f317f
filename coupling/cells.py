"""Points in the cells of a P1 mesh: the cell that holds each point (a geometric rule that
serial and distributed runs agree on) and the P1 basis values and gradients there.

Points: (N, dim) arrays; dolfinx's point location gets them padded to (N, 3). Used by the layer
map and the weight rules (:mod:`.layer`, :mod:`.segment`, :mod:`.consistency`).
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.fem
    import dolfinx.mesh


#: a generic direction: a point on a face or edge shared by several cells is given to the cell
#: that holds it moved by a tiny step along this direction (see :func:`locate_cells`)
NUDGE = np.array([0.5377, 0.1835, 0.8233])
#: the step of :func:`nudged`, in sizes (longest edge) of the candidate cell [-]: above the
#: round-off of the barycentric coordinates, far below an automaton radius
NUDGE_STEP = 1e-6
#: a point lies in a cell when its smallest barycentric coordinate there is ≥ −ROUND_OFF [-]
ROUND_OFF = 1e-9


def cell_sizes(mesh: dolfinx.mesh.Mesh, cells: np.ndarray) -> np.ndarray:
    """Longest edge (N,) [m] of each of the (affine simplex) ``cells``."""
    dim = mesh.topology.dim
    cx = mesh.geometry.x[mesh.geometry.dofmaps[0][cells]][:, :, :dim]  # (N, dim+1, dim)
    nv = cx.shape[1]
    edges = [np.linalg.norm(cx[:, a] - cx[:, b], axis=1) for a in range(nv) for b in range(a)]
    return np.max(edges, axis=0)


def nudged(mesh: dolfinx.mesh.Mesh, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Points (N, dim) [m] moved along :data:`NUDGE` by :data:`NUDGE_STEP` of the size of their
    candidate cell (N,): a step that depends on that cell alone, not on which part of the mesh
    a rank holds, so serial and distributed runs nudge alike."""
    dim = points.shape[1]
    d = NUDGE[:dim] / np.linalg.norm(NUDGE[:dim])
    return points + (NUDGE_STEP * cell_sizes(mesh, cells))[:, None] * d


def _colliding(mesh, pts: np.ndarray, entities: np.ndarray, padding: float = 0.0):
    from mca_fem.fem.point_location import colliding_cells

    return colliding_cells(mesh, pts, entities, padding)


def candidate_scores(mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
                     points: np.ndarray) -> np.ndarray:
    """The score (N,) of each candidate cell for its point (N, dim): the smallest barycentric
    coordinate of the nudged point (:func:`nudged`) when the cell holds the point itself (its
    smallest coordinate ≥ −:data:`ROUND_OFF`), else the point's own smallest coordinate less 2
    (below every cell that holds it: an extrapolated cell is taken only for a point outside
    every candidate, the nearest one). Geometric: the same on every partition."""
    raw, _ = _p1_values(mesh, cells, points)  # (values only: no gradients)
    nud, _ = _p1_values(mesh, cells, nudged(mesh, points, cells))
    raw_min = raw.min(axis=1)
    return np.where(raw_min >= -ROUND_OFF, nud.min(axis=1), raw_min - 2.0)


def locate_cells(mesh: dolfinx.mesh.Mesh, points: np.ndarray, owned_only: bool = False,
                 with_score: bool = False, padding: float = 0.0
                 ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Cell (N,) int32 holding each point (N, dim) [m], −1 where none (local cells incl. ghosts;
    ``owned_only``: the rank's owned cells). ``with_score``: also the score (N,) of the cell
    taken (−inf where none), for :func:`mca_fem.coupling.distributed.cell_owners`.
    ``padding`` [m]: widen the cells' bounding boxes (:func:`mca_fem.fem.point_location.
    colliding_cells`; 0: a point outside every box is outside the mesh).

    The cell search reports every cell within its tolerance of the point (dolfinx: 1e-6 m,
    absolute), and a point on a face, edge or vertex belongs to several cells whose P1 values
    agree but whose gradients (the ½ curl rows of the layer map) do not. The cell taken is the
    best candidate by :func:`candidate_scores`: a cell that holds the point (no shape function
    negative beyond round-off) before any that does not, and among those the one that holds the
    point moved by a tiny step (:data:`NUDGE_STEP` of the cell's size) along a fixed generic
    direction: for a point on a shared face the cell on the nudge's side. A geometric rule on
    each cell's own size, so serial and distributed runs (whatever their cell numbering and
    whatever part of the mesh a rank holds) tie each automaton to the same cell. (A step of
    the *rank's* mesh extent, as before, pushed a point 0.3 µm inside a cell into its
    neighbour serially and not on two ranks.)"""
    points = np.asarray(points, np.float64)
    key = (points.shape, hashlib.sha1(np.ascontiguousarray(points).tobytes()).hexdigest(),
           bool(owned_only), float(padding))
    known = mesh.__dict__.setdefault("_mca_fem_located", {})
    if key not in known or (with_score and known[key][1] is None):
        if len(known) >= LOCATIONS_KEPT and key not in known:
            known.pop(next(iter(known)))
        known[key] = _locate(mesh, points, owned_only, padding, with_score)
    cells, score = known[key]
    return (cells.copy(), score.copy()) if with_score else cells.copy()


#: the last point sets located on a mesh, kept on the mesh object: a coupled scene's set-up
#: locates the same automata centres on its continuum several times (the overlap, the
#: weights, the supports' and loads' test, the consistency rows; the geometry never moves)
LOCATIONS_KEPT = 6


def _locate(mesh: dolfinx.mesh.Mesh, points: np.ndarray, owned_only: bool, padding: float,
            with_score: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """(cells, scores) of :func:`locate_cells`, searched. Without ``with_score`` the points
    with one candidate cell take it unscored (the best of one; the most of a layer's points:
    a midpoint more than the collision tolerance inside a cell) and the scores are None.

    The candidates come from the compiled box pass (:func:`candidate_cells`: the cells whose box
    holds the point by dolfinx's own test, in ascending order, no bounding-box tree built per
    mesh). The best candidate by score does not depend on the candidates' order unless two
    share the best score exactly; the points with such a tie (none on the meshes measured) are
    searched again in dolfinx's tree order (:func:`_colliding`), so the cell taken is the
    former one bit for bit."""
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    ncell = imap.size_local + (0 if owned_only else imap.num_ghosts)
    pts = np.zeros((len(points), 3))
    pts[:, : points.shape[1]] = points
    ents = np.arange(ncell, dtype=np.int32)
    cells, score, tied = _best(mesh, pts, *candidate_cells(mesh, pts, ents, padding), with_score)
    if tied.size:  # the first of equal best in the tree's order, as before
        c_t, s_t, _ = _best(mesh, pts[tied], *_colliding(mesh, pts[tied], ents, padding),
                            with_score)
        cells[tied], score[tied] = c_t, s_t
    return cells, (score if with_score else None)


def candidate_cells(mesh: dolfinx.mesh.Mesh, pts: np.ndarray, entities: np.ndarray,
                    padding: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mca_fem.fem.point_location.colliding_cells`'s cells of each point (N, 3), the
    same set, each point's in ascending order instead of the tree's. ``padding`` 0: its padded
    (tree-free) search with :data:`~mca_fem.fem.point_location.COLLISION_TOL` (a superset:
    every box only grows), then the exact boxes' test of dolfinx (``point_in_bbox``: the box
    widened by :data:`~mca_fem.fem.point_location.BOX_RTOL` of its extent) on each pair."""
    from mca_fem.fem.point_location import BOX_RTOL, COLLISION_TOL, colliding_cells

    if padding > 0:
        return colliding_cells(mesh, pts, entities, padding)
    off, links = colliding_cells(mesh, pts, entities, COLLISION_TOL)
    if links.size == 0:
        return off, links
    dim = mesh.topology.dim
    rows = np.repeat(np.arange(len(pts)), np.diff(off))
    cx = mesh.geometry.x[mesh.geometry.dofmaps[0][links]][:, :, :dim]  # (K, dim+1, dim)
    lo, hi = cx.min(axis=1), cx.max(axis=1)
    eps = BOX_RTOL * (hi - lo)
    p = pts[rows, :dim]
    keep = ((p >= lo - eps) & (p <= hi + eps)).all(axis=1)
    counts = np.bincount(rows[keep], minlength=len(pts))
    return np.concatenate([[0], np.cumsum(counts)]), links[keep]


def _best(mesh, pts: np.ndarray, off: np.ndarray, links: np.ndarray, with_score: bool
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell (N,), score (N,), the points (T,) whose best score two candidates share) of the
    candidates (CSR ``off``, ``links``) of points (N, 3): the best scored candidate of each
    point, the first of equal best in the candidates' order (a stable sort)."""
    tdim = mesh.topology.dim
    n = len(pts)
    cells = np.full(n, -1, np.int32)
    score = np.full(n, -np.inf)
    counts = np.diff(off)
    if links.size == 0:
        return cells, score, np.zeros(0, np.int64)
    rows = np.repeat(np.arange(n), counts)
    scored = np.ones(links.size, bool) if with_score else counts[rows] > 1
    cand_score = np.zeros(links.size)
    cand_score[scored] = candidate_scores(mesh, links[scored].astype(np.int32),
                                          pts[rows[scored]][:, :tdim])
    order = np.lexsort((-cand_score, rows))  # by point, best candidate first
    head = np.unique(rows[order], return_index=True)[1]  # each point's first in `order`
    first = order[head]
    cells[rows[first]] = links[first]
    score[rows[first]] = cand_score[first]
    # a point's second candidate in that order, where it has one, scored as its first
    two = counts[rows[first]] > 1
    second = order[head[two] + 1]
    tied = rows[first][two][cand_score[second] == cand_score[first[two]]]
    return cells, score, tied


def barycentric(mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
                points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P1 values (N, dim+1) and physical gradients (N, dim+1, dim) of the vertex basis of each
    point's (affine simplex) cell, in the order of the cell's geometry nodes."""
    vals, J = _p1_values(mesh, cells, points)
    ginv = np.linalg.inv(J)  # rows: gradients of lambda_1..dim
    grads = np.concatenate([-ginv.sum(axis=1, keepdims=True), ginv], axis=1)
    return vals, grads


def _p1_values(mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
               points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P1 values (N, dim+1) of :func:`barycentric` and the cells' Jacobians (N, dim, dim)."""
    dim = mesh.topology.dim
    x = mesh.geometry.x[:, :dim]
    cx = x[mesh.geometry.dofmaps[0][cells]]  # (N, dim+1, dim)
    J = np.transpose(cx[:, 1:] - cx[:, :1], (0, 2, 1))  # columns x_k - x_0
    lam = np.linalg.solve(J, (points - cx[:, 0])[..., None])[..., 0]  # (N, dim)
    return np.column_stack([1.0 - lam.sum(axis=1), lam]), J


def p1_gradients(mesh: dolfinx.mesh.Mesh, cells: np.ndarray) -> np.ndarray:
    """Physical gradients (N, dim+1, dim) [1/m] of the vertex basis of each (affine simplex)
    cell: those of :func:`barycentric` bit for bit, without its point values."""
    dim = mesh.topology.dim
    cx = mesh.geometry.x[:, :dim][mesh.geometry.dofmaps[0][cells]]  # (N, dim+1, dim)
    ginv = np.linalg.inv(np.transpose(cx[:, 1:] - cx[:, :1], (0, 2, 1)))
    return np.concatenate([-ginv.sum(axis=1, keepdims=True), ginv], axis=1)


def interpolate_p1(space: dolfinx.fem.FunctionSpace, mesh: dolfinx.mesh.Mesh, cells: np.ndarray,
                   points: np.ndarray, nodal: np.ndarray) -> np.ndarray:
    """Value (N,) of the scalar P1 field with dof values ``nodal`` at points (N, dim) in cells;
    0 where cells == −1 (outside the mesh)."""
    out = np.zeros(len(points))
    inside = cells >= 0
    if not inside.any():
        return out
    vals, _ = _p1_values(mesh, cells[inside], points[inside])  # (no gradients needed)
    dofs = space.dofmap.list[cells[inside]]
    out[inside] = (vals * nodal[dofs]).sum(axis=1)
    return out
