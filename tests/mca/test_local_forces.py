"""The forces after a step's breaks recomputed on the rows they change (mca.local_forces) are
those of the full pass over every automaton, bit for bit.

Reference: the same run with the full pass (``_rows_of_breaks`` returning None: the mean strain
and pair forces of every automaton and the energy correction summed over all of them), stepped
side by side; after every step the state (forces, torques, mean strains, stresses, clipped
forces, released energy, positions, velocities) must be equal exactly. Scenes: a notched
plate pulled to fracture (2D, elastic and J2 plastic, fitted surface strain, with a wall and a
ball pressing on it: contacts, rigid forces), a bar pulled apart under every kind of boundary
condition (2D and 3D, elastic and plastic, fused and unfused steps).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import local_forces
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, difference, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

FIELDS = ("f", "trq", "ebar", "sig_m", "sig_eq", "fclip", "w_broken", "x", "v", "om", "st",
          "r0", "tau", "mom", "epl", "gpl", "w_friction", "w_plastic", "e_boundary", "w_clip",
          "w_walls")
R = 0.25e-3


def notched_plate(yield_stress=None, surface="plain"):
    """A 2D plate with an edge notch pulled apart (top, bottom), a wall pressed on its right
    edge and a ball on its left one (rigid forces on some rows)."""
    W, H, notch = 10e-3, 6e-3, 3e-3
    cut = box([-1.0, -0.6 * R], [notch, 0.6 * R])
    region = difference(box([0, -H / 2], [W, H / 2]), cut)
    pk = fill_region("hex", R, region, [0, -H / 2], [W, H / 2])
    E = 70e9
    mat = Material(E=E, nu=0.22, rho=2500.0, yield_stress=yield_stress,
                   hardening=0.05 * E if yield_stress else 0.0,
                   strength=Fracture("strain", eps_crit=1.2e-3))
    model = build_model(pk, mat, c_moment=0.25)
    if surface != "plain":
        from dataclasses import replace
        model = replace(model, surface_strain=surface)
    solver = MCASolver(model, safety=0.8)
    y = pk.points[:, 1]
    ramp = lambda t: min(t / 2e-6, 1.0)
    solver.add_bc(y > H / 2 - 1.5 * R, "velocity", [0.0, 8.0], ramp, name="top")
    solver.add_bc(y < -H / 2 + 1.5 * R, "velocity", [0.0, -8.0], ramp, name="bottom")
    xr = pk.points[:, 0].max() + R
    solver.add_wall([xr - 0.05 * R, 0.0], [-1.0, 0.0], friction=0.3, velocity=[-2.0, 0.0])
    left = np.flatnonzero(pk.points[:, 0] < pk.points[:, 0].min() + 0.1 * R)
    a = left[np.argmin(np.abs(pk.points[left, 1] + 1.5e-3))]  # a left-edge automaton
    solver.add_ball(pk.points[a] - [3.0 * R, 0.0], 2.02 * R, velocity=[3.0, 0.0])
    return solver


def pulled_bar(dim, yield_stress, rigid=False):
    """The bar of tests/mca/test_fused_step.py: fixed, rotated, pulled, forced, spring and
    dashpot automata, random spins, halves flying apart: it breaks across many rows."""
    E = 100e9
    mat = Material(E=E, nu=0.3, rho=5000.0, yield_stress=yield_stress,
                   hardening=0.05 * E if yield_stress else 0.0,
                   strength=Fracture("strain", eps_crit=1.2e-3 if yield_stress else 2e-3))
    cells = (14, 8) if dim == 2 else (6, 4, 4)
    solver = MCASolver(block("hex" if dim == 2 else "fcc", cells, 1e-3, mat))
    x = solver.model.x0[:, 0]
    lo, hi = x <= x.min() + 1e-4, x >= x.max() - 1e-4
    y = solver.model.x0[:, 1]
    pull = np.zeros(dim)
    pull[0] = 200.0
    solver.add_bc(lo, "fixed", spin="free")
    solver.add_bc(hi, "velocity", pull, history=lambda t: min(1.0, t / 1e-5))
    side = np.flatnonzero((y >= y.max() - 1e-4) & ~lo & ~hi)
    solver.add_bc(side[::3], "force", np.full(dim, -5.0), history=lambda t: np.sin(t / 3e-6))
    solver.add_bc(side[1::3], "spring", 1e4)
    solver.add_bc(side[2::3], "dashpot", 10.0)
    rng = np.random.default_rng(1)
    solver.state.om[...] = 1e2 * rng.standard_normal(solver.state.om.shape)
    solver.state.v[:, 0] = np.where(x > 0.5 * (x.min() + x.max()), 10.0, -10.0)
    if rigid:  # a wall under the bar, a ball on its top face
        r = 1e-3
        below = np.zeros(dim)
        below[1] = y.min() - 0.95 * r
        up = np.zeros(dim)
        up[1] = 1.0
        solver.add_wall(below, up, friction=0.3)
        top = np.flatnonzero(y >= y.max() - 1e-4)
        a = top[np.argmin(np.linalg.norm(solver.model.x0[top], axis=1))]
        solver.add_ball(solver.model.x0[a] + 3.0 * r * up, 2.02 * r, velocity=-5.0 * up)
    return solver


def _side_by_side(make, steps, fused=None):
    """Step a run with the local recompute and one with the full pass; compare after every
    step. Returns (steps with breaks, the largest set A and D of one step)."""
    local, full = make(), make()
    full._rows_of_breaks = lambda: None  # the full pass after every break
    if fused is not None:
        local._fusable = full._fusable = lambda: fused
    seen = []
    real = local._local_forces_after_breaks

    def counted(rows, na, nd):
        seen.append((na, nd))
        real(rows, na, nd)

    local._local_forces_after_breaks = counted
    with_breaks = 0
    for it in range(steps):
        before = len(seen)
        b1, b2 = local.step(1), full.step(1)
        assert b1 == b2
        if b1:
            with_breaks += 1
            assert len(seen) == before + 1, "the local recompute was not taken"
        for name in FIELDS:
            a, b = getattr(local.state, name), getattr(full.state, name)
            assert np.array_equal(a, b), f"{name} differs at step {it}"
    na = max((s[0] for s in seen), default=0)
    nd = max((s[1] for s in seen), default=0)
    return with_breaks, na, nd


@pytest.mark.validation
@pytest.mark.parametrize("yield_stress,surface", [(None, "plain"), (1e-4 * 70e9, "plain"),
                                                  (None, "fitted")])
def test_notched_plate_local_equals_full(yield_stress, surface):
    breaks, na, nd = _side_by_side(lambda: notched_plate(yield_stress, surface), 500)
    print(f"{breaks} steps with breaks, largest A {na}, D {nd}")
    assert breaks >= 20 and na >= 10 and nd > na


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("yield_stress", [None, 2e7])
@pytest.mark.parametrize("fused", [False, True])
def test_pulled_bar_local_equals_full(dim, yield_stress, fused):
    breaks, na, nd = _side_by_side(lambda: pulled_bar(dim, yield_stress), 150, fused)
    print(f"{breaks} steps with breaks, largest A {na}, D {nd}")
    assert breaks >= 3 and na >= 4 and nd > na


@pytest.mark.parametrize("dim", [2, 3])
def test_pulled_bar_with_wall_and_ball_local_equals_full(dim):
    breaks, na, nd = _side_by_side(lambda: pulled_bar(dim, None, rigid=True), 150)
    print(f"{breaks} steps with breaks, largest A {na}, D {nd}")
    assert breaks >= 3 and na >= 4 and nd > na


def test_break_rows_are_the_marked_automata_and_their_neighbours():
    """break_rows against a NumPy construction on a random slot table."""
    rng = np.random.default_rng(3)
    n, cap = 50, 6
    nbr = rng.integers(0, n, n * cap).astype(np.int32)
    st = rng.choice(np.array([0, 1, 2], np.int8), n * cap, p=[0.2, 0.7, 0.1])
    st[rng.choice(n * cap, 7, replace=False)] = 3  # BREAKING
    st[rng.choice(n * cap, 2, replace=False)] = 4  # HEALING
    flag, rows = np.zeros(n, np.uint8), np.empty(n, np.int64)
    na, nd = local_forces.break_rows(st, nbr, cap, flag, rows)
    owner = np.repeat(np.arange(n), cap)
    a = np.unique(owner[(st == 3) | (st == 4)])
    used = (st != 0) & np.isin(owner, a)
    d = np.union1d(a, nbr[used])
    assert np.array_equal(rows[:na], a)
    assert np.array_equal(np.sort(rows[:nd]), d)
    assert not flag.any()
