"""Cell-list neighbour search of automata: all pairs within a cutoff (:func:`neighbour_pairs`),
the same with periodic images (:func:`periodic_pairs`), and the grid and kernel that
:mod:`mca_fem.mca.topology` also uses for the contact search; the input checks they share.

Points are ``(N, dim)`` float64 arrays in metres, ``dim`` in {2, 3}. The cell-list kernels treat
2D as 3D with one cell layer (z = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["neighbour_pairs", "periodic_pairs", "as_points", "check_positive", "pad3",
           "check_slots", "cell_grid", "search_pairs"]

_MAX_CELLS_PER_POINT = 8  # dense cell grids up to this many cells per point, sparse beyond


# --------------------------------------------------------------------------- input checks


def as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape (N, 2) or (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise ValueError(f"{name} must be finite; row {bad} is {p[bad]}")
    return p


def check_positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def pad3(p: np.ndarray) -> np.ndarray:
    """(N, 2|3) -> a new writable contiguous (N, 3) array with z = 0 in 2D (one Numba
    specialisation whatever the caller passes, e.g. the read-only points of a Packing)."""
    out = np.zeros((p.shape[0], 3))
    out[:, : p.shape[1]] = p
    return out


def check_slots(nbr: np.ndarray, mirror: np.ndarray, count: np.ndarray, capacity: int) -> int:
    if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    n = count.shape[0]
    for name, a, dt in (
        ("nbr", nbr, np.int32),
        ("mirror", mirror, np.int32),
        ("count", count, np.int32),
    ):
        if a.dtype != dt or a.ndim != 1:
            raise ValueError(
                f"{name} must be a 1-D {np.dtype(dt).name} array, got {a.dtype} {a.shape}"
            )
    if nbr.shape[0] != n * capacity or mirror.shape[0] != n * capacity:
        raise ValueError(
            f"nbr and mirror must have shape (n*capacity,) = ({n * capacity},), "
            f"got {nbr.shape} and {mirror.shape}"
        )
    return n


# --------------------------------------------------------------------------- cell list


def cell_grid(p3: np.ndarray, cell: float, dim: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """Origin (3,), cells per axis (3,) int64, cell size and storage mode of a cell grid.

    The cell size is ``cell`` (enlarged only if the cell keys would overflow int64). The grid is
    *dense* (a start offset per cell, O(1) look-up) when it has at most ``_MAX_CELLS_PER_POINT * N``
    cells, otherwise *sparse* (sorted keys of the occupied cells, binary-search look-up): memory is
    O(N) and the cost O(N log N) even when a fragment flies far from the body.
    """
    lo = p3.min(axis=0)
    with np.errstate(over="ignore"):
        ext = p3.max(axis=0) - lo
    if not np.all(np.isfinite(ext)):
        raise ValueError(f"points must span a finite box, got extents {ext} [m]")
    while True:
        # counted in floats: far-flung (finite) points would overflow an int64 cast, whose
        # negative counts once let the binning kernel write outside its arrays (a segfault)
        nf = np.floor(ext / cell) + 1.0
        if dim == 2:
            nf[2] = 1.0
        total = float(np.prod(nf))
        if total < 2.0**62:
            ncell = nf.astype(np.int64)
            return lo, ncell, cell, total <= _MAX_CELLS_PER_POINT * p3.shape[0] + 27
        cell *= 2.0


@njit(cache=True)
def _bin_points(p3, lo, ncell, cell, dense):
    """Sort points into cells.

    Returns (order (N,), keys (K,), start (K+1,), cid (N,)): the points of the k-th cell are
    ``order[start[k]:start[k+1]]`` in increasing index order. Dense: k is the cell key itself
    (K = number of cells); sparse: ``keys`` lists the occupied cell keys in increasing order.
    """
    n = p3.shape[0]
    cid = np.empty(n, np.int64)
    for i in range(n):
        cx = min(int((p3[i, 0] - lo[0]) / cell), ncell[0] - 1)
        cy = min(int((p3[i, 1] - lo[1]) / cell), ncell[1] - 1)
        cz = min(int((p3[i, 2] - lo[2]) / cell), ncell[2] - 1)
        cid[i] = (cz * ncell[1] + cy) * ncell[0] + cx
    if dense:
        nc = ncell[0] * ncell[1] * ncell[2]
        start = np.zeros(nc + 1, np.int64)
        for i in range(n):
            start[cid[i] + 1] += 1
        for c in range(nc):
            start[c + 1] += start[c]
        fill = start[:-1].copy()
        order = np.empty(n, np.int64)
        for i in range(n):  # increasing i: stable
            order[fill[cid[i]]] = i
            fill[cid[i]] += 1
        return order, np.empty(0, np.int64), start, cid
    order = np.argsort(cid, kind="mergesort")  # stable
    nk = 0
    keys = np.empty(n, np.int64)
    start = np.empty(n + 1, np.int64)
    for k in range(n):
        key = cid[order[k]]
        if nk == 0 or keys[nk - 1] != key:
            keys[nk] = key
            start[nk] = k
            nk += 1
    start[nk] = n
    return order, keys[:nk], start[: nk + 1], cid


@njit(cache=True)
def _cell_range(key, dense, keys, start):
    """(first, end) positions in ``order`` of the points of cell ``key``."""
    if dense:
        return start[key], start[key + 1]
    k = np.searchsorted(keys, key)
    if k < keys.shape[0] and keys[k] == key:
        return start[k], start[k + 1]
    return 0, 0


@njit(cache=True)
def _cell_of(cid, ncell):
    cx = cid % ncell[0]
    cy = (cid // ncell[0]) % ncell[1]
    cz = cid // (ncell[0] * ncell[1])
    return cx, cy, cz


@njit(cache=True)
def _pairs_kernel(p3, lo, ncell, cell, dense, cutoff, radius, skin, mode, nbr, cap, out):
    """Candidate pairs i < j from the 27 (9 in 2D) neighbouring cells.

    mode 0: keep |x_i - x_j| <= cutoff.
    mode 1: keep |x_i - x_j| - r_i - r_j < skin and j not already a neighbour in row i of ``nbr``.
    Writes at most ``out.shape[0]`` pairs into ``out``; returns the total number found (a second
    call with a larger ``out`` is needed when it exceeds the size). Pairs are grouped by i in
    increasing order, j within a group increasing (each group sorted as it is written: the
    pairs come out sorted lexicographically, as a sort of the whole list would give them).
    """
    order, keys, start, cid = _bin_points(p3, lo, ncell, cell, dense)
    n = p3.shape[0]
    cut2 = cutoff * cutoff
    cnt = 0
    for i in range(n):
        row_start = cnt
        cx, cy, cz = _cell_of(cid[i], ncell)
        for dz in range(-1, 2):
            z = cz + dz
            if z < 0 or z >= ncell[2]:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= ncell[1]:
                    continue
                for dx in range(-1, 2):
                    x = cx + dx
                    if x < 0 or x >= ncell[0]:
                        continue
                    first, end = _cell_range((z * ncell[1] + y) * ncell[0] + x, dense, keys, start)
                    for k in range(first, end):
                        j = order[k]
                        if j <= i:
                            continue
                        d0 = p3[j, 0] - p3[i, 0]
                        d1 = p3[j, 1] - p3[i, 1]
                        d2 = p3[j, 2] - p3[i, 2]
                        r2 = d0 * d0 + d1 * d1 + d2 * d2
                        if mode == 0:
                            if r2 > cut2:
                                continue
                        else:
                            if math.sqrt(r2) - radius[i] - radius[j] >= skin:
                                continue
                            known = False
                            for s in range(i * cap, (i + 1) * cap):
                                if nbr[s] == j:
                                    known = True
                                    break
                            if known:
                                continue
                        if cnt < out.shape[0]:
                            out[cnt, 0] = i
                            out[cnt, 1] = j
                        cnt += 1
        _sort_group(out, row_start, min(cnt, out.shape[0]))
    return cnt


@njit(cache=True)
def _sort_group(out, first, end):
    """Sort the pairs ``out[first:end]`` (one i, a handful of j) by j, in place (insertion
    sort: the groups hold at most a few dozen pairs)."""
    for a in range(first + 1, end):
        j = out[a, 1]
        b = a - 1
        while b >= first and out[b, 1] > j:
            out[b + 1, 1] = out[b, 1]
            b -= 1
        out[b + 1, 1] = j


def search_pairs(p3, grid, cutoff, radius, skin, mode, nbr, cap, guess):
    lo, ncell, cell, dense = grid
    out = np.empty((max(guess, 16), 2), np.int64)
    cnt = _pairs_kernel(p3, lo, ncell, cell, dense, cutoff, radius, skin, mode, nbr, cap, out)
    if cnt > out.shape[0]:
        out = np.empty((cnt, 2), np.int64)
        _pairs_kernel(p3, lo, ncell, cell, dense, cutoff, radius, skin, mode, nbr, cap, out)
    return out[:cnt]  # sorted by (i, j): the kernel writes the rows of i in order, j sorted


def neighbour_pairs(points: np.ndarray, cutoff: float) -> np.ndarray:
    """All pairs of points closer than a cutoff, by a cell list (O(N)).

    Parameters
    ----------
    points : (N, dim) float64 array [m], dim in {2, 3}
        Automaton centres.
    cutoff : float [m], > 0
        Pairs with centre distance ``<= cutoff`` are returned. For bonding a packing of radius r
        use ``2 r (1 + 1e-3)`` (nearest neighbours only; the next shell lies at >= 2.83 r).

    Returns
    -------
    pairs : (P, 2) int64 array
        Pairs ``(i, j)`` with ``i < j``, sorted lexicographically (deterministic).
    """
    p = as_points(points)
    cutoff = check_positive("cutoff", cutoff)
    if p.shape[0] < 2:
        return np.empty((0, 2), np.int64)
    kept = _kept_pairs(p, cutoff)
    if kept is not None:
        return kept
    p3 = pad3(p)
    grid = cell_grid(p3, cutoff, p.shape[1])
    dummy = np.empty(1, np.int32)
    zero = np.zeros(1)
    pairs = search_pairs(p3, grid, cutoff, zero, 0.0, 0, dummy, 1, 8 * p.shape[0])
    _LAST[:] = [p, p.copy(), cutoff, pairs]
    return pairs.copy()


#: the last search of :func:`neighbour_pairs`: [points (the caller's array), a copy of
#: them, cutoff [m], pairs]. A model's set-up searches the same points up to three times (the
#: surface flags, the overlap check at 2r, the bonds; a growth event on every rebuild)
_LAST: list = []


def forget_kept_search() -> None:
    """Drop the kept last search of :func:`neighbour_pairs` (the caller's points, their copy and
    the pairs: ~150 B per automaton in 3D), so it does not outlive a model's set-up."""
    _LAST.clear()


def _kept_pairs(p: np.ndarray, cutoff: float) -> np.ndarray | None:
    """The pairs of ``p`` within ``cutoff`` from the last search when it was of the same
    array, unchanged, at a cutoff at least as large: its pairs kept by the kernel's own test
    (the squared distance of the padded points, summed in the same order, against
    ``cutoff²``), in the same sorted order, so the same answer as a new search. None: search."""
    if not _LAST or _LAST[0] is not p or _LAST[2] < cutoff or not np.array_equal(p, _LAST[1]):
        return None
    pairs = _LAST[3]
    if _LAST[2] == cutoff:
        return pairs.copy()
    p3 = pad3(p)
    d = p3[pairs[:, 1]] - p3[pairs[:, 0]]
    r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    return pairs[~(r2 > cutoff * cutoff)]


def periodic_pairs(
    points: np.ndarray, cutoff: float, period: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs closer than a cutoff in a body periodic along some axes (minimum image).

    Parameters
    ----------
    points : (N, dim) float64 [m]
        Centres of one period cell, inside ``[x_min, x_min + period)`` along periodic axes.
    cutoff : float [m], > 0
    period : (dim,) float64 [m]
        Period per axis, ``0`` (or ``inf``) = not periodic; periods must exceed ``2 * cutoff``.

    Returns
    -------
    pairs : (P, 2) int64
        ``i < j`` sorted lexicographically; each bond once.
    bond_vectors : (P, dim) float64 [m]
        ``x_j − x_i`` of the nearest image (for ``linear_stiffness(..., bond_vectors=...)``).
    """
    p = as_points(points)
    cutoff = check_positive("cutoff", cutoff)
    per = np.asarray(period, dtype=np.float64).reshape(-1)
    if per.shape != (p.shape[1],):
        raise ValueError(f"period must have {p.shape[1]} components, got {per.shape}")
    periodic = np.isfinite(per) & (per > 0)
    if np.any(per[periodic] <= 2.0 * cutoff):
        raise ValueError(f"periods must exceed 2 * cutoff = {2 * cutoff:g} m, got {per}")
    steps = [np.array([-1.0, 0.0, 1.0]) if periodic[k] else np.zeros(1) for k in range(p.shape[1])]
    shifts = np.stack(np.meshgrid(*steps, indexing="ij"), -1).reshape(-1, p.shape[1])
    shifts = shifts[np.argsort(np.abs(shifts).sum(axis=1), kind="stable")] * np.where(
        periodic, per, 0
    )
    n = p.shape[0]
    tiled = (p[None, :, :] + shifts[:, None, :]).reshape(-1, p.shape[1])
    cand = neighbour_pairs(tiled, cutoff)
    cand = cand[cand[:, 0] < n]  # first automaton in the central image (shift 0 comes first)
    i, jt = cand[:, 0], cand[:, 1]
    j = jt % n
    vec = tiled[jt] - p[i]
    keep = i < j
    i, j, vec = i[keep], j[keep], vec[keep]
    order = np.lexsort((j, i))
    return np.stack([i[order], j[order]], axis=1), vec[order]
