"""The main-job demo (``mca-fem demo --quick``): the crack starts at the notch tip and runs along
the notch line; the energy balance closes; the output folder is protected.

References: a notched brittle plate in mode-I tension cracks from the notch tip along the notch
line (symmetry); the energy book must balance the work put in by the grips to 1 %.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mca_fem import cli
from mca_fem.demo import SUMMARY, DemoParams, check_output_folder, run_demo
from mca_fem.io.automata import read_pvd, read_vtu
from mca_fem.io.energy import read_energy_csv

P = DemoParams.quick()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    import numba

    out = tmp_path_factory.mktemp("demo") / "out"
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # as `mca-fem demo` does by default
    try:
        summary = run_demo(out, P, progress=False)
    finally:
        numba.set_num_threads(threads)
    return out, summary


def test_outputs(demo):
    out, s = demo
    for name in ("damage.png", "energy.png", "energy.csv", "automata.pvd", SUMMARY):
        assert (out / name).is_file(), name
    assert json.loads((out / SUMMARY).read_text()) == json.loads(json.dumps(s))
    frames = read_pvd(out / "automata.pvd")
    assert len(frames) == s["vtu_frames"] >= P.frames
    assert frames[-1][0] == s["end_time_s"] >= P.t_end - s["dt_s"]
    assert s["steps"] == read_energy_csv(out / "energy.csv")["step"][-1]
    assert s["broken_pairs"] > 0 and s["fragments"] >= 2


def test_crack_starts_at_the_notch_tip_and_runs_along_the_notch_line(demo):
    out, s = demo
    r, (xt, yt) = P.radius, P.notch_tip
    first = s["first_break"]
    assert first is not None
    assert abs(first["x"] - xt) <= 3 * r and abs(first["y"] - yt) <= 3 * r, first
    pts, data = read_vtu(read_pvd(out / "automata.pvd")[-1][1])
    hit = data["damage"] > 0
    c = pts[hit].mean(axis=0)
    assert abs(c[1] - yt) <= 3 * r, f"damage centroid y = {c[1]:.5f} m, notch line {yt} m"
    assert pts[hit, 0].min() >= xt - 2 * r  # nothing breaks behind the tip
    assert pts[hit, 0].max() >= xt + 0.75 * (P.width - xt)  # the crack ran across the ligament
    # before it reaches the far edge (where it branches), the crack follows the notch line:
    # the crack faces (automata that lost at least 45 % of their bonds, i.e. separated) lie on
    # it; the short side branches of a fast crack only nick their neighbours (damage < 0.45;
    # measured: 96 % of the faces, 70 % of all damaged automata within 3 r of the line)
    faces = data["damage"] >= 0.45
    first_half = pts[faces, 0] <= xt + 0.5 * (P.width - xt)
    near_line = np.abs(pts[faces, 1][first_half] - yt) <= 3 * r
    assert near_line.mean() >= 0.85, f"only {near_line.mean():.0%} of the crack faces on the line"


def test_energy_balance_before_fracture(demo):
    """Until the first break the plate is elastic: kinetic + elastic = work of the grips to
    0.1 % once the grips are at speed (velocity Verlet: an O(dt^2) oscillation, large only
    relative to the tiny work of the first steps)."""
    out, s = demo
    e = read_energy_csv(out / "energy.csv")
    pre = (e["step"] < s["first_break"]["step"]) & (e["time"] >= P.ramp_time)
    assert pre.sum() >= 5
    rel = np.abs(e["residual"][pre]) / e["boundary"][pre]
    assert rel.max() <= 1e-3, rel.max()


def test_whole_run_residual_within_1_percent_of_boundary_work(demo):
    """Across the fracture too: kinetic + elastic + broken + friction + clipped = grip work."""
    e = demo[1]["energies_J_per_m"]
    assert abs(e["residual"]) <= 0.01 * e["boundary"]


def test_output_folder_is_protected(tmp_path, capsys):
    other = tmp_path / "someone-elses"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    for overwrite in (False, True):
        with pytest.raises(FileExistsError, match="no previous demo output"):
            check_output_folder(other, overwrite)
    assert cli.main(["demo", "--quick", "--out", str(other), "--overwrite"]) == 2
    assert "refusing" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me"

    previous = tmp_path / "previous"
    previous.mkdir()
    (previous / SUMMARY).write_text(json.dumps({"program": "mca-fem demo"}))
    (previous / "automata_00000.vtu").write_text("old")
    (previous / "mine.txt").write_text("not a demo file")
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        check_output_folder(previous, False)
    check_output_folder(previous, True)
    assert sorted(p.name for p in previous.iterdir()) == ["mine.txt"]  # only demo files removed

    fresh = tmp_path / "new" / "deep"
    assert check_output_folder(fresh, False).is_dir()


def test_default_demo_is_the_coupled_impact(tmp_path, capsys):
    """``mca-fem demo --quick`` (the main job's scene, reduced): a coupled run whose damage
    sits under the impact point, symmetric about it (the scene is symmetric: centroid within
    2 automaton diameters of x = W/2), starting at the contact (the top 2 mm hold damage);
    energy balance within 1 % of the input."""
    from mca_fem.demo import impact_scene

    out = tmp_path / "impact"
    assert cli.main(["demo", "--quick", "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "JIT" in printed and "damage.png" in printed
    s = json.loads((out / SUMMARY).read_text())
    assert s["mode"] == "coupled" and s["status"] == "completed" and s["jit_s"] > 0
    assert abs(s["residual_over_input"]) <= 0.01
    pts, data = read_vtu(read_pvd(out / "automata.pvd")[-1][1])
    n_body = s["zone_automata"]
    hit = data["damage"][:n_body] > 0
    assert hit.sum() > 20
    W = impact_scene(quick=True).geometry.args["L"]
    r = s["radius_m"]
    assert abs(pts[:n_body][hit, 0].mean() - 0.5 * W) <= 4 * r
    H = impact_scene(quick=True).geometry.args["H"]
    assert pts[:n_body][hit, 1].max() >= H - 2e-3
    assert (out / "damage.png").stat().st_size > 10_000
