"""Linked -> unlinked switching by equivalent strain and stress, and the calibration of eps_crit.

References: the calibration of the equivalent pair strain (docs/theory-mca.md): in uniaxial
stress (3D) or in-plane uniaxial stress under plane strain (2D) a pair along the load axis
reaches eps_eq = eps_crit when the axial strain does. The bulk onset is therefore
eps_crit / max_pairs(eps_eq / eps_axial), the maximum over the lattice's pair directions of the
closed-form equivalent strain of the continuum strain (1 along a lattice direction; FCC loaded
along [100], whose pairs lie at 45 degrees, breaks at 1.265 eps_crit): within 1 % for two
orientations each. The outer layers are given an unbreakable copy of the material, since surface
automata (missing slots count 0 in the mean strain) unlink earlier -- at 0.94 eps_crit in 2D --
and the failure then runs inward one layer per step.
The von Mises criterion unlinks at sigma_eq = sigma_crit in tension (within 1 %) and never in
hydrostatic compression.
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from test_drucker_prager import axis_rotation, first_interior_break

E, NU = 1e9, 0.3
EPS_CRIT = 1e-6


def model_with(kind, cells, fracture, rotation=None):
    """Outer two layers unbreakable (material 1), the rest breakable (material 0)."""
    from mca_fem.mca import analysis
    from mca_fem.mca.model import build_model

    mat = Material(E=E, nu=NU, rho=1000.0, strength=fracture)
    probe = block(kind, cells, 1e-3, mat, c_moment=0.25, rotation=rotation)
    mid = (analysis.surface_layers(probe, 2) > 0).astype(np.int32)
    model = build_model(probe.packing, [mat, mat.with_(strength=None)], mid=mid, c_moment=0.25)
    return MCASolver(model, dt=1e-12)


def predicted_onset(packing, grad_unit, dim):
    """Axial strain at which the most strained pair direction reaches eps_crit (closed form)."""
    from mca_fem.mca.law import strain_calibration

    d = packing.points[packing.bonds()[:, 1]] - packing.points[packing.bonds()[:, 0]]
    n = d / np.linalg.norm(d, axis=1)[:, None]
    eps = 0.5 * (grad_unit + grad_unit.T)
    e = np.einsum("pi,ij,pj->p", n, eps, n)
    dev = e - np.trace(eps) / 3.0
    shear = np.linalg.norm(n @ eps - e[:, None] * n, axis=1)
    value = strain_calibration(dim, NU) * np.sqrt(dev**2 + shear**2)
    return EPS_CRIT / value[e > 0].max()


@pytest.mark.parametrize("axis", [(1, 0, 0), (1, 1, 0)])
def test_strain_criterion_calibration_3d(axis):
    rot = axis_rotation(axis)
    steps = np.linspace(0, 1.5 * EPS_CRIT, 601)[1:]
    unit = rot @ np.diag([1.0, -NU, -NU]) @ rot.T
    solver = model_with("fcc", (3, 3, 3), Fracture("strain", eps_crit=EPS_CRIT))
    k = first_interior_break(solver, [e * unit for e in steps])
    expect = predicted_onset(solver.model.packing, unit, 3)
    print(f"3D axis {axis}: breaks at axial strain {steps[k] / EPS_CRIT:.4f} eps_crit "
          f"(closed form {expect / EPS_CRIT:.4f})")
    assert steps[k] == pytest.approx(expect, rel=0.01)


@pytest.mark.parametrize("angle", [0.0, 15.0])
def test_strain_criterion_calibration_2d(angle):
    steps = np.linspace(0, 1.5 * EPS_CRIT, 601)[1:]
    lat = NU / (1 - NU)
    unit = np.diag([1.0, -lat])
    solver = model_with("hex", (10, 10), Fracture("strain", eps_crit=EPS_CRIT), np.radians(angle))
    k = first_interior_break(solver, [e * unit for e in steps])
    unit3 = np.diag([1.0, -lat, 0.0])  # plane strain: eps_zz = 0 in the trace
    pk = solver.model.packing
    from types import SimpleNamespace
    pts3 = np.column_stack([pk.points, np.zeros(pk.n)])
    expect = predicted_onset(SimpleNamespace(points=pts3, bonds=pk.bonds), unit3, 2)
    print(f"2D lattice at {angle} deg: breaks at axial strain {steps[k] / EPS_CRIT:.4f} eps_crit "
          f"(closed form {expect / EPS_CRIT:.4f})")
    assert steps[k] == pytest.approx(expect, rel=0.01)


def test_stress_criterion():
    sc = 1e3
    steps = np.linspace(0, 1.5 * sc / E, 601)[1:]
    grads = [np.diag([e, -NU * e, -NU * e]) for e in steps]
    k = first_interior_break(model_with("fcc", (3, 3, 3), Fracture("stress", sigma_crit=sc)), grads)
    assert E * steps[k] == pytest.approx(sc, rel=0.01)
    solver = model_with("fcc", (3, 3, 3), Fracture("stress", sigma_crit=sc))
    s, m = solver.state, solver.model
    s.x[:] = m.x0 * (1 - 1e-5)  # hydrostatic compression far above sigma_crit in magnitude
    solver._forces()
    assert not (s.st == P.CONTACT).any()
