"""Pair topology of the automata: per-side slot storage (the cell-list neighbour search is
:mod:`mca_fem.mca.pair_search`, re-exported here).

Slot storage ("CSR with a fixed row capacity")
----------------------------------------------
Row ``i`` (automaton ``i``) owns the slots ``[i*cap, (i+1)*cap)``. A slot holds one *side* of a
pair: ``nbr[s]`` is the other automaton (``-1`` = free slot) and ``mirror[s]`` is the index of the
slot holding the same pair in the other row (``-1`` = free). ``count[i]`` is the number of occupied
slots of row ``i``. Per-slot state (reference distance, side stresses, pair state ...) lives in
arrays of shape ``(n*cap,)`` owned by the solver, indexed by the same slot index.

Layout rules (all deterministic: the same calls give the same slots):

* :func:`build_slots` fills every row compactly, sorted by neighbour index.
* **Slots never move.** :func:`insert_pairs` puts a new pair into the *lowest free* slot of each of
  its two rows and :func:`remove_far_pairs` frees both slots of a pair in place, so per-slot state
  owned by the solver stays valid without any remapping. After removals a row may therefore have
  holes and be unsorted: kernels loop over all ``cap`` slots of a row and skip ``nbr < 0``
  (``count`` is the occupancy, not the loop bound).
* :func:`sort_slots` restores compact sorted rows when wanted and returns the slot permutation
  with which the solver reorders its per-slot arrays; :func:`resize_slots` changes the capacity.

Points are ``(N, dim)`` float64 arrays in metres, ``dim`` in {2, 3}. The cell-list kernels treat
2D as 3D with one cell layer (z = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mca_fem.mca.pair_search import (as_points, cell_grid, check_slots,
                                     neighbour_pairs, pad3, periodic_pairs, search_pairs)

__all__ = [
    "neighbour_pairs",
    "periodic_pairs",
    "build_slots",
    "find_new_contacts",
    "insert_pairs",
    "remove_far_pairs",
    "sort_slots",
    "resize_slots",
]

# --------------------------------------------------------------------------- slots


def build_slots(
    n: int, pairs: np.ndarray, capacity: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-side slot storage of a pair list (vectorised set-up).

    Parameters
    ----------
    n : int, >= 1
        Number of automata (rows).
    pairs : (P, 2) int array
        Pairs ``(i, j)``, ``0 <= i, j < n``, ``i != j``, each pair once.
    capacity : int, >= 1
        Slots per row (e.g. the coordination number plus room for new contacts).

    Returns
    -------
    nbr : (n*capacity,) int32
        Neighbour of each slot, ``-1`` = free. Each row is compact and sorted by neighbour.
    mirror : (n*capacity,) int32
        Slot of the same pair in the neighbour's row, ``-1`` = free.
    count : (n,) int32
        Occupied slots per row.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    pr = _check_pairs(pairs, n)
    _check_unique_pairs(pr)
    rows = np.concatenate([pr[:, 0], pr[:, 1]])
    cols = np.concatenate([pr[:, 1], pr[:, 0]])
    order = np.lexsort((cols, rows))
    count = np.bincount(rows, minlength=n).astype(np.int32)
    if count.size and count.max() > capacity:
        worst = int(np.argmax(count))
        raise ValueError(
            f"automaton {worst} needs {int(count[worst])} slots but capacity is {capacity}; "
            f"raise capacity to >= {int(count.max())}"
        )
    first = np.concatenate([[0], np.cumsum(count)[:-1]])  # first sorted entry of each row
    rank = np.arange(rows.size) - first[rows[order]]
    slot = np.empty(rows.size, np.int64)
    slot[order] = rows[order] * capacity + rank
    nbr = np.full(n * capacity, -1, np.int32)
    mirror = np.full(n * capacity, -1, np.int32)
    nbr[slot] = cols
    p = pr.shape[0]
    mirror[slot[:p]] = slot[p:]
    mirror[slot[p:]] = slot[:p]
    return nbr, mirror, count


def _check_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    pr = np.asarray(pairs)
    if pr.size == 0:
        return np.empty((0, 2), np.int64)
    if pr.ndim != 2 or pr.shape[1] != 2 or not np.issubdtype(pr.dtype, np.integer):
        raise ValueError(
            f"pairs must be an integer array of shape (P, 2), got {pr.dtype} {pr.shape}"
        )
    pr = pr.astype(np.int64)
    if pr.min() < 0 or pr.max() >= n:
        raise ValueError(
            f"pairs must index automata in [0, {n - 1}], got range [{pr.min()}, {pr.max()}]"
        )
    same = np.flatnonzero(pr[:, 0] == pr[:, 1])
    if same.size:
        raise ValueError(f"pair {int(same[0])} joins automaton {int(pr[same[0], 0])} to itself")
    return pr


def _check_unique_pairs(pr: np.ndarray) -> None:
    key = np.sort(pr, axis=1)
    _, idx, cnt = np.unique(key, axis=0, return_index=True, return_counts=True)
    if np.any(cnt > 1):
        k = int(idx[np.argmax(cnt > 1)])
        raise ValueError(f"pair ({int(key[k, 0])}, {int(key[k, 1])}) is listed more than once")


# --------------------------------------------------------------------------- contacts


def _writable(a: np.ndarray) -> np.ndarray:
    """``a`` when it is writable and C-contiguous (read only here), else a copy that is."""
    return a if a.flags.writeable and a.flags.c_contiguous else np.array(a)


def find_new_contacts(
    x: np.ndarray,
    radius: np.ndarray,
    nbr: np.ndarray,
    mirror: np.ndarray,
    count: np.ndarray,
    capacity: int,
    skin: float,
) -> tuple[np.ndarray, bool]:
    """Pairs that come within ``skin`` of contact and have no slot yet (cell list, O(N)).

    Parameters
    ----------
    x : (N, dim) float64 [m]
        Current centres.
    radius : (N,) float64 [m], > 0
        Radii.
    nbr, mirror, count, capacity
        Slot storage (see the module docstring).
    skin : float [m], >= 0
        A pair is returned when its gap ``|x_i - x_j| - r_i - r_j < skin``.

    Returns
    -------
    new_pairs : (Q, 2) int64
        Pairs ``(i, j)``, ``i < j``, sorted lexicographically.
    overflow : bool
        True when inserting all of them would exceed ``capacity`` in some row.
    """
    p = as_points(x, "x")
    r = _writable(np.asarray(radius, dtype=np.float64))  # one Numba specialisation
    if r.shape != (p.shape[0],) or not np.all(np.isfinite(r) & (r > 0)):
        raise ValueError(f"radius must be a finite positive (N,) array with N = {p.shape[0]}")
    skin = float(skin)
    if not (math.isfinite(skin) and skin >= 0):
        raise ValueError(f"skin must be a finite number >= 0 [m], got {skin!r}")
    n = check_slots(nbr, mirror, count, capacity)
    if n != p.shape[0]:
        raise ValueError(f"count has {n} rows but x has {p.shape[0]} automata")
    if n < 2:
        return np.empty((0, 2), np.int64), False
    p3 = p if p.shape[1] == 3 and _writable(p) is p else pad3(p)  # 3D state: no copy of x
    grid = cell_grid(p3, 2.0 * r.max() + skin, p.shape[1])
    new = search_pairs(p3, grid, 0.0, r, skin, 1, nbr, capacity, n)
    add = np.bincount(new.ravel(), minlength=n) if new.size else np.zeros(n, np.int64)
    return new, bool(np.any(count + add > capacity))


@njit(cache=True)
def _insert_kernel(nbr, mirror, count, cap, new_pairs, slots_out):
    overflow = False
    for q in range(new_pairs.shape[0]):
        i = new_pairs[q, 0]
        j = new_pairs[q, 1]
        si = -1
        sj = -1
        for s in range(i * cap, (i + 1) * cap):
            if nbr[s] < 0:
                si = s
                break
        for s in range(j * cap, (j + 1) * cap):
            if nbr[s] < 0:
                sj = s
                break
        if si < 0 or sj < 0:
            overflow = True
            slots_out[q, 0] = -1
            slots_out[q, 1] = -1
            continue
        nbr[si] = j
        nbr[sj] = i
        mirror[si] = sj
        mirror[sj] = si
        count[i] += 1
        count[j] += 1
        slots_out[q, 0] = si
        slots_out[q, 1] = sj
    return overflow


def insert_pairs(
    nbr: np.ndarray,
    mirror: np.ndarray,
    count: np.ndarray,
    capacity: int,
    new_pairs: np.ndarray,
    slots_out: np.ndarray | None = None,
) -> bool:
    """Insert pairs into the lowest free slot of both rows, in place (Numba).

    Parameters
    ----------
    nbr, mirror, count, capacity
        Slot storage, modified in place.
    new_pairs : (Q, 2) int64
        Pairs without a slot (from :func:`find_new_contacts`), inserted in the given order.
    slots_out : (Q, 2) int32 or int64, optional (output)
        Receives the two slots of each inserted pair (row i, row j), ``-1`` for a pair that did not
        fit; the solver initialises their per-slot state ("unlinked, not in contact").

    Returns
    -------
    overflow : bool
        True when a pair did not fit (it is skipped whole; the other pairs are still inserted).
        Grow the storage with :func:`resize_slots` and insert the rest.
    """
    check_slots(nbr, mirror, count, capacity)
    pr = _check_pairs(new_pairs, count.shape[0])
    if slots_out is None:
        slots_out = np.empty((pr.shape[0], 2), np.int32)
    elif slots_out.shape != (pr.shape[0], 2) or slots_out.dtype not in (np.int32, np.int64):
        raise ValueError(
            f"slots_out must be an int32 or int64 array of shape ({pr.shape[0]}, 2), "
            f"got {slots_out.dtype} {slots_out.shape}"
        )
    return bool(_insert_kernel(nbr, mirror, count, capacity, pr, slots_out))


@njit(cache=True)
def _remove_kernel(x3, radius, nbr, mirror, count, cap, keep, threshold):
    removed = 0
    n = count.shape[0]
    for i in range(n):
        for s in range(i * cap, (i + 1) * cap):
            j = nbr[s]
            if j <= i:  # free slot, or handled from the lower row
                continue
            m = mirror[s]
            if keep[s] or keep[m]:
                continue
            d0 = x3[j, 0] - x3[i, 0]
            d1 = x3[j, 1] - x3[i, 1]
            d2 = x3[j, 2] - x3[i, 2]
            gap = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radius[i] - radius[j]
            if gap > threshold:
                nbr[s] = -1
                nbr[m] = -1
                mirror[s] = -1
                mirror[m] = -1
                count[i] -= 1
                count[j] -= 1
                removed += 1
    return removed


def remove_far_pairs(
    x: np.ndarray,
    radius: np.ndarray,
    nbr: np.ndarray,
    mirror: np.ndarray,
    count: np.ndarray,
    capacity: int,
    keep: np.ndarray,
    threshold: float,
) -> int:
    """Free the slots of pairs that are far apart and not kept, in both rows, in place (Numba).

    Parameters
    ----------
    x : (N, dim) float64 [m]
        Current centres.
    radius : (N,) float64 [m]
        Radii.
    nbr, mirror, count, capacity
        Slot storage, modified in place (slots do not move; freed slots get ``nbr = -1``).
    keep : (N*capacity,) bool
        Slots that must stay (linked pairs, pairs in contact). A pair is removed only when
        neither of its two sides is kept.
    threshold : float [m], >= 0
        A pair is removed when its gap ``|x_i - x_j| - r_i - r_j > threshold``.

    Returns
    -------
    removed : int
        Number of pairs freed.
    """
    p = as_points(x, "x")
    n = check_slots(nbr, mirror, count, capacity)
    r = np.array(radius, dtype=np.float64)
    if p.shape[0] != n or r.shape != (n,):
        raise ValueError(f"x and radius must have {n} rows (as count)")
    keep = np.asarray(keep)
    if keep.dtype != np.bool_ or keep.shape != (n * capacity,):
        raise ValueError(f"keep must be a bool array of shape ({n * capacity},)")
    keep = np.require(keep, requirements="CW")
    threshold = float(threshold)
    if not (math.isfinite(threshold) and threshold >= 0):
        raise ValueError(f"threshold must be a finite number >= 0 [m], got {threshold!r}")
    return int(_remove_kernel(pad3(p), r, nbr, mirror, count, capacity, keep, threshold))


# --------------------------------------------------------------------------- re-layout


def sort_slots(
    nbr: np.ndarray, mirror: np.ndarray, count: np.ndarray, capacity: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compact every row and sort it by neighbour (vectorised).

    Returns
    -------
    nbr, mirror : (n*capacity,) int32
        New storage (``count`` is unchanged).
    perm : (n*capacity,) int64
        Old slot of each new slot (``-1`` for free slots): reorder a per-slot array ``a`` of the
        solver by ``a_new = a[perm]`` (free slots then hold garbage, reinitialise them).
    """
    n = check_slots(nbr, mirror, count, capacity)
    row = np.repeat(np.arange(n), capacity)
    key_nbr = np.where(nbr < 0, np.iinfo(np.int64).max, nbr.astype(np.int64))
    order = np.lexsort((key_nbr, row))  # old slots, row by row, occupied first, by neighbour
    rank = np.arange(n * capacity) - row[order] * capacity
    new_of_old = np.empty(n * capacity, np.int64)
    new_of_old[order] = row[order] * capacity + rank
    perm = np.where(nbr[order] >= 0, order, -1)
    nbr_new = nbr[order].astype(np.int32)
    old_m = mirror[order]
    mirror_new = np.where(old_m >= 0, new_of_old[np.maximum(old_m, 0)], -1).astype(np.int32)
    return nbr_new, mirror_new, perm


def resize_slots(
    nbr: np.ndarray, mirror: np.ndarray, count: np.ndarray, capacity: int, new_capacity: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Change the row capacity.

    Growing keeps every side at its position within its row; shrinking (down to the largest
    ``count``) first compacts and sorts the rows as :func:`sort_slots` does.

    Returns
    -------
    nbr, mirror : (n*new_capacity,) int32
        New storage.
    perm : (n*new_capacity,) int64
        Old slot of each new slot, ``-1`` for free ones (``a_new = a[perm]``, as in
        :func:`sort_slots`).
    """
    n = check_slots(nbr, mirror, count, capacity)
    if not (isinstance(new_capacity, (int, np.integer)) and new_capacity >= 1):
        raise ValueError(f"new_capacity must be an integer >= 1, got {new_capacity!r}")
    first = np.arange(n * capacity)
    if new_capacity < capacity:  # compact first so that only free slots are cut
        if count.max() > new_capacity:
            raise ValueError(
                f"new_capacity must be >= the largest row count {int(count.max())}, "
                f"got {new_capacity}"
            )
        nbr, mirror, first = sort_slots(nbr, mirror, count, capacity)
    old = np.arange(n * capacity)
    new_of_old = (old // capacity) * new_capacity + old % capacity
    nbr_new = np.full(n * new_capacity, -1, np.int32)
    mirror_new = np.full(n * new_capacity, -1, np.int32)
    perm = np.full(n * new_capacity, -1, np.int64)
    occ = nbr >= 0
    nbr_new[new_of_old[occ]] = nbr[occ]
    mirror_new[new_of_old[occ]] = new_of_old[mirror[occ]]
    perm[new_of_old[occ]] = first[occ]
    return nbr_new, mirror_new, perm


@njit(parallel=True, cache=True)
def mirror_breaks(st: np.ndarray, mir: np.ndarray, cap: int) -> int:
    """Make the break decisions symmetric: a linked side whose mirror side is marked
    BREAKING (3) is marked too, so that a pair unlinks on both sides the same step even when
    only one side's material has a fracture criterion (a breakable automaton bonded to an
    unbreakable one). Slots st (N*cap,), mirrors mir (N*cap,) [slot index, -1 = none].
    Returns the number of sides marked here. Safe in parallel: a side changes only when its
    mirror was already BREAKING, and a BREAKING side is never changed here."""
    n = st.shape[0] // cap
    added = np.zeros(n, np.int64)
    for i in prange(n):
        for k in range(i * cap, (i + 1) * cap):
            m = mir[k]
            if st[k] == 1 and m >= 0 and st[m] == 3:  # LINKED, mirror BREAKING
                st[k] = 3
                added[i] += 1
    return added.sum()
