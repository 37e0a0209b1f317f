"""Patch tests: an affine field prescribed on the two outermost layers gives Hooke's stress inside.

Reference: linear elasticity, sigma = lam tr(eps) I + 2 G eps (3D; 2D plane strain with
sigma_zz = lam tr(eps)). The interior is solved to equilibrium on the assembled linearised
operator (relative residual <= 1e-12), then every interior automaton's Love--Weber stress is
computed by the engine's kernels at the solved state and compared with Hooke: tolerance 1e-6 of
the largest Hooke stress component (the kernels' round-off floor at strain 1e-7 is ~1e-7).

The kernels use the exact finite-deformation pair geometry, so an affine shear of amplitude a
also changes the volume by O(a^2); near incompressibility (lam/G = 49 at nu = 0.49) that second
order term reaches 14 a relative to the shear stress (1.4e-6 at a = 1e-7, measured). The test
therefore compares the odd part of the response, (sigma(+z) - sigma(-z))/2, which is the
kernels' linear response up to O(a^3).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

AMP = 1e-7
CASES = {
    "tension": lambda d: np.diag([AMP] + [0.0] * (d - 1)),
    "shear": lambda d: AMP * (np.eye(d)[[1, 0] + list(range(2, d))] - np.diag([0, 0, 1][:d] if d == 3 else [0, 0])),
    "hydrostatic": lambda d: AMP * np.eye(d),
}


def hooke(eps: np.ndarray, mat: Material) -> np.ndarray:
    """Hooke stress in the kernels' component order (2D xx,yy,xy,zz; 3D xx,yy,zz,yz,xz,xy)."""
    tr = np.trace(eps)
    s = mat.lam * tr * np.eye(eps.shape[0]) + 2 * mat.G * eps
    if eps.shape[0] == 2:
        return np.array([s[0, 0], s[1, 1], s[0, 1], mat.lam * tr])
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1]])


def patch_error(kind, cells, nu, case):
    mat = Material(E=2e9, nu=nu, rho=1500.0)
    model = block(kind, cells, 1e-3, mat, c_moment=0.25)
    dim = model.dim
    eps = CASES[case](dim)
    layers = analysis.surface_layers(model, 2)
    z_aff = analysis.affine_dofs(model, eps)
    z, res = analysis.solve_equilibrium(model, layers > 0, z_aff)
    sig = []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        sig.append(solver.state.sig.copy())
    linear = 0.5 * (sig[0] - sig[1])
    inner = layers == 0
    ref = hooke(eps, mat)
    err = np.abs(linear[inner] - ref).max() / np.abs(ref).max()
    return err, res, inner.sum()


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.4, 0.49])
@pytest.mark.parametrize("case", sorted(CASES))
def test_patch_2d_hex(nu, case):
    err, res, n_inner = patch_error("hex", (14, 14), nu, case)
    print(f"2D hex nu={nu} {case}: stress error {err:.2e}, solve residual {res:.1e}, {n_inner} inner")
    assert res <= 1e-12
    assert n_inner > 50
    assert err <= 1e-6


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.4, 0.49])
@pytest.mark.parametrize("case", sorted(CASES))
def test_patch_3d_fcc(nu, case):
    err, res, n_inner = patch_error("fcc", (4, 4, 4), nu, case)
    print(f"3D fcc nu={nu} {case}: stress error {err:.2e}, solve residual {res:.1e}, {n_inner} inner")
    assert res <= 1e-12
    assert n_inner > 20
    assert err <= 1e-6
