"""Static analysis helpers on an MCA model: surface layers, linear equilibrium, kinematic states.

Used by the patch and free-surface tests and by quasi-static validation scenes. The linear
solve uses the independent reference stiffness of :mod:`mca_fem.mca.linear`; the stresses are then
evaluated by the engine's own kernels at the solved configuration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mca_fem.mca.linear import linear_stiffness
from mca_fem.mca.model import MCAModel
from mca_fem.mca.solver import MCASolver

if TYPE_CHECKING:
    from mca_fem.materials import Material


def surface_layers(model: MCAModel, depth: int) -> np.ndarray:
    """Layer index (N,) int: 1 for automata with an incomplete neighbourhood, 2 for their
    neighbours, ... up to ``depth``; 0 beyond (the interior)."""
    n = model.n
    b = model.bonds
    adj = sp.coo_matrix((np.ones(2 * len(b)), (np.r_[b[:, 0], b[:, 1]], np.r_[b[:, 1], b[:, 0]])),
                        shape=(n, n)).tocsr()
    layer = np.zeros(n, np.int64)
    front = np.bincount(b.ravel(), minlength=n) < model.packing.n_c
    layer[front] = 1
    for d in range(2, depth + 1):
        reach = (adj @ front.astype(float)) > 0
        front = reach & (layer == 0)
        layer[front] = d
    return layer


def rotation_part(grad: np.ndarray) -> np.ndarray:
    """Rotation of a displacement gradient (dim, dim): 2D scalar (1,), 3D axial vector (3,)."""
    w = 0.5 * (grad - grad.T)
    if grad.shape[0] == 2:
        return np.array([w[1, 0]])
    return np.array([w[2, 1], w[0, 2], w[1, 0]])


def solve_equilibrium(model: MCAModel, prescribed: np.ndarray, z_prescribed: np.ndarray,
                      material: Material | None = None, method: str = "direct",
                      rtol: float = 1e-12) -> tuple[np.ndarray, float]:
    """Linear static equilibrium with some automata's dofs prescribed and no load elsewhere.

    Args:
        prescribed (N,) bool: automata whose translations and rotations are given.
        z_prescribed (ndof,): full dof vector (linear.py ordering) holding the prescribed values.
        method: "direct" (sparse LU) or "cg" (conjugate gradients with the diagonal as
            preconditioner, for 3D systems beyond ~50,000 dofs; K_II is symmetric positive
            definite once some automata are prescribed).
        rtol: relative residual at which "cg" stops [-].
    Returns:
        (z (ndof,), relative residual ||K_II z_I + K_IB z_B|| / ||K_IB z_B||).
    """
    if method not in ("direct", "cg"):
        raise ValueError(f"method must be 'direct' or 'cg', got {method!r}")
    mat = material or model.materials[0]
    k = linear_stiffness(model.x0, model.bonds, model.packing, mat, model.c_moment)
    dim, nr = model.dim, model.n_rot
    fixed = np.concatenate([np.repeat(prescribed, dim), np.repeat(prescribed, nr)])
    free = ~fixed
    k = k.tocsr()
    kii = k[free][:, free].tocsc()
    rhs = -(k[free][:, fixed] @ z_prescribed[fixed])
    z = z_prescribed.copy()
    if method == "direct":
        z[free] = spla.spsolve(kii, rhs)
    else:
        kii = kii.tocsr()
        dinv = 1.0 / kii.diagonal()
        pre = spla.LinearOperator(kii.shape, matvec=lambda y: dinv * y, dtype=float)
        z[free], info = spla.cg(kii, rhs, rtol=rtol, atol=0.0, maxiter=20 * kii.shape[0],
                                M=pre)
        if info != 0:
            raise RuntimeError(f"solve_equilibrium: CG did not reach rtol = {rtol} (info {info})")
    res = np.linalg.norm(kii @ z[free] - rhs) / max(np.linalg.norm(rhs), 1e-300)
    return z, float(res)


def affine_dofs(model: MCAModel, grad: np.ndarray) -> np.ndarray:
    """Dof vector (linear.py ordering) of the affine field u = grad x, rotations = its rotation."""
    u = model.x0 @ np.asarray(grad).T
    th = np.tile(rotation_part(np.asarray(grad)), (model.n, 1))
    return np.concatenate([u.ravel(), th.ravel()])


def quaternions(theta: np.ndarray) -> np.ndarray:
    """Unit quaternions (N,4) (w, x, y, z) of rotation vectors theta (N,3) [rad]."""
    a = np.linalg.norm(theta, axis=1)
    s = np.where(a > 0, np.sin(0.5 * a) / np.where(a > 0, a, 1.0), 0.5)
    return np.column_stack([np.cos(0.5 * a), theta * s[:, None]])


def impose(solver: MCASolver, z: np.ndarray) -> None:
    """Set positions and orientations to the reference plus the dofs z, in one increment from
    the current state, and evaluate the law there (kernels only)."""
    m, s = solver.model, solver.state
    n, dim = m.n, m.dim
    u = z[: n * dim].reshape(n, dim)
    th = z[n * dim:].reshape(n, m.n_rot)
    s.rot_prev[:] = s.rot
    s.x[:] = m.x0 + u
    if dim == 2:
        s.rot[:] = th[:, 0]
    else:
        s.rot[:] = quaternions(th)
    solver.compute_forces()


def plain_love_weber_2d(solver: MCASolver) -> np.ndarray:
    """The plain Love--Weber stress (N, 4) [Pa] (xx, yy, xy, zz) of a 2D solver's current state:
    ``(1/V) sum_j q_j A (sigma_j n n + sym(tau_j t n))`` over the sides present with the full
    cell volume V, i.e. missing sides as zero-traction faces in their own directions, and
    ``szz = lam dim ebar + zoff``. The kernels use it for complete stars only; for automata with
    missing neighbours they fit the stress to the sides present (:mod:`mca_fem.mca.surface`).
    For comparisons (NumPy; one material and radius, no contacts: raises otherwise)."""
    from mca_fem.mca import params as P

    m, s = solver.model, solver.state
    if (m.dim != 2 or len(m.materials) != 1 or np.any(s.st == P.CONTACT)
            or np.ptp(m.rad) != 0.0):
        raise ValueError("plain_love_weber_2d needs a 2D model of one material and one radius "
                         "without contacts")
    mat = m.materials[0]
    cap = m.capacity
    k = np.flatnonzero(s.st == P.LINKED)
    i, j = k // cap, s.nbr[k]
    d = s.x[j] - s.x[i]
    r = np.linalg.norm(d, axis=1)
    n = d / r[:, None]
    e = (r - s.r0[k]) / s.r0[k]
    sigma = 2.0 * mat.G * (e - s.epl[k]) + 2.0 * mat.lam * s.ebar[i]
    wq = 0.5 * r * m.packing.contact_area
    a = wq * (sigma * n[:, 0] - s.tau[k] * n[:, 1])
    b = wq * (sigma * n[:, 1] + s.tau[k] * n[:, 0])
    out = np.zeros((m.n, 4))
    np.add.at(out[:, 0], i, a * n[:, 0])
    np.add.at(out[:, 1], i, b * n[:, 1])
    np.add.at(out[:, 2], i, 0.5 * (a * n[:, 1] + b * n[:, 0]))
    out[:, :3] /= m.vol[:, None]
    out[:, 3] = 2.0 * mat.lam * s.ebar + s.zoff
    return out
