"""``mca-fem bench modes``: one scene in fem, mca and coupled, pulled to failure (quick size).

References and tolerances: the continuum cannot break, so its reaction never drops and ends
above the broken runs' (measured at r = 0.4 mm: 5,084 against 3,046 and 3,142 kN/m); the
all-MCA run is the reference of the coupled one: the first fracture's load within 10 %
(measured 975 against 994 kN/m, at the same pull) and both break pairs (195 and 199), with a
third of the automata; energy residuals below 1 % of the input.
"""

from __future__ import annotations

import math

import pytest

from mca_fem.bench import modes


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    result = modes.run_modes(4e-4, 1.0, tmp_path_factory.mktemp("modes"))
    modes.plot(result, tmp_path_factory.mktemp("fig") / "modes.png")
    return {r["mode"]: r for r in result["rows"]}


def test_fem_cannot_break(rows):
    fem = rows["fem"]
    assert math.isnan(fem["first_peak_N_per_m"]) and fem["broken_pairs"] == 0
    assert fem["end_reaction_N_per_m"] > 1.3 * rows["mca"]["end_reaction_N_per_m"]


def test_coupled_breaks_like_all_mca(rows):
    mca, cpl = rows["mca"], rows["coupled"]
    print(f"\nfirst fracture: mca {mca['first_peak_N_per_m']:.4g}, coupled "
          f"{cpl['first_peak_N_per_m']:.4g} N/m; automata {mca['automata']} / {cpl['automata']}")
    assert abs(cpl["first_peak_N_per_m"] / mca["first_peak_N_per_m"] - 1) <= 0.10
    assert mca["broken_pairs"] > 50 and cpl["broken_pairs"] > 50
    assert cpl["automata"] < 0.5 * mca["automata"]
    for r in rows.values():
        assert abs(r["residual_over_input"]) < 0.01
