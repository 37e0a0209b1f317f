"""The 2D one-pass step on more than one thread (issue 19): kernels2d.strain_pass, then
sides_forces doing the side update, the forces, the closing half kick and the next step's
opening kick and drift in one row pass (two parallel regions per step), against the reference
of the unfused general passes on one thread (drift, update_sides, pair_forces, kick; the
kernel-reference tests check those). The same arithmetic in another order of passes, so every
state array must be equal bit for bit; the energy book closes (an independent check of the
run, not a comparison of two codes)."""

import numba
import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import kernels2d, motion
from mca_fem.mca import threads as thread_policy
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver


@pytest.fixture(autouse=True)
def _thread_counts_as_set(monkeypatch):
    """The counts this test sets hold: an automatic request left in the process by an entry
    point run before (``mca_fem.mca.threads.request(None)``, e.g. an in-process CLI test on the
    same pytest worker) would let each region choose its own count (one thread at this size)."""
    monkeypatch.setattr(thread_policy, "_auto", False)

FIELDS = ("x", "v", "rot", "rot_prev", "om", "f", "trq", "tau", "mom", "nprev", "epl", "ebar",
          "sig", "sig_m", "sig_eq", "st", "r0", "w_broken", "w_friction", "w_clip", "e_boundary")
needs_two = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2,
                               reason="Numba pool of one thread")


def _solver(eps_crit, weights, bcs, seed=3):
    """A hex block (surface automata with 2-4 sides) with random velocities and spins; with
    ``eps_crit`` the halves fly apart and pairs break; ``bcs``: a fixed edge (free spin) and
    a pulled one."""
    strength = Fracture("strain", eps_crit=eps_crit) if eps_crit else None
    mat = Material(E=100e9, nu=0.3, rho=5000.0, strength=strength)
    solver = MCASolver(block("hex", (16, 10), 1e-3, mat), contacts=False if not eps_crit else None)
    s, m = solver.state, solver.model
    rng = np.random.default_rng(seed)
    c_p = m.materials[0].c_p
    s.v[:] = 2e-4 * c_p * rng.standard_normal(s.v.shape)
    s.om[:] = 2e-4 * c_p / 1e-3 * rng.standard_normal(s.om.shape)
    x = m.x0[:, 0]
    s.v[:, 0] += np.where(x > x.mean(), 1.0, -1.0) * (5.0 if eps_crit else 0.0)
    if weights:  # coupling weights on the automata and the pair sides (masses kept)
        wp = 0.5 + 0.5 * rng.random(s.st.shape[0])
        used = s.nbr >= 0
        wp[used] = np.minimum(wp[used], wp[s.mir[used]])  # one weight per pair
        solver.set_weights(0.5 + 0.5 * rng.random(m.n), np.ones(m.n), wp)
    if bcs:
        solver.add_bc(x <= x.min() + 1e-4, "fixed", spin="free")
        solver.add_bc(x >= x.max() - 1e-4, "velocity", np.array([3.0, 0.0]),
                      history=lambda t: min(1.0, t / 2e-6))
    return solver


class _Count:
    """The solver's kernel module, counting the calls of sides_forces by (kick, drift)."""

    def __init__(self):
        self.calls: dict = {}

    def __getattr__(self, name):
        f = getattr(kernels2d, name)
        if name != "sides_forces":
            return f

        def counted(*args):
            key = (bool(args[-5]), bool(args[-4]))  # kick, drift
            self.calls[key] = self.calls.get(key, 0) + 1
            return f(*args)

        return counted


def _run(scene, threads, general, blocks):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        solver = _solver(*scene)
        if general:  # the reference: unfused general passes
            solver._fusable = lambda: False
            solver._one_pass = lambda: False
        solver.k = counter = _Count()
        broken = [solver.step(n) for n in blocks]
    finally:
        numba.set_num_threads(before)
    return solver, broken, counter.calls


# (eps_crit, weights, bcs), and the energy book's residual bound over the energy turned over
# (initial + |boundary work| + released + friction; measured 1.3e-5, 9.1e-5, 2.3e-3: the
# breaks' book closes to O(F v dt) per break, solver._forces_after_breaks)
SCENES = {"plain": ((None, False, False), 1e-4), "weights-bcs": ((None, True, True), 1e-3),
          "breaking-bcs": ((2e-3, False, True), 2e-2)}


@needs_two
@pytest.mark.parametrize("name", list(SCENES))
def test_one_pass_on_two_threads_is_the_general_passes_bit_for_bit(name):
    scene, tol = SCENES[name]
    blocks = [1, 2, 47, 100]  # single steps (no fused drift) and long calls
    ref, broken_ref, calls = _run(scene, 1, True, blocks)
    assert calls == {}
    book = ref.energies()
    turned = book["initial"] + abs(book["boundary"]) + book["broken"] + book["friction"]
    assert abs(book["residual"]) < tol * turned  # a conservative, stable run
    if scene[0]:
        assert sum(broken_ref) > 0 and ref.has_contacts  # the region leaves the path mid-run
    for threads in (1, 2):  # on one thread: the unfused one-pass step
        new, broken, calls = _run(scene, threads, False, blocks)
        if threads == 1:
            assert set(calls) == {(False, False)}
        else:  # every force pass of a step kicks; all but a call's last step also drift
            assert calls.get((True, True), 0) > 0 and (False, False) not in calls
            if not scene[0]:
                assert calls[(True, True)] == sum(blocks) - len(blocks)
                assert calls[(True, False)] == len(blocks)
        assert broken == broken_ref
        for name in FIELDS:
            a, b = getattr(ref.state, name), getattr(new.state, name)
            assert np.array_equal(a, b), f"{name} differs ({threads} threads)"
        assert new.energies() == ref.energies()


def _parallel(f) -> bool:
    return bool(getattr(f, "targetoptions", {}).get("parallel"))


@needs_two
def test_two_parallel_regions_per_step():
    """A call of n steps on two threads, no contact search or switch: the drift of the first
    step, then per step strain_pass and sides_forces (each one parallel region: sides_forces'
    marked sides are a reduction, no array and sum of their own), 2 n + 1 in all."""
    solver = _solver(None, False, False)
    regions = []

    class Wrap:
        def __init__(self, mod):
            self.mod = mod

        def __getattr__(self, name):
            f = getattr(self.mod, name)
            if not _parallel(f):
                return f

            def called(*args):
                regions.append(name)
                return f(*args)

            return called

    import mca_fem.mca.solver as S

    before = numba.get_num_threads()
    numba.set_num_threads(2)
    solver.k = Wrap(kernels2d)
    S.motion = Wrap(motion)
    try:
        solver.step(1)
        regions.clear()
        solver.step(10)
    finally:
        S.motion = motion
        numba.set_num_threads(before)
    assert regions[0] == "kick_drift_2d"
    assert regions[1:] == ["strain_pass", "sides_forces"] * 10
