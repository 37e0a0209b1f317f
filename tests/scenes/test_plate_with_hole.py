"""examples/cases/plate_with_hole.toml, the case of docs/scenes.md, in the three modes.

A 20 x 20 mm glass plate with a 4 mm hole (plane strain), 'left' fixed, 'right' pulled at
v0 = 1 m/s (ramped over 0.5 µs), a steel pellet flying at 20 m/s inside the hole at its right
edge; automata in the ring 2-6 mm ('mca_zone') and its handshake ring 6-7.5 mm. Run to the
case's 3 µs with records every 4 steps; mode ``fem`` with the pellet as a rigid disc of radius
R in penalty contact with the FE boundary (mca_fem.fem.rigid_contact): 0.34 mm from the hole's
edge at 20 m/s it does not reach it before 3 µs (the automata pellet's outer automata do at
~1.7 µs), so the fem pellet keeps its velocity.

Reference (independent of the modes): before any wave from the hole or the pellet comes back
(0.7-2.6 µs; the reflection from the hole is back at 2.8 µs, the pellet touches at about
1.7 µs and its waves reach the edge after 3 µs), the pulled edge carries the plane-strain
P-wave impedance force rho c_L H v0 = 283 kN/m. Tolerance: the mean over the window 3 %, each
record 5 % (measured: mean 0.996 mca, 0.982 fem, 0.980 coupled; records within 3.3 %).
Between the modes (fem as the continuum reference): mca and coupled within 3 % of fem at every
record (measured 1.4 %, 0.45 %). The pellet: slowed by the hit (20 -> 10.4 m/s along x), the
same in mca and coupled within 3 % (measured 10.43 and 10.48 m/s: the far field, automata or
FE, has not acted on the contact yet).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mca_fem import run
from mca_fem.case import load_case
from mca_fem.cli import main as cli

CASE = Path(__file__).resolve().parents[2] / "examples" / "cases" / "plate_with_hole.toml"
WINDOW = (0.7e-6, 2.6e-6)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    scene = load_case(CASE)
    assert scene.end_time == 3e-6
    scene = replace(scene, output=replace(scene.output, energy_every=4, frames=1,
                                          progress=False))
    out = {}
    for mode in ("mca", "fem", "coupled"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[mode] = run(scene, mode, tmp_path_factory.mktemp(mode) / "run")
    return scene, out


def _impedance_force(scene) -> float:
    m = scene.materials["domain"]
    c_l = math.sqrt(m.E * (1 - m.nu) / ((1 + m.nu) * (1 - 2 * m.nu) * m.rho))
    H = scene.geometry.args["H"]
    return m.rho * c_l * H * scene.supports[1].velocity[0]


def _window(res):
    t, f = res.loads["time"], -res.loads["right_force_x"]  # the pull, positive
    sel = (t >= WINDOW[0]) & (t <= WINDOW[1])
    assert sel.sum() >= 8
    return t[sel], f[sel]


def test_each_mode_completes(runs):
    scene, out = runs
    for mode, res in out.items():
        s = res.summary
        assert res.status == "completed" and s["mode"] == mode, (mode, s["message"])
        assert abs(s["end_time_s"] - 3e-6) <= s.get("dt_s", s.get("dt_fe_s"))
    assert out["coupled"].summary["zone_automata"] < out["mca"].summary["automata"]


def test_pulled_edge_force_is_the_impedance_force(runs):
    scene, out = runs
    ref = _impedance_force(scene)
    assert 2.8e5 < ref < 2.9e5
    for mode, res in out.items():
        _, f = _window(res)
        assert abs(f.mean() / ref - 1) < 0.03, (mode, f.mean() / ref)
        assert np.abs(f / ref - 1).max() < 0.05, (mode, f / ref)


def test_modes_agree_with_the_continuum(runs):
    scene, out = runs
    ref = _impedance_force(scene)
    t_fem, f_fem = out["fem"].loads["time"], -out["fem"].loads["right_force_x"]
    for mode in ("mca", "coupled"):
        t, f = _window(out[mode])
        diff = np.abs(f - np.interp(t, t_fem, f_fem)) / ref
        assert diff.max() < 0.03, (mode, diff)


def test_the_pellet_hits_the_same_way_in_mca_and_coupled(runs):
    scene, out = runs
    v0 = scene.projectiles[0].velocity[0]
    v = {m: out[m].summary["projectiles"]["pellet"]["residual_velocity"][0]
         for m in ("mca", "coupled")}
    assert all(x < 0.9 * v0 for x in v.values()), v
    assert abs(v["coupled"] / v["mca"] - 1) < 0.03, v
    assert out["mca"].summary["broken_pairs"] > 0  # the pellet breaks the hole's edge


def test_fem_mode_runs_the_pellet_as_a_rigid_disc(runs):
    scene, out = runs
    s = out["fem"].summary
    pellet = s["projectiles"]["pellet"]
    assert pellet["rigid"] and pellet["residual_velocity"][0] == pytest.approx(20.0)
    assert abs(s["residual_over_input"]) < 1e-3
    # the breakable ring is run as elastic, and said so
    assert any("'mca_zone'" in w and "fracture is not modelled" in w for w in s["warnings"])


def test_fem_mode_runs_the_case_from_the_command_line(tmp_path):
    assert cli(["run", str(CASE), "--mode", "fem", "--out", str(tmp_path / "fem"),
                "--no-progress"]) == 0
    assert (tmp_path / "fem" / "summary.json").exists()
