"""Mode ``fem`` with impactors and projectiles: rigid bodies in penalty contact with the FE
boundary (mca_fem.fem.rigid_contact, wired by mca_fem.runner.fem_setup).

* The main job's disc (steel, R = 2 mm, 30 m/s) on the elastic glass plate: the run completes,
  the disc bounces back, the energy book (FE + rigid disc + contact stored) closes to 1e-3 of
  the input (measured -3.1e-5), loads.csv carries the disc's velocity, and the breakable zone
  material is warned (fracture is not modelled in mode fem) and listed in summary.json.
* A flat punch with friction and a rigid ball (kinematic) drive into a block: the punch's mean
  force is the P-wave impedance force rho c_p W v while no wave has come back and the release
  from the free sides has not reached the middle (measured -1.6 %); the friction is warned;
  the books close to -9.8e-5 (punch) and -7.8e-5 (ball).
* A run stopped and continued equals the uninterrupted one bit for bit (the disc's state in the
  checkpoint).
* Validation (all-MCA runs, ~100 s): the same disc impact in modes fem and mca (all automata,
  elastic): the rebound velocities agree to first order in r/R, the MCA contact's resolution:
  measured fem 20.0 / 20.5 / 28.9 m/s against mca 15.4 / 18.2 / 27.7 m/s for R/r = 8, 16, 32
  (-23 %, -11 %, -4.2 %; the gap halves with each doubling of R/r). Tested at R/r = 16 and 32.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from mca_fem import run
from mca_fem.restart import restart
from mca_fem.scene import (FlatPunch, MCASettings, MeshBuilder, Output, RigidBall, Scene,
                           Support, glass, plate_impact)


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


@pytest.fixture(scope="module")
def disc_run(tmp_path_factory):
    scene = plate_impact(end_time=14e-6, progress=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run(scene, "fem", tmp_path_factory.mktemp("disc") / "run")
    return scene, res, [str(w.message) for w in caught]


def test_disc_bounces_off_the_plate_and_the_book_closes(disc_run):
    scene, res, _ = disc_run
    s = res.summary
    assert res.status == "completed", s["message"]
    disc = s["projectiles"]["disc"]
    assert disc["rigid"] and disc["mass"] == pytest.approx(7800 * math.pi * 2e-3**2)
    v = disc["residual_velocity"][1]
    assert 0.3 * 30 < v < 30, v  # bounced back up (measured 20.0 m/s), slower than it came
    assert abs(s["residual_over_input"]) < 1e-3, s["residual_over_input"]  # measured -3.1e-5
    assert np.abs(res.loads["disc_vel_y"]).max() == pytest.approx(30.0)
    assert res.loads["disc_vel_y"][-1] == pytest.approx(v)
    book = s["energies_J_per_m"]
    assert book["contact"] == pytest.approx(0.0, abs=1e-9 * book["initial"])  # separated
    energy = (res.out / "energy.csv").read_text().splitlines()[0].split(",")
    assert "contact" in energy
    # the contact stored energy is its own line of the book, and it was used
    from mca_fem.io.energy import read_energy_csv

    col = read_energy_csv(res.out / "energy.csv")
    assert col["contact"].max() > 0.01 * book["initial"]


def test_breakable_material_is_warned(disc_run):
    _, res, caught = disc_run
    msg = [m for m in caught if "fracture is not modelled in mode 'fem'" in m]
    assert msg and "'mca_zone'" in msg[0] and "'glass'" in msg[0], caught
    assert msg[0] in res.summary["warnings"]


def _block(impactor, end_time=1.5e-6, radius=2.5e-4):
    W, H = 0.01, 0.01
    return Scene(MeshBuilder("rectangle", {"L": W, "H": H, "h": 5e-4, "structured": True}),
                 {"domain": glass()}, MCASettings(radius=radius), end_time=end_time,
                 supports=[Support("bottom")], impactors=[impactor],
                 output=Output(frames=1, energy_every=1, progress=False), name="block")


def test_flat_punch_force_is_the_impedance_force(tmp_path):
    v = 2.0
    punch = FlatPunch([0.0, 0.01 + 1e-9], [0.0, -1.0], [0.0, -v], friction=0.3, name="punch")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run(_block(punch), "fem", tmp_path / "punch")
    assert res.status == "completed"
    assert any("friction 0.3 is not modelled" in str(w.message) for w in caught)
    mat = glass()
    ref = mat.rho * mat.c_p * 0.01 * v  # uniaxial strain under a frictionless full-width face
    t, f = res.loads["time"], res.loads["punch_force_y"]
    # before the release from the free sides' corners reaches the middle (~0.9 us); the force
    # rings about its mean at the end nodes' contact frequency
    sel = (t > 0.2e-6) & (t < 0.9e-6)
    assert sel.sum() >= 20
    assert abs(f[sel].mean() / ref - 1) < 0.05, f[sel].mean() / ref  # measured -1.6 %
    assert res.loads["punch_disp_y"][-1] == pytest.approx(-v * t[-1])
    assert abs(res.summary["residual_over_input"]) < 1e-3  # measured -9.8e-5
    assert res.summary["energies_J_per_m"]["boundary"] > 0  # the punch's work


def test_kinematic_ball_presses_the_block(tmp_path):
    # 30 um above the block (the scene's check asks the ball to come within mca.radius)
    ball = RigidBall([0.005, 0.0115 + 3e-5], 1.5e-3, [0.0, -20.0], name="ball")
    res = _quiet(run, _block(ball, end_time=3e-6, radius=2e-5), "fem", tmp_path / "ball")
    assert res.status == "completed"
    f = res.loads["ball_force_y"]
    assert f.max() > 0 and f[0] == 0  # pushed up by the block once it touched
    assert abs(res.loads["ball_force_x"]).max() < 0.01 * f.max()  # measured 1e-3 (the mesh
    # diagonals all lean one way)
    assert abs(res.summary["residual_over_input"]) < 1e-3


def test_fem_run_with_a_projectile_continues_bit_for_bit(tmp_path):
    scene = plate_impact(end_time=8e-6, progress=False)
    ref = _quiet(run, scene, "fem", tmp_path / "ref")
    out = tmp_path / "cut"
    _quiet(run, scene, "fem", out, stop_after_steps=120)
    cont = _quiet(restart, out)
    assert cont.status == "completed"
    for a, b in ((ref.solver.state.u.x.array, cont.solver.state.u.x.array),
                 (ref.solver.contacts[0].velocity, cont.solver.contacts[0].velocity),
                 (ref.solver.contacts[0].position, cont.solver.contacts[0].position)):
        assert np.array_equal(a, b)
    assert (ref.out / "energy.csv").read_text() == (cont.out / "energy.csv").read_text()
    assert (ref.out / "loads.csv").read_text() == (cont.out / "loads.csv").read_text()


def _rebounds(tmp_path, R: float) -> dict[str, float]:
    scene = plate_impact(R=R, end_time=14e-6 * R / 2e-3, progress=False, frames=1)
    scene = replace(scene, materials={k: glass(None) for k in scene.materials})
    out = {}
    for mode in ("fem", "mca"):
        res = _quiet(run, scene, mode, tmp_path / f"{mode}-{R}")
        assert res.status == "completed"
        out[mode] = res.summary["projectiles"]["disc"]["residual_velocity"][1]
    return out


@pytest.mark.validation
def test_fem_and_mca_rebound_agree_as_the_automata_resolve_the_disc(tmp_path):
    r16, r32 = _rebounds(tmp_path, 4e-3), _rebounds(tmp_path, 8e-3)
    gap16, gap32 = (r["mca"] / r["fem"] - 1 for r in (r16, r32))
    assert abs(gap32) < 0.08, (r16, r32)  # measured -4.2 %
    assert abs(gap32) < 0.7 * abs(gap16), (r16, r32)  # measured -4.2 % vs -11 %


def test_sphere_hits_a_block_in_3d(tmp_path):
    """A steel sphere (R = 1.5 mm, 20 m/s) on a 4 x 4 x 2 mm glass block, its 'front' face
    (z max); measured at 3 us: slowed to -18.1 m/s, lateral 0.15 m/s (the nearest node of an
    unstructured surface pushes it sideways: 0.012 m/s at h/2), book -8.8e-6."""
    from mca_fem.scene import Projectile, steel

    sc = Scene(MeshBuilder("box", {"Lx": 0.004, "Ly": 0.004, "Lz": 0.002, "h": 5e-4}),
               {"domain": glass()}, MCASettings(radius=2.5e-4, packing="fcc"), end_time=3e-6,
               supports=[Support("bottom")],
               projectiles=[Projectile([0.002, 0.002, 0.002 + 1.5e-3 + 2e-5], 1.5e-3,
                                       [0.0, 0.0, -20.0], steel(), "ball")],
               output=Output(frames=1, energy_every=10, progress=False))
    res = _quiet(run, sc, "fem", tmp_path / "3d")
    assert res.status == "completed"
    v = np.array(res.summary["projectiles"]["ball"]["residual_velocity"])
    assert -19.5 < v[2] < -10.0, v  # slowed by the block
    assert np.hypot(v[0], v[1]) < 0.1 * abs(v[2]), v
    assert abs(res.summary["residual_over_input"]) < 1e-3  # measured -8.8e-6
    assert "ball_vel_z" in res.loads


def test_mca_projectile_meets_an_unbreakable_body(tmp_path):
    """Mode mca searches contacts when the scene has projectiles: an unbreakable plate (no
    fracture, so no contact search before) stopped nothing, the disc passed through untouched
    (residual velocity = initial, no elastic energy)."""
    H = 14 * math.sqrt(3.0) * 2.5e-4
    sc = plate_impact(W=0.012, H=H, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=1.5e-3, R=0.75e-3, speed=40.0, end_time=9e-6, frames=1,
                      progress=False)
    sc = replace(sc, materials={k: glass(None) for k in sc.materials})
    res = _quiet(run, sc, "mca", tmp_path / "mca")
    v = res.summary["projectiles"]["disc"]["residual_velocity"][1]
    assert v > -30.0, v  # slowed or bounced (before the fix: -40.0)
    assert res.summary["energies_J_per_m"]["elastic"] > 0.01 * res.summary[
        "energies_J_per_m"]["initial"]
