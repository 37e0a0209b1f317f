"""Plastic flow under a rigid flat punch against independent references (issue 18 item 5).

Runs of :mod:`mca_fem.bench.indentation` (docs/validation.md, "Plastic flow under a punch").

FE reference (:mod:`mca_fem.fem.plastic_reference`), checked itself:
- plane strain, side rollers: the limit pressure converges on Prandtl's (2 + pi) k: +4.9 % on
  4 and +1.4 % on 8 cells across the half-punch (checked: within 3 % on 8, the error at least
  halved by the refinement);
- 3D square punch: two graded meshes (2 and 3 cells across the half-punch) agree within 5 %
  (measured 2.2-2.6 %) in force at every depth.

Automata against them:
- the staircase loading is quasi-static: at the end of every hold the kinetic energy is below
  1e-7 of the plastic work (measured <= 1.4e-8);
- 2D: the mean pressure stays above the limit and the excess over (2 + pi) k shrinks with the
  resolution by at least 1.3 from 8 to 16 automata across the punch (measured +31 % -> +19 %
  at delta/B = 0.006, a factor 1.6);
- 3D: the force exceeds the FE force by an amount that falls like 1/m with the automata m
  across the punch (m = 3, 5, 6 increments, FE on 2 cells: +59 %, +35 % at 6 yield strains of
  depth; m * excess 1.76 and 1.75, checked within 10 %; 1.9 and 1.95 with 12 increments and
  the FE on 3 cells).
- 2D, Prandtl within 5 % at two resolutions with the width the punch of n automata stands
  for (a reading of the corner, measured on the automata themselves: not an independent
  reference, so the issue's target counts on the nominal width only, the strict xfail below), B_eff = 2r(n + 2) (mca_fem/bench/indentation.py, docs/validation.md
  "The corner": the n driven automata are the rigid punch, and the lattice carries the
  velocity jump at its corner over one pair, so it acts one automaton spacing wider at each
  side; a length fixed in units of r): measured 1.017 (n = 8) and 1.031 (n = 16) with the
  surface automata's mean strain fitted (surface_strain="fitted", energy-exact weights,
  the bench's default; with the model's default "plain" 1.050 and 1.060); with the nominal
  B = 2rn 1.272 and 1.160 (the corner's 1/n), a strict xfail. The inner punch automata (not
  the outer three a side) carry Prandtl's uniform pressure: 0.999 at n = 16 (FE 0.98-1.00).
- 3D force within 10 % of the FE: the issue's target, not met (kernels3d keeps the plain
  mean strain): strict xfail. Where the excess lies (docs/validation.md, "Where the excess
  comes from"): not in the bulk flow (periodic cells, tests/mca/test_plastic_cell.py), but at
  the punch corner and in the surface automata's mean strain.
"""

import math

import numpy as np
import pytest

from mca_fem.bench import indentation as ind

pytestmark = pytest.mark.validation


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.fixture(scope="module")
def prandtl_runs():
    return {n: ind.prandtl_2d(n, cycles=15, keep_state=True) for n in (8, 16)}


@pytest.fixture(scope="module")
def punch_3d():
    runs = {}
    for m, cells in ((3, 8), (5, 12)):
        mca = ind.punch_3d_mca(cells=cells, punch=m, cycles=6)
        fe = ind.punch_3d_fe(mca["geometry"], mca["depth"], mca["yield_strain"],
                             mca["hardening_ratio"], n_punch=2)
        runs[m] = (mca, fe)
    return runs


def test_fe_reference_reaches_prandtl():
    from mca_fem.fem.plastic_reference import PunchBlock, punch_force_depth

    B, ey = 10e-3, 1e-4
    prob = PunchBlock(width=5 * B, depth=2.5 * B, punch=B, E=ind.E, nu=ind.NU, sigma_y=ey * ind.E,
                      dim=2, sides="roller")
    pref = (2 + math.pi) * ey * ind.E / math.sqrt(3)
    got = {}
    for n in (4, 8):
        out = punch_force_depth(prob, np.linspace(0.0004, 0.004, 10) * B, n_punch=n,
                                solver="mumps")
        got[n] = out["force"][-1] / B / pref
    print(f"FE plane strain limit / (2+pi)k: {got}")
    assert got[8] == pytest.approx(1.0, abs=0.03)
    assert abs(got[8] - 1.0) < abs(got[4] - 1.0) / 2  # converging on Prandtl


def test_fe_reference_mesh_converged_3d():
    geom = {"width": 6.5e-3, "depth": 3.5e-3, "punch": 2.5e-3}
    depths = np.linspace(1, 6, 6) * 1e-3 * geom["punch"]
    f2 = ind.punch_3d_fe(geom, depths, 1e-3, 0.02, n_punch=2)["force"]
    f3 = ind.punch_3d_fe(geom, depths, 1e-3, 0.02, n_punch=3)["force"]
    rel = np.abs(f2 / f3 - 1)
    print(f"3D FE, 2 vs 3 cells across the half-punch: |F2/F3 - 1| = {np.round(rel, 4)}")
    assert rel.max() <= 0.05


def test_prandtl_staircase_is_quasi_static(prandtl_runs):
    for n, run in prandtl_runs.items():
        ke = run["ke_ratio"][np.isfinite(run["ke_ratio"])]
        print(f"n = {n}: max KE / plastic work at the holds {ke.max():.1e}")
        assert ke.max() <= 1e-7


def test_prandtl_excess_falls_with_resolution(prandtl_runs):
    p = {n: run["pressure_ratio"][-1] for n, run in prandtl_runs.items()}
    print(f"p / (2+pi)k at delta/B = 0.006: {p}")
    assert p[8] > 1.0 and p[16] > 1.0  # above the limit (the FE reference: 1.014)
    assert (p[16] - 1.0) < (p[8] - 1.0) / 1.3


def test_prandtl_at_the_automata_punch_width(prandtl_runs):
    """p = F / B_eff, B_eff = 2r(n + 2) the width a punch of n automata stands for: within 5 %
    of (2 + pi) k at n = 8 and 16 (measured +1.7 %, +3.1 %), and the two resolutions agree
    within 4 % (measured 1.4 %: the corner's 1/n is taken out by the width). B_eff comes from
    last session's reading of the automata's own corner (docs/validation.md, "The corner"), so
    what this checks independently is that the corner is a length fixed in units of r (the two
    resolutions agree) and that the rest is Prandtl's pressure; the issue's 5 % on the nominal
    width is the strict xfail below."""
    p = {n: run["pressure_ratio_eff"][-1] for n, run in prandtl_runs.items()}
    print(f"p_eff / (2+pi)k at delta/B = 0.006: {p}")
    for n in p:
        assert p[n] == pytest.approx(1.0, abs=0.05), n
    assert abs(p[16] - p[8]) <= 0.04


def test_prandtl_inner_punch_carries_prandtls_pressure(prandtl_runs):
    """Away from the corner (all but the outer three automata a side, n = 16) the punch
    automata carry Prandtl's uniform pressure: mean share within 3 % of 1 (measured 0.999;
    the FE's traction there 0.98-1.00; with the plain surface mean strain 1.037)."""
    _, share = ind.punch_profile(prandtl_runs[16])
    inner = share[3:-3].mean()
    print(f"n = 16: inner punch automata, mean share {inner:.4f}; all {np.round(share, 3)}")
    assert inner == pytest.approx(1.0, abs=0.03)


@pytest.mark.xfail(strict=True, reason="issue 18 item 5: with the nominal width B = 2rn the "
                   "corner adds about 2.0/n: p/(2 + pi)k = 1.272 (n = 8), 1.160 (n = 16); "
                   "with the width the automata's punch stands for, 2r(n + 2), within 5 % "
                   "(test_prandtl_at_the_automata_punch_width), docs/validation.md")
def test_prandtl_within_five_percent_of_the_nominal_width(prandtl_runs):
    for n, run in prandtl_runs.items():
        assert run["pressure_ratio"][-1] == pytest.approx(1.0, abs=0.05), n


def test_3d_excess_over_fe_falls_like_one_over_m(punch_3d):
    excess = {m: mca["force"][-1] / fe["force"][-1] - 1 for m, (mca, fe) in punch_3d.items()}
    print(f"3D MCA / FE - 1 at the final depth: {excess}")
    for mca, _ in punch_3d.values():
        ke = mca["ke_ratio"][np.isfinite(mca["ke_ratio"])]
        assert ke.max() <= 1e-7
    assert excess[3] > excess[5] > 0
    assert 3 * excess[3] == pytest.approx(5 * excess[5], rel=0.1)


@pytest.mark.xfail(strict=True, reason="issue 18 item 5: the automata's force exceeds the FE J2 "
                   "force by about 1.8/m (m automata across the punch; the bulk SC flow is "
                   "right: tests/mca/test_plastic_cell.py), docs/validation.md")
def test_3d_force_within_ten_percent_of_fe(punch_3d):
    mca, fe = punch_3d[5]
    assert np.all(np.abs(mca["force"] / fe["force"] - 1) <= 0.10)
