"""Frictional contact between two materials: one Coulomb cap per pair, and a closed energy book.

A steel disc (2D) or ball (3D) grazes a glass block with friction 0.8, no fracture, at
0.3 Δt_crit (so that the step's own error is small).

References (measured, docs/theory-mca.md "Unlinked pairs"):
- the two sides of every contact pair keep equal shear tractions (2D: τ_i = τ_j in the pair
  frame; 3D: τ_i = −τ_j), to round-off. The stored energy A r0 τ² (1/8G_i + 1/8G_j) of the
  pair's tangential spring is the energy of springs in series, which holds only then;
- the energy book closes: residual −0.93e-4 (2D) and −1.1e-4 (3D) of the input; test 1e-3.
  Capping each side at its own contact stress, as the kernels did before, let the glass side
  slip at a third of the steel side's traction: the sides' tractions parted and the book lost
  −5.9e-3 (2D) and −7.3e-3 (3D) of the input here, −3.0 % in the disc impact of
  ``mca-fem demo`` (now −0.27 %).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import ball, box, fill_region, surface_flags
from mca_fem.mca.solver import MCASolver

GLASS = Material(E=70e9, nu=0.22, rho=2500.0, friction=0.8)
STEEL = Material(E=200e9, nu=0.3, rho=7800.0, friction=0.8)


def _graze(dim: int) -> tuple[MCASolver, tuple[int, int]]:
    r = 1.5e-4
    if dim == 2:
        kind, size, R, steps = "hex", [8e-3, 2e-3], 1e-3, (450, 1500)
    else:
        kind, size, R, steps = "fcc", [3e-3, 3e-3, 1.2e-3], 6e-4, (350, 600)
    block = fill_region(kind, r, box(np.zeros(dim), size), np.zeros(dim), size)
    c = np.array([0.5 * s for s in size[:-1]] + [size[-1] + R + 3 * r])
    pad = np.full(dim, R + 2 * r)
    disc = fill_region(kind, r, ball(c, R), c - pad, c + pad, origin=c)
    gap = cKDTree(block.points).query(disc.points)[0].min()
    up = np.zeros(dim)
    up[-1] = gap - 2.01 * r  # just clear of the block: contact within a few steps
    x = np.ascontiguousarray(np.concatenate([block.points, disc.points - up]))
    pk = replace(block, points=x, surface=surface_flags(x, r, block.n_c))
    mid = np.r_[np.zeros(block.n, np.int32), np.ones(disc.n, np.int32)]
    solver = MCASolver(build_model(pk, [GLASS, STEEL], mid=mid), contacts=True, safety=0.3)
    v = np.zeros(dim)
    v[0], v[-1] = 20.0, -5.0
    solver.state.v[block.n:] = v
    solver.add_bc(np.flatnonzero(block.points[:, -1] < 1.5 * r), "fixed")
    return solver, steps


@pytest.mark.parametrize("dim", [2, 3])
def test_two_material_friction_keeps_one_traction_and_closes_the_book(dim):
    solver, (mid, steps) = _graze(dim)
    s = solver.state
    solver.step(mid)  # the disc is on the block, sliding
    contact = np.flatnonzero((s.st == P.CONTACT) & (np.abs(s.tau).reshape(s.st.size, -1)
                                                     .max(axis=1) > 0))
    assert contact.size
    ti, tj = s.tau[contact], s.tau[s.mir[contact]]
    # 2D: one scalar in the pair frame on both sides; 3D: each side the traction on its owner
    assert np.abs(ti - tj if dim == 2 else ti + tj).max() <= 1e-12 * np.abs(ti).max()
    solver.step(steps - s.step)
    book = solver.energies()
    assert book["friction"] > 0.05 * book["initial"], book  # the disc slid on the block
    assert abs(book["residual"]) <= 1e-3 * book["initial"], book
