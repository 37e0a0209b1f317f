"""The interface band over an ensemble of runs (issue 14): the ratio of the mean counts and its
standard error, and the ensemble's perturbed scenes."""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.bench.adaptive_compare import ensemble_factors, with_speed_factor
from mca_fem.bench.damage_measures import ratio_of_means


def test_ratio_of_means_closed_form():
    """[1, 2, 3] over [2, 2, 2]: ratio 1, error sqrt(var / (n mean^2)) = sqrt(1 / 12)."""
    r, se = ratio_of_means([1, 2, 3], [2, 2, 2])
    assert r == pytest.approx(1.0, rel=1e-15)
    assert se == pytest.approx(np.sqrt(1.0 / 12.0), rel=1e-14)
    r, se = ratio_of_means([6], [3, 3])  # one draw: no spread of its own
    assert (r, se) == (2.0, 0.0)


def test_ratio_error_matches_the_spread_of_repeated_ensembles():
    """Ensembles of 6 Poisson counts of means 150 and 125 (the main job's band), drawn 20,000
    times: the rms of the delta-method errors against the standard deviation of the ratios,
    and the mean ratio against 150 / 125 (measured: 0.5 % and 0.14 %, the ratio's
    bias (1 + 1 / (6 x 125))))."""
    rng = np.random.default_rng(12)
    n, draws = 6, 20000
    a = rng.poisson(150.0, (draws, n))
    b = rng.poisson(125.0, (draws, n))
    got = np.array([ratio_of_means(x, y) for x, y in zip(a, b)])
    spread = got[:, 0].std()
    assert np.sqrt(np.mean(got[:, 1] ** 2)) == pytest.approx(spread, rel=0.05)
    assert got[:, 0].mean() == pytest.approx(1.2, rel=0.015)


def test_ratio_of_means_refuses_bad_samples():
    with pytest.raises(ValueError, match="sample a is empty"):
        ratio_of_means([], [1.0])
    with pytest.raises(ValueError, match="mean of sample b is 0"):
        ratio_of_means([1.0], [0.0, 0.0])


def test_ensemble_factors_and_speed():
    from mca_fem.demo import impact_scene

    f = ensemble_factors(5, 1e-4)
    assert f == pytest.approx([1.0, 1.0001, 0.9999, 1.0002, 0.9998], rel=1e-15)
    sc = impact_scene(quick=True)
    v0 = np.asarray(sc.projectiles[0].velocity)
    v = np.asarray(with_speed_factor(sc, 1.0001).projectiles[0].velocity)
    assert np.allclose(v, 1.0001 * v0, rtol=1e-15, atol=0.0)
    with pytest.raises(ValueError, match="count must be >= 1"):
        ensemble_factors(0)
    with pytest.raises(ValueError, match="spread must be in"):
        ensemble_factors(3, 0.5)
    with pytest.raises(ValueError, match="factor must be a finite number > 0"):
        with_speed_factor(sc, -1.0)


@pytest.mark.validation
def test_quick_plate_interface_band_over_an_ensemble():
    """The demo's quick plate run coupled with growth and all-MCA at 5 disc speeds 1, 1 ± 1e-4,
    1 ± 2e-4: the ratio of the mean interface bands (damaged automata within 2 d of the first
    zone's edge) at most the issue's 1.2 with two standard errors to spare (measured: 0.984 ±
    0.012, the all-MCA bands 97-101; over 7 speeds 0.994 ± 0.030). 76 s at load 6."""
    from mca_fem.bench.adaptive_compare import band_ensemble
    from mca_fem.demo import impact_scene

    e = band_ensemble(impact_scene(quick=True), ensemble_factors(5))
    print("\n", e)
    assert len(e["band_mca"]) == 5 and min(e["band_mca"]) > 50  # the cone crosses the band
    assert e["ratio"] + 2.0 * e["ratio_se"] <= 1.2
