"""P-wave packet FE → overlap → MCA → overlap → FE through the conforming strip (issue #5).

Set-up and the definitions of R (reflected), R_s (scattered), T (transmitted), A (absorbed):
:mod:`mca_fem.coupling.waves` (energies per region at the measurement time, of the incident
energy E_inc that an all-FE reference run of the same strip carries out of the incident region).
Plane strain, ν = 0.3 (steel), h_FE = d at the layer, 8 automata rows, free lateral faces.

References and tolerances:
- nothing amplified: R + T + A = 1 ± 1e-3 at every λ (validation catalogue; measured ≤ 1e-8:
  the coupled scheme is conservative and the region split is exact).
- λ/d = 40: R ≤ 1 %, T ≥ 98 % (catalogue target; measured R = 0.65 %, T = 98.9 %).
- the residual long-wave reflection is the strip's width mismatch (the automata strip is one
  automaton row, 2r, wider than the FE strip whose faces pass through the outer centres): it
  falls with the number of rows (measured 3.7 % at 4 rows, 0.65 % at 8).
The full λ/d = 2 … 40 sweep (CSV + PNG into docs/figures) is the validation test.
"""

from pathlib import Path

import pytest

from mca_fem.coupling import waves


def _show(r):
    print(f"λ/d = {r.lam_d:g}: R = {r.reflected:+.2e}, R_s = {r.scattered:.2e}, "
          f"T = {r.transmitted:.4f}, A = {r.absorbed:.2e}, R+T+A−1 = {r.total - 1:+.1e} "
          f"(reference: T {r.ref_transmitted:.4f}, left behind {r.ref_behind:.1e}); "
          f"{r.steps} steps, {r.seconds:.1f} s")


@pytest.mark.parametrize("lam_d", [4, 10])
def test_pwave_nothing_amplified(lam_d):
    """Short and medium wavelengths: whatever the layer does, R + T + A = 1 and the
    scattered field carries a positive share no larger than the incident energy."""
    r = waves.measure_pwave(lam_d)
    _show(r)
    assert abs(r.total - 1.0) <= 1e-3
    assert 0.0 <= r.scattered <= 1.0 and 0.0 <= r.transmitted <= 1.0 and r.absorbed >= 0.0
    assert r.leak <= 1e-12  # the launched packet was entirely in the incident region


def test_pwave_long_wave_targets():
    r = waves.measure_pwave(40)
    _show(r)
    assert abs(r.total - 1.0) <= 1e-3
    assert r.ref_transmitted >= 0.99  # the set-up itself carries the packet through
    assert r.scattered <= 0.01 and r.reflected <= 0.01
    assert r.transmitted >= 0.98


def test_long_wave_reflection_is_the_width_mismatch():
    """Halving the rows raises the long-wave reflection several-fold: a strip-width (surface
    row) effect, not the handshake's."""
    r4, r8 = waves.measure_pwave(40, rows=4), waves.measure_pwave(40, rows=8)
    _show(r4)
    _show(r8)
    assert r4.scattered > 3.0 * r8.scattered


@pytest.mark.validation
def test_pwave_sweep_writes_curve():
    rows = waves.sweep_pwave(waves.SWEEP)
    for r in rows:
        _show(r)
    figs = Path(__file__).resolve().parents[2] / "docs" / "figures"
    waves.write_csv(rows, figs / "coupling_pwave.csv")
    waves.plot(rows, figs / "coupling_pwave.png", "P packet FE → MCA → FE, plane strain, ν = 0.3")
    for r in rows:
        assert abs(r.total - 1.0) <= 1e-3, r
        if r.lam_d >= 30:
            assert r.scattered <= 0.01 and r.reflected <= 0.01, r
