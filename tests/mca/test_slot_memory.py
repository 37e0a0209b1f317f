"""3D stepping memory (docs/benchmarks.md, "2026-12-25b: 3D stepping memory"): no spare slots
by default (the contact search grows the rows when a contact needs room), the coupling weights
``wp`` and the clipped contact forces ``fclip`` held only when needed, the initial bond list in
int32, the kinetic energy without (N, 3) temporaries. The reference of each is the layout it
replaces: the same run with two spare slots per automaton and ``wp``, ``fclip`` held from the
start must give the same numbers bit for bit (slot arrays compared by row and position), and
the kinetic energy equals the numpy expressions it replaced to the bit."""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import ball, box, fill_region, union
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.state import hold_pair_weights, initial_state

R = 1e-3
SLOT = ("nbr", "st", "r0", "epl", "gpl", "tau", "mom", "nprev", "wp", "heal")


def _impact_model(spare: int | None, yield_stress: float | None):
    """A brittle FCC plate (16 x 16 x 6 r) and a ball of the same lattice (radius 3 r) 1.5 r
    above it, not bonded to it."""
    mat = Material(E=70e9, nu=0.25, rho=2700.0, strength=Fracture("strain", eps_crit=4e-3),
                   friction=0.3, yield_stress=yield_stress,
                   hardening=2e9 if yield_stress else 0.0)
    half, h, rp = 8 * R, 6 * R, 3 * R
    cz = h + rp + 1.5 * R
    pred = union(box([-half, -half, 0.0], [half, half, h]), ball([0.0, 0.0, cz], rp))
    pk = fill_region("fcc", R, pred, [-half - R, -half - R, -R],
                     [half + R, half + R, cz + rp + R])
    return build_model(pk, mat, spare_slots=spare), h


def _impact(spare: int | None, held: bool, yield_stress: float | None, steps: int = 400):
    model, h = _impact_model(spare, yield_stress)
    state = initial_state(model)
    if held:  # the old layout: wp and fclip held from the start
        hold_pair_weights(state)
        state.fclip = np.zeros_like(state.x)
    solver = MCASolver(model, state=state)
    solver.state.v[model.x0[:, 2] > h + 0.75 * R, 2] = -1000.0  # m/s, the ball
    caps, book = [solver.model.capacity], []
    for _ in range(steps // 40):
        solver.step(40)
        caps.append(solver.model.capacity)
        book.append(solver.energies())
    return solver, caps, book


def _by_position(solver, name):
    """A slot array as (N, cap, ...) (positions within the rows)."""
    a = getattr(solver.state, name)
    n, cap = solver.model.n, solver.model.capacity
    return a.reshape((n, cap) + a.shape[1:])


@pytest.mark.parametrize("yield_stress", [None, 4e8])
def test_a_fragmenting_impact_without_spare_slots_gives_the_old_layout_bit_for_bit(yield_stress):
    lean, caps, book = _impact(None, False, yield_stress)
    ref, caps_ref, book_ref = _impact(2, True, yield_stress)
    s, r = lean.state, ref.state
    # many contacts formed: the rows grew from the 12 FCC neighbours (no spare slot)
    assert caps[0] == 12 and caps_ref[0] == 14
    assert caps[-1] > 12 and (s.st == 2).sum() > 2 * lean.model.n  # CONTACT sides
    assert s.wp.shape == (0,) and r.wp.shape == r.st.shape  # never weighted: wp not held
    assert s.fclip.shape == s.x.shape  # held since the first contact
    assert book == book_ref  # the energy book, every 40 steps
    for name, a in s.arrays().items():
        if name in SLOT or name in ("mir", "count"):
            continue
        assert np.array_equal(a, getattr(r, name)), f"{name} differs"
    assert np.array_equal(s.count, r.count)
    c = min(lean.model.capacity, ref.model.capacity)
    used = _by_position(lean, "nbr")[:, :c] >= 0
    for big in (lean, ref):  # no side beyond the common columns
        assert not (_by_position(big, "nbr")[:, c:] >= 0).any()
    for name in SLOT:
        a, b = getattr(s, name), getattr(r, name)
        if a.shape[0] == 0:  # not held by the lean run: the reference holds its default
            if b.shape[0]:
                assert np.all(b[r.nbr >= 0] == (1.0 if name == "wp" else 0.0)), name
            continue
        assert np.array_equal(_by_position(lean, name)[:, :c][used],
                              _by_position(ref, name)[:, :c][used]), f"{name} differs"
    # the mirror slot as (row, position) of the other side
    ma, mb = _by_position(lean, "mir")[:, :c], _by_position(ref, "mir")[:, :c]
    cl, cr = lean.model.capacity, ref.model.capacity
    assert np.array_equal(np.where(used, ma // cl * 100 + ma % cl, -1),
                          np.where(used, mb // cr * 100 + mb % cr, -1))


def test_a_3d_elastic_state_holds_no_spare_slot_weight_or_clipped_force():
    mat = Material(E=100e9, nu=0.3, rho=5000.0, strength=Fracture("strain", eps_crit=1.0))
    model = block("fcc", (3, 3, 3), R, mat)
    assert model.capacity == 12 and model.bonds.dtype == np.int32
    solver = MCASolver(model)
    solver.step(3)
    s = solver.state
    assert s.wp.shape == (0,) and s.fclip.shape == (0, 3) and not solver.has_contacts
    # coupling weights put in: wp held, the given values
    wp = np.linspace(0.5, 1.0, s.st.shape[0])
    solver.set_weights(np.ones(model.n), None, wp)
    assert np.array_equal(solver.state.wp, wp)
    # 2D keeps its two spare slots and every array
    flat = block("hex", (4, 4), R, mat)
    assert flat.capacity == flat.packing.n_c + 2
    s2 = initial_state(flat)
    assert s2.wp.shape == s2.st.shape and s2.fclip.shape == s2.x.shape


def test_kinetic_energy_equals_the_numpy_expressions_bit_for_bit():
    mat = Material(E=100e9, nu=0.3, rho=5000.0)
    for model in (block("fcc", (3, 3, 3), R, mat), block("hex", (6, 6), R, mat)):
        solver = MCASolver(model)
        rng = np.random.default_rng(5)
        s = solver.state
        s.v[:] = rng.standard_normal(s.v.shape) * rng.uniform(1e-3, 1e2, s.v.shape)
        s.om[...] = 1e3 * rng.standard_normal(s.om.shape)
        s.f[:] = 1e3 * rng.standard_normal(s.f.shape)
        s.trq[...] = rng.standard_normal(s.trq.shape)
        solver.add_bc(np.arange(0, model.n, 7), "fixed")
        solver._fbc[:] = rng.standard_normal(solver._fbc.shape)
        # the expressions of the previous EnergyBook.kinetic_energy
        m_eff, j_eff = 1.0 / solver._inv_m, 1.0 / solver._inv_j
        v2 = (s.v**2).sum(axis=1)
        w2 = (solver._om2() ** 2).sum(axis=1)
        assert solver.kinetic_energy(half_step=False) == float(
            0.5 * (m_eff * v2).sum() + 0.5 * (j_eff * w2).sum())
        h = 0.5 * solver.dt
        free = ~solver.constrained
        a2 = (((s.f + solver._fbc) * solver._inv_m[:, None]) ** 2).sum(axis=1)
        b2 = ((s.trq.reshape(model.n, -1) * solver._inv_j[:, None]) ** 2).sum(axis=1)
        v2 = v2 - np.where(free, h * h * a2, 0.0)
        w2 = w2 - np.where(free, h * h * b2, 0.0)
        assert solver.kinetic_energy() == float(0.5 * (m_eff * v2).sum()
                                                + 0.5 * (j_eff * w2).sum())



def test_wide_rows_take_the_general_paths_with_the_same_decisions():
    """Rows of 72 slots (60 spare: more than kernels3d's 16 vector lanes and the 64 break bits
    of a row) take the scalar geometry, the general side rows and the force pass's direct
    marks. Against the 12-slot rows (vector geometry, fast rows, breaks as bits) over 80 steps
    of the fragmenting impact: the same sides broke and touched (slot states by position), and
    the state moves by round-off only (measured <= 9.3e-15 of each array's largest entry, the
    energy book equal; the wide rows differ by round-off in 9d64ea5 too, so not bit for bit)."""
    lean, _, book = _impact(None, False, None, steps=80)
    wide, caps, book_wide = _impact(60, False, None, steps=80)
    assert caps[0] == 72 and lean.state.w_broken.sum() > 0.0  # wide rows; pairs broke
    c = lean.model.capacity
    st, st_wide = _by_position(lean, "st"), _by_position(wide, "st")
    assert (st == 2).sum() > lean.model.n  # many contact sides
    assert np.array_equal(st, st_wide[:, :c]) and not st_wide[:, c:].any()
    for name in ("x", "v", "rot", "om", "f", "trq", "ebar"):
        a, b = getattr(lean.state, name), getattr(wide.state, name)
        assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max(), name
    for row, row_wide in zip(book, book_wide):
        for k, v in row.items():
            assert abs(v - row_wide[k]) <= 1e-13 * max(abs(row_wide[k]), 1e-30), k
