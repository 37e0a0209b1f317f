"""Multi-rate stepping with element groups (issue #5): the layer's small FE cells step with the
automata at δ, the far field at its own stable step Δ = k δ (:mod:`mca_fem.coupling.graded`).

Scene: the elastic glass plate of ``plate_impact`` (r = 0.25 mm, layer FE size h = d … 4d
graded to 3 mm), a smooth velocity bump launched in the far field towards the zone, 12 µs: the
packet crosses the group boundary and the layer into the automata.

References and tolerances:
* k = 1 is the common step: the same state as the plain scheme (1e-9 of the displacement);
* the energy book (half-step measure, each group with its own half step) is bounded and
  second order in Δ: halving Δ at fixed k = 3 cuts its largest deviation by ≥ 3× (Δ², 4×);
  measured 4.70e-3 → 1.18e-3 of E0 (3.98×; 3.98× again at the next halving);
* the displacement converges as Δ² to a finer solution, the common step (k = 1) at a quarter
  of the plain one: halving Δ cuts the difference by ≥ 3× (measured 1.11e-2 → 2.62e-3,
  4.2×; 4.85× at the next halving). Every run ends at the same time, a whole number of
  each run's checks (the runs step in checks of 5 FE steps to the first check past the end
  time: compared at their own end times, up to one check apart, the difference was the
  pulse's motion over that offset, not the step's error: 0.17, 0.12, 0.055, 2.9e-3, 0.043
  at safety 0.9, 0.8, 0.7, 0.6, 0.45, so one halving gave 4.0× or 2.1× as the last bits of
  the step moved the end by a check). The plain step is not the reference: its own error
  (2.9e-3 of the finer solution) exceeds the multi-rate one's at the half step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.bench.graded import pulse_run


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_k1_is_the_common_step(tmp_path):
    plain = pulse_run(1.0, None, tmp_path / "a", ratio=None, end_time=4e-6)
    groups = pulse_run(1.0, 1, tmp_path / "b", ratio=4.0, end_time=4e-6)
    assert groups.k == 1 and groups.fine_fraction < 1.0
    assert groups.dt == pytest.approx(plain.dt, rel=1e-12)
    assert _rel(groups.u, plain.u) <= 1e-9
    assert abs(groups.drift - plain.drift) <= 1e-9


def test_energy_and_displacement_second_order_in_the_far_field_step(tmp_path):
    probe = pulse_run(1.0, 3, tmp_path / "p", ratio=4.0, safety=0.9, end_time=1e-12)
    check = 5  # FE steps per check of pulse_run
    end = math.ceil(12e-6 / (check * probe.dt)) * check * probe.dt  # whole checks of each run
    fine = pulse_run(1.0, 1, tmp_path / "f", ratio=4.0, safety=0.225, end_time=end)
    coarse = pulse_run(1.0, 3, tmp_path / "c", ratio=4.0, safety=0.9, end_time=end)
    half = pulse_run(1.0, 3, tmp_path / "h", ratio=4.0, safety=0.45, end_time=end)
    print(f"k = 3: book {coarse.drift:.2e} -> {half.drift:.2e}; u vs the finer common step "
          f"{_rel(coarse.u, fine.u):.2e} -> {_rel(half.u, fine.u):.2e}; fine cells "
          f"{coarse.fine_fraction:.2f}")
    assert coarse.status == half.status == fine.status == "stable"
    assert coarse.k_auto >= 3  # the far field can step ≥ 3x the automata here
    # the regime the ratios measure: Δ halved at k = 3 (no coarse cap), every run at one end
    assert coarse.k == half.k == 3 and fine.k == 1
    assert half.dt == pytest.approx(coarse.dt / 2, rel=1e-12)
    assert fine.dt == pytest.approx(coarse.dt / 12, rel=1e-12)
    for r in (fine, coarse, half):
        assert r.fe_steps * r.dt == pytest.approx(end, rel=1e-9)
    assert coarse.drift <= 1e-2
    assert half.drift <= coarse.drift / 3.0
    assert _rel(half.u, fine.u) <= _rel(coarse.u, fine.u) / 3.0


@pytest.mark.validation
@pytest.mark.parametrize("h_over_d", [1.0, 2.0, 4.0])
def test_stable_for_k_1_to_8(tmp_path, h_over_d):
    """k forced (Δ = min(k · 0.9 Δt_crit,fine, 0.9 Δt_crit,coarse)), 12 µs: stable, book within
    5e-2 of E0 (the table in docs/coupling.md measures every k = 1 … 8). The test takes
    k = 1 (the common step), 2 and 5 (the default k at h/d = 1 and 2, 4) and 8 (the largest):
    half the runs of the full table, so that the validation stage keeps within its budget on a
    busy machine."""
    for k in (1, 2, 5, 8):
        run = pulse_run(h_over_d, k, tmp_path / f"k{k}")
        print(f"h/d = {h_over_d:g}, k = {k} (auto {run.k_auto}): Δ = {run.dt:.3e} s, "
              f"δ = {run.dt_fine:.3e} s, fine cells {run.fine_fraction:.2f}, {run.fe_steps} "
              f"FE steps, book max {run.drift:.2e}, end {run.final:+.2e}, {run.status}")
        assert run.status == "stable"
        assert run.drift <= 5e-2


@pytest.mark.validation
@pytest.mark.parametrize("h_over_d", [1.0, 2.0, 4.0])
def test_long_run_at_the_default_k(tmp_path, h_over_d):
    """The default k (far field at 0.7 of its limit), 10^4 automaton steps: stable, the book
    bounded (measured: 1.7e-3 at h/d = 1, k = 2; 4.7e-3 at 2, k = 5; 1.7e-2 at 4, k = 5)."""
    run = pulse_run(h_over_d, None, tmp_path, end_time=10_000 * 5.07e-8, check=25)
    print(f"h/d = {h_over_d:g}: k = {run.k}, {run.fe_steps * run.k} automaton steps, book max "
          f"{run.drift:.2e}, end {run.final:+.2e}, {run.status}")
    assert run.status == "stable" and run.fe_steps * run.k >= 10_000
    assert run.drift <= 3e-2
