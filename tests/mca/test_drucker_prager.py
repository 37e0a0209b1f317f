"""Drucker--Prager switching on the automaton invariants.

3D, nu = 0.25, uniaxial stress (elastic, lateral strain -nu eps) along two lattice directions
([100] and [111] of the FCC packing), in tension and in compression: the first interior pair
unlinks at sigma_t and at sigma_c within REL = 5e-4 (the criterion acts on the mean of the two
automata's von Mises and mean stresses; pair-level invariants would give 0.54-1.92 sigma_c).
2D plane strain along an in-plane path: the onset load factor equals that of the continuum
Drucker--Prager function on the plane-strain Hooke stress (with sigma_zz; closed form, the function
is linear in the load factor) within REL. The onset is located on 300 load steps, then on 100
sub-steps of the bracketing step.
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
REL = 5e-4  # onset tolerance: the located onset is at most one refined load step above the
# true one (5e-5 of sigma_c uniaxial, 1.2e-4 of the plane-strain factor); measured 0, 5e-5, 8.6e-5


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


def onset(factory, grad_of, t_max, n=300, refine=100):
    """Load factor t at which the first interior pair unlinks along grad_of(t), located on n
    steps up to t_max, then on `refine` sub-steps of the bracketing step (fresh solvers): the
    result lies within t_max / (n * refine) above the true onset."""
    ts = np.linspace(0, t_max, n + 1)[1:]
    k = first_interior_break(factory(), [grad_of(t) for t in ts])
    assert k > 0, "broke at the first load step: the path starts too high"
    fine = np.linspace(ts[k - 1], ts[k], refine + 1)[1:]
    return fine[first_interior_break(factory(), [grad_of(t) for t in fine])]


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
    e = onset(lambda: make("fcc", (3, 3, 3)),
              lambda e: rot @ np.diag([sign * e, -NU * sign * e, -NU * sign * e]) @ rot.T,
              1.5 * strength / E)
    print(f"axis {axis} {'tension' if sign > 0 else 'compression'}: onset {E * e:.4f} Pa vs "
          f"{strength:.1f} (rel {E * e / strength - 1:.1e})")
    assert E * e == pytest.approx(strength, rel=REL)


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

    continuum = SC / dp(1.0)  # the stresses, and so dp, are linear in the load factor
    t = onset(lambda: make("hex", (10, 10)), lambda t: t * base, 3.0)
    print(f"2D plane strain: onset load factor {t:.6f} vs continuum {continuum:.6f} "
          f"(rel {t / continuum - 1:.1e})")
    assert t == pytest.approx(continuum, rel=REL)
