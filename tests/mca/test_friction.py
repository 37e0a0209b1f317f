"""Coulomb friction: a block on an inclined rigid plane starts to slide at tan(alpha) = mu.

Reference: a rigid block on a plane with Coulomb friction mu stays at rest for
tan(alpha) < mu and slides with acceleration g (sin(alpha) - mu cos(alpha)) above. The incline
is modelled by tilting gravity against a horizontal rigid wall. A block of >= 20 automata,
mu = 0.4 (21.8 degrees), gravity ramped in: 1 degree below the onset it stays (mean velocity
along the plane below 2 % of what Coulomb sliding 1 degree above would reach), 1 degree above it
slides (at least half the Coulomb velocity). The energy book (friction dissipation, work of
gravity) closes to 1 % of the work of gravity in both runs.
The sliding block's acceleration is printed, not asserted: without damping the elastic block
keeps bouncing (contact force 0 to 3 times its weight), sticks part of the time and rocks, so
its mean friction force stays below mu N and it accelerates faster than a rigid Coulomb block.
"""

import math

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.model import build_model
from mca_fem.mca.solver import MCASolver

MU = 0.4
G_ACC = 2e4  # [m/s^2]: a strong gravity keeps the run short
R = 0.5e-3
T_RAMP = 0.5e-3  # gravity ramped over ~10 periods of the block's vertical vibration
T_END = 2.0e-3


def sliding_block(alpha_deg):
    pk = fill_region("hex", R, box([0, R - 1e-9], [8e-3, 4e-3]), [0, R - 1e-9], [8e-3, 4e-3])
    mat = Material(E=1e8, nu=0.25, rho=1000.0, friction=MU)
    # dt = 0.4 dt_crit: the friction book's discretisation error at a sliding speed of ~2 m/s
    # is 2.4 % at 0.8 dt_crit and 0.5 % at 0.4 (second order, measured)
    solver = MCASolver(build_model(pk, mat, c_moment=0.25), safety=0.4)
    solver.add_wall([0.0, 0.0], [0.0, 1.0], friction=MU)
    a = math.radians(alpha_deg)
    m = solver.model.mass[0]
    gravity = m * G_ACC * np.array([math.sin(a), -math.cos(a)])
    solver.add_bc(np.arange(pk.n), "force", gravity, lambda t: min(t / T_RAMP, 1.0),
                  name="gravity")
    return solver


def mean_velocity_along_plane(alpha_deg):
    """Mean velocity along the plane at T_END, and the acceleration after the ramp (fit)."""
    solver = sliding_block(alpha_deg)
    solver.run(T_RAMP + 0.25e-3, check_every=500)
    times, vel = [], []
    while solver.state.t < T_END:
        solver.step(100)
        times.append(solver.state.t)
        vel.append(solver.state.v[:, 0].mean())
    accel = np.polyfit(times, vel, 1)[0]
    return float(vel[-1]), float(accel), solver


def test_onset_at_tan_alpha_equal_mu():
    onset = math.degrees(math.atan(MU))
    v_below, a_below, s_below = mean_velocity_along_plane(onset - 1.0)
    v_above, a_above, s_above = mean_velocity_along_plane(onset + 1.0)
    a = math.radians(onset + 1.0)
    coulomb = G_ACC * (math.sin(a) - MU * math.cos(a))
    print(f"at onset-1 deg: v = {v_below:.3e} m/s, acceleration {a_below:.3e}; at onset+1 deg: "
          f"v = {v_above:.3e} m/s, acceleration {a_above:.3e} m/s^2 (Coulomb {coulomb:.3e})")
    assert n_automata(s_below) >= 20
    assert abs(v_below) < 0.02 * coulomb * T_END
    assert v_above > 0.5 * coulomb * (T_END - T_RAMP)
    for s in (s_below, s_above):
        book = s.energies()
        assert abs(book["residual"]) <= 0.01 * abs(book["external"])


def n_automata(solver):
    return solver.model.n


def block_on_substrate(alpha_deg, mu=0.3):
    """A block of automata resting in the hollows of a fixed automaton slab (no bonds between
    the two), gravity tilted by alpha."""
    from mca_fem.mca import params as P

    from mca_fem.mca.packing import union

    lo, hi = [-6e-3, -3e-3], [14e-3, 5e-3]
    region = union(box([-6e-3, -3e-3], [14e-3, 1e-9]), box([0.0, 1e-9], [8e-3, 5e-3]))
    pk = fill_region("hex", R, region, lo, hi)  # one lattice: the block sits in the hollows
    pts = pk.points
    mat = Material(E=1e8, nu=0.25, rho=1000.0, friction=mu)
    solver = MCASolver(build_model(pk, mat, c_moment=0.25), safety=0.4, contacts=True)
    in_block = pts[:, 1] > 1e-9
    s = solver.state
    rows = np.repeat(np.arange(len(pts)), solver.model.capacity)
    cross = (s.nbr >= 0) & (in_block[rows] != in_block[np.maximum(s.nbr, 0)])
    s.st[cross] = P.CONTACT
    solver.add_bc(~in_block, "fixed", name="substrate")
    a = math.radians(alpha_deg)
    gravity = solver.model.mass[0] * G_ACC * np.array([math.sin(a), -math.cos(a)])
    solver.add_bc(in_block, "force", gravity, lambda t: min(t / T_RAMP, 1.0), name="gravity")
    return solver, in_block


@pytest.mark.validation
def test_onset_on_automaton_substrate_is_reported():
    """Reported, not a reference: on hexagonal roughness the block should slide near
    30 degrees + atan(mu) (46.7 degrees for mu = 0.3), later than on a flat plane (16.7)."""
    slid = {}
    for alpha in (20.0, 35.0, 45.0, 50.0, 55.0):
        solver, in_block = block_on_substrate(alpha)
        solver.run(T_END, check_every=500)
        v = float(solver.state.v[in_block, 0].mean())
        slid[alpha] = v
    onset = min((a for a, v in slid.items() if v > 0.1), default=None)
    print("mean block velocity along the slope at the end [m/s]: "
          + ", ".join(f"{a:.0f} deg: {v:.3f}" for a, v in slid.items())
          + f"; first sliding angle: {onset} deg (flat-plane onset {math.degrees(math.atan(0.3)):.1f})")
    assert onset is not None and onset > math.degrees(math.atan(0.3))
