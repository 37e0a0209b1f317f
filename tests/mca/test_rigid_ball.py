"""Rigid balls (:mod:`mca_fem.mca.balls`): a kinematic disc/sphere pressing on the automata.

References:
- a slow frictionless ball (1 m/s) pressing into an elastic 2D block held on its far side: the
  energy book closes to 1e-5 of the ball's (boundary) work, and the reaction on the held side
  equals the force on the ball within 2 % at the end of the push (quasi-static);
- a ball passing parallel to the body, clear of it, does nothing: its force is exactly 0 and
  the run is bit for bit the run without it;
- scene level: a rigid steel-sized ball hitting the glass plate of
  :func:`mca_fem.scene.plate_impact` breaks pairs under it, in mode 'mca' and 'coupled' alike
  (broken pairs within 20 %); a ball overlapping the body is refused, naming the impactor.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.solver import MCASolver

R_A = 2.5e-4  # automaton radius [m]


def _block(ball_center=None, ball_velocity=None, R=4 * R_A):
    L, H = 24 * R_A, 12 * R_A
    pk = fill_region("hex", R_A, box([0, 0], [L, H]), [0, 0], [L, H])
    mat = Material(E=70e9, nu=0.22, rho=2500.0)
    solver = MCASolver(build_model(pk, mat))
    x = solver.model.x0
    bottom = np.flatnonzero(x[:, 1] < x[:, 1].min() + 0.5 * R_A)
    solver.add_bc(bottom, "fixed")
    top = x[:, 1].max()
    if ball_center is None:  # touching the top automaton under it, unstressed
        ball_center = [0.5 * L, top + R_A + R]
    if ball_velocity is not None:
        k = solver.add_ball(ball_center, R, ball_velocity)
        assert k == 0
    return solver, bottom


def test_slow_ball_energy_and_force_balance():
    solver, bottom = _block(ball_velocity=[0.0, -1.0])
    solver.step(1800)  # indentation 0.34 r
    book = solver.energies()
    assert book["boundary"] > 0 and book["elastic"] > 0
    # trapezoidal work of the ball: measured 7e-7 (the end-of-step rule of the walls: 6e-4)
    assert abs(book["residual"]) <= 1e-5 * book["boundary"], book
    f_ball = solver.ball_force(0)  # the body pushes the ball up
    reaction = solver.state.f[bottom].sum(axis=0)  # the body pushes the support down
    assert f_ball[1] > 0
    assert -reaction[1] == pytest.approx(f_ball[1], rel=0.02)
    assert abs(f_ball[0]) <= 1e-6 * f_ball[1]  # symmetric


def test_clear_ball_does_nothing():
    free, _ = _block()
    free.state.v[:, 0] = 0.3  # some motion, so that a spurious force would show
    x_top = free.model.x0[:, 1].max()
    solver, _ = _block(ball_center=[-0.01, x_top + 3 * R_A + 4 * R_A],
                       ball_velocity=[20.0, 0.0])
    solver.state.v[:, 0] = 0.3
    for _ in range(20):
        free.step(10)
        solver.step(10)
        assert np.all(solver.ball_force(0) == 0.0)
    assert np.array_equal(solver.state.x, free.state.x)
    assert np.all(solver.state.w_walls == 0.0)


def _ball_scene(lift: float = 0.05, end_time: float = 8e-6):
    """The glass plate of :func:`plate_impact` (smaller, small zone) hit by a rigid ball of
    radius 2 mm at 30 m/s, its surface ``lift`` automaton radii above the plate's top edge."""
    from mca_fem.scene import RigidBall, plate_impact

    W, H, R = 0.03, 0.015, 2e-3
    sc = plate_impact(W=W, H=H, zone_w=0.008, zone_h=0.004, speed=30.0, end_time=end_time,
                      frames=2)
    ball = RigidBall([0.5 * W, H + R + lift * sc.mca.radius], R, [0.0, -30.0], name="ball")
    return replace(sc, projectiles=(), impactors=(ball,))


def test_ball_impact_breaks_glass_in_mca_and_coupled(tmp_path):
    from mca_fem import run

    res = {}
    for mode in ("mca", "coupled"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res[mode] = run(_ball_scene(), mode, tmp_path / mode, progress=False)
    m, c = res["mca"], res["coupled"]
    assert m.status == c.status == "completed"
    assert m.summary["broken_pairs"] > 100  # measured 275 (coupled: 296)
    assert c.summary["broken_pairs"] == pytest.approx(m.summary["broken_pairs"], rel=0.20)
    for r in (m, c):
        assert abs(r.summary["residual_over_input"]) <= 0.01, r.summary
        lines = (r.out / "loads.csv").read_text().splitlines()
        header = lines[0].split(",")
        assert {"ball_force_y", "ball_disp_y"} <= set(header)
        fy = np.array([float(ln.split(",")[header.index("ball_force_y")]) for ln in lines[1:]])
        assert fy.max() > 0  # the plate pushes the ball back up
    assert m.summary["peak_loads_N_per_m"]["ball"]["peak_force"] > 0


def test_ball_overlapping_the_body_is_refused(tmp_path):
    from mca_fem import run

    with pytest.raises(ValueError, match="impactor 'ball'.*overlaps"):
        run(_ball_scene(lift=-0.5), "mca", tmp_path / "o", progress=False)


def test_ball_case_round_trip_and_reach(tmp_path):
    from mca_fem.case import dump_case, parse_case
    from mca_fem import run
    from mca_fem.scene import RigidBall

    sc = _ball_scene()
    back = parse_case(dump_case(sc))
    assert back.impactors == sc.impactors and isinstance(back.impactors[0], RigidBall)
    sideways = replace(sc, impactors=(replace(sc.impactors[0], velocity=(30.0, 0.0)),))
    with pytest.raises(ValueError, match="impactor 'ball' does not reach the body"):
        run(sideways, "mca", tmp_path / "o", progress=False)


def test_3d_sphere_pressing_a_block_keeps_the_energy_balance():
    """3D: a rigid sphere (R = 4 r) pushed at 1 m/s into an FCC block held on its bottom;
    reference: the energy book closes (elastic + kinetic = the sphere's work) to 1e-5 of the
    work (measured 6e-7 after 1800 steps)."""
    from mca_fem.materials import Material
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.solver import MCASolver

    r = 2.5e-4
    L = 12 * r
    pk = fill_region("fcc", r, box([0, 0, 0], [L, L, L]), [0, 0, 0], [L, L, L])
    s = MCASolver(build_model(pk, Material(E=70e9, nu=0.22, rho=2500.0)))
    z = pk.points[:, 2]
    s.add_bc(z < z.min() + 0.5 * r, "fixed")
    R = 4 * r
    s.add_ball([L / 2, L / 2, z.max() + r + R + 1e-9], R, [0, 0, -1.0])
    s.step(1800)
    b = s.energies()
    assert b["boundary"] > 0 and s.ball_force(0)[2] > 0  # pressed in, pushing down
    assert abs(b["residual"]) <= 1e-5 * b["boundary"]
