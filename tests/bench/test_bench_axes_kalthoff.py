"""The new axes of ``mca-fem bench stability`` (FE size h/d and layer width, on the coupled
mode's gmsh-group strip) and the Kalthoff–Winkler rows of ``mca-fem bench chart``, on the
quick paths. Nothing here depends on speed.

What is checked, with the measured values the tolerances rest on:

- stability axes (T = 60 Δt_crit,MCA, ratios 0.5 and 1.2 of Δt_crit(k)): the default point
  (h/d = 1, layer 4 d, k = 1) is stable at 0.5 with the common step's exact book (measured
  residual 4e-9; tolerance 1e-6) and a small time-step error (1.6e-4; < 1e-2), and blows up
  at 1.2 (E = 4.3 E0 at FE step 20); at h/d = 8 the coupled mode subcycles (k = 4 measured:
  the FE limit, 4.7e-7 s, grows with h; the automata's is 1.17e-7 s) and the run at 0.5 is
  stable with the multi-rate book's bounded oscillation (3e-4; < 1e-2); its pure-zone automata
  differ more from the default point's reference than the default point's own run does (4.9e-2
  against 1.4e-4; checked: more than 3 x): the coarse FE carries the pulse less well; a 1 d
  layer (below the coupled mode's 2 d) is built only in the explicit unsafe mode, is marked
  so, and is refused with the coupled mode's own message without it;
- Kalthoff–Winkler, the quick suite (one lattice orientation, r = 1 and 0.75 mm): the rows are
  there (reference, all-MCA, coupled), every run completes, the crack angle to the notch line
  runs along the quick lattice's 60° rows (within 1°; measured 60.00° in both modes; the
  experiment's 60–75°, validation.md, needs the full suite's four orientations) and matches
  the finer all-MCA reference (relative error <= 0.02, measured 0), the coupled plate has fewer automata than 0.7 of the all-MCA one
  (1,469 of 2,879) and the energy book closes within 2 % of the input (measured 5e-4);
- the turned Kalthoff–Winkler mesh keeps its groups where the plate's frame puts them (1e-9 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.bench import chart, kalthoff, stability
from mca_fem.bench import stability_axes as AX

AXES = AX.AxisPlan(h_over_d=(1.0, 8.0), layers_d=(1.0,), ratios=(0.5, 1.2), t_end=60.0,
                   ref_ratio=0.25)


@pytest.fixture(scope="module")
def stab():
    plan = stability.Plan(ratios=(0.5,), ks=(1,), layers=(), layer_ks=(), t_end=60.0,
                          ref_ratio=0.25, axes=AXES)
    return stability.collect(plan, quick=True, quiet=True)


def _axis_run(res: dict, h: float, w: float, ratio: float) -> dict:
    hit = [r for r in res["axes"]["runs"] if (r["h_over_d"], r["layer_d"], r["ratio_nominal"])
           == (h, w, ratio)]
    assert len(hit) == 1
    return hit[0]


def test_default_point_stable_below_and_unstable_above_the_limit(stab):
    ok, bad = _axis_run(stab, 1.0, 4.0, 0.5), _axis_run(stab, 1.0, 4.0, 1.2)
    assert ok["status"] == "stable" and ok["steps"] == ok["steps_planned"]
    assert ok["k"] == 1 and not ok["unsafe"]
    assert ok["energy_residual"] < 1e-6
    assert 0 < ok["error"] < 1e-2
    assert 0.95 < ok["h_over_d_measured"] < 1.2 and ok["layer_d_measured"] == pytest.approx(4.0)
    assert bad["status"] == "unstable" and bad["steps"] < bad["steps_planned"]
    assert math.isnan(bad["error"])
    # (the map's "largest stable" entry was compared with the run it is copied from; the limit
    # itself is checked against 1.0 / 1.02 dt_crit in test_bench_scaling_stability.py)


def test_coarse_fe_subcycles_and_changes_the_zone_answer(stab):
    coarse, fine = _axis_run(stab, 8.0, 4.0, 0.5), _axis_run(stab, 1.0, 4.0, 0.5)
    assert coarse["k"] >= 2 and coarse["h_over_d_measured"] > 4.0
    assert coarse["dt_crit_fe"] > 2 * coarse["dt_crit_mca"]
    assert coarse["status"] == "stable" and coarse["energy_residual"] < 1e-2
    assert coarse["automata"] == fine["automata"]  # the same zone and layer automata
    assert coarse["zone_error"] > 3 * fine["zone_error"] > 0


def test_narrow_layer_only_in_the_unsafe_mode(stab, tmp_path):
    from mca_fem import coupled_run

    narrow = _axis_run(stab, 1.0, 1.0, 0.5)
    assert narrow["unsafe"] and narrow["status"] == "stable"
    assert narrow["layer_d_measured"] == pytest.approx(1.0, rel=0.05)
    assert coupled_run.MIN_LAYER_DIAMETERS == 2.0  # the limit is back after the build
    safe = AX.AxisPlan(h_over_d=(), layers_d=(1.0,), ratios=(0.5,), unsafe=False)
    lay = AX.Layout(1.0, 1.0, tmp_path)
    run = AX.run_point(lay, "layer", 1, 0.5, safe)
    assert run.status == "refused" and run.note.startswith("mca.layer:")


def test_axes_in_the_csv_and_the_figure(stab, tmp_path):
    rows = stability.csv_rows(stab)
    assert len(rows) == len(stab["runs"]) + len(stab["axes"]["runs"])
    assert {r["axis"] for r in rows} == {"strip", "h_over_d", "layer"}
    csv = stability.O.write_csv(rows, tmp_path / "map.csv")
    header = csv.read_text().splitlines()[0].split(",")
    for col in ("axis", "h_over_d", "h_over_d_measured", "layer_d_measured", "unsafe",
                "zone_error"):
        assert col in header
    assert csv.read_text().count("\n") == len(rows) + 1
    assert stability.plot(stab, tmp_path / "map.png").stat().st_size > 1000


def test_plans_cover_the_issue_axes():
    assert set(AX.FULL.h_over_d) == {1.0, 2.0, 4.0, 8.0}
    assert set(AX.FULL.layers_d) == {1.0, 2.0, 3.0, 4.0, 6.0}
    assert min(AX.FULL.ratios) <= 0.25 and max(AX.FULL.ratios) >= 1.2
    assert stability.QUICK.axes is AX.QUICK and stability.FULL.axes is AX.FULL
    assert len(chart.FULL.kw_radii) >= 4 and len(chart.FULL.kw_zones) >= 2
    assert chart.FULL.kw_ref < min(chart.FULL.kw_radii)


# --------------------------------------------------------------------------- Kalthoff-Winkler


@pytest.fixture(scope="module")
def kw(tmp_path_factory):
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return chart.run_kalthoff(chart.QUICK, tmp_path_factory.mktemp("kw"), lambda r: None)
    finally:
        numba.set_num_threads(threads)


def test_kalthoff_rows_of_the_quick_suite(kw):
    q = chart.QUICK
    assert all(r["problem"] == "kalthoff" for r in kw)
    refs = [r for r in kw if r["reference"]]
    assert len(refs) == 1 and refs[0]["mode"] == "mca" and refs[0]["error"] == 0.0
    assert refs[0]["radius_mm"] == pytest.approx(q.kw_ref * 1e3)
    assert len(kw) == 1 + len(q.kw_radii) * (1 + len(q.kw_zones))
    for r in kw:
        assert r["status"] == "completed", r
        print(f"{r['mode']:8s} r = {r['radius_mm']:.2f} mm, reference {r['reference']}: angle "
              f"{r['angle_deg']:.2f} deg ({r['angles_deg']}), error {r['error']:.3f}")
        # the quick lattice (one orientation) has rows at 60 deg to the notch line and the
        # crack runs along them (measured 60.00 in every run); the experiment's 60-75 deg
        # (validation.md) needs the four orientations of the full suite
        assert abs(r["angle_deg"] - 60.0) <= 1.0, r
        # against the finer all-MCA reference run (r = 0.75 mm): the same angle (measured
        # error 0.000); a crack one lattice direction off would be 0 or 120 deg
        assert r["error"] <= 0.02, r
        assert abs(r["energy_residual"]) <= 0.02
        assert len(r["angles_deg"].split("/")) == len(q.kw_rotations)
    for rad in q.kw_radii:
        mca = next(r for r in kw if r["mode"] == "mca" and not r["reference"]
                   and r["radius_mm"] == pytest.approx(rad * 1e3))
        for c in (r for r in kw if r["mode"] == "coupled"
                  and r["radius_mm"] == pytest.approx(rad * 1e3)):
            # the zone grows with the crack across this small plate, each event by the
            # crack's reach (zone_reach, at most 5 % of the plate along the crack): measured
            # 1,469 of the all-MCA 2,879 automata at r = 1 mm (0.51; 0.72 with the events
            # widened to a quarter of the zone, 0.55 before them)
            print(f"coupled r = {rad * 1e3:g} mm: {c['automata']} of {mca['automata']} "
                  f"automata ({c['automata'] / mca['automata']:.3f})")
            assert 0 < c["automata"] < 0.7 * mca["automata"] and c["dofs"] > 0
    g = chart.gains(kw)
    assert "kalthoff_coupled_speedup" in g and g["kalthoff_time_ratio_by_r"]


def test_kalthoff_panel_in_the_chart(kw, tmp_path):
    png = chart.plot(kw, tmp_path / "chart.png", "test machine")
    assert png.stat().st_size > 1000


def test_turned_plate_keeps_its_groups():
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    from mca_fem.meshes.scenes import kalthoff_winkler_turned

    from mca_fem.fem.geometry import load
    from mca_fem.mca.geometry_fill import facet_coordinates

    theta = -30.0
    geo = load(kalthoff_winkler_turned(theta, 5e-3, h_zone=None, notch_width=1e-3, zone=None,
                                       layer=0.0))
    back = kalthoff._turn(-theta)  # into the plate's frame
    xf, _ = facet_coordinates(geo, "impact")
    p = xf.reshape(-1, 2) @ back.T
    assert np.abs(p[:, 0]).max() < 1e-9 and p[:, 1].max() <= 0.025 - 0.5e-3 + 1e-9
    xf, _ = facet_coordinates(geo, "notch")
    p = xf.reshape(-1, 2) @ back.T
    assert p[:, 0].max() == pytest.approx(0.05, abs=1e-9)
    assert np.abs(p[:, 1] - 0.025).max() <= 0.5e-3 + 1e-9
