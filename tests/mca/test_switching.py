"""Linked -> unlinked switching by equivalent strain and stress, and the calibration of eps_crit.

References: the calibration of the equivalent pair strain (docs/theory-mca.md): in uniaxial
stress (3D) or in-plane uniaxial stress under plane strain (2D) a pair along the load axis
reaches eps_eq = eps_crit when the axial strain does. The bulk onset is therefore
eps_crit / max_pairs(eps_eq / eps_axial), the maximum over the lattice's pair directions of the
closed-form equivalent strain of the continuum strain (1 along a lattice direction; FCC loaded
along [100], whose pairs lie at 45 degrees, breaks at 1.265 eps_crit): within REL = 5e-4 for
two orientations each. The calibration factor c and the uniaxial strain states are derived here
from the definition and Hooke's law (not taken from the law module, which is checked against
them). The outer layers are given an unbreakable copy of the material, since surface
automata (missing slots count 0 in the mean strain) unlink earlier -- at 0.94 eps_crit in 2D --
and the failure then runs inward one layer per step.
The von Mises criterion unlinks at sigma_eq = sigma_crit in tension (within REL) and never in
hydrostatic compression.
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from test_drucker_prager import axis_rotation, onset

E, NU = 1e9, 0.3
EPS_CRIT = 1e-6
REL = 5e-4  # onset located to 5e-5 eps_crit (300 steps, then 100 sub-steps); measured <= 5.0e-5


def model_with(kind, cells, fracture, rotation=None):
    """Outer two layers unbreakable (material 1), the rest breakable (material 0)."""
    from mca_fem.mca import analysis
    from mca_fem.mca.model import build_model

    mat = Material(E=E, nu=NU, rho=1000.0, strength=fracture)
    probe = block(kind, cells, 1e-3, mat, c_moment=0.25, rotation=rotation)
    mid = (analysis.surface_layers(probe, 2) > 0).astype(np.int32)
    model = build_model(probe.packing, [mat, mat.with_(strength=None)], mid=mid, c_moment=0.25)
    return MCASolver(model, dt=1e-12)


def uniaxial_unit_strain(dim):
    """Continuum strain per unit axial strain: uniaxial stress sigma_xx (3D), or in-plane uniaxial
    stress under plane strain (2D, sigma_zz = nu sigma_xx so that eps_zz = 0), from Hooke's law
    eps = ((1 + nu) sigma - nu tr(sigma) I) / E, in 3 x 3."""
    sigma = np.diag([1.0, 0.0, 0.0 if dim == 3 else NU])
    eps = ((1 + NU) * sigma - NU * np.trace(sigma) * np.eye(3)) / E
    assert dim == 3 or abs(eps[2, 2]) < 1e-30
    return eps / eps[0, 0]


def calibration(dim):
    """Factor c of the equivalent pair strain c sqrt((e - tr(eps)/3)^2 + gamma^2) (theory-mca,
    with dim/3 ebar = tr(eps)/3, eps_zz = 0 in 2D), fixed by its definition: the pair along the
    axis (e = 1, gamma = 0) of the unit uniaxial state reaches 1. Derived here from Hooke's law,
    not taken from the law module."""
    return 1.0 / (1.0 - np.trace(uniaxial_unit_strain(dim)) / 3.0)


def predicted_onset(points, bonds, unit, dim):
    """Axial strain at which the most strained pair direction reaches eps_crit (closed form)."""
    d = points[bonds[:, 1]] - points[bonds[:, 0]]
    n = d / np.linalg.norm(d, axis=1)[:, None]
    eps = 0.5 * (unit + unit.T)
    e = np.einsum("pi,ij,pj->p", n, eps, n)
    dev = e - np.trace(eps) / 3.0
    shear = np.linalg.norm(n @ eps - e[:, None] * n, axis=1)
    value = calibration(dim) * np.sqrt(dev**2 + shear**2)
    return EPS_CRIT / value[e > 0].max()


def test_law_calibration_is_the_closed_form():
    from mca_fem.mca.law import strain_calibration

    for dim in (2, 3):
        assert strain_calibration(dim, NU) == pytest.approx(calibration(dim), rel=1e-14)
    # the closed forms of theory-mca: 3 / (2 (1 + nu)) in 3D, 3 (1 - nu) / (2 - nu) in 2D
    assert calibration(3) == pytest.approx(3 / (2 * (1 + NU)), rel=1e-14)
    assert calibration(2) == pytest.approx(3 * (1 - NU) / (2 - NU), rel=1e-14)


@pytest.mark.parametrize("axis", [(1, 0, 0), (1, 1, 0)])
def test_strain_criterion_calibration_3d(axis):
    rot = axis_rotation(axis)
    unit = rot @ uniaxial_unit_strain(3) @ rot.T
    fracture = Fracture("strain", eps_crit=EPS_CRIT)
    e = onset(lambda: model_with("fcc", (3, 3, 3), fracture), lambda e: e * unit, 1.5 * EPS_CRIT)
    pk = model_with("fcc", (3, 3, 3), fracture).model.packing
    expect = predicted_onset(pk.points, pk.bonds(), unit, 3)
    print(f"3D axis {axis}: breaks at axial strain {e / EPS_CRIT:.6f} eps_crit "
          f"(closed form {expect / EPS_CRIT:.6f}, rel {e / expect - 1:.1e})")
    assert e == pytest.approx(expect, rel=REL)


@pytest.mark.parametrize("angle", [0.0, 15.0])
def test_strain_criterion_calibration_2d(angle):
    unit3 = uniaxial_unit_strain(2)  # plane strain: eps_zz = 0 in the trace
    unit = unit3[:2, :2]
    fracture = Fracture("strain", eps_crit=EPS_CRIT)
    e = onset(lambda: model_with("hex", (10, 10), fracture, np.radians(angle)),
              lambda e: e * unit, 1.5 * EPS_CRIT)
    pk = model_with("hex", (10, 10), fracture, np.radians(angle)).model.packing
    pts3 = np.column_stack([pk.points, np.zeros(pk.n)])
    expect = predicted_onset(pts3, pk.bonds(), unit3, 2)
    print(f"2D lattice at {angle} deg: breaks at axial strain {e / EPS_CRIT:.6f} eps_crit "
          f"(closed form {expect / EPS_CRIT:.6f}, rel {e / expect - 1:.1e})")
    assert e == pytest.approx(expect, rel=REL)


def test_stress_criterion():
    sc = 1e3
    e = onset(lambda: model_with("fcc", (3, 3, 3), Fracture("stress", sigma_crit=sc)),
              lambda e: e * uniaxial_unit_strain(3), 1.5 * sc / E)
    print(f"von Mises: onset {E * e:.4f} Pa vs {sc:.1f} (rel {E * e / sc - 1:.1e})")
    assert E * e == pytest.approx(sc, rel=REL)
    solver = model_with("fcc", (3, 3, 3), Fracture("stress", sigma_crit=sc))
    s, m = solver.state, solver.model
    s.x[:] = m.x0 * (1 - 1e-5)  # hydrostatic compression far above sigma_crit in magnitude
    solver._forces()
    assert not (s.st == P.CONTACT).any()
