"""Smoke tests of ``mca-fem bench scaling`` and ``mca-fem bench stability`` on tiny sizes.

Nothing here depends on speed. What is checked:

- stability (T = 100 Δt_crit,MCA): the common step (k = 1) at half the computed limit keeps
  the energy book (for k = 1 it is the velocity-Verlet half-step book, exact but for round-off
  and a bounded O(Δ²) oscillation: measured 6e-7; tolerance 1e-3) and is marked stable; at
  1.2 × the limit it blows up (the highest mode's amplitude grows about 3.5 × per step at
  ω Δt = 2.4, so E passes 2 E0 within a few tens of steps: measured at the second check, step
  20, E = 2e8 E0) and is marked unstable, the benchmark going on; the displacement error at T
  against a k = 1 run at 0.1 Δt_crit decreases with the step (measured 1.5e-3 at 0.5, 3.5e-4
  at 0.25: second order); checked: it decreases and stays below 1e-2;
- scaling: two tiny sizes of one MCA and one FE kind in fresh subprocesses give finite,
  positive times, finite slopes and a peak RSS not below the RSS at the reset of the mark
  (tiny models differ by less than the RSS noise, so the memory slope is only required to be
  finite);
- both commands are registered in ``mca-fem bench`` and reject bad options clearly.
"""

from __future__ import annotations

import math

import pytest

from mca_fem.bench import scaling, stability
from mca_fem.bench.output import write_csv
from mca_fem.cli import build_parser

TINY = stability.Plan(ratios=(0.25, 0.5, 1.2), ks=(1,), layers=(), layer_ks=(),
                      t_end=100.0, ref_ratio=0.1)


@pytest.fixture(scope="module")
def stab():
    return stability.collect(TINY, quick=True, quiet=True)


def _run(res: dict, k: int, ratio: float) -> dict:
    hit = [r for r in res["runs"] if r["k"] == k and r["ratio_nominal"] == ratio
           and r["layer"] == stability.BASE_LAYER]
    assert len(hit) == 1
    return hit[0]


def test_common_step_below_the_limit_is_stable(stab):
    r = _run(stab, 1, 0.5)
    assert r["status"] == "stable"
    assert r["steps"] == r["steps_planned"]
    assert r["energy_residual"] < 1e-3
    assert 0.49 < r["ratio"] <= 0.5 and r["binding"] == "MCA"


def test_common_step_above_the_limit_is_caught_as_unstable(stab):
    r = _run(stab, 1, 1.2)
    assert r["status"] == "unstable"
    assert r["steps"] < r["steps_planned"]  # stopped at the failing check
    assert not math.isfinite(r["energy_residual"]) or r["energy_residual"] > 1.0
    assert math.isnan(r["error"])


def test_error_shrinks_with_the_step(stab):
    e_half, e_quarter = _run(stab, 1, 0.5)["error"], _run(stab, 1, 0.25)["error"]
    assert 0 < e_quarter < e_half < 1e-2


SHARP = stability.Plan(ratios=(1.0, 1.02), ks=(1, 8), layers=(), layer_ks=(), t_end=300.0,
                       ref_ratio=1.0)


def test_limit_is_sharp_for_every_k():
    """docs/benchmarks.md: "stable at 1.0 x dt_crit(k) and unstable at 1.02 x" for every k. The
    reference is the computed limit (the regions' eigenvalue bounds), checked here as the
    scheme's own: k = 1 and 8, the ends of the map's k = 1 ... 8 (k = 2 and 4 behave as 8:
    measured), T = 300 dt_crit,MCA (a shorter T fits the step to T more coarsely: 0.995 at
    T = 200, k = 2). At the nominal 1.0 (actual 0.9993-1.0000) every run is stable to the end
    with the book of its scheme (k = 1: half-step book, measured 1.3e-6, bound 1e-5; k >= 2:
    the bounded multi-rate oscillation, measured 3.3e-3-4.1e-3, bound 1e-2); at the nominal
    1.02 (actual 1.016-1.017) every run is stopped as unstable (measured at FE step 80 for
    k = 1, 40 for k = 8)."""
    res = stability.collect(SHARP, quick=True, quiet=True)
    for k in SHARP.ks:
        ok, bad = _run(res, k, 1.0), _run(res, k, 1.02)
        print(f"k = {k}: {ok['ratio']:.4f} {ok['status']} (book {ok['energy_residual']:.1e}), "
              f"{bad['ratio']:.4f} {bad['status']} at step {bad['steps']}")
        assert ok["status"] == "stable" and ok["steps"] == ok["steps_planned"]
        assert 0.999 <= ok["ratio"] <= 1.0 + 1e-12
        assert ok["energy_residual"] < (1e-5 if k == 1 else 1e-2)
        assert bad["status"] == "unstable" and bad["steps"] < bad["steps_planned"]
        assert 1.01 <= bad["ratio"] <= 1.02


def test_stability_figure_and_csv(stab, tmp_path):
    png = stability.plot(stab, tmp_path / "map.png")
    csv = write_csv(stab["runs"], tmp_path / "map.csv")
    assert png.stat().st_size > 1000
    assert csv.read_text().count("\n") == len(stab["runs"]) + 1


def test_scaling_tiny_sizes():
    res = scaling.collect(["mca3d", "fe2d"], quick=True, quiet=True,
                          sizes={"mca3d": (2, 4), "fe2d": (4, 16)})
    for key in ("mca3d", "fe2d"):
        rows = res["cases"][key]["rows"]
        assert all(r["step_s"] > 0 and math.isfinite(r["step_s"]) for r in rows)
        assert rows[1]["n"] > rows[0]["n"]
        assert math.isfinite(res["slopes"][key])
        assert all(r["peak_rss"] >= r["base_rss"] > 0 for r in rows)  # peak after the reset
    assert res["cases"]["mca3d"]["rows"][0]["n"] == 4 * 2**3
    assert res["cases"]["fe2d"]["rows"][1]["dofs"] == 2 * 17**2
    assert math.isfinite(res["bytes_per_automaton_3d"]) and math.isfinite(res["bytes_per_dof_2d"])


def test_commands_registered_and_bad_options():
    parser = build_parser()
    for name in ("scaling", "stability"):
        args = parser.parse_args(["bench", name, "--quick", "--json", "--out", "x"])
        assert args.command_module == f"mca_fem.bench.{name}" and args.quick and args.json
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "scaling", "--kinds", "nope"])
    with pytest.raises(SystemExit, match="drop --quick"):
        stability.main(parser.parse_args(["bench", "stability", "--quick", "--docs"]))
    with pytest.raises(ValueError, match="ratios"):
        stability.collect(stability.Plan((0.0,), (1,), (), (), 10.0, 0.1), quiet=True)
    with pytest.raises(ValueError, match="unknown kinds"):
        scaling.collect(["nope"], quiet=True)
