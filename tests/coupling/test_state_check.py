"""The coupled solver's per-step state check kernel (coupling/state_kernels.py) against the
NumPy reductions it replaces: the largest |v|² and every kind of non-finite number in each of
the three arrays it scans."""

import numpy as np
import pytest

from mca_fem.coupling.state_kernels import max_speed2_finite


@pytest.mark.parametrize("dim", [2, 3])
def test_max_speed_matches_numpy(dim):
    rng = np.random.default_rng(7)
    x, v, fe_v = rng.normal(size=(501, dim)), rng.normal(size=(501, dim)) * 30, rng.normal(size=999)
    ref = float(np.einsum("ij,ij->i", v, v).max())
    assert max_speed2_finite(x, v, fe_v) == pytest.approx(ref, rel=1e-15)
    assert max_speed2_finite(x[:0], v[:0], fe_v) == 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["x", "v", "fe_v"])
def test_non_finite_found_anywhere(bad, where):
    rng = np.random.default_rng(3)
    arrays = {"x": rng.normal(size=(200, 2)), "v": rng.normal(size=(200, 2)),
              "fe_v": rng.normal(size=300)}
    assert max_speed2_finite(arrays["x"], arrays["v"], arrays["fe_v"]) > 0.0
    a = arrays[where]
    a.flat[a.size - 1] = bad  # the last entry: the scan must reach it
    assert max_speed2_finite(arrays["x"], arrays["v"], arrays["fe_v"]) == -1.0
