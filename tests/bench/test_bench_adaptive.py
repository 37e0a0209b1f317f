"""The measures of ``mca-fem bench adaptive`` on lattices whose answer is known by
construction (the benchmark itself runs in CI's bench stage)."""

import numpy as np

from mca_fem.bench.adaptive import band_count, damage_overlap
from mca_fem.mca.packing import fill_region


def _lattice(r=1e-3):
    pk = fill_region("hex", r, lambda x: np.ones(len(x), bool), [0.0, 0.0], [0.04, 0.02])
    return np.asarray(pk.points), r


def test_damage_overlap_counts_shared_sites():
    x, r = _lattice()
    hit = x[:, 0] < 0.01  # a band of damaged sites
    assert damage_overlap(x, hit, x, hit, r) == 1.0
    # the other run holds only the right half of the lattice, moved by a tenth of r (displaced
    # automata still match), and its damage is the band's upper half
    keep = x[:, 0] > 0.005
    other_hit = hit & (x[:, 1] > 0.01)
    got = damage_overlap(x, hit, x[keep] + 0.1 * r, other_hit[keep], r)
    expected = np.count_nonzero(hit & keep & (x[:, 1] > 0.01)) / np.count_nonzero(hit)
    assert got == expected
    # moved by a whole radius: no site matches
    assert damage_overlap(x, hit, x + [r, 0.0], hit, r) == 0.0
    assert damage_overlap(x, np.zeros(len(x), bool), x, hit, r) == 1.0


def test_band_count_near_an_edge():
    x, r = _lattice()
    hit = np.ones(len(x), bool)
    edge = np.array([[[0.0, 0.01], [0.04, 0.01]]])  # the line y = 10 mm
    width = 2.5e-3
    assert band_count(x, hit, edge, width) == np.count_nonzero(np.abs(x[:, 1] - 0.01) < width)
    assert band_count(x, ~hit, edge, width) == 0
