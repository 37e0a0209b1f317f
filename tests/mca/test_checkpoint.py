"""Checkpoint and restart: a run split by save/restore equals the uninterrupted run bit for bit.

The scene exercises every stored state: prescribed velocities, fracture (pairs switch to unlinked
and touch again), plasticity off/on. Reference: the uninterrupted run; tolerance: exact equality.
"""

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

MAT = Material(E=1e9, nu=0.25, rho=1000.0, yield_stress=2e6, hardening=1e8,
               strength=Fracture("strain", eps_crit=4e-3))


def make(model_cells=(14, 8)):
    model = block("hex", model_cells, 1e-3, MAT)
    solver = MCASolver(model, safety=0.8)
    y = model.x0[:, 1]
    solver.add_bc(y > y.max() - 1e-3, "velocity", [0.0, 2.0])
    solver.add_bc(y < y.min() + 1e-3, "fixed")
    return solver


def test_restart_is_bit_identical(tmp_path):
    whole = make()
    whole.step(400)
    assert (whole.state.st == 2).any(), "the scene should break pairs before the end"
    first = make()
    first.step(250)
    path = first.save(tmp_path / "ckpt.npz")
    second = make()
    second.restore(path)
    second.step(150)
    for name, a in whole.state.arrays().items():
        b = second.state.arrays()[name]
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
    assert whole.state.t == second.state.t
