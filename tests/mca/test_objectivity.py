"""Objectivity: a kinematically prescribed rigid rotation leaves the body-frame stress unchanged.

Reference: a rigid rotation does no work and changes no strain; the Cauchy stress rotates with
the body. A body is rotated by 10, 45 and 90 degrees in 100 increments (the law evaluated after
each); the stress in the body frame may change by at most 1e-8 of the stress of a 1e-3 strain
(E * 1e-3), for an unstressed body and for one prestressed by an affine strain (with shear).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

MAT = Material(E=1e9, nu=0.3, rho=1000.0)
TOL = 1e-8 * MAT.E * 1e-3


def _tensor(sig, dim):
    if dim == 2:
        xx, yy, xy, zz = sig.T
        return np.stack([np.stack([xx, xy, 0 * xx], -1), np.stack([xy, yy, 0 * xx], -1),
                         np.stack([0 * xx, 0 * xx, zz], -1)], -2)
    xx, yy, zz, yz, xz, xy = sig.T
    return np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1),
                     np.stack([xz, yz, zz], -1)], -2)


def rotate_body(kind, cells, angle_deg, prestrain):
    model = block(kind, cells, 1e-3, MAT, c_moment=0.3)
    dim = model.dim
    solver = MCASolver(model, dt=1e-12)
    axis = np.array([0.0, 0.0, 1.0]) if dim == 2 else np.array([1.0, 2.0, 3.0]) / np.sqrt(14)
    eps = prestrain * (np.eye(dim) + 0.5 * np.ones((dim, dim)))
    z = analysis.affine_dofs(model, eps)
    analysis.impose(solver, z)
    base = model.x0 + z[: model.n * dim].reshape(model.n, dim)
    sig0 = _tensor(solver.state.sig.copy(), dim)
    s = solver.state
    for k in range(1, 101):
        rot = Rotation.from_rotvec(np.radians(angle_deg) * k / 100 * axis)
        mat3 = rot.as_matrix()
        s.rot_prev[:] = s.rot
        if dim == 2:
            s.x[:] = base @ mat3[:2, :2].T
            s.rot[:] = np.radians(angle_deg) * k / 100
        else:
            s.x[:] = base @ mat3.T
            q = rot.as_quat()  # x, y, z, w
            s.rot[:] = [q[3], q[0], q[1], q[2]]
        solver._forces()
    sig = _tensor(s.sig, dim)
    body = np.einsum("ji,njk,kl->nil", mat3, sig, mat3)  # R^T sigma R
    return np.abs(body - sig0).max()


@pytest.mark.parametrize("angle", [10.0, 45.0, 90.0])
@pytest.mark.parametrize("prestrain", [0.0, 1e-3])
@pytest.mark.parametrize("kind,cells", [("hex", (8, 8)), ("fcc", (2, 2, 2))])
def test_rigid_rotation_is_stress_free(kind, cells, angle, prestrain):
    change = rotate_body(kind, cells, angle, prestrain)
    print(f"{kind} {angle} deg prestrain {prestrain}: body-frame change {change / (MAT.E * 1e-3):.1e} of E*1e-3")
    assert change <= TOL
