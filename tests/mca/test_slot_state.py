"""Optional slot state in 3D (mca.state): the plastic strains epl, gpl are held only when a
material yields and the healing clock heal only when one heals; otherwise they are empty and the
kernels never read them. The reference is the same run with every slot array held (the layout
of a distributed region, ``full_slot_state``): an elastic FCC bar pulled apart (breaks, crack
faces in contact, the contact search, friction) must come out bit for bit the same, and the held
arrays of the reference must stay zero (nothing was dropped)."""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.state import MCAState, ensure_slot_state, full_slot_state, initial_state

OPTIONAL = ("epl", "gpl", "heal", "wp")  # wp: the coupling weights, held as ones


def _bar(healing: bool, yield_stress: float | None = None):
    mat = Material(E=100e9, nu=0.3, rho=5000.0, yield_stress=yield_stress,
                   hardening=5e9 if yield_stress else 0.0,
                   strength=Fracture("strain", eps_crit=2e-3),
                   healing_pressure=1e6 if healing else None, healing_time=1e-7)
    return block("fcc", (6, 3, 3), 1e-3, mat)


def _run(model, state: MCAState | None, steps: int = 160) -> MCASolver:
    solver = MCASolver(model, state=state)
    x = solver.model.x0[:, 0]
    rng = np.random.default_rng(3)
    solver.state.om[...] = 1e2 * rng.standard_normal(solver.state.om.shape)
    apart = np.where(x > 0.5 * (x.min() + x.max()), 12.0, -12.0)  # m/s
    solver.state.v[:, 0] = apart
    solver.step(steps // 4)
    # the halves come back, sliding: the crack faces close (contacts, friction)
    solver.state.v[:, 0] = -apart
    solver.state.v[:, 1] = 0.5 * apart
    solver.step(steps - steps // 4)
    return solver


@pytest.mark.parametrize("healing", [False, True])
def test_empty_optional_slot_state_gives_the_held_state_bit_for_bit(healing):
    model = _bar(healing)
    lean = _run(model, None)
    held = _run(model, full_slot_state(initial_state(model)))
    s, r = lean.state, held.state
    assert s.w_broken.sum() > 0.0 and lean.has_contacts  # pairs broke and touched again
    assert s.w_friction.sum() > 0.0
    ns = s.st.shape[0]
    assert s.epl.shape == (0,) and s.gpl.shape == (0, 3)
    assert s.heal.shape == ((ns,) if healing else (0,))
    for name, a in s.arrays().items():
        b = getattr(r, name)
        if name in OPTIONAL and a.shape[0] == 0:
            assert b.shape[0] == ns
            if name == "wp":
                assert np.all(b == 1.0), "wp of the held run is not 1"
            elif name != "heal":
                assert not b.any(), f"{name} of the held run is not zero"
            continue
        assert np.array_equal(a, b), f"{name} differs"
    assert lean.energies() == held.energies()
    # the lean region's slot arrays: 48 B per slot less (epl 8, gpl 24, heal 8, wp 8; heal
    # held when healing)
    saved = sum(getattr(r, k).nbytes - getattr(s, k).nbytes for k in OPTIONAL)
    assert saved == ns * (40 if healing else 48)


def test_a_yielding_model_given_an_elastic_state_gets_its_plastic_state():
    elastic, yielding = _bar(False), _bar(False, yield_stress=2e8)
    state = initial_state(elastic)
    assert state.epl.shape == (0,)
    ensure_slot_state(state, yielding)
    assert state.epl.shape == (state.st.shape[0],) and state.gpl.shape == state.tau.shape
    solver = _run(yielding, state, steps=60)
    assert solver.state.w_plastic.sum() > 0.0 and np.abs(solver.state.gpl).max() > 0.0
