"""Pair search and slot storage against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist, squareform

from mca_fem.mca import packing as pk
from mca_fem.mca import pair_search as ps
from mca_fem.mca import topology as tp

R = 1.0e-3  # [m]


def _brute_pairs(x: np.ndarray, cutoff: float) -> np.ndarray:
    d = squareform(pdist(x))
    i, j = np.nonzero(np.triu(d <= cutoff, k=1))
    return np.stack([i, j], axis=1)


def _gap_pairs(x: np.ndarray, r: np.ndarray, skin: float) -> set[tuple[int, int]]:
    gap = squareform(pdist(x)) - r[:, None] - r[None, :]
    i, j = np.nonzero(np.triu(gap < skin, k=1))
    return set(zip(i.tolist(), j.tolist()))


def _assert_consistent(nbr, mirror, count, cap):
    """Invariants of the slot storage: mirrors are involutive and point to the other row."""
    occ = np.flatnonzero(nbr >= 0)
    row = occ // cap
    assert np.array_equal(nbr[mirror[occ]], row)
    assert np.array_equal(mirror[mirror[occ]], occ)
    assert np.all(mirror[nbr < 0] == -1)
    assert np.array_equal(np.bincount(row, minlength=count.size), count)


def _slot_pairs(nbr, cap) -> set[tuple[int, int]]:
    occ = np.flatnonzero(nbr >= 0)
    row = occ // cap
    return {(int(a), int(b)) for a, b in zip(row, nbr[occ]) if a < b}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("far", [0.0, 1e3])
def test_neighbour_pairs_equal_brute_force(dim, far):
    """Cell-list pairs equal the brute-force O(N^2) pair set (exact), sorted lexicographically:
    for a compact cloud (dense cell grid) and for two clusters 1e3 cutoffs apart (sparse grid)."""
    rng = np.random.default_rng(dim)
    x = rng.uniform(0, 20 * R, (600, dim))
    cutoff = 2.5 * R
    x[:100] += far * cutoff
    assert ps.cell_grid(ps.pad3(x), cutoff, dim)[3] == (far == 0.0)  # dense or sparse grid
    got = tp.neighbour_pairs(x, cutoff)
    ref = _brute_pairs(x, cutoff)
    assert np.array_equal(got, ref[np.lexsort((ref[:, 1], ref[:, 0]))])
    assert np.array_equal(got, tp.neighbour_pairs(x, cutoff))  # deterministic


def test_periodic_pairs_give_full_coordination():
    """A periodic FCC cell (4^3 conventional cells) and hex cell (12x12): every automaton has N_c
    bonds (exact), bond vectors have length 2r (1e-12) and the bonds are each listed once."""
    a = 2 * np.sqrt(2) * R
    for kind, period in [
        ("fcc", np.full(3, 4 * a)),
        ("hex", np.array([24 * R, 12 * np.sqrt(3) * R])),
    ]:
        dim = period.size
        p = pk.fill_region(
            kind, R, pk.box(np.zeros(dim), period * (1 - 1e-9)), np.zeros(dim), period * (1 - 1e-9)
        )
        pairs, vec = tp.periodic_pairs(p.points, 2 * R * 1.001, period)
        assert np.all(np.bincount(pairs.ravel(), minlength=p.n) == p.n_c)
        assert np.allclose(np.linalg.norm(vec, axis=1), 2 * R, rtol=1e-12)
        assert np.unique(pairs, axis=0).shape[0] == pairs.shape[0]


def test_build_slots_layout_and_overflow():
    """Slots of an FCC ball: each row holds its lattice neighbours sorted (exact), count = bond
    degree, mirrors consistent; a capacity below the degree raises naming the automaton."""
    p = pk.fill_region("fcc", R, pk.ball([0.0] * 3, 6 * R), [-6 * R] * 3, [6 * R] * 3)
    pairs = p.bonds()
    cap = 14
    nbr, mirror, count = tp.build_slots(p.n, pairs, cap)
    _assert_consistent(nbr, mirror, count, cap)
    deg = np.bincount(pairs.ravel(), minlength=p.n)
    assert np.array_equal(count, deg)
    for i in range(p.n):
        row = nbr[i * cap : (i + 1) * cap]
        assert np.all(row[: count[i]] >= 0) and np.all(row[count[i] :] == -1)
        assert np.all(np.diff(row[: count[i]]) > 0)
    assert _slot_pairs(nbr, cap) == set(map(tuple, pairs.tolist()))
    worst = int(np.argmax(deg))
    with pytest.raises(ValueError, match=f"automaton {worst} needs 12 slots but capacity is 11"):
        tp.build_slots(p.n, pairs, 11)
    with pytest.raises(ValueError, match="listed more than once"):
        tp.build_slots(p.n, np.vstack([pairs, pairs[:1, ::-1]]), cap)


def test_contact_search_insert_and_remove_against_brute_force():
    """New contacts equal the brute-force set {gap < skin} minus the pairs already stored (exact);
    after insertion the storage holds exactly {gap < skin} ∪ old pairs and a second search finds
    nothing; removal frees exactly the unkept pairs whose gap exceeds the threshold."""
    rng = np.random.default_rng(7)
    n, dim, cap = 400, 3, 24
    x = rng.uniform(0, 30 * R, (n, dim))
    r = rng.uniform(0.8 * R, 1.2 * R, n)
    old = tp.neighbour_pairs(x, 2.0 * R)  # some pairs already have slots
    nbr, mirror, count = tp.build_slots(n, old, cap)
    skin = 0.3 * R
    new, overflow = tp.find_new_contacts(x, r, nbr, mirror, count, cap, skin)
    want = _gap_pairs(x, r, skin) - set(map(tuple, old.tolist()))
    assert set(map(tuple, new.tolist())) == want and not overflow
    assert np.array_equal(new, new[np.lexsort((new[:, 1], new[:, 0]))])
    slots = np.empty((new.shape[0], 2), np.int32)
    assert not tp.insert_pairs(nbr, mirror, count, cap, new, slots)
    _assert_consistent(nbr, mirror, count, cap)
    assert np.array_equal(nbr[slots[:, 0]], new[:, 1]) and np.array_equal(
        nbr[slots[:, 1]], new[:, 0]
    )
    assert _slot_pairs(nbr, cap) == want | set(map(tuple, old.tolist()))
    again, _ = tp.find_new_contacts(x, r, nbr, mirror, count, cap, skin)
    assert again.shape == (0, 2)
    # remove: keep the original pairs, free the others farther than the threshold
    keep = np.zeros(n * cap, bool)
    occ = np.flatnonzero(nbr >= 0)
    keep[occ] = [
        (min(a, b), max(a, b)) in set(map(tuple, old.tolist()))
        for a, b in zip(occ // cap, nbr[occ])
    ]
    thr = 0.1 * R
    gap = lambda a, b: np.linalg.norm(x[a] - x[b]) - r[a] - r[b]  # noqa: E731
    expect = {
        pq for pq in _slot_pairs(nbr, cap) if pq in set(map(tuple, old.tolist())) or gap(*pq) <= thr
    }
    before = len(_slot_pairs(nbr, cap))
    removed = tp.remove_far_pairs(x, r, nbr, mirror, count, cap, keep, thr)
    _assert_consistent(nbr, mirror, count, cap)
    assert _slot_pairs(nbr, cap) == expect and removed == before - len(expect)


def test_insert_overflow_skips_whole_pairs_and_resize_keeps_slot_data():
    """Insertion into full rows reports overflow and leaves no half pair (storage consistent);
    after resize_slots the per-slot data permuted by the returned map stays attached to the same
    (row, neighbour) (exact), and the remaining pairs then fit. sort_slots compacts and sorts rows
    with the same guarantee."""
    x = np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 1.5], [-1.5, 0.0]]) * R
    nbr, mirror, count = tp.build_slots(4, np.array([[0, 1]]), 2)
    new = np.array([[0, 2], [0, 3], [2, 3]])
    slots = np.empty((3, 2), np.int32)
    assert tp.insert_pairs(nbr, mirror, count, 2, new, slots)
    _assert_consistent(nbr, mirror, count, 2)
    assert slots[1].tolist() == [-1, -1] and _slot_pairs(nbr, 2) == {(0, 1), (0, 2), (2, 3)}
    data = np.where(nbr >= 0, (np.arange(8) // 2) * 100 + nbr, -7)  # per-slot state: row*100+nbr
    nbr2, mirror2, perm = tp.resize_slots(nbr, mirror, count, 2, 4)
    _assert_consistent(nbr2, mirror2, count, 4)
    data2 = np.where(perm >= 0, data[np.maximum(perm, 0)], -7)
    assert np.array_equal(data2, np.where(nbr2 >= 0, (np.arange(16) // 4) * 100 + nbr2, -7))
    assert not tp.insert_pairs(nbr2, mirror2, count, 4, new[1:2])
    # free a slot in the middle of row 0, then sort: rows compact and sorted, data follows
    keep = np.ones(16, bool)
    keep[[s for s in range(4) if nbr2[s] == 1]] = False
    keep[[s for s in range(4, 8) if nbr2[s] == 0]] = False
    xf = x.copy()
    xf[1] += [10 * R, 0]
    assert tp.remove_far_pairs(xf, np.full(4, 0.5 * R), nbr2, mirror2, count, 4, keep, 0.0) == 1
    data2 = np.where(nbr2 >= 0, (np.arange(16) // 4) * 100 + nbr2, -7)
    nbr3, mirror3, perm3 = tp.sort_slots(nbr2, mirror2, count, 4)
    _assert_consistent(nbr3, mirror3, count, 4)
    for i in range(4):
        row = nbr3[4 * i : 4 * i + 4]
        assert np.all(np.diff(row[: count[i]]) > 0) and np.all(row[count[i] :] == -1)
    data3 = np.where(perm3 >= 0, data2[np.maximum(perm3, 0)], -7)
    assert np.array_equal(data3, np.where(nbr3 >= 0, (np.arange(16) // 4) * 100 + nbr3, -7))
    # shrink back to the largest row count: data still follows
    small = int(count.max())
    nbr4, mirror4, perm4 = tp.resize_slots(nbr2, mirror2, count, 4, small)
    _assert_consistent(nbr4, mirror4, count, small)
    data4 = np.where(perm4 >= 0, data2[np.maximum(perm4, 0)], -7)
    assert np.array_equal(
        data4, np.where(nbr4 >= 0, (np.arange(4 * small) // small) * 100 + nbr4, -7)
    )
    with pytest.raises(ValueError, match="new_capacity must be >= the largest row count"):
        tp.resize_slots(nbr2, mirror2, count, 4, small - 1)
