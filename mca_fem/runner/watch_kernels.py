"""Compiled passes of the growth watch (:mod:`mca_fem.runner.growth_watch`) and the coupled
records (:mod:`mca_fem.runner.records`): one pass each over the slot states or a few automata,
instead of the NumPy temporaries of a whole-region expression at every FE step.

Slot arrays are those of :class:`mca_fem.mca.state.MCAState`: ``st`` (N cap,) int8 states,
``nbr`` (N cap,) the neighbour of each slot, row i the slots ``i cap .. (i + 1) cap - 1``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["linked_rows", "update_rows", "crack_candidates", "projectile_spread",
           "layer_broken_bonds"]

@numba.njit(cache=True)
def linked_rows(st: np.ndarray, cap: int, n: int, linked: int) -> np.ndarray:  # pragma: no cover
    """Linked slots of each of the ``n`` rows (n,) int64."""
    out = np.zeros(n, np.int64)
    for i in range(n):
        c = 0
        for j in range(i * cap, (i + 1) * cap):
            c += st[j] == linked
        out[i] = c
    return out


@numba.njit(cache=True, inline="always")
def _slots(st, prev, s0, s1, cap, counts, initial, flags, linked):  # pragma: no cover
    """:func:`update_rows` on the slots s0 .. s1 - 1 (some of which changed)."""
    m = flags.size
    delta = 0
    for s in range(s0, s1):
        if st[s] == prev[s]:
            continue
        i = s // cap
        d = int(st[s] == linked) - int(prev[s] == linked)
        prev[s] = st[s]
        if d != 0:
            counts[i] += d
            delta += d
            if i < m:
                flags[i] = initial[i] > 0 and counts[i] < initial[i]
    return delta


@numba.njit(cache=True)
def update_rows(st: np.ndarray, prev: np.ndarray, cap: int, counts: np.ndarray,
                initial: np.ndarray, flags: np.ndarray, linked: int) -> int:  # pragma: no cover
    """Bring the per-row linked counts ``counts`` (N,) and the damage flags ``flags`` (M,)
    (row i < M: ``initial[i] > 0`` and fewer linked slots than ``initial[i]``) from the slot
    states ``prev`` (N cap,) int8 to ``st`` (the same layout), and ``prev`` to ``st``; only
    the slots that changed are visited (the states compared 8 at a time as 64-bit words).
    Returns the change of the total linked count."""
    size = st.size
    words = size // 8
    a = st[:words * 8].view(np.uint64)
    b = prev[:words * 8].view(np.uint64)
    delta = 0
    for w in range(words):
        if a[w] != b[w]:
            delta += _slots(st, prev, 8 * w, 8 * w + 8, cap, counts, initial, flags, linked)
    if words * 8 < size:
        delta += _slots(st, prev, words * 8, size, cap, counts, initial, flags, linked)
    return delta


@numba.njit(cache=True)
def crack_candidates(flags: np.ndarray, x: np.ndarray, xref: np.ndarray, dist: np.ndarray,
                     known: np.ndarray, limit: float, nbr: np.ndarray,
                     cap: int) -> np.ndarray:  # pragma: no cover
    """Indices of the flagged (damaged) rows i whose distance [m] to the layer's inner edge may
    now be below ``limit`` [m]. ``dist[i]`` (M,) is a lower bound of row i's distance at
    ``xref[i]`` (M, dim) where ``known[i]``; a distance is 1-Lipschitz in the point, so
    ``dist[i] - |x[i] - xref[i]|`` bounds it now. A row not known is bounded by the rows
    k < M named in its slots ``nbr`` (N cap,) that are known (``dist[k] - |x[i] - xref[k]|``,
    the best of them: valid for any k, the neighbours are the near ones); where that bound is
    at least ``limit`` it is kept as the row's (known from now on) and the row is not a
    candidate. The rows left are those whose bound is below ``limit``."""
    m, dim = flags.size, x.shape[1]
    out = np.empty(m, np.int64)
    k = 0
    for i in range(m):
        if not flags[i]:
            continue
        if known[i]:
            s = 0.0
            for c in range(dim):
                e = x[i, c] - xref[i, c]
                s += e * e
            if not dist[i] - math.sqrt(s) < limit:
                continue
        else:
            best = -np.inf
            for slot in range(i * cap, (i + 1) * cap):
                j = nbr[slot]
                if j < 0 or j >= m or not known[j]:
                    continue
                s = 0.0
                for c in range(dim):
                    e = x[i, c] - xref[j, c]
                    s += e * e
                best = max(best, dist[j] - math.sqrt(s))
            if best >= limit:
                dist[i] = best
                for c in range(dim):
                    xref[i, c] = x[i, c]
                known[i] = True
                continue
        out[k] = i
        k += 1
    return out[:k].copy()


@numba.njit(cache=True)
def projectile_spread(xp: np.ndarray, vp: np.ndarray) -> tuple:  # pragma: no cover
    """(centroid (dim,) [m], largest distance of a point from it [m], largest speed [m/s])
    of the points xp (P, dim) with velocities vp (P, dim), P > 0."""
    p, dim = xp.shape
    centre = np.zeros(dim)
    for i in range(p):
        for c in range(dim):
            centre[c] += xp[i, c]
    for c in range(dim):
        centre[c] /= p
    ext2 = 0.0
    v2 = 0.0
    for i in range(p):
        s = 0.0
        w = 0.0
        for c in range(dim):
            e = xp[i, c] - centre[c]
            s += e * e
            w += vp[i, c] * vp[i, c]
        ext2 = max(ext2, s)
        v2 = max(v2, w)
    return centre, math.sqrt(ext2), math.sqrt(v2)


@numba.njit(cache=True)
def layer_broken_bonds(st: np.ndarray, nbr: np.ndarray, cap: int, bi: np.ndarray,
                       bj: np.ndarray, oi: np.ndarray, oj: np.ndarray,
                       linked: int) -> int:  # pragma: no cover
    """Bonds (bi[b], bj[b]) (B,) not linked: no linked slot of row bi with neighbour bj (looked
    at where ``oi[b]``) nor of row bj with neighbour bi (where ``oj[b]``)."""
    count = 0
    for b in range(bi.size):
        i, j = bi[b], bj[b]
        found = False
        if oi[b]:
            for s in range(i * cap, (i + 1) * cap):
                if nbr[s] == j and st[s] == linked:
                    found = True
                    break
        if not found and oj[b]:
            for s in range(j * cap, (j + 1) * cap):
                if nbr[s] == i and st[s] == linked:
                    found = True
                    break
        if not found:
            count += 1
    return count
