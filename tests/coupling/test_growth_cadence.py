"""Growth on by default (issue 14, item 5) and the growth check's cadence.

* ``mca.grow`` absent (None, "auto") resolves when the run is built
  (:func:`mca_fem.scene_parts.growth_on`): on in coupled mode for a breakable material or a
  projectile / impactor, off otherwise; an explicit value wins; a wrong value names the key.
* The triggers are judged after every FE step by a pre-check and on their own cadence
  (:mod:`mca_fem.runner.growth_watch`), not at the records: a run that records rarely grows
  its zone at the same times as one that records often, and breaks the pairs the all-MCA run
  of the same plate breaks.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import pytest

from mca_fem.case import CaseError, dump_case, parse_case
from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.scene import MCASettings, plate_impact
from mca_fem.scene_parts import growth_on


def _plate(**kw):
    """The small disc-impact plate of tests/coupling/test_zone_growth.py, breakable
    everywhere (the all-MCA reference then breaks where the coupled run may)."""
    sc = plate_impact(W=0.024, H=0.012, zone_w=0.008, zone_h=0.004, layer=1e-3, radius=2.5e-4,
                      h=1.5e-3, R=0.75e-3, speed=20.0, frames=1, **kw)
    glass = sc.materials["mca_zone"]
    return replace(sc, materials={n: glass for n in sc.materials})


def test_grow_auto_resolution():
    """None resolves by the scene: breakable material or projectile -> on (coupled only);
    an elastic body without impactors -> off; True / False always win."""
    sc = _plate(end_time=1e-6)
    auto = replace(sc, mca=replace(sc.mca, grow=None))
    assert growth_on(auto, "coupled") is True
    assert growth_on(auto, "mca") is False and growth_on(auto, "fem") is False
    assert growth_on(replace(sc, mca=replace(sc.mca, grow=False)), "coupled") is False
    elastic = Material(E=70e9, nu=0.22, rho=2500.0)
    plain = replace(auto, materials={n: elastic for n in sc.materials})
    assert growth_on(plain, "coupled") is True  # the disc: contact must meet automata
    assert growth_on(replace(plain, projectiles=()), "coupled") is False
    unbreakable = replace(elastic, strength=Fracture("none"))
    assert growth_on(replace(plain, projectiles=(), materials={
        n: unbreakable for n in sc.materials}), "coupled") is False
    assert growth_on(replace(plain, projectiles=(), mca=replace(plain.mca, grow=True)),
                     "coupled") is True
    with pytest.raises(ValueError, match=r"mca\.grow must be true, false or absent"):
        MCASettings(radius=1e-4, grow="yes")


def test_grow_auto_in_case_files():
    """A case file without ``grow`` (or ``grow = "auto"``) gives None; true / false stay; a
    wrong value is refused naming the key; the written case omits the auto default."""
    sc = _plate(end_time=1e-6)
    text = dump_case(replace(sc, mca=replace(sc.mca, grow=None)))
    assert "grow =" not in text
    assert parse_case(text).mca.grow is None
    assert parse_case(text.replace("[mca]\n", '[mca]\ngrow = "auto"\n')).mca.grow is None
    assert parse_case(text.replace("[mca]\n", "[mca]\ngrow = false\n")).mca.grow is False
    with pytest.raises(CaseError, match=r"mca\]\.grow must be a boolean or \"auto\""):
        parse_case(text.replace("[mca]\n", '[mca]\ngrow = "sometimes"\n'))


def _growth_times(monkeypatch) -> list[float]:
    """The times [s] of the growth events of the runs that follow (the stepper's _grow)."""
    from mca_fem.runner.steppers import CoupledStepper

    times: list[float] = []
    grow = CoupledStepper._grow

    def logged(self):
        grew = grow(self)
        if grew:
            times.append(self.t)
        return grew

    monkeypatch.setattr(CoupledStepper, "_grow", logged)
    return times


def test_rare_records_grow_as_frequent_ones(tmp_path, monkeypatch):
    """The cone crack of the small plate crosses the first zone's layer: with records every
    5 automaton steps and with one record only (energy_every above the run's steps) the zone
    grows at the same times (the same FE steps: the cadence does not depend on the records)
    and the broken pairs agree with the all-MCA run of the same plate within 10 %."""
    import mca_fem

    sc = _plate(end_time=8e-6)
    sc = replace(sc, mca=replace(sc.mca, grow=None, grow_margin=3.0))
    times = _growth_times(monkeypatch)
    events, pairs = {}, {}
    for every in (5, 100000):
        run = replace(sc, output=replace(sc.output, energy_every=every))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = mca_fem.run(run, "coupled", tmp_path / f"e{every}", progress=False).summary
        assert s["status"] == "completed" and s["zone"]["grow"] is True
        events[every], pairs[every] = list(times), s["broken_pairs"]
        times.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = mca_fem.run(sc, "mca", tmp_path / "mca", progress=False).summary["broken_pairs"]
    dt = s["dt_fe_s"]
    print(f"growth times [us]: frequent {[t * 1e6 for t in events[5]]}, "
          f"rare {[t * 1e6 for t in events[100000]]}; broken pairs {pairs} against all-MCA "
          f"{ref}")
    assert len(events[5]) >= 1 and len(events[5]) == len(events[100000])
    for a, b in zip(events[5], events[100000]):
        assert abs(a - b) <= 1.5 * dt  # within one check interval (one FE step)
    for every in (5, 100000):
        assert pairs[every] == pytest.approx(ref, rel=0.10)


def test_contact_look_ahead_is_the_same_time_for_any_k(tmp_path):
    """The contact trigger looks a projectile ahead by the same time interval with element
    groups (mca.fine_ratio = 2: an FE step is k automaton steps) as with one FE step: the
    distance reach × |v| of the look-ahead is lookahead automaton steps of travel in both
    (before it was lookahead FE steps: k times farther with groups)."""
    import numpy as np

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.zone_growth import GrowthSettings, contact_reach

    sc = _plate(end_time=1e-6)
    settings = GrowthSettings.of(sc.mca)
    out = {}
    for name, ratio in (("plain", None), ("groups", 2.0)):
        run = replace(sc, mca=replace(sc.mca, fine_ratio=ratio))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cs = build_coupled(run, load(run.geometry), tmp_path / name)
        v = float(np.abs(cs.mca.state.v[cs.n_body:]).max(axis=0)[1])
        out[name] = (cs.coupler.k, cs.coupler.dt_fine, contact_reach(cs, settings) * v)
    (k1, dt1, dist1), (k2, dt2, dist2) = out["plain"], out["groups"]
    print(f"k = {k1}, {k2}; automaton step {dt1:.4e}, {dt2:.4e} s; look-ahead distance "
          f"{dist1:.5e}, {dist2:.5e} m")
    assert k1 == 1 and k2 >= 2  # the groups' FE step is k automaton steps
    assert dt2 == pytest.approx(dt1, rel=1e-12)
    # the same time interval (lookahead automaton steps) -> the same distance at 20 m/s
    assert dist1 == pytest.approx(settings.lookahead * dt1 * 20.0, rel=1e-9)
    assert dist2 == pytest.approx(dist1, rel=1e-9)
