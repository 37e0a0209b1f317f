"""The fused step (closing kick, and the next opening kick and drift, inside the force pass:
two parallel regions per step) against the unfused sequence of kernels (drift, side pass,
force pass, kick: the kernel-reference tests check those). Same arithmetic in another order of
passes, so the states must be equal bit for bit, through boundary conditions of every kind
(rotations and free spins too), pair switches (the opening then waits for the forces after the
switch), contact searches, friction and plasticity, in 2D and 3D and on 1 and 2 threads. The 2D
elastic bar takes the one-pass row (kernels2d.sides_forces with the kicks and the drift) until
its first break, the other cases the general passes."""

import numba
import numpy as np
import pytest

from mca_fem.materials import Material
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


V_APART = 10.0  # m/s: the halves of the bar fly apart and it breaks within the run
FIELDS = ("x", "v", "rot", "rot_prev", "om", "f", "trq", "tau", "mom", "epl", "gpl", "ebar",
          "sig", "st", "r0", "w_plastic", "w_friction", "w_broken", "e_boundary", "w_clip")


def _scene(dim, yield_stress):
    E = 100e9
    mat = Material(E=E, nu=0.3, rho=5000.0, yield_stress=yield_stress,
                   hardening=0.05 * E if yield_stress else 0.0,
                   strength=Fracture("strain", eps_crit=1.2e-3 if yield_stress else 2e-3))
    cells = (14, 8) if dim == 2 else (6, 4, 4)
    solver = MCASolver(block("hex" if dim == 2 else "fcc", cells, 1e-3, mat), contact_skin=None)
    x = solver.model.x0[:, 0]
    lo, hi = x <= x.min() + 1e-4, x >= x.max() - 1e-4
    y = solver.model.x0[:, 1]
    top = (y >= y.max() - 1e-4) & ~lo & ~hi
    pull = np.zeros(dim)
    pull[0] = 200.0  # m/s: the bar breaks within the run
    solver.add_bc(lo, "fixed", spin="free")
    bottom = np.flatnonzero((y <= y.min() + 1e-4) & ~lo & ~hi)
    omega = np.array([300.0]) if dim == 2 else np.array([0.0, 0.0, 300.0])  # rad/s
    solver.add_bc(bottom[::2], "rotation", omega, centre=solver.model.x0[bottom[0]])
    solver.add_bc(hi, "velocity", pull, history=lambda t: min(1.0, t / 1e-5))  # dt ~ 2e-7 s
    side = np.flatnonzero(top)
    solver.add_bc(side[::3], "force", np.full(dim, -5.0), history=lambda t: np.sin(t / 3e-6))
    solver.add_bc(side[1::3], "spring", 1e4)
    solver.add_bc(side[2::3], "dashpot", 10.0)
    rng = np.random.default_rng(1)
    solver.state.om[...] = 1e2 * rng.standard_normal(solver.state.om.shape)
    solver.state.v[:, 0] = np.where(x > 0.5 * (x.min() + x.max()), V_APART, -V_APART)
    return solver


class _OnePass:
    """The solver's kernel module, counting the fused one-pass force passes (kernels2d
    sides_forces with the kick: 2D, elastic, until the first break)."""

    def __init__(self, module):
        self.module, self.fused = module, 0

    def __getattr__(self, name):
        f = getattr(self.module, name)
        if name != "sides_forces":
            return f

        def counted(*args):
            self.fused += bool(args[-5])  # kick
            return f(*args)

        return counted


def _run(dim, yield_stress, fused, threads, blocks):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        solver = _scene(dim, yield_stress)
        solver._fusable = lambda: fused  # fused (also on one thread) or the unfused passes
        solver.k = counter = _OnePass(solver.k)
        broken = [solver.step(n) for n in blocks]
    finally:
        numba.set_num_threads(before)
    solver.one_pass_fused = counter.fused
    return solver, broken


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("yield_stress", [None, 1e8])
def test_fused_step_is_the_unfused_step_bit_for_bit(dim, yield_stress):
    blocks = [1, 2, 37, 60, 100]  # single steps and long calls; breaks happen in between
    ref, broken_ref = _run(dim, yield_stress, False, 1, blocks)
    assert sum(broken_ref[2:]) > 0 and ref.has_contacts  # switches inside long calls
    assert abs(ref.state.e_boundary).min() > 0.0  # every kind of boundary work booked
    if yield_stress:
        assert ref.state.w_plastic.sum() > 0.0
    x_id = id(ref.state.x)
    assert not hasattr(ref, "_work") or "x_alt" not in ref._work
    for threads in (1, 2):
        new, broken = _run(dim, yield_stress, True, threads, blocks)
        assert broken == broken_ref
        for name in FIELDS:
            a, b = getattr(ref.state, name), getattr(new.state, name)
            assert np.array_equal(a, b), f"{name} differs ({threads} threads)"
        assert new.energies() == ref.energies() and "x_alt" in new._work  # it was fused
        # 2D elastic: the one-pass row (side update, forces, kicks, drift) until the breaks
        assert (new.one_pass_fused > 0) == (dim == 2 and not yield_stress)
    assert id(ref.state.x) == x_id
