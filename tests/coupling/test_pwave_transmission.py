"""P- and S-wave packets FE → overlap → MCA → overlap → FE through the conforming strip (issue #5).

Set-up and the definitions of R (reflected), R_s (scattered), T (transmitted), A (absorbed):
:mod:`mca_fem.bench.waves` (energies per region at the measurement time, of the incident
energy E_inc that an all-FE reference run of the same strip carries out of the incident region).
Plane strain, ν = 0.3 (steel), h_FE = d at the layer, 8 automata rows, free lateral faces.

References and tolerances:
- nothing amplified: R + T + A = 1 to :data:`AMPLIFIED` = 1e-7, 10 × the largest deviation
  measured (|R + T + A − 1| = 1.0e-8 at λ/d = 4, 5.8e-9 at 10, 1.8e-9 at 40; the validation
  catalogue asks 1e-3): the coupled scheme is conservative and the region split is exact.
- λ/d = 40: R ≤ 1 %, T ≥ 98 % (catalogue target; measured R = 0.65 %, T = 98.9 %).
- the residual long-wave reflection is the strip's width mismatch (the automata strip is one
  automaton row, 2r, wider than the FE strip whose faces pass through the outer centres): it
  falls with the number of rows (measured 3.7 % at 4 rows, 0.65 % at 8).
The full λ/d = 2 … 40 sweep (CSV + PNG written to the test's tmp_path; the documented figures
come from ``python -m mca_fem.bench.waves``) is the validation test.
"""

import pytest

from mca_fem.bench import waves

#: the tolerance on R + T + A − 1 (module docstring: 10 × the largest measured)
AMPLIFIED = 1e-7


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
    assert abs(r.total - 1.0) <= AMPLIFIED
    assert 0.0 <= r.scattered <= 1.0 and 0.0 <= r.transmitted <= 1.0 and r.absorbed >= 0.0
    assert r.leak <= 1e-12  # the launched packet was entirely in the incident region


def test_pwave_long_wave_targets():
    r = waves.measure_pwave(40)
    _show(r)
    assert abs(r.total - 1.0) <= AMPLIFIED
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
def test_pwave_sweep_writes_curve(tmp_path):
    rows = waves.sweep_pwave(waves.SWEEP)
    for r in rows:
        _show(r)
    assert waves.write_csv(rows, tmp_path / "coupling_pwave.csv").stat().st_size > 0
    png = waves.plot(rows, tmp_path / "coupling_pwave.png",
                     "P packet FE → MCA → FE, plane strain, ν = 0.3")
    assert png.stat().st_size > 0
    for r in rows:
        assert abs(r.total - 1.0) <= 1e-3, r
        if r.lam_d >= 30:
            assert r.scattered <= 0.01 and r.reflected <= 0.01, r


@pytest.mark.parametrize("lam_d", [10, 20])
def test_pwave_targets_at_lambda_over_h_10_in_a_wide_strip(lam_d):
    """The catalogue target at λ/h_FE ≥ 10 (h_FE = d): R ≤ 1 %, T ≥ 98 %; R + T + A = 1 to
    :data:`AMPLIFIED`.

    In the 8-row strip the packet at λ/d = 10–20 couples to the strip's lateral modes, so the
    all-FE reference itself carries only 77–88 % through by the measurement time. In a strip of
    384 rows (332 d high, ≫ λ) the packet travels as a plane P wave away from the free faces;
    their edge disturbance, which both runs share, falls as 1/rows (reference T at λ/d = 10:
    89.9 % at 48 rows, 95.3 % at 96, 98.3 % at 256; at λ/d = 20, 256 rows: 97.97 %, the
    coupled run 97.99 %). Measured at 384 rows: λ/d = 10: R = 0.15 %, T = 98.8 % (reference
    98.9 %); λ/d = 20: R = 0.04 %, T = 98.7 % (reference 98.7 %). The coupled run transmits
    what the continuum itself transmits (|T − T_ref| ≤ 0.1 % at every width);
    R + T + A − 1 ≤ 3e-9."""
    r = waves.measure_pwave(lam_d, rows=384)
    _show(r)
    assert abs(r.total - 1.0) <= AMPLIFIED
    assert r.reflected <= 0.01 and r.scattered <= 0.01
    assert r.transmitted >= 0.98
    assert abs(r.transmitted - r.ref_transmitted) <= 0.002


@pytest.mark.parametrize("lam_d", [10, 20])
def test_swave_reflection(lam_d):
    """An S packet (σ_xy end traction, λ = c_S/f) FE → MCA → FE: reflected ≤ 2 % for λ ≥ 10 d
    (catalogue), nothing amplified (R + T + A = 1 to :data:`AMPLIFIED`). The shear packet turns
    the automata, so this also exercises the rotation rows of the constraint. 96 rows (the narrow 8-row strip
    reflects 2.6 % at λ/d = 10 through its lateral modes). Measured at 96 rows: λ/d = 10:
    R = 0.31 %, T = 99.5 % (reference 99.8 %); λ/d = 20: R = 0.12 %, T = 99.6 %; at 384 rows
    0.15 % and 0.03 %. R + T + A − 1 ≤ 1.1e-9."""
    r = waves.measure_pwave(lam_d, rows=96, kind="S")
    _show(r)
    assert abs(r.total - 1.0) <= AMPLIFIED
    assert r.reflected <= 0.02 and r.scattered <= 0.02
    assert abs(r.transmitted - r.ref_transmitted) <= 0.01
