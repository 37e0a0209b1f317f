"""Multi-rate coupled stepping (:mod:`mca_fem.coupling.multirate`): FE at Δ, automata at Δ/k.

Set-up: the conforming strip of the common-step energy test (8 rows, overlaps of 4 columns,
6 pure-MCA columns, plane strain, steel) with the same smooth velocity pulse started at the
left FE part, overlapping the layer (:func:`mca_fem.bench.multirate_runs.pulse_strip`).

References and tolerances (figures: docs/coupling.md, "Multi-rate stepping"):
- k = 1 is the common-step solver (the same operations in another order): state to 1e-8 of
  its peak (measured 7e-12 in u, 1.7e-10 in the automata velocities after 200 steps: the
  MCA law's nonlinearity amplifies the round-off), energy book to 1e-10 (measured 1.5e-12).
- k = 2, 4, substep returns: the half-step energy book is exact for k = 1 only; for k > 1 it
  is not the scheme's conserved quantity and oscillates by O(Δ²) without drifting (measured:
  ≤ 1.8e-3 (k = 2), 2.1e-3 (k = 4) over 6000 FE steps, 3.7e-4 / 4.5e-4 at Δ/2). Tolerance
  5e-3 over 500 steps: 2.5 × the largest value seen in 6000 steps. Momentum: 1e-9 of p0
  (measured 2.5e-11); constraint residual during the drifts: 1e-10 of the peak velocity
  (measured ~1e-11).
- classic returns ("end": the layer driven kinematically, the impulses given to the FE at the
  end of its step): the energy grows (measured +6 % of E0 after 30 FE steps at k = 2); the
  test asserts > 1 % so that it stays a documented negative result.
- P packet λ/d = 40: k = 2 transmits what k = 1 does (measured |ΔT| = 2e-5, |ΔR| = 3e-5);
  tolerance 1e-3 on T and R, R + T + A = 1 ± 1e-3 (measured 1.5e-6). At λ/d = 10
  (validation) the book's O(Δ²) error shows: R + T + A − 1 = 2.6e-3 (k = 2), 3.3e-3 (k = 4).
"""

import numpy as np
import pytest

from mca_fem.bench import multirate_runs
from mca_fem.coupling import multirate
from mca_fem.coupling.scenes import StripLayout

from coupled_helpers import coupled_strip

LAYOUT = StripLayout(radius=5e-4, rows=8, fe_left=8, layer=4, mca=6, fe_right=8)


def _common_pulse():
    cs = coupled_strip(LAYOUT)
    X = cs.fe.model.V.tabulate_dof_coordinates()[:, :2]
    bump = np.exp(-(((X[:, 0] - LAYOUT.x(4)) / (4 * LAYOUT.dx)) ** 2))
    v = np.zeros_like(X)
    v[:, 0] = bump
    v[:, 1] = 0.3 * bump * np.sin(X[:, 1] / LAYOUT.height * np.pi)
    cs.fe.state.v.x.array[:] = v.ravel()
    cs.initialise()
    return cs


def test_k1_reproduces_common_step():
    cs = _common_pulse()
    mr = multirate_runs.pulse_strip(LAYOUT, 1, dt=cs.dt)
    assert mr.dt == cs.dt and mr.dt_fine == cs.dt
    cs.step(200)
    mr.step(200)
    u_c, u_m = cs.fe.state.u.x.array, mr.fe.state.u.x.array
    du = np.abs(u_c - u_m).max() / np.abs(u_c).max()
    dv = np.abs(cs.mca.state.v - mr.mca.state.v).max() / np.abs(cs.mca.state.v).max()
    e_c, e_m = cs.energies()["total"], mr.energies()["total"]
    print(f"k = 1 vs common step after 200 steps: u {du:.1e}, MCA v {dv:.1e}, "
          f"energy {abs(e_c - e_m) / e_c:.1e}")
    assert du <= 1e-8 and dv <= 1e-8
    assert abs(e_c - e_m) <= 1e-10 * e_c


@pytest.mark.parametrize("k", [2, 4])
def test_multirate_energy_bounded(k):
    dt = _common_dt()
    r = multirate_runs.energy_run(LAYOUT, k, 500, dt=dt)
    print(f"k = {k}: {r.steps} FE steps ({r.steps * k} MCA), energy book {r.drift:.2e} of E0 "
          f"(end {r.final:+.2e}), momentum {r.momentum:.1e}, drift residual {r.mismatch:.1e}, "
          f"MCA share {r.mca_share:.2f}, {r.seconds:.1f} s")
    assert r.status == "stable"
    assert r.mca_share > 0.05  # the pulse went into the automata
    assert r.drift <= 5e-3
    assert r.momentum <= 1e-9
    assert r.mismatch <= 1e-10


def test_classic_end_returns_gain_energy():
    """Returning the layer's impulses at the end of the FE step delays them: energy grows."""
    r = multirate_runs.energy_run(LAYOUT, 2, 30, dt=_common_dt(), returns="end", check=10)
    print(f"k = 2, end returns: energy {r.final:+.2e} of E0 after {r.steps} FE steps")
    assert r.final > 1e-2


def test_fine_step_must_be_stable():
    """Δ = 0.9 Δt_crit,FE exceeds the automata's limit here: k = 1 is refused, k = 2 chosen."""
    with pytest.raises(ValueError, match="must not exceed the MCA"):
        multirate_runs.pulse_strip(LAYOUT, 1)
    mr = multirate_runs.pulse_strip(LAYOUT, None)
    assert mr.k == multirate.substeps(mr.dt, 0.9 * mr.mca.dt_crit) == 2


def test_pwave_k2_transmits_like_k1():
    r1 = multirate_runs.measure_pwave_multirate(40, 1)
    r2 = multirate_runs.measure_pwave_multirate(40, 2)
    print(f"λ/d = 40: k = 1 T {r1.transmitted:.5f} R {r1.reflected:.2e}; "
          f"k = 2 T {r2.transmitted:.5f} R {r2.reflected:.2e} (R+T+A−1 {r2.total - 1:+.1e})")
    assert abs(r2.total - 1.0) <= 1e-3
    assert abs(r2.transmitted - r1.transmitted) <= 1e-3
    assert abs(r2.reflected - r1.reflected) <= 1e-3


_DT = {}


def _common_dt():
    """The common step of the strip, 0.9 min(Δt_crit) (the k = 1 reference's step)."""
    if "dt" not in _DT:
        _DT["dt"] = _common_pulse().dt
    return _DT["dt"]


@pytest.mark.validation
def test_multirate_sweep():
    """k = 1 … 8: (a) FE at the common step, substep returns, 4000 FE steps; (b) FE at its own
    step 0.9 Δt_crit,FE (k ≥ 2 needed), 2000 steps; (c) classic end returns, 200 steps; P
    packet at λ/d = 10 and 40 for k = 1, 2, 4."""
    dt = _common_dt()
    rows = []
    for k in range(1, 9):
        rows.append(multirate_runs.energy_run(LAYOUT, k, 4000, dt=dt))
    for k in range(2, 9):
        rows.append(multirate_runs.energy_run(LAYOUT, k, 2000))
    for k in range(2, 9):
        rows.append(multirate_runs.energy_run(LAYOUT, k, 200, dt=dt, returns="end", check=10))
    for r in rows:
        print(f"{r.returns:7s} k = {r.k}  Δ = {r.dt:.4g} s  δ = {r.dt_fine:.4g} s: {r.status} "
              f"after {r.steps} steps, energy {r.drift:.2e} (end {r.final:+.2e}), momentum "
              f"{r.momentum:.1e}, residual {r.mismatch:.1e}, {r.seconds:.1f} s", flush=True)
    for r in rows:
        if r.returns == "substep":
            assert r.status == "stable" and r.drift <= 5e-3 and r.momentum <= 1e-9, r
        else:
            assert r.final > 1e-2 or r.status == "unstable", r
    assert rows[0].drift <= 1e-5  # k = 1: the common step's exact book
    for lam in (10, 40):
        ts = {k: multirate_runs.measure_pwave_multirate(lam, k) for k in (1, 2, 4)}
        for k, r in ts.items():
            print(f"λ/d = {lam}, k = {k}: R {r.reflected:+.2e} R_s {r.scattered:.2e} "
                  f"T {r.transmitted:.5f} A {r.absorbed:.2e} R+T+A−1 {r.total - 1:+.1e}",
                  flush=True)
            # k = 1: the exact book (1e-3, measured ≤ 1e-8); k > 1: the book's bounded O(Δ²)
            # error (5e-3, measured 3.3e-3 at λ/d = 10, k = 4); T within 1.5e-2 of k = 1
            # (measured 9e-3 at λ/d = 10, 3e-5 at 40)
            assert abs(r.total - 1.0) <= (1e-3 if k == 1 else 5e-3)
            assert abs(r.transmitted - ts[1].transmitted) <= 1.5e-2
