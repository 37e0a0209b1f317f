"""Small MCA scenes run serially and distributed by the tests of this folder."""

from __future__ import annotations

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, difference, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block

STEEL = Material(E=200e9, nu=0.3, rho=7800.0)
R = 0.5e-3


def elastic_block(dim: int):
    """2D hex 16x10 cells (~200 automata) or 3D FCC 4x3x3 cells (~230): left face fixed, a
    smooth initial velocity field (every mode excited, no symmetry)."""
    if dim == 2:
        return block("hex", (16, 10), R, STEEL)
    return block("fcc", (4, 3, 3), R, STEEL)


def elastic_setup(solver, model):
    """Boundary conditions and initial velocity (global indices), the same for any solver."""
    x = model.x0
    solver.add_bc(x[:, 0] < x[:, 0].min() + 0.5 * R, "fixed", name="left")
    solver.add_bc(x[:, 0] > x[:, 0].max() - 0.5 * R, "force", [0.0, 2e3] + [0.0] * (model.dim - 2),
                  lambda t: np.sin(2e5 * t), name="right")
    v = np.sin(700 * x[:, :1] + 300 * x[:, 1:2]) * np.array([0.3, -0.2, 0.1][: model.dim])
    return v


def set_velocity(solver, v_global, gid=None, n_own=None):
    """Put a global (N, dim) velocity field into a serial or distributed solver."""
    if gid is None:
        solver.state.v[:] = v_global
    else:
        solver.state.v[:n_own] = v_global[gid[:n_own]]


PLATE_W, PLATE_H, NOTCH = 8e-3, 5e-3, 2.5e-3
RP = 0.25e-3


def notched_plate_model(eps_crit: float = 1.2e-3):
    """A brittle 2D plate 8 x 5 mm (hex, r = 0.25 mm, ~370 automata), edge notch at
    mid-height."""
    notch = box([-1.0, -0.6 * RP], [NOTCH, 0.6 * RP])
    region = difference(box([0, -PLATE_H / 2], [PLATE_W, PLATE_H / 2]), notch)
    pk = fill_region("hex", RP, region, [0, -PLATE_H / 2], [PLATE_W, PLATE_H / 2])
    mat = Material(E=70e9, nu=0.22, rho=2500.0, strength=Fracture("strain", eps_crit=eps_crit))
    return build_model(pk, mat, c_moment=0.25)


def plate_setup(solver, model, velocity: float = 2.0):
    y = model.x0[:, 1]
    ramp = lambda t: min(t / 4e-6, 1.0)  # noqa: E731
    solver.add_bc(y > PLATE_H / 2 - 1.5 * RP, "velocity", [0.0, velocity], ramp, name="top")
    solver.add_bc(y < -PLATE_H / 2 + 1.5 * RP, "velocity", [0.0, -velocity], ramp, name="bottom")


def two_blocks_model():
    """A 2D projectile block (hex 5x4 cells, r = 0.25 mm) flying at a target block of the same
    size 0.5 mm away (~60 automata in all); no bonds between them."""
    left = box([-3.0e-3, -0.9e-3], [-0.5e-3, 0.9e-3])
    right = box([0.25e-3, -0.9e-3], [2.75e-3, 0.9e-3])
    pk = fill_region("hex", RP, lambda p: left(p) | right(p), [-3.0e-3, -0.9e-3],
                     [2.75e-3, 0.9e-3])
    mat = Material(E=70e9, nu=0.22, rho=2500.0, friction=0.3)
    return build_model(pk, mat, c_moment=0.25, spare_slots=3)


def projectile_velocity(model, speed: float = 150.0):
    """(N, 2) velocity: the left block at +speed along x, the right one at rest."""
    v = np.zeros((model.n, 2))
    v[model.x0[:, 0] < 0.0, 0] = speed
    return v
