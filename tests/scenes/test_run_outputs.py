"""run(): the output folder, its files (parsed back), clean stops, and the checks of a scene
against its mesh (group names, impactor position)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from mca_fem.io.automata import read_pvd, read_vtu
from mca_fem.io.energy import read_energy_csv
from mca_fem import run
from mca_fem.scene import FlatPunch, Load, Support, bar_in_tension, glass

PNG = b"\x89PNG\r\n\x1a\n"


def _small(**kw):
    """A 24 x 4 mm bar at r = 0.5 mm (~220 automata), two transits: well under a second."""
    return bar_in_tension(radius=5e-4, transits=2, ramp_transits=1, progress=False, **kw)


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    """The small bar with a pressure on 'top' and a traction on 'bottom' as well."""
    scene = replace(_small(), loads=[Load("top", "pressure", 2e6, [[0, 0], [1e-6, 1]]),
                                     Load("bottom", "traction", [1e6, -1e6])])
    out = tmp_path_factory.mktemp("loaded")
    return scene, run(scene, out=out)


def test_output_files_present_and_parseable(loaded):
    scene, res = loaded
    out = res.out
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["program"] == "mca-fem run"
    for key in ("end_time_s", "steps", "wall_s", "energies_J_per_m", "residual_over_input",
                "broken_pairs", "fragments", "fragment_sizes", "peak_loads_N_per_m"):
        assert key in s
    assert s["end_time_s"] == pytest.approx(scene.end_time, abs=res.solver.dt)
    assert set(s["peak_loads_N_per_m"]) == {"left", "right", "top", "bottom"}
    frames = read_pvd(out / "automata.pvd")
    assert len(frames) == s["vtu_frames"] >= 2 and frames[-1][0] == pytest.approx(
        s["end_time_s"])
    pts, data = read_vtu(frames[-1][1])
    assert pts.shape == (s["automata"], 3) and data["damage"].shape == (s["automata"],)
    e = read_energy_csv(out / "energy.csv")
    assert e["residual"][-1] == pytest.approx(s["energies_J_per_m"]["residual"])
    header = (out / "loads.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "right_force_x" in header and "top_disp_y" in header
    for png in ("damage.png", "energy.png", "load_displacement.png"):
        assert (out / png).read_bytes()[:8] == PNG
    assert abs(s["residual_over_input"]) < 1e-4


def test_pressure_and_traction_totals_are_exact(loaded):
    """Loads become forces on the nearest automata; the totals are p L and t L exactly
    (pressure on 'top': -p L along y; traction (1, -1) MPa on 'bottom')."""
    scene, res = loaded
    L = scene.geometry.args["L"]
    a = res.loads
    assert a["top_force_y"][-1] == pytest.approx(-2e6 * L, rel=1e-12)
    assert a["top_force_x"][-1] == pytest.approx(0.0, abs=1e-9 * 2e6 * L)
    assert a["bottom_force_x"][-1] == pytest.approx(1e6 * L, rel=1e-12)
    assert res.summary["energies_J_per_m"]["external"] != 0


def test_output_folder_rules(tmp_path, loaded):
    scene, _ = loaded
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="holds no previous run"):
        run(scene, out=other, overwrite=True)
    first = run(_small(), out=tmp_path / "a")
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        run(_small(), out=first.out)
    (first.out / "keep.txt").write_text("not an output")
    again = run(_small(), out=first.out, overwrite=True)
    assert again.status == "completed" and (first.out / "keep.txt").exists()


def test_ctrl_c_stops_cleanly_with_a_checkpoint(tmp_path, monkeypatch):
    from mca_fem.mca.solver import MCASolver

    calls = {"n": 0}
    real = MCASolver.check_stability

    def interrupt(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(MCASolver, "check_stability", interrupt)
    res = run(_small(), out=tmp_path / "stop")
    assert res.status == "interrupted" and "Ctrl-C" in res.summary["message"]
    assert (tmp_path / "stop" / "checkpoint.npz").exists()
    assert res.summary["end_time_s"] < res.summary["requested_end_time_s"]
    step = res.solver.state.step
    res.solver.step(5)
    res.solver.restore(tmp_path / "stop" / "checkpoint.npz")
    assert res.solver.state.step == step


def test_instability_stops_cleanly(tmp_path, monkeypatch):
    from mca_fem.mca import solver as S

    def unstable(self, *a, **k):
        path = self.save(self.checkpoint_dir / f"unstable-step{self.state.step}.npz")
        raise S.UnstableRunError("MCA run unstable (test)", path)

    monkeypatch.setattr(S.MCASolver, "check_stability", unstable)
    res = run(_small(), out=tmp_path / "boom")
    assert res.status == "unstable" and res.summary["checkpoint"].endswith(".npz")
    assert (tmp_path / "boom" / "summary.json").exists()


@pytest.mark.parametrize("change, message", [
    (dict(supports=[Support("west")]), "boundary group 'west' not found in"),
    (dict(loads=[Load("north", "pressure", 1.0)]), "boundary group 'north' not found"),
    (dict(materials={"steel": glass()}), "cell group 'steel' not found"),
    (dict(supports=[Support("right", "velocity", [1.0, 0, 0])]), "the mesh is 2D"),
    (dict(impactors=[FlatPunch([0.01, 0.002], [0, -1], [0, -1])]), "cuts into the body"),
    (dict(impactors=[FlatPunch([0.01, 0.01], [0, -1], [0, 1])]), "does not move the face"),
    (dict(impactors=[FlatPunch([0.01, 0.5], [0, -1], [0, -1])]),
     "is outside the domain and does not reach it"),
])
def test_scene_checked_against_the_mesh(tmp_path, change, message):
    scene = replace(_small(), **change)
    with pytest.raises(ValueError) as err:
        run(scene, out=tmp_path / "x")
    assert message in str(err.value)
    if "not found" in message:  # lists the groups found
        assert "'left' (dim 1)" in str(err.value) and "'domain' (dim 2)" in str(err.value)
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_impactor_touching_automata_is_refused(tmp_path):
    """A face on the mesh boundary when automata are centred on it: they would start pressed
    into the punch by a radius."""
    H = 6 * math.sqrt(3) * 5e-4  # the top hex row lies on y = H
    scene = replace(_small(H=H), impactors=[FlatPunch([0, H], [0, -1], [0, -1])])
    with pytest.raises(ValueError, match="less than the radius"):
        run(scene, out=tmp_path / "x")


def test_modes(tmp_path):
    with pytest.raises(ValueError, match="mode 'coupled' needs mca.zone"):
        run(_small(), mode="coupled", out=tmp_path / "c")  # the bar has no MCA zone
    with pytest.raises(ValueError, match="mode must be one of"):
        run(_small(), mode="dem", out=tmp_path / "d")


def test_cli_run(tmp_path, capsys):
    from mca_fem.case import dump_case
    from mca_fem.cli import main

    case = tmp_path / "bar.toml"
    case.write_text(dump_case(_small()))
    assert main(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert "completed" in capsys.readouterr().out
    assert main(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["run", str(case), "--out", str(tmp_path / "o"), "--no-progress",
                 "--overwrite"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(dump_case(_small()).replace("end_time", "end_tim"))
    assert main(["run", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "unknown key 'end_tim'" in capsys.readouterr().err
    assert np.all(np.isfinite(read_energy_csv(tmp_path / "o" / "energy.csv")["kinetic"]))
