"""``mca-fem restart``: a run stopped early and continued equals the run that never stopped.

Reference: the uninterrupted run of the same scene in the same mode. Tolerance: none -- the
largest |difference| of the automata positions, velocities and rotation rates and of the FE
displacement and velocity is 0.0, and ``energy.csv``, ``loads.csv`` and ``automata.pvd`` are
the same text. The disc-impact and fem runs are cut twice (Ctrl-C inside a step or
``stop_after_steps``, then ``stop_after_steps`` again), the punch run once; each is finished
from the command line or from Python.
Scenes: the disc impact on the glass plate at 20 m/s, all automata (fracture: pairs break
before and after each cut) and coupled (k = 2 subcycles); a frictional punch sliding on a
breaking block (a rigid wall); the bar in tension in ``fem`` mode. Bad input: exit code 2 and
the folder left as it was.
"""

from __future__ import annotations

import json
import signal
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mca_fem.cli import main as cli
from mca_fem.restart import restart
from mca_fem import run
from mca_fem.scene import Support, bar_in_tension, plate_impact

# summary keys that differ between a continued and an uninterrupted run by design
_RUN_KEYS = {"wall_s", "setup_s", "steps_per_s", "restarts", "restart", "fields"}


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


def _fields(res, mode: str) -> dict[str, np.ndarray]:
    if mode == "fem":
        return {"u": res.solver.state.u.x.array, "v": res.solver.state.v.x.array}
    mca = res.solver.mca if mode == "coupled" else res.solver
    out = {"x": mca.state.x, "v": mca.state.v, "omega": mca.state.om}
    if mode == "coupled":
        out.update(u=res.solver.fe.state.u.x.array, v_fe=res.solver.fe.state.v.x.array)
    return out


def _assert_same_run(ref, cont, mode: str, restarts: int = 2) -> None:
    assert ref.status == cont.status == "completed"
    a, b = _fields(ref, mode), _fields(cont, mode)
    diff = {k: float(np.abs(a[k] - b[k]).max()) for k in a}
    assert all(d == 0.0 for d in diff.values()), diff
    if mode != "fem":  # the contact-search schedule and the contact flag went on the same way
        ma, mb = (r.solver.mca if mode == "coupled" else r.solver for r in (ref, cont))
        assert (mb._next_search, mb._has_contacts) == (ma._next_search, ma._has_contacts)
    for name in ("energy.csv", "loads.csv", "automata.pvd"):
        if (ref.out / name).exists():
            assert (ref.out / name).read_text() == (cont.out / name).read_text(), name
    for key, value in ref.summary.items():
        if key == "zone" and value:  # a grown zone's block: its growth_wall_s is a timing
            value = {k: v for k, v in value.items() if k != "growth_wall_s"}
            assert {k: v for k, v in cont.summary[key].items() if k != "growth_wall_s"} == value
        elif key not in _RUN_KEYS:
            assert cont.summary[key] == value, key
    saved = json.loads((cont.out / "summary.json").read_text())
    assert saved["status"] == "completed" and saved["restarts"] == restarts
    assert not (cont.out / "checkpoint.npz").exists() and not (cont.out / "checkpoint").exists()


def _cli_restart(monkeypatch, out: Path):
    """``mca-fem restart out --no-progress`` (exit code 0); returns its Result."""
    import mca_fem.restart as mod

    real, got = mod.restart, []
    monkeypatch.setattr(mod, "restart", lambda *a, **k: got.append(real(*a, **k)) or got[-1])
    assert cli(["restart", str(out), "--no-progress"]) == 0
    return got[0]


def _ctrl_c_inside_a_step(monkeypatch, at_step: int) -> None:
    """Send SIGINT (once) from inside the force evaluation of the step that starts at step
    count ``at_step``."""
    from mca_fem.mca.solver import MCASolver

    real, sent = MCASolver._forces, []

    def forces(self):
        if self._stepping and self.state.step == at_step and not sent:
            sent.append(at_step)
            signal.raise_signal(signal.SIGINT)
        return real(self)

    monkeypatch.setattr(MCASolver, "_forces", forces)


def test_mca_fracture_run_continues_bit_for_bit(tmp_path, monkeypatch):
    """A 20 x 10 mm plate (1,033 automata): 258 pairs broken at the first cut (a Ctrl-C inside
    step 108, taken at the record of step 120), 404 at the second, 606 at the end."""
    impact = plate_impact(W=0.02, H=0.01, zone_w=0.01, zone_h=0.005, layer=1.5e-3, speed=20.0,
                          frames=3)
    ref = run(impact, "mca", tmp_path / "ref", progress=False)
    out = tmp_path / "cut"
    with monkeypatch.context() as m:
        _ctrl_c_inside_a_step(m, 107)
        first = run(impact, "mca", out, progress=False)
    assert first.status == "interrupted" and "Ctrl-C" in first.summary["message"]
    assert first.summary["steps"] == 120  # the next energy record after step 107
    assert first.summary["restart"]["available"] and first.summary["broken_pairs"] > 0
    assert (out / "scene.toml").exists() and (out / "checkpoint.npz").exists()
    second = restart(out, progress=False, stop_after_steps=100)
    assert second.status == "interrupted" and second.summary["steps"] == 220
    assert first.summary["broken_pairs"] < second.summary["broken_pairs"] < \
        ref.summary["broken_pairs"]
    final = _cli_restart(monkeypatch, out)
    _assert_same_run(ref, final, "mca")
    assert final.summary["vtu_frames"] == ref.summary["vtu_frames"]
    # the last VTU frame holds the final state too (float64, at the end time)
    from mca_fem.io.automata import pad3, read_pvd, read_vtu

    t_last, last = read_pvd(out / "automata.pvd")[-1]
    s = ref.solver.state
    assert t_last == s.t
    points, data = read_vtu(last)
    assert np.abs(points - pad3(s.x)).max() == 0.0
    assert np.abs(data["velocity"] - pad3(s.v)).max() == 0.0


def test_mca_sliding_punch_continues_bit_for_bit(tmp_path):
    """A rigid flat punch (a solver wall) with friction 0.3 pressing and sliding on a breaking
    block: the wall shear tractions and the punch force in loads.csv go on unchanged."""
    from mca_fem.scene import glass, punch_on_block

    scene = punch_on_block(material=glass(1e-3), speed=5.0, transits=6.0)
    punch = replace(scene.impactors[0], friction=0.3, velocity=(1.0, -5.0))
    scene = replace(scene, impactors=[punch])
    ref = run(scene, "mca", tmp_path / "ref", progress=False)
    assert ref.summary["broken_pairs"] > 0 and ref.summary["energies_J_per_m"]["friction"] > 0
    cut = run(scene, "mca", tmp_path / "cut", progress=False, stop_after_steps=100)
    assert cut.summary["steps"] == 100 and cut.summary["broken_pairs"] > 0
    final = restart(cut.out, progress=False)
    _assert_same_run(ref, final, "mca", restarts=1)
    assert np.abs(final.solver.state.wtau - ref.solver.state.wtau).max() == 0.0


def test_coupled_run_continues_bit_for_bit(tmp_path):
    """Coupled, k = 2 automaton steps per FE step (h/d = 2 in the layer): the FE acceleration
    carries the constraint force of the next opening kick, restored from coupler.npz."""
    scene = plate_impact(speed=20.0, frames=3, h_zone=1e-3)
    ref = _quiet(run, scene, "coupled", tmp_path / "ref", progress=False)
    assert ref.summary["subcycles"] == 2
    out = tmp_path / "cut"
    first = _quiet(run, scene, "coupled", out, progress=False, stop_after_steps=45)
    assert first.status == "interrupted" and first.summary["fe_steps"] == 50  # records: 10
    assert (out / "checkpoint" / "coupler.npz").exists()
    second = _quiet(restart, out, progress=False, stop_after_steps=60)
    assert second.summary["fe_steps"] == 110 and second.summary["restarts"] == 1
    final = _quiet(restart, out, progress=False)
    _assert_same_run(ref, final, "coupled")
    assert final.summary["fields"] == ["fields.bp", "fields_stress.bp", "fields-restart1.bp",
                                       "fields-restart1_stress.bp", "fields-restart2.bp",
                                       "fields-restart2_stress.bp"]


def test_grown_coupled_run_continues_bit_for_bit(tmp_path):
    """A coupled run whose zone grows (the demo's quick plate, breakable everywhere: several
    growth events with mesh refinement), cut at the record where the uninterrupted run first
    shows a growth event and again at the record where it shows the next one: the restarts
    rebuild the grown mesh and scene from the checkpoint (mca_fem.growth_restart) and end where
    the uninterrupted run ends. The cuts follow the run's own events (read from its records),
    not fixed step counts, so a change of the step in its last bits moves them with the events
    (a fixed cut at 150 FE steps came before the first event once the step was 2 % shorter)."""
    from mca_fem.demo import impact_scene
    from mca_fem.io.energy import read_energy_csv

    scene = impact_scene(quick=True)
    seen: list[tuple[float, int]] = []  # (t [s], growth events) at each record
    ref = _quiet(run, scene, "coupled", tmp_path / "ref", progress=False,
                 on_record=lambda cs: seen.append((cs.mca.state.t, int(cs.conversions))))
    rows = read_energy_csv(ref.out / "energy.csv")

    def step_at(t: float) -> int:  # the record's FE step count (energy.csv: step, time)
        return int(rows["step"][np.argmin(np.abs(rows["time"] - t))])

    grown = [(t, c) for t, c in seen if c > 0]
    assert grown, "the reference run has no growth event"
    t1, c1 = grown[0]
    later = [t for t, c in grown if c > c1]
    assert later, f"the reference run grows only at one record ({c1} events)"
    s1, s2 = step_at(t1), step_at(later[0])
    assert 0 < s1 < s2 < int(rows["step"][-1])
    out = tmp_path / "cut"
    first = _quiet(run, scene, "coupled", out, progress=False, stop_after_steps=s1)
    assert first.status == "interrupted" and first.summary["restart"]["available"]
    assert (out / "checkpoint" / "growth.npz").exists()
    second = _quiet(restart, out, progress=False, stop_after_steps=s2 - s1)
    assert second.status == "interrupted"
    final = _quiet(restart, out, progress=False)
    events = [r.summary["zone"]["conversions"] for r in (first, second, final)]
    print(f"growth events at the cuts (FE steps {s1}, {s2}) and the end:", events, "of",
          ref.summary["zone"])
    # the zone grew before the first cut and again after a restart
    assert events[0] == c1 and c1 < events[1] <= events[2] == ref.summary["zone"]["conversions"]
    _assert_same_run(ref, final, "coupled")


def test_fem_run_continues_bit_for_bit(tmp_path):
    scene = bar_in_tension(progress=False)
    ref = run(scene, "fem", tmp_path / "ref")
    out = tmp_path / "cut"
    assert run(scene, "fem", out, stop_after_steps=70).summary["steps"] == 80
    assert restart(out, stop_after_steps=40).summary["steps"] == 120
    _assert_same_run(ref, restart(out), "fem")


# --------------------------------------------------------------------------- bad input


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in sorted(folder.rglob("*"))}


def _refused(folder: Path, capsys, message: str, *extra: str) -> None:
    before = _snapshot(folder)
    assert cli(["restart", str(folder), "--no-progress", *extra]) == 2
    assert message in capsys.readouterr().err
    assert _snapshot(folder) == before, "a refused restart wrote something"


def test_bad_input_is_refused_and_nothing_is_written(tmp_path, capsys):
    scene = bar_in_tension(progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    _refused(empty, capsys, "no summary.json")
    assert cli(["restart", str(tmp_path / "missing")]) == 2
    other = tmp_path / "other"
    other.mkdir()
    (other / "summary.json").write_text('{"program": "someone else"}')
    _refused(other, capsys, "is not the summary of a run of 'mca-fem run'")

    done = run(scene, "fem", tmp_path / "done")
    _refused(done.out, capsys, "the run completed")

    cut = run(scene, "fem", tmp_path / "cut", stop_after_steps=20)
    reached = cut.summary["end_time_s"]
    _refused(cut.out, capsys, "must be a time after the one the run reached", "--end-time",
             repr(0.5 * reached))
    summary = json.loads((cut.out / "summary.json").read_text())
    (cut.out / "summary.json").write_text(json.dumps(dict(summary, status="unstable")))
    _refused(cut.out, capsys, "went unstable")
    (cut.out / "summary.json").write_text(json.dumps(summary))
    for f in (cut.out / "checkpoint").iterdir():
        f.unlink()
    (cut.out / "checkpoint").rmdir()
    _refused(cut.out, capsys, "the checkpoint 'checkpoint' is missing")

    # a history given as a Python function: no scene.toml, and summary.json says why
    ramp = Support("right", "velocity", [0.5, 0.0], lambda t: min(1.0, t / 1e-5))
    fn = run(replace(scene, supports=[scene.supports[0], ramp]), "fem", tmp_path / "fn",
             stop_after_steps=20)
    assert fn.status == "interrupted" and not (fn.out / "scene.toml").exists()
    assert not fn.summary["restart"]["available"]
    assert "history given as a function" in fn.summary["restart"]["reason"]
    _refused(fn.out, capsys, "cannot be restarted: the scene cannot be written")


def test_second_ctrl_c_stops_at_once_and_is_not_offered(tmp_path, monkeypatch):
    """A KeyboardInterrupt raised inside the run (what a second Ctrl-C does) stops it at once
    with a checkpoint, as before restart existed, but marks it not restartable."""
    from mca_fem.fem.explicit import ExplicitSolver

    real, calls = ExplicitSolver.run, {"n": 0}

    def interrupt(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(ExplicitSolver, "run", interrupt)
    res = run(bar_in_tension(progress=False), "fem", tmp_path / "hard")
    assert res.status == "interrupted" and res.summary["checkpoint"]
    assert not res.summary["restart"]["available"]
    assert "second Ctrl-C" in res.summary["restart"]["reason"]
    with pytest.raises(ValueError, match="cannot be restarted"):
        restart(res.out)


def test_end_time_option_moves_the_end(tmp_path):
    """``--end-time`` (here earlier than the scene's, later than the stop): the run ends there
    and ``scene.toml`` says so."""
    from mca_fem.case import load_case

    scene = bar_in_tension(progress=False)
    cut = run(scene, "fem", tmp_path / "cut", stop_after_steps=20)
    t_end = 0.5 * (cut.summary["end_time_s"] + scene.end_time)
    assert cli(["restart", str(cut.out), "--no-progress", "--end-time", repr(t_end)]) == 0
    summary = json.loads((cut.out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["requested_end_time_s"] == t_end
    assert abs(summary["end_time_s"] - t_end) <= summary["dt_s"]
    assert load_case(cut.out / "scene.toml").end_time == t_end
