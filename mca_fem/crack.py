"""Crack path and crack angle from the broken bonds of the automata, measured from a notch.

A **broken pair** is a bond of the initial packing (``model.bonds``) that is no longer linked;
it sits at the midpoint of its two automata's reference positions ``model.x0``. Everything
here is read from those midpoints, so it is the crack in the undeformed body.

* **Cracks.** Two broken pairs belong to one crack when their midpoints are at most
  ``link_radii`` r apart (default 2.01 r: consecutive cut bonds of a crack in a hexagonal
  lattice are r apart, in a square lattice up to 2r). The cracks are the connected components
  of that graph (``scipy.sparse.csgraph``). The **main crack** is the one with most pairs; the
  **notch crack** is the largest crack with a pair within ``start_radii`` r of the notch tip.
* **Start** (where a crack initiated). With break times (``t_break``, e.g. from
  :class:`BreakTimes`): the crack's earliest broken pair; of several broken in the same
  record, the widest open one (below), or without openings the nearest to the tip. Without
  times, read from the final state only: a crack that reaches the tip zone started at the tip,
  and any other crack at its widest opening (the pair whose current separation exceeds its
  reference distance most: the mouth of an edge crack, the middle of an interior one). A crack
  is **from the notch** when its start lies within ``start_radii`` r of the tip.
* **Path.** The crack's ordered polyline: from its root (the pair nearest the tip for a crack
  from the notch, else its start) along the shortest chain of linked midpoints to the pair
  farthest along the crack (Dijkstra over the graph above). ``length_m`` is the length of the
  polyline from the origin (below) through the path (the lattice zigzag adds up to about 5 %
  on a straight crack across the rows); ``reach_m`` is the largest straight distance of a path
  point from the origin.
* **Angle** [deg]. The origin is the notch tip for a crack from the notch, else the crack's
  start. The crack direction d is the straight line that fits the path points within
  ``fit_radii`` r of the origin best (total least squares: the principal axis of their
  covariance, so an offset of the crack from the tip, e.g. half a row, does not tilt it),
  pointing from the origin towards the points' centroid. The angle is from the notch direction
  t to d: in 2D signed, positive counter-clockwise (about +z), in (-180, 180]; in 3D unsigned,
  in [0, 180]. So a crack running straight on along the notch line has 0 degrees, one turning
  left of it (seen from the notch) a positive angle.

Arrays: positions (N, dim) [m], bonds (P, 2) int (i < j), per-bond flags and times (P,).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.mca.model import MCAModel
    from mca_fem.mca.solver import MCASolver
    from mca_fem.mca.state import MCAState

__all__ = ["bond_linked", "BreakTimes", "crack_reach", "crack_report", "crack_summary"]

START_RADII = 4.0  # a crack is from the notch if it starts within this many radii of the tip
FIT_RADII = 30.0  # path points within this many radii of the origin fix the crack angle
LINK_RADII = 2.01  # broken pairs this close (in radii) belong to one crack


def bond_linked(model: MCAModel, state: MCAState) -> np.ndarray:
    """Whether each initial bond ``model.bonds`` (P, 2) is still linked in ``state``: (P,)
    bool (a pair relinked by healing counts as linked)."""
    from mca_fem.mca import params as P

    n = model.n
    rows = np.repeat(np.arange(n, dtype=np.int64), model.capacity)
    keep = state.st == P.LINKED
    i, j = rows[keep], state.nbr[keep].astype(np.int64)
    linked = np.minimum(i, j) * n + np.maximum(i, j)
    b = np.sort(np.asarray(model.bonds, np.int64), axis=1)
    return np.isin(b[:, 0] * n + b[:, 1], linked)


class BreakTimes:
    """The time [s] at which each initial bond was first seen unlinked, NaN while linked.

    Call :meth:`update` at every record (e.g. from ``MCASolver.run(on_check=...)``): a bond
    is timed at the first record that finds it broken, so the times are as fine as the records.

    Attributes:
        t_break: (P,) [s], aligned with ``model.bonds``.
    """

    def __init__(self, solver) -> None:
        self.t_break = np.full(solver.model.bonds.shape[0], np.nan)

    def update(self, solver: MCASolver) -> None:
        """Time the bonds that broke since the last call at ``solver.state.t``."""
        new = ~bond_linked(solver.model, solver.state) & np.isnan(self.t_break)
        self.t_break[new] = solver.state.t


def crack_reach(model: MCAModel, state: MCAState, tip: Sequence[float],
                n_body: int | None = None) -> float:
    """The largest distance [m] from ``tip`` (dim,) of a broken initial pair's midpoint (in
    the reference positions), among the pairs of the first ``n_body`` automata (default all:
    projectiles come last); 0.0 without a broken pair. How far a crack from a notch has run,
    at any time (e.g. at every record: :func:`mca_fem.run`'s ``on_record``)."""
    n = model.n if n_body is None else int(n_body)
    b = np.asarray(model.bonds)
    keep = ~bond_linked(model, state) & (b[:, 0] < n) & (b[:, 1] < n)
    if not keep.any():
        return 0.0
    x0 = np.asarray(model.x0)
    mid = 0.5 * (x0[b[keep, 0]] + x0[b[keep, 1]])
    return float(np.linalg.norm(mid - np.asarray(tip, float), axis=1).max())


def _graph(mid: np.ndarray, reach: float):
    """Symmetric sparse graph (B, B) of the midpoints within ``reach`` [m], weights = distance."""
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    b = mid.shape[0]
    ij = cKDTree(mid).query_pairs(reach, output_type="ndarray").reshape(-1, 2)
    w = np.linalg.norm(mid[ij[:, 0]] - mid[ij[:, 1]], axis=1) + 1e-12 * reach  # no 0 weights
    g = coo_matrix((np.r_[w, w], (np.r_[ij[:, 0], ij[:, 1]], np.r_[ij[:, 1], ij[:, 0]])),
                   shape=(b, b))
    return g.tocsr()


def _path(g, root: int) -> np.ndarray:
    """Node indices of the shortest chain from ``root`` to the node farthest along it."""
    from scipy.sparse.csgraph import dijkstra

    dist, pred = dijkstra(g, indices=root, return_predecessors=True)
    dist[~np.isfinite(dist)] = -1.0
    node = int(np.argmax(dist))
    chain = [node]
    for _ in range(g.shape[0]):  # bounded by the crack's size; ends at the root
        if node == root:
            break
        node = int(pred[node])
        chain.append(node)
    return np.array(chain[::-1], dtype=np.int64)


def _angle(points: np.ndarray, origin: np.ndarray, t: np.ndarray, fit: float):
    """(angle [deg] or None, points used): the line fitted to the ``points`` (K, dim) within
    ``fit`` [m] of ``origin``, against the unit notch direction ``t`` (module docstring)."""
    rel = points - origin
    dist = np.linalg.norm(rel, axis=1)
    rel = rel[(dist > 0) & (dist <= fit)]
    if rel.shape[0] < 2:
        return None, int(rel.shape[0])
    centred = rel - rel.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    d = vecs[:, -1]
    if d @ rel.sum(axis=0) < 0:
        d = -d
    if d.size == 2:
        ang = math.degrees(math.atan2(t[0] * d[1] - t[1] * d[0], float(t @ d)))
    else:
        ang = math.degrees(math.acos(float(np.clip(t @ d, -1.0, 1.0))))
    return ang, int(rel.shape[0])


def _earliest(first: np.ndarray, d_tip: np.ndarray, opening: np.ndarray | None) -> int:
    """Of pairs timed alike (one record), the widest open one, else the nearest to the tip."""
    if opening is None:
        return int(first[np.argmin(d_tip[first])])
    return int(first[np.argmax(opening[first])])


def _crack(c: int, labels, mid, d_tip, g, tip, t, r, t_break, opening, start_radii, fit_radii):
    """The report of crack ``c`` (see the module docstring)."""
    members = np.flatnonzero(labels == c)
    nearest = int(members[np.argmin(d_tip[members])])
    touches = d_tip[nearest] <= start_radii * r
    if t_break is not None:
        tm = np.where(np.isnan(t_break[members]), np.inf, t_break[members])
        start = _earliest(members[tm == tm.min()], d_tip, opening)
    elif touches or opening is None:
        start = nearest
    else:
        start = int(members[np.argmax(opening[members])])
    from_notch = bool(d_tip[start] <= start_radii * r)
    root = nearest if from_notch else start
    origin = tip if from_notch else mid[root]
    path = mid[_path(g, root)]
    angle, used = _angle(path, origin, t, fit_radii * r)
    t_start = None if t_break is None or not np.isfinite(t_break[start]) else float(
        t_break[start])
    return {"pairs": int(members.size), "from_notch": from_notch,
            "start_m": mid[start].tolist(), "start_distance_from_tip_m": float(d_tip[start]),
            "t_start_s": t_start, "path_m": path.tolist(),
            "length_m": float(np.linalg.norm(np.diff(np.vstack([origin, path]), axis=0),
                                             axis=1).sum()),
            "reach_m": float(np.linalg.norm(path - origin, axis=1).max()),
            "angle_deg": angle, "angle_fit_points": used}


def crack_report(x0: np.ndarray, bonds: np.ndarray, broken: np.ndarray, radius: float,
                 tip: Sequence[float], direction: Sequence[float], *,
                 t_break: np.ndarray | None = None, opening: np.ndarray | None = None,
                 start_radii: float = START_RADII, fit_radii: float = FIT_RADII,
                 link_radii: float = LINK_RADII) -> dict:
    """The cracks of a set of broken bonds, measured from a notch (module docstring).

    Args:
        x0: (N, dim) reference positions of the automata [m].
        bonds: (P, 2) int, the initial bonds.
        broken: (P,) bool, the bonds no longer linked.
        radius: automaton radius r [m].
        tip: (dim,) notch tip [m]; direction: (dim,) notch direction into the body [-].
        t_break: (P,) break time of each bond [s] (NaN: not timed), or None (untimed: the
            starts are read from the final state).
        opening: (P,) current separation minus reference distance of each bond [m], or None;
            places the start of an untimed crack away from the notch.
        start_radii, fit_radii, link_radii: the distances of the module docstring [radii].

    Returns:
        JSON-ready dict: ``broken_pairs``, ``cracks`` (count) and ``crack_sizes`` (pairs of
        the 10 largest), ``timed``, ``first_break_m`` / ``first_break_s`` (the earliest broken
        pair, timed only), ``initiation`` ("notch", "elsewhere" or "none": where the main crack
        started), ``main`` and ``notch_crack`` (None if no crack reaches the tip zone), each
        with ``pairs``, ``from_notch``, ``start_m``, ``start_distance_from_tip_m``,
        ``t_start_s``, ``path_m`` (K, dim), ``length_m``, ``reach_m``, ``angle_deg`` (None
        with fewer than two path points in the fit range) and ``angle_fit_points``.
    """
    x0, bonds = np.asarray(x0, float), np.asarray(bonds, np.int64)
    broken = np.asarray(broken, bool)
    tip = np.asarray(tip, float)
    t = np.asarray(direction, float)
    t = t / np.linalg.norm(t)
    sel = np.flatnonzero(broken)
    out = {"broken_pairs": int(sel.size), "cracks": 0, "crack_sizes": [],
           "timed": t_break is not None, "first_break_m": None, "first_break_s": None,
           "initiation": "none", "main": None, "notch_crack": None}
    if sel.size == 0:
        return out
    mid = 0.5 * (x0[bonds[sel, 0]] + x0[bonds[sel, 1]])
    d_tip = np.linalg.norm(mid - tip, axis=1)
    tb = None if t_break is None else np.asarray(t_break, float)[sel]
    op = None if opening is None else np.asarray(opening, float)[sel]
    g = _graph(mid, link_radii * radius)
    from scipy.sparse.csgraph import connected_components

    n_c, labels = connected_components(g, directed=False)
    sizes = np.bincount(labels)
    args = (labels, mid, d_tip, g, tip, t, radius, tb, op, start_radii, fit_radii)
    main = int(np.argmax(sizes))
    out.update(cracks=int(n_c), crack_sizes=np.sort(sizes)[::-1][:10].tolist(),
               main=_crack(main, *args))
    out["initiation"] = "notch" if out["main"]["from_notch"] else "elsewhere"
    near = np.unique(labels[d_tip <= start_radii * radius])
    if near.size:
        c = int(near[np.argmax(sizes[near])])
        out["notch_crack"] = out["main"] if c == main else _crack(c, *args)
    if tb is not None and np.isfinite(tb).any():
        k = _earliest(np.flatnonzero(tb == np.nanmin(tb)), d_tip, op)
        out["first_break_m"], out["first_break_s"] = mid[k].tolist(), float(tb[k])
    return out


def crack_summary(scene: object, solver: MCASolver, n_body: int | None = None, *,
                  t_break: np.ndarray | None = None, **distances: float) -> dict | None:
    """The ``crack`` entry of summary.json: :func:`crack_report` of the solver's body
    automata, measured from ``scene.notch``; None when the scene names no notch.

    Args:
        scene: the :class:`~mca_fem.scene.Scene` (only ``scene.notch`` is read).
        solver: the MCA solver in its final state (``model``, ``state``).
        n_body: the body automata are the first ``n_body`` (projectiles follow); None = all.
        t_break: (P,) break times of ``solver.model.bonds`` [s] (:class:`BreakTimes`), or None.
        distances: ``start_radii``, ``fit_radii``, ``link_radii`` of :func:`crack_report`.

    Returns:
        The report, with ``notch`` (name), ``tip_m``, ``direction`` (unit) and ``radius_m``.
    """
    notch = getattr(scene, "notch", None)
    if notch is None:
        return None
    model, state = solver.model, solver.state
    n_body = model.n if n_body is None else int(n_body)
    b = np.asarray(model.bonds, np.int64)
    body = b.max(axis=1) < n_body
    broken = ~bond_linked(model, state) & body
    x = state.x
    opening = (np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1)
               - np.linalg.norm(model.x0[b[:, 0]] - model.x0[b[:, 1]], axis=1))
    radius = float(model.packing.radius)
    report = crack_report(model.x0, b, broken, radius, notch.tip, notch.direction,
                          t_break=t_break, opening=opening, **distances)
    return {"notch": notch.name, "tip_m": list(notch.tip), "direction": notch.unit.tolist(),
            "radius_m": radius, **report}
