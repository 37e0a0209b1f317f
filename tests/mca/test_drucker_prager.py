"""Drucker--Prager switching on the automaton invariants.

3D, nu = 0.25, uniaxial stress (elastic, lateral strain -nu eps) along two lattice directions
([100] and [111] of the FCC packing), in tension and in compression: the first interior pair
unlinks at sigma_t and at sigma_c within 5 % (the criterion acts on the mean of the two
automata's von Mises and mean stresses; pair-level invariants would give 0.54-1.92 sigma_c).
2D plane strain along an in-plane path: the onset load factor equals that of the continuum
Drucker--Prager function on the plane-strain Hooke stress (with sigma_zz) within 5 %.
The strains are small (1e-6) so that the small-strain references hold to 1e-6.
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import params as P
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

E, NU = 1e9, 0.25
ST, SC = 1e3, 3e3  # strengths [Pa]: onset strains ~1e-6


def first_interior_break(solver, grads):
    """Index of the first load step at which a pair between two interior automata unlinks."""
    model = solver.model
    inner = analysis.surface_layers(model, 2) == 0
    rows = np.repeat(np.arange(model.n), model.capacity)
    for k, grad in enumerate(grads):
        s = solver.state
        s.rot_prev[:] = s.rot
        s.x[:] = model.x0 + model.x0 @ np.asarray(grad).T
        solver._forces()
        nb = np.maximum(s.nbr, 0)
        broken = (s.st == P.CONTACT) & inner[rows] & inner[nb] & (s.nbr >= 0)
        if broken.any():
            return k
    raise AssertionError("no interior pair broke along the path")


def make(kind, cells):
    mat = Material(E=E, nu=NU, rho=1000.0,
                   strength=Fracture("drucker_prager", sigma_t=ST, sigma_c=SC))
    return MCASolver(block(kind, cells, 1e-3, mat, c_moment=0.25), dt=1e-12)


def axis_rotation(axis):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    b = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    b /= np.linalg.norm(b)
    return np.column_stack([a, b, np.cross(a, b)])


@pytest.mark.parametrize("axis", [(1, 0, 0), (1, 1, 1)])
@pytest.mark.parametrize("sign,strength", [(1.0, ST), (-1.0, SC)])
def test_uniaxial_onset_3d(axis, sign, strength):
    rot = axis_rotation(axis)
    steps = np.linspace(0, 1.5 * strength / E, 301)[1:]
    grads = [rot @ np.diag([sign * e, -NU * sign * e, -NU * sign * e]) @ rot.T for e in steps]
    k = first_interior_break(make("fcc", (3, 3, 3)), grads)
    onset = E * steps[k]
    print(f"axis {axis} {'tension' if sign > 0 else 'compression'}: onset {onset:.1f} Pa vs {strength:.1f}")
    assert onset == pytest.approx(strength, rel=0.05)


def test_plane_strain_onset_matches_continuum():
    G = E / (2 * (1 + NU))
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    base = np.array([[1.0, 0.4], [0.4, -0.3]]) * 1e-6

    def dp(t):
        eps = t * base
        tr = np.trace(eps)
        s = np.zeros((3, 3))
        s[:2, :2] = lam * tr * np.eye(2) + 2 * G * eps
        s[2, 2] = lam * tr
        m = np.trace(s) / 3
        dev = s - m * np.eye(3)
        seq = np.sqrt(1.5 * (dev * dev).sum())
        a = SC / ST
        return 0.5 * (a + 1) * seq + 1.5 * (a - 1) * m

    ts = np.linspace(0, 3, 601)[1:]
    continuum = ts[np.argmax([dp(t) > SC for t in ts])]
    k = first_interior_break(make("hex", (10, 10)), [t * base for t in ts])
    print(f"2D plane strain: onset load factor {ts[k]:.3f} vs continuum {continuum:.3f}")
    assert ts[k] == pytest.approx(continuum, rel=0.05)
