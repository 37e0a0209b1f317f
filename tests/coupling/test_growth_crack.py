"""A crack that runs out of its first zone: the zone grows ahead of it and the crack runs as in
the all-automata run of the same plate on the same lattice (issue 14, "a crack across the old
layer").

Scene (:mod:`mca_fem.bench.adaptive_crack`): the Kalthoff–Winkler half plate at r = 0.5 mm,
the steel breakable everywhere in both runs, coupled with a first zone of 12 × 12 mm around the
notch tip (12 diameters; the crack runs ~70 mm) and growth on, against the all-MCA run.
Reference: the all-MCA run. Bounds (the issue's; d = 2r):

* the notch crack's path: every point of one run's path within 2 d of the other's;
* the crack's reach from the tip against time, at equal times (each run's reach interpolated
  between its records, every 5 of its own steps): within 5 % of the final reach;
* broken pairs within 10 %, the crack angle the same;
* no interface artefact: damaged automata within 2 d of the first zone's edge at most
  1.2 × the all-MCA run's.
"""

from __future__ import annotations

import pytest


@pytest.mark.validation
def test_crack_runs_out_of_the_first_zone_as_all_mca():
    from mca_fem.bench.adaptive_crack import run_crack_case

    f = run_crack_case(0.5e-3)
    print("\n", f)
    assert f["conversions"] >= 1 and f["automata_final"] > 4 * f["automata_initial"]
    assert f["final_reach_m"] > 0.05  # the crack ran far out of the 12 mm first zone
    assert f["record_interval_s"] <= 0.6e-6  # the crack runs about a diameter between records
    assert f["off_crack_pairs"] == [0, 0]  # the reach is the notch crack's
    assert f["path_distance_d"] <= 2.0
    assert f["crack_length_error"] <= 0.05
    assert abs(f["broken_pairs_error"]) <= 0.10
    assert f["angle_deg"][0] == pytest.approx(f["angle_deg"][1], abs=5.0)
    band_c, band_m = f["interface_band"]
    assert band_c <= 1.2 * band_m


def test_path_distance_and_first_zone():
    """The two helpers on hand-made input: a path moved by 3 mm is 3 mm from the other; the
    first zone is centred on the notch tip."""
    import numpy as np

    from mca_fem.bench.adaptive_crack import first_zone, path_distance
    from mca_fem.bench.kalthoff import TIP

    a = np.array([[0.0, 0.0], [1e-3, 0.0], [2e-3, 0.0]])
    assert path_distance(a, a + [0.0, 3e-3]) == pytest.approx(3e-3, rel=1e-12)
    assert path_distance(a, a[:1]) == pytest.approx(2e-3, rel=1e-12)
    z = first_zone(0.5e-3)
    assert (z[0] + z[2]) / 2 == pytest.approx(TIP[0]) and z[2] - z[0] == pytest.approx(0.012)
