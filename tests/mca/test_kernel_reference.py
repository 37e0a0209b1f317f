"""The Numba kernels against independent NumPy implementations of the same law.

1. A vectorised NumPy evaluation of the many-body law (normal, tangential with exact finite
   rotations, moments) for one increment from the unstressed state, written from the formulas
   of docs/theory-mca.md (SciPy's Rotation for the 3D kinematics): forces and torques within
   1e-12 of the largest force (round-off), on >= 100 automata with surfaces.
2. The assembled linearised stiffness (mca_fem.mca.linear): at displacement amplitude 1e-8 the
   kernel forces equal -K z within 1e-6 relative (the neglected geometric terms are O(1e-8)).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.linear import linear_stiffness
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

MAT = Material(E=3e9, nu=0.3, rho=2000.0)
C_MOMENT = 0.4


def reference_forces(model, x, theta):
    """Forces (N,dim) and torques (N,n_rot) of the elastic law after one increment from the
    reference state to positions x and rotation vectors theta (N, n_rot)."""
    b = model.bonds
    i = np.r_[b[:, 0], b[:, 1]]
    j = np.r_[b[:, 1], b[:, 0]]
    G, lam, dim = MAT.G, MAT.lam, model.dim
    A, n_c, r_a = model.packing.contact_area, model.packing.n_c, model.packing.radius
    d0 = model.x0[j] - model.x0[i]
    r0 = np.linalg.norm(d0, axis=1)
    n0 = d0 / r0[:, None]
    d = x[j] - x[i]
    r = np.linalg.norm(d, axis=1)
    n = d / r[:, None]
    e = (r - r0) / r0
    ebar = np.bincount(i, weights=e, minlength=model.n) / n_c
    sigma = 2 * G * e + dim * lam * ebar[i]
    # the side of the same pair seen from j is the entry shifted by P
    p = len(b)
    other = np.r_[np.arange(p, 2 * p), np.arange(p)]
    fn = A * 0.5 * (sigma + sigma[other])
    km = C_MOMENT * G * r_a
    q = 0.5 * r
    kt = 2 * G / r0  # traction per unit slip on the reference arms (docs/theory-mca.md)
    if dim == 2:
        t = np.column_stack([-n[:, 1], n[:, 0]])
        dphi = np.arctan2(n0[:, 0] * n[:, 1] - n0[:, 1] * n[:, 0], (n0 * n).sum(1))
        th = theta[:, 0]
        tau = kt * (r * dphi - q * th[i] - q * th[j])
        ft = A * 0.5 * (tau + tau[other])
        fpair = fn[:, None] * n + ft[:, None] * t
        mom = km * (th[j] - th[i])
        tpair = q * ft + A * 0.5 * (mom - mom[other])
        tpair = tpair[:, None]
    else:
        rot = Rotation.from_rotvec(theta)
        ai = rot[i].apply(n0)
        aj = rot[j].apply(n0)
        dl = r[:, None] * n - q[:, None] * ai - q[:, None] * aj
        dl -= (dl * n).sum(1)[:, None] * n
        tau = kt[:, None] * dl
        ft = A * 0.5 * (tau - tau[other])
        fpair = fn[:, None] * n + ft
        mom = km * (rot[j] * rot[i].inv()).as_rotvec()
        tpair = q[:, None] * np.cross(n, ft) + A * 0.5 * (mom - mom[other])
    f = np.zeros((model.n, dim))
    trq = np.zeros((model.n, tpair.shape[1]))
    np.add.at(f, i, fpair)
    np.add.at(trq, i, tpair)
    return f, trq


def kernel_forces(model, z):
    solver = MCASolver(model, dt=1e-12)
    analysis.impose(solver, z)
    return solver.state.f.copy(), solver.state.trq.reshape(model.n, -1).copy()


@pytest.mark.parametrize("kind,cells", [("hex", (12, 12)), ("fcc", (3, 3, 3))])
def test_kernels_match_numpy_reference(kind, cells):
    model = block(kind, cells, 1e-3, MAT, c_moment=C_MOMENT)
    assert model.n >= 100
    rng = np.random.default_rng(7)
    u = 1e-3 * model.packing.radius * rng.standard_normal((model.n, model.dim))
    th = 1e-2 * rng.standard_normal((model.n, model.n_rot))
    f_ref, t_ref = reference_forces(model, model.x0 + u, th)
    f, t = kernel_forces(model, np.concatenate([u.ravel(), th.ravel()]))
    f_err = np.abs(f - f_ref).max() / np.abs(f_ref).max()
    t_err = np.abs(t - t_ref).max() / np.abs(t_ref).max()
    print(f"{kind}: force error {f_err:.1e}, torque error {t_err:.1e}")
    assert f_err <= 1e-12
    assert t_err <= 1e-12


@pytest.mark.parametrize("kind,cells", [("hex", (12, 12)), ("fcc", (3, 3, 3))])
def test_kernels_match_linear_stiffness(kind, cells):
    model = block(kind, cells, 1e-3, MAT, c_moment=C_MOMENT)
    rng = np.random.default_rng(3)
    amp = 1e-8
    u = amp * model.packing.radius * rng.standard_normal((model.n, model.dim))
    th = amp * rng.standard_normal((model.n, model.n_rot))
    z = np.concatenate([u.ravel(), th.ravel()])
    k = linear_stiffness(model.x0, model.bonds, model.packing, MAT, C_MOMENT)
    f_lin = -(k @ z)
    f, t = kernel_forces(model, z)
    got = np.concatenate([f.ravel(), t.ravel()])
    nd = model.n * model.dim
    f_err = np.abs(got[:nd] - f_lin[:nd]).max() / np.abs(f_lin[:nd]).max()
    t_err = np.abs(got[nd:] - f_lin[nd:]).max() / np.abs(f_lin[nd:]).max()
    print(f"{kind}: |f - (-K z)| {f_err:.1e}, torques {t_err:.1e}")
    assert f_err <= 1e-6
    assert t_err <= 1e-6
