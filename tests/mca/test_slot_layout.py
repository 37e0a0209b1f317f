"""The layout of the 3D slot vectors (mca.state: ``tau, mom, nprev, gpl`` (S, 3) in Fortran
order, so that the kernels read each component as one contiguous run). Every creator of a state
gives that layout (the constructor converts what it is handed), 2D keeps C order, and the
kernels compiled for the Fortran layout give the same bits as those compiled for C order (the
reference: the same run with the arrays forced back to C order), through plasticity, fracture
and contacts; only the booked plastic work may round differently (see the test)."""

import numpy as np
import pytest

from mca_fem.bench.lattice import bench_model, excite
from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.state import (SLOT_VECTORS, ensure_slot_state, full_slot_state, initial_state,
                               load_state, save_state)

HELD = ("tau", "mom", "nprev")  # always held in 3D; gpl only when a material yields


def _fortran(state, names=HELD):
    return all(getattr(state, k).flags.f_contiguous and getattr(state, k).shape[0] > 1
               for k in names)


def test_every_creator_gives_the_layout(tmp_path):
    model = bench_model(3, 3)
    s = initial_state(model)
    assert _fortran(s) and not s.tau.flags.c_contiguous
    assert _fortran(s.copy()) and _fortran(full_slot_state(s), HELD + ("gpl",))
    save_state(s, tmp_path / "c.npz")
    back, _ = load_state(tmp_path / "c.npz")
    assert _fortran(back)
    for k in HELD:
        assert np.array_equal(getattr(back, k), getattr(s, k))
    s.tau = np.zeros((s.tau.shape[0], 3))  # a creator that builds C order: converted on assignment
    assert _fortran(s)
    yielding = block("fcc", (2, 2, 2), 1e-3, Material(E=100e9, nu=0.3, rho=5000.0,
                                                      yield_stress=1e8, hardening=1e9))
    sy = initial_state(yielding)
    assert _fortran(sy, HELD + ("gpl",))
    sy.gpl = np.zeros((0, 3))
    ensure_slot_state(sy, yielding)
    assert _fortran(sy, HELD + ("gpl",))
    s2 = initial_state(bench_model(2, 3))  # 2D: unchanged, C order
    assert s2.nprev.shape[1] == 2 and s2.nprev.flags.c_contiguous and s2.tau.ndim == 1
    assert SLOT_VECTORS == {"tau", "mom", "nprev", "gpl"}


def _bar(layout: str) -> MCASolver:
    """A yielding FCC bar pulled apart (it yields, breaks, and its fragments touch), with its
    slot vectors in ``layout`` ("F": the state's own; "C": forced back to C order)."""
    E = 100e9
    mat = Material(E=E, nu=0.3, rho=5000.0, yield_stress=5e7, hardening=0.05 * E,
                   strength=Fracture("strain", eps_crit=1.2e-3), friction=0.3)
    solver = MCASolver(block("fcc", (6, 3, 3), 1e-3, mat))
    excite(solver, seed=4)
    x = solver.model.x0[:, 0]
    lo, hi = x <= x.min() + 1e-4, x >= x.max() - 1e-4
    solver.add_bc(lo, "fixed", spin="free")
    solver.add_bc(hi, "velocity", np.array([200.0, 0.0, 0.0]),
                  history=lambda t: min(1.0, t / 1e-5))
    if layout == "C":
        for k in SLOT_VECTORS:
            object.__setattr__(solver.state, k, np.ascontiguousarray(getattr(solver.state, k)))
    return solver


def _force_c(solver):
    """After a slot growth the state's own setattr gave Fortran order again: back to C."""
    for k in SLOT_VECTORS:
        a = getattr(solver.state, k)
        if a.shape[0] > 1 and not a.flags.c_contiguous:
            object.__setattr__(solver.state, k, np.ascontiguousarray(a))


@pytest.mark.validation  # compiles every 3D kernel a second time, for C order (~75 s CPU cold)
def test_fortran_layout_same_bits_as_c():
    runs = {}
    for layout in ("C", "F"):
        solver = _bar(layout)
        assert _fortran(solver.state) == (layout == "F")
        for _ in range(12):
            solver.step(25)
            if layout == "C":
                _force_c(solver)
        assert _fortran(solver.state, HELD + ("gpl",)) == (layout == "F")
        runs[layout] = solver
    c, f = runs["C"].state, runs["F"].state
    broken = int(np.sum(f.st == 2))  # CONTACT sides: the bar broke
    print(f"contact sides {broken}, yielded {int(np.sum(f.eps_p > 0))}, slots {f.st.shape[0]}")
    assert broken > 0 and np.any(f.eps_p > 0)
    for name, a in c.arrays().items():
        if name != "w_plastic":
            assert np.array_equal(a, getattr(f, name)), name
    # the plastic work booked by the J2 return (an output, never read back) may round once
    # differently: the side pass is compiled with FMA contraction, and which products LLVM
    # fuses there depends on whether a side's three components are adjacent (measured 1.9e-16
    # of the largest entry in 21 of the automata; every other array the same bits)
    wp_err = np.abs(c.w_plastic - f.w_plastic).max() / np.abs(c.w_plastic).max()
    print(f"w_plastic difference {wp_err:.1e}")
    assert wp_err <= 2e-15
    ec, ef = runs["C"].energies(), runs["F"].energies()
    for k, v in ec.items():
        assert abs(v - ef[k]) <= 1e-14 * max(abs(v), 1e-300), k
