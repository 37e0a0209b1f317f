"""Geometric partition of automata over MPI ranks: recursive coordinate bisection (RCB).

The parts are axis-aligned boxes that tile space (outer faces at +-inf). At the start every part
holds ``floor`` or ``ceil`` of ``N / n_parts`` automata: each bisection splits the points sorted
along the longest axis of their bounding box (ties by index) at the count share of each side, and
the cut plane goes through the last point of the lower side. Points are ``(N, dim)`` float64 [m].
"""

from __future__ import annotations

import numpy as np


def rcb(points: np.ndarray, n_parts: int) -> tuple[np.ndarray, np.ndarray]:
    """Partition points into ``n_parts`` boxes balanced by count.

    Args:
        points: (N, dim) float64 [m], N >= n_parts.
        n_parts: number of parts (ranks), >= 1.

    Returns:
        owner: (N,) int32 part of each point.
        boxes: (n_parts, 2, dim) float64, ``boxes[p, 0]`` lower and ``boxes[p, 1]`` upper
            corner of part p (+-inf on the outer faces).
    """
    p = np.asarray(points, dtype=np.float64)
    n, dim = p.shape
    if not (isinstance(n_parts, (int, np.integer)) and n_parts >= 1):
        raise ValueError(f"n_parts must be an integer >= 1, got {n_parts!r}")
    if n < n_parts:
        raise ValueError(f"cannot partition {n} automata over {n_parts} ranks: every rank needs "
                         f"at least one automaton (use at most {n} ranks)")
    owner = np.zeros(n, np.int32)
    boxes = np.empty((n_parts, 2, dim))
    box = np.stack([np.full(dim, -np.inf), np.full(dim, np.inf)])
    _bisect(p, np.arange(n), 0, n_parts, box, owner, boxes)
    return owner, boxes


def _bisect(p, idx, first, parts, box, owner, boxes) -> None:
    if parts == 1:
        owner[idx] = first
        boxes[first] = box
        return
    left = parts // 2
    sub = p[idx]
    axis = int(np.argmax(sub.max(axis=0) - sub.min(axis=0)))
    order = np.lexsort((idx, sub[:, axis]))
    k = (idx.size * left) // parts  # points on the lower side
    cut = float(sub[order[k - 1], axis])
    lo_box, hi_box = box.copy(), box.copy()
    lo_box[1, axis] = cut
    hi_box[0, axis] = cut
    _bisect(p, idx[order[:k]], first, left, lo_box, owner, boxes)
    _bisect(p, idx[order[k:]], first + left, parts - left, hi_box, owner, boxes)


def part_of(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The part (N,) int32 whose box holds each point (lower faces closed, upper open; a point on
    a shared face goes to the upper part)."""
    p = np.asarray(points, dtype=np.float64)
    inside = np.all((p[:, None, :] >= boxes[None, :, 0]) & (p[:, None, :] < boxes[None, :, 1]),
                    axis=2)
    return np.argmax(inside, axis=1).astype(np.int32)


def in_box(points: np.ndarray, box: np.ndarray, margin: float) -> np.ndarray:
    """True (N,) where a point lies in ``box`` (2, dim) grown by ``margin`` [m] on every face."""
    p = np.asarray(points, dtype=np.float64)
    return np.all((p >= box[0] - margin) & (p <= box[1] + margin), axis=1)
