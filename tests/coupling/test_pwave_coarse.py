"""P- and S-wave packets FE → overlap → MCA → overlap → FE on a coarse FE mesh, h_FE = 2d (#5).

Set-up and the definitions of R (reflected), R_s (scattered), T (transmitted), A (absorbed):
:mod:`mca_fem.bench.waves`, with ``fe_size=2``: every FE piece, and the all-FE reference
strip the packet is launched in, is the triangulation of the hex sub-lattice of every other
column and row (equilateral triangles of side 2d; :mod:`mca_fem.coupling.scenes`). One automaton
in four sits on an FE node, the others at FE edge midpoints: a non-conforming layer, on which the
default quadrature-consistent pair weights are applied (checked in every test). Plane strain,
ν = 0.3 (steel), layer 4 columns (2 FE columns, 3.5 d), 6 pure-MCA columns, free lateral faces.

References and tolerances (validation catalogue, issue #5):
- nothing amplified: R + T + A = 1 ± 1e-3 at every λ (measured ≤ 1e-8: the coupled scheme is
  conservative and the region split is exact);
- P wave, λ/h_FE ≥ 10 (λ ≥ 20 d): R ≤ 1 %, T ≥ 98 %, in a strip wide enough for the packet to
  travel as a plane wave (at 8–96 rows the strip's lateral modes keep the all-FE reference
  itself below 98 %: T_ref = 83 % at λ = 20 d, 8 rows; 94 % at 96 rows);
- S wave: R ≤ 2 % for λ ≥ 10 d.
The measured figures: docs/coupling.md, section "h_FE = 2d at the layer".
"""

import numpy as np
import pytest

from mca_fem.bench import waves
from mca_fem.coupling.layer import locate_cells
from mca_fem.coupling.scenes import fe_piece, strip_fe_mesh, strip_mca_model
from mca_fem.materials import STEEL


def _show(r):
    print(f"h = {r.fe_size}d, {r.rows} rows, λ/d = {r.lam_d:g}: R = {r.reflected:+.2e}, "
          f"R_s = {r.scattered:.2e}, T = {r.transmitted:.4f}, A = {r.absorbed:.2e}, "
          f"R+T+A−1 = {r.total - 1:+.1e} (reference: T {r.ref_transmitted:.4f}, left behind "
          f"{r.ref_behind:.1e}); consistent weights applied {r.weights_applied} (ghost "
          f"{r.ghost_before:.1e} → {r.ghost_after:.1e}); {r.steps} steps, {r.seconds:.1f} s")


def _keys(points: np.ndarray, r: float) -> list[tuple]:
    """Points (M, 2) [m] as hashable tuples in units of r (rounded)."""
    return [tuple(p) for p in np.round(points / r, 9)]


def _triangle_set(points: np.ndarray, tris: np.ndarray, r: float) -> set:
    """Triangles (T, 3) as sets of their vertex keys (independent of numbering)."""
    keys = _keys(points, r)
    return {frozenset(keys[k] for k in t) for t in tris}


def test_coarse_strip_matches_its_reference():
    """The coupled FE pieces are the all-FE reference strip without the pure-MCA columns (same
    nodes, same triangles: the packet is copied between them by dof coordinates); h_FE = 2d
    (median edge 2d, longest 2.5 d next to the top face); every automaton of the overlaps lies
    in the FE mesh (no free automaton in the overlap), none of the pure-MCA zone does."""
    lay, _ = waves.wave_layout(20, rows=12, fe_size=2)
    r, d = lay.radius, 2.0 * lay.radius
    full_x, full_t = fe_piece(lay, 0, lay.n_cols - 1)
    x_lo, x_hi = lay.x(lay.a1), lay.x(lay.b0)
    outside = {k for k in _keys(full_x, r) if not x_lo / r + 1e-6 < k[0] < x_hi / r - 1e-6}
    full_tris = _triangle_set(full_x, full_t, r)
    nodes = set()
    for c0, c1 in ((0, lay.a1), (lay.b0, lay.n_cols - 1)):
        px, pt = fe_piece(lay, c0, c1)
        nodes |= set(_keys(px, r))
        assert _triangle_set(px, pt, r) <= full_tris
    assert nodes == outside
    edges = np.linalg.norm(full_x[full_t] - full_x[np.roll(full_t, 1, axis=1)], axis=2)
    assert np.isclose(np.median(edges), 2.0 * d) and edges.max() <= 2.5 * d * (1 + 1e-12)
    x0 = np.asarray(strip_mca_model(lay, STEEL).x0)
    cells = locate_cells(strip_fe_mesh(lay).mesh, x0)
    in_fe = (x0[:, 0] <= x_lo + 1e-6 * r) | (x0[:, 0] >= x_hi - 1e-6 * r)
    assert np.array_equal(cells >= 0, in_fe)


@pytest.mark.parametrize("lam_d", [4, 10])
def test_coarse_nothing_amplified(lam_d):
    """Short and medium wavelengths at h_FE = 2d (λ/h = 2 and 5; 8 rows): whatever the layer
    does, R + T + A = 1 ± 1e-3 (catalogue; measured |R + T + A − 1| ≤ 1e-8) and the scattered
    field carries a positive share no larger than the incident energy. At these λ the coarse
    P1 mesh is strongly dispersive (the reference leaves 64–70 % of E0 behind), so R, T are
    not compared with targets here."""
    r = waves.measure_pwave(lam_d, fe_size=2)
    _show(r)
    assert r.weights_applied
    assert abs(r.total - 1.0) <= 1e-3
    assert 0.0 <= r.scattered <= 1.0 and 0.0 <= r.transmitted <= 1.0 and r.absorbed >= 0.0
    assert r.leak <= 1e-12  # the launched packet was entirely in the incident region


def test_coarse_pwave_target_at_lambda_over_h_10_in_a_wide_strip(lam_d: float = 20):
    """The catalogue target at λ/h_FE ≥ 10 with h_FE = 2d: R ≤ 1 %, T ≥ 98 %,
    R + T + A = 1 ± 1e-3, in a 384-row strip (332 d high, ≫ λ; as at h = d, the free faces'
    edge disturbance, shared by both runs, falls as 1/rows: reference T at λ = 20 d: 83.4 % at
    8 rows, 94.2 % at 96, 98.0 % at 256, 98.7 % at 384). Measured at 384 rows: λ = 20 d:
    R = 0.11 %, R_s = 0.06 %, T = 98.67 % (reference 98.66 %), R + T + A − 1 = 6e-9. The
    coupled run transmits what the all-FE strip transmits (|T − T_ref| ≤ 0.2 %, measured
    0.01 %). λ = 40 d and the whole sweep: :func:`test_coarse_pwave_sweep_wide_strip`."""
    r = waves.measure_pwave(lam_d, rows=384, fe_size=2)
    _show(r)
    assert r.weights_applied
    assert abs(r.total - 1.0) <= 1e-3
    assert r.reflected <= 0.01 and r.scattered <= 0.01
    assert r.transmitted >= 0.98
    assert abs(r.transmitted - r.ref_transmitted) <= 0.002


@pytest.mark.parametrize("lam_d", [10, 20])
def test_coarse_swave_reflection(lam_d):
    """An S packet (σ_xy end traction, λ = c_S/f) at h_FE = 2d, 96 rows: reflected ≤ 2 % for
    λ ≥ 10 d (catalogue), nothing amplified (R + T + A = 1 ± 1e-3). Measured at 96 rows:
    λ = 10 d: R = 0.94 %, T = 92.3 % (reference 90.3 %); λ = 20 d: R = 0.13 %, T = 99.6 %
    (reference 99.7 %); at 384 rows 0.81 % and 0.10 % (the reflection at λ = 10 d = 5 h does
    not fall with the width: it is the coarse mesh's own dispersion, not a lateral mode; the
    8-row strip adds its lateral modes, 2.5 % at 10 d). At λ = 10 d the coupled run carries
    2 % more to the right than the reference by t_m (the reference's dispersed tail is still in
    the middle columns: A_ref = 9.7 %, A = 6.8 %; T + A agree), so there T is only checked not
    to fall short of T_ref by more than 1 %; at 20 d |T − T_ref| ≤ 1 % (measured 0.13 %)."""
    r = waves.measure_pwave(lam_d, rows=96, kind="S", fe_size=2)
    _show(r)
    assert r.weights_applied
    assert abs(r.total - 1.0) <= 1e-3
    assert r.reflected <= 0.02 and r.scattered <= 0.02
    assert r.transmitted >= r.ref_transmitted - 0.01
    if lam_d >= 20:
        assert abs(r.transmitted - r.ref_transmitted) <= 0.01


@pytest.mark.validation
def test_coarse_pwave_sweep_wide_strip():
    """The λ/d = 2 … 40 sweep at h_FE = 2d in the 384-row strip: nothing amplified at every λ
    (R + T + A = 1 ± 1e-3; measured ≤ 2e-8), the targets for λ/h_FE ≥ 10 (λ ≥ 20 d: R ≤ 1 %,
    T ≥ 98 %; measured R ≤ 0.11 %, T = 98.6–98.7 %, the reference's own 98.6–98.7 %); below
    (λ/h ≤ 7.5) the coarse mesh's dispersion decides, R_s ≤ 0.4 % at every λ (measured)."""
    for r in waves.sweep_pwave(waves.SWEEP, rows=384, fe_size=2):
        _show(r)
        assert r.weights_applied
        assert abs(r.total - 1.0) <= 1e-3, r
        if r.lam_h >= 10:
            assert r.reflected <= 0.01 and r.scattered <= 0.01, r
            assert r.transmitted >= 0.98, r


@pytest.mark.validation
@pytest.mark.parametrize("lam_d", [10, 20, 40])
def test_coarse_swave_reflection_wide_strip(lam_d):
    """S packet at h_FE = 2d, 384 rows: R ≤ 2 % for λ ≥ 10 d (catalogue), nothing amplified.
    Measured: λ = 10 d: R = 0.81 %, 20 d: 0.10 %, 40 d: 0.02 %; R + T + A − 1 ≤ 1.1e-9."""
    r = waves.measure_pwave(lam_d, rows=384, kind="S", fe_size=2)
    _show(r)
    assert r.weights_applied
    assert abs(r.total - 1.0) <= 1e-3
    assert r.reflected <= 0.02 and r.scattered <= 0.02
