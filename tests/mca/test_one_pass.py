"""The one-pass 2D force evaluation (kernels2d.strain_pass + sides_forces: each automaton
advances its own sides and sums its forces from them, without reading the mirror side) against
the two passes it replaces (update_sides, then pair_forces, which read both sides of a pair:
the kernel-reference tests check those). Same arithmetic, so equal bit for bit; and the
property it rests on: in an elastic region of one material and radius the two sides of a
linked pair hold the same traction and opposite moments, bit for bit, under the two passes."""

from dataclasses import replace

import numba
import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import kernels2d
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

FIELDS = ("x", "v", "rot", "rot_prev", "om", "f", "trq", "tau", "mom", "nprev", "epl", "ebar",
          "sig", "sig_m", "sig_eq", "st", "r0", "w_broken", "w_friction", "w_clip")


def _material(eps_crit=None, **kw):
    strength = Fracture("strain", eps_crit=eps_crit) if eps_crit else None
    return Material(E=100e9, nu=0.3, rho=5000.0, strength=strength, **kw)


def _solver(eps_crit, weights, seed=0):
    """A hex block (surface automata with 2-4 sides) with random velocities and spins; the
    halves move apart, so with ``eps_crit`` pairs break during the run."""
    solver = MCASolver(block("hex", (16, 10), 1e-3, _material(eps_crit)))
    s, m = solver.state, solver.model
    rng = np.random.default_rng(seed)
    c_p = m.materials[0].c_p
    s.v[:] = 2e-4 * c_p * rng.standard_normal(s.v.shape)
    s.om[:] = 2e-4 * c_p / 1e-3 * rng.standard_normal(s.om.shape)
    x = m.x0[:, 0]
    s.v[:, 0] += np.where(x > x.mean(), 1.0, -1.0) * (5.0 if eps_crit else 0.0)
    if weights:  # coupling weights on the automata and the pair sides (the masses kept: a
        # softer region, its step stays stable)
        wp = 0.5 + 0.5 * rng.random(s.st.shape[0])
        used = s.nbr >= 0
        wp[used] = np.minimum(wp[used], wp[s.mir[used]])  # one weight per pair
        solver.set_weights(0.5 + 0.5 * rng.random(m.n), np.ones(m.n), wp)
    return solver


class _Count:
    """Counts calls of sides_forces (the one-pass path taken)."""

    def __init__(self):
        self.calls = 0

    def __getattr__(self, name):
        f = getattr(kernels2d, name)
        if name != "sides_forces":
            return f

        def counted(*args):
            self.calls += 1
            return f(*args)

        return counted


def _run(eps_crit, weights, one_pass, threads, blocks):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        solver = _solver(eps_crit, weights)
        solver._fusable = lambda: False  # the unfused step, also on 2 threads
        if not one_pass:
            solver._one_pass = lambda: False
        solver.k = counter = _Count()
        broken = [solver.step(n) for n in blocks]
    finally:
        numba.set_num_threads(before)
    return solver, broken, counter.calls


@pytest.mark.parametrize("eps_crit, weights", [(None, False), (None, True), (1.5e-3, False)])
def test_one_pass_is_the_two_passes_bit_for_bit(eps_crit, weights):
    blocks = [1, 3, 50, 100]
    ref, broken_ref, calls_ref = _run(eps_crit, weights, False, 1, blocks)
    assert calls_ref == 0
    if eps_crit:  # pairs break during the run: the region then leaves the one-pass path
        assert sum(broken_ref) > 0 and ref.has_contacts
    book = ref.energies()
    assert abs(book["residual"]) < 1e-4 * book["initial"]  # a stable, conservative run
    assert np.abs(ref.state.tau).max() > 0.0 and np.abs(ref.state.mom).max() > 0.0
    for threads in (1, 2):
        new, broken, calls = _run(eps_crit, weights, True, threads, blocks)
        assert calls > 0 and (calls < sum(blocks) if eps_crit else calls == sum(blocks))
        assert broken == broken_ref
        for name in FIELDS:
            a, b = getattr(ref.state, name), getattr(new.state, name)
            assert np.array_equal(a, b), f"{name} differs ({threads} threads)"
        assert new.energies() == ref.energies()


def test_the_two_sides_of_a_pair_stay_equal_bit_for_bit():
    """What sides_forces relies on: under update_sides + pair_forces (equal radii, one elastic
    material) tau[k] == tau[mir[k]] and mom[k] == -mom[mir[k]] on every linked pair."""
    solver, _, _ = _run(None, True, False, 1, [200])
    s = solver.state
    used = np.flatnonzero(s.st == P.LINKED)
    m = s.mir[used]
    assert np.abs(s.tau[used]).max() > 0.0
    assert np.array_equal(s.tau[used], s.tau[m])
    assert np.array_equal(s.mom[used], -s.mom[m])


def _model(materials):
    return block("hex", (6, 4), 1e-3, materials)


def test_one_pass_applies_only_where_both_sides_run_the_same_arithmetic():
    assert kernels2d.one_pass_applies(_model(_material(1e-3)))
    assert kernels2d.one_pass_applies(_model(_material()))
    assert not kernels2d.one_pass_applies(_model(_material(yield_stress=1e8)))
    stress = Material(E=100e9, nu=0.3, rho=5000.0, strength=Fracture("stress", sigma_crit=1e8))
    assert not kernels2d.one_pass_applies(_model(stress))
    one = _model(_material())
    two = build_model(one.packing, [_material(), _material(1e-3)])
    assert kernels2d.one_pass_applies(two)  # a second material no automaton has
    mid = np.zeros(one.n, int)
    mid[::2] = 1
    assert not kernels2d.one_pass_applies(replace(two, mid=mid))
    rad = one.rad.copy()
    rad[0] *= 1.01
    assert not kernels2d.one_pass_applies(replace(one, rad=rad))
