"""The large plate of ``mca-fem bench adaptive`` (mca_fem/bench/adaptive_large.py): its lattice
count against a filled lattice, and its size against issue 16 (the runs are the benchmark's)."""

import numpy as np
import pytest

from mca_fem.bench.adaptive_large import FULL, QUICK, hex_sites, large_scene
from mca_fem.mca.packing import fill_region


@pytest.mark.parametrize("W, H, r", [(0.04, 0.02, 1e-3), (0.031, 0.017, 0.7e-3),
                                     (0.12, 0.06, 3e-4)])
def test_hex_sites_counts_a_filled_box(W, H, r):
    pk = fill_region("hex", r, lambda x: np.ones(len(x), bool), [0.0, 0.0], [W, H])
    n = len(np.asarray(pk.points))
    rows = H / (np.sqrt(3.0) * r)
    per_row = W / (2 * r)
    # measured: 0, 2 and 0 sites off (the row ends of a box that is no whole number of rows)
    assert abs(hex_sites(W, H, r) - n) <= 0.25 * (rows + per_row)


def test_hex_sites_refuses_bad_sizes():
    with pytest.raises(ValueError, match="radius"):
        hex_sites(0.1, 0.1, 0.0)


def test_full_plate_is_the_issue_size():
    W, H, r = FULL
    assert W >= 0.2 and H >= 0.1 and hex_sites(W, H, r) >= 100_000
    sc = large_scene()
    assert (sc.geometry.args["L"], sc.geometry.args["H"], sc.mca.radius) == FULL
    q = large_scene(quick=True)
    assert (q.geometry.args["L"], q.geometry.args["H"], q.mca.radius) == QUICK
    assert sc.projectiles[0].radius == 2.5e-3 and sc.projectiles[0].velocity[1] == -20.0
