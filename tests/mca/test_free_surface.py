"""Uniaxial stress with free lateral faces: the stress error of the automata against depth.

Reference: the continuum uniaxial-stress state (3D: sigma_xx = E eps, other components 0;
2D plane strain: sigma_xx = E/(1 - nu^2) eps, sigma_zz = nu sigma_xx). The two outermost layers
at both ends carry the exact continuum displacement; the lateral faces are free; the rest is
solved to equilibrium on the linearised operator and the stresses evaluated by the kernels
(odd part of +-z, see test_patch). At nu = 0.3 every automaton >= 5 d deep (from the free faces
and from the loaded ends) lies within 5e-4 (2D) and 1e-3 (3D) of the reference (relative to
sigma_xx); the error
by depth is printed for nu = 0.3, 0.4 and 0.49 (3D: nu = 0.4, 0.49 in the validation stage).

Measured (34 x 30 hex; 10 x 9 x 9 FCC): 5 d deep 1.5e-4 (2D) and 3.7e-4 (3D) at nu = 0.3. What
remains beyond ~3 d in 2D is the mismatch with the continuum displacement imposed at the ends
(it halves when the strip is twice as long), not the surface layer itself.
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

EPS = 1e-7
DEEP_TOL = {"hex": 5e-4, "fcc": 1e-3}  # measured 1.5e-4 and 3.7e-4: 3x, the end-mismatch floor


def stress_error_by_depth(kind, cells, nu):
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    model = block(kind, cells, 1e-3, mat, c_moment=0.25)
    dim, x0 = model.dim, model.x0
    nu_lat = nu / (1 - nu) if dim == 2 else nu
    grad = np.diag([EPS] + [-nu_lat * EPS] * (dim - 1))
    z_exact = analysis.affine_dofs(model, grad)
    lo, hi = x0.min(axis=0), x0.max(axis=0)
    ends = np.minimum(x0[:, 0] - lo[0], hi[0] - x0[:, 0])
    prescribed = ends < 2.5 * 1e-3 * 2  # the two outermost layers at each end (spacing <= 2r)
    z, res = analysis.solve_equilibrium(model, prescribed, z_exact)
    sig = []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        sig.append(solver.state.sig.copy())
    lin = 0.5 * (sig[0] - sig[1])
    sxx = mat.E * EPS / (1 - nu**2) if dim == 2 else mat.E * EPS
    ref = np.zeros(lin.shape[1])
    ref[0] = sxx
    if dim == 2:
        ref[3] = nu * sxx
    err = np.abs(lin - ref).max(axis=1) / sxx
    lateral = np.min(np.minimum(x0[:, 1:] - lo[1:], hi[1:] - x0[:, 1:]), axis=1)
    depth = np.minimum(lateral, ends) / 2e-3  # in automaton diameters
    return depth, err, res


@pytest.mark.parametrize("kind,cells,nus", [
    ("hex", (34, 30), (0.3, 0.4, 0.49)),
    ("fcc", (10, 9, 9), (0.3,)),
    pytest.param("fcc", (10, 9, 9), (0.3, 0.4, 0.49), marks=pytest.mark.validation),
])
def test_error_by_depth(kind, cells, nus):
    worst = {}
    for nu in nus:
        depth, err, res = stress_error_by_depth(kind, cells, nu)
        assert res <= 1e-10
        bins = np.arange(0, np.floor(depth.max()) + 1)
        curve = [(b, err[(depth >= b) & (depth < b + 1)].max()) for b in bins
                 if ((depth >= b) & (depth < b + 1)).any()]
        print(f"{kind} nu={nu}: max error by depth [d]: "
              + ", ".join(f"{b:.0f}: {e:.1e}" for b, e in curve))
        worst[nu] = err[depth >= 5].max()
        assert (depth >= 5).sum() >= 3
    print(f"{kind} nu=0.3: worst error >= 5 d deep {worst[0.3]:.2e} (tolerance {DEEP_TOL[kind]:g})")
    assert worst[0.3] <= DEEP_TOL[kind]
