"""Ctrl-C outside the clean stop, and what a run says while it starts.

* A Ctrl-C during set-up (here a SIGINT raised from inside the solver build, where gmsh, SciPy
  and the kernels' first compilation run) ends ``mca-fem run``, ``restart`` and ``demo`` with
  one line on stderr, exit code 130, and no half-written folder: a folder the command created
  is removed, an empty one that existed stays (empty), a previous run's folder is unchanged
  (every file's mtime and size).
* A second Ctrl-C stops at once inside a step (a KeyboardInterrupt raised from the automata
  step, inside a chunk of FE steps and inside an FE step of k = 2 automaton steps):
  summary.json's ``steps`` and ``end_time_s`` are of one state, end_time = steps · dt to
  round-off (reference: the automata solver's own step and time).
* Without a terminal the progress is printed as whole lines; a cold Numba cache is told
  before the kernels compile.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path


from mca_fem import run
from mca_fem.cli import main as cli
from mca_fem.scene import bar_in_tension, plate_impact

REPO = Path(__file__).resolve().parents[2]
CASE = REPO / "examples" / "cases" / "bar_tension.toml"


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in sorted(folder.rglob("*"))}


def _sigint_in_build(monkeypatch, module: str = "mca_fem.runner.automata_setup",
                     name: str = "build_mca") -> None:
    """A Ctrl-C from inside the automata build: the KeyboardInterrupt the default SIGINT
    handler raises, raised in the test's own thread (a real SIGINT goes to the process's main
    thread, which under pytest-xdist is the worker's I/O loop, not the test: it crashed the
    worker in 2 of 4 suite runs)."""
    import importlib

    mod = importlib.import_module(module)
    getattr(mod, name)  # the build function exists

    def build(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(mod, name, build)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_ctrl_c_during_set_up_of_run_leaves_no_folder(tmp_path, monkeypatch, capsys):
    _sigint_in_build(monkeypatch)
    new = tmp_path / "new" / "run"
    assert cli(["run", str(CASE), "--out", str(new), "--no-progress"]) == 130
    assert _one_line(capsys) == ("mca-fem run: stopped by Ctrl-C during set-up; nothing was "
                                 "written")
    assert not new.exists()  # created by the run: removed (its parent, made too, may stay)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli(["run", str(CASE), "--out", str(empty), "--no-progress"]) == 130
    assert "nothing was written" in _one_line(capsys)
    assert empty.is_dir() and not any(empty.iterdir())  # existed: left as it was


def test_ctrl_c_during_set_up_of_restart_and_demo(tmp_path, monkeypatch, capsys):
    scene = bar_in_tension(radius=5e-4, transits=2, ramp_transits=1, progress=False)
    cut = run(scene, "mca", tmp_path / "cut", stop_after_steps=20)
    assert cut.status == "interrupted" and cut.summary["restart"]["available"]
    before = _snapshot(cut.out)
    capsys.readouterr()
    with monkeypatch.context() as m:
        _sigint_in_build(m)
        assert cli(["restart", str(cut.out), "--no-progress"]) == 130
    assert _one_line(capsys) == ("mca-fem restart: stopped by Ctrl-C during set-up; nothing "
                                 "was written")
    assert _snapshot(cut.out) == before  # a previous run's folder is not touched
    # the demo: Ctrl-C while it compiles its kernels on a tiny plate
    with monkeypatch.context() as m:
        _sigint_in_build(m, "mca_fem.demo", "_warm_up")
        demo = tmp_path / "demo"
        assert cli(["demo", "--scene", "notched", "--quick", "--out", str(demo),
                    "--no-progress"]) == 130
    assert "mca-fem demo: stopped by Ctrl-C during set-up; nothing was written" in \
        capsys.readouterr().err
    assert not demo.exists()


def test_second_ctrl_c_inside_a_coupled_step_reports_one_state(tmp_path, monkeypatch):
    """k = 2 automaton steps per FE step, records every 10 FE steps: the KeyboardInterrupt
    comes inside automaton step 34 (the second of FE step 17, inside the chunk of FE steps
    10-20): 33 automaton steps and 16 FE steps are done."""
    from mca_fem.mca.solver import MCASolver

    real, hit = MCASolver.step, []

    def step(self, n=1):
        if self.state.step == 33 and not hit:
            hit.append(self.state.t)
            raise KeyboardInterrupt
        return real(self, n)

    monkeypatch.setattr(MCASolver, "step", step)
    scene = plate_impact(speed=20.0, frames=3, h_zone=1e-3, end_time=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(scene, "coupled", tmp_path / "hard", progress=False)
    s = json.loads((tmp_path / "hard" / "summary.json").read_text())
    assert s["subcycles"] == 2 and res.status == "interrupted"
    assert not s["restart"]["available"] and "second Ctrl-C" in s["restart"]["reason"]
    assert (s["steps"], s["fe_steps"]) == (33, 16)
    assert s["end_time_s"] == hit[0] == res.solver.mca.state.t
    assert abs(s["end_time_s"] - s["steps"] * s["dt_mca_s"]) < 1e-9 * s["dt_mca_s"] * 33
    assert f"t = {s['end_time_s']:.6g} s" in s["message"]


def test_second_ctrl_c_inside_an_mca_step_reports_one_state(tmp_path, monkeypatch):
    from mca_fem.mca.solver import MCASolver

    real, hit = MCASolver._forces, []

    def forces(self):
        if self._stepping and self.state.step == 27 and not hit:
            hit.append(self.state.t)
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(MCASolver, "_forces", forces)
    scene = bar_in_tension(radius=5e-4, transits=2, ramp_transits=1, progress=False)
    res = run(scene, "mca", tmp_path / "hard")
    s = res.summary
    assert res.status == "interrupted" and not s["restart"]["available"]
    assert s["steps"] == 27 and s["end_time_s"] == hit[0]
    assert abs(s["end_time_s"] - 27 * s["dt_s"]) < 1e-9 * s["dt_s"] * 27


def test_plain_progress_lines_without_a_terminal(capsys):
    from mca_fem.io.progress import RunProgress

    with RunProgress(1e-5, True, "bar", plain=True) as bar:
        for i in range(1, 18):
            bar.update(i * 0.05e-5, 1234.0, -1e-8, 3)  # records every 5 %, stopped at 85 %
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 9, lines  # 10 %, 20 %, ..., 80 %, and where it stopped
    assert lines[0].startswith("bar: t = 1.000 / 10.000 µs ( 10 %), 1234 steps/s, residual "
                               "-1.00e-08, broken 3, elapsed 0 s, ETA 0 s")
    assert lines[-1].startswith("bar: t = 8.500 / 10.000 µs ( 85 %)")
    assert all(len(ln) < 120 for ln in lines)
    with RunProgress(1e-5, False, "off", plain=True) as bar:
        bar.update(1e-5, 1.0, 0.0, 0)
    assert capsys.readouterr().out == ""


def test_run_in_a_log_file_prints_lines_and_the_cold_cache_notice(tmp_path):
    """An empty Numba cache is told cold (in a fresh process), a warm one not; ``mca-fem run``
    with stdout to a file prints its progress as whole lines (no bar)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    code = ("from mca_fem.io.progress import kernels_cold; import sys; "
            "sys.exit(0 if kernels_cold(2) and kernels_cold(3) else 1)")
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 0
    from mca_fem.io.progress import kernels_cold

    run(bar_in_tension(radius=5e-4, transits=1, ramp_transits=1, progress=False), "mca",
        tmp_path / "warm")  # this process's cache is warm now
    assert not kernels_cold(2)
    log = tmp_path / "log.txt"
    with log.open("w") as f:
        done = subprocess.run([sys.executable, "-m", "mca_fem.cli", "run", str(CASE), "--out",
                               str(tmp_path / "bar")], stdout=f, stderr=subprocess.STDOUT,
                              env=dict(os.environ), timeout=600)
    text = log.read_text()
    assert done.returncode == 0, text
    lines = text.splitlines()
    progress = [ln for ln in lines if ln.startswith("bar_tension: t = ")]
    assert 5 <= len(progress) <= 11 and "(100 %)" in progress[-1], text
    assert all(len(ln) < 120 for ln in progress), text
    # warm here (checked above); were a kernel's source edited meanwhile, the notice would come
    # first, before any progress
    notice = [i for i, ln in enumerate(lines) if ln.startswith("compiling the automata")]
    assert notice in ([], [0]), text


def test_cold_cache_notice_comes_before_the_run(tmp_path, monkeypatch, capsys):
    import mca_fem.io.progress as progress

    monkeypatch.setattr(progress, "kernels_cold", lambda dim: True)
    run(bar_in_tension(radius=5e-4, transits=1, ramp_transits=1, progress=False), "mca",
        tmp_path / "bar")
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("compiling the automata kernels (first run only, ~20 s"), out
    assert (tmp_path / "bar" / "summary.json").exists()
