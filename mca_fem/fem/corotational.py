"""Finite rotations of the P1 continuum: the corotational internal force (issue 18, item 3).

Per simplex e (constant deformation gradient F = Σ_a x_a ⊗ ∇N_a, x = X + u), the polar
decomposition F = R U gives the rotation R; the element's strain is measured in its rotated
frame, ε = sym(Rᵀ F) − I = U − I (the Biot strain), with the model's linear law
σ_loc = 2μ ε + λ tr(ε) I, and the nodal forces are

    f_a = α_e V_e R σ_loc ∇N_a,          W_e = ½ α_e V_e σ_loc : ε,

α_e the mean of the P1 weight α over the cell (the exact ∫α/V), V_e its volume. For an
isotropic law σ_loc commutes with U, so f = ∂W/∂x exactly (a hyperelastic "Biot" material):
rigid motions of any size carry no stress, small strains give the linear element (f = K u to
first order in |∇u|). 2D (plane strain / plane stress λ as the model) and 3D; P1 only.

The rotation: 2D R = (c, −s; s, c) with (c, s) ∝ (F₁₁ + F₂₂, F₂₁ − F₁₂); 3D the Newton–Schulz
iteration R ← ½ R (3I − RᵀR) from R = F (quadratic while |FᵀF − I| < ½, 2–4 iterations to
1e-15), Higham's R ← ½ (R + R⁻ᵀ) beyond.

The kernel loops over the rank's owned cells in numba (cache=True); ghost contributions are
added to their owners by one reverse scatter.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba as nb
import numpy as np

if TYPE_CHECKING:
    from .model import ElasticModel

__all__ = ["Corotational"]


@nb.njit(cache=True, inline="always")
def _inv_t3(R, out):
    """out = R⁻ᵀ (3 × 3, by cofactors)."""
    c00 = R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]
    c01 = R[1, 2] * R[2, 0] - R[1, 0] * R[2, 2]
    c02 = R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]
    det = R[0, 0] * c00 + R[0, 1] * c01 + R[0, 2] * c02
    out[0, 0], out[0, 1], out[0, 2] = c00 / det, c01 / det, c02 / det
    out[1, 0] = (R[0, 2] * R[2, 1] - R[0, 1] * R[2, 2]) / det
    out[1, 1] = (R[0, 0] * R[2, 2] - R[0, 2] * R[2, 0]) / det
    out[1, 2] = (R[0, 1] * R[2, 0] - R[0, 0] * R[2, 1]) / det
    out[2, 0] = (R[0, 1] * R[1, 2] - R[0, 2] * R[1, 1]) / det
    out[2, 1] = (R[0, 2] * R[1, 0] - R[0, 0] * R[1, 2]) / det
    out[2, 2] = (R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0]) / det


@nb.njit(cache=True)
def _polar3(F, R, T, E):
    """R of F = R U (3 × 3): Newton–Schulz R ← ½ R (3I − RᵀR) (no division; converges
    quadratically while |RᵀR − I| < 1, i.e. for the strains of an elastic solid), Higham's
    R ← ½ (R + R⁻ᵀ) when it does not (strains of order one). T, E: work arrays."""
    for i in range(3):
        for j in range(3):
            R[i, j] = F[i, j]
    for it in range(12):
        err = 0.0
        for i in range(3):  # T = 3I − RᵀR
            for j in range(3):
                g = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j]
                d = g - (1.0 if i == j else 0.0)
                err = max(err, abs(d))
                T[i, j] = (3.0 if i == j else 0.0) - g
        if err < 1e-15:
            return
        if err > 0.5:
            break
        for i in range(3):
            for j in range(3):
                E[i, j] = 0.5 * (R[i, 0] * T[0, j] + R[i, 1] * T[1, j] + R[i, 2] * T[2, j])
        for i in range(3):
            for j in range(3):
                R[i, j] = E[i, j]
    for i in range(3):
        for j in range(3):
            R[i, j] = F[i, j]
    for _ in range(60):
        _inv_t3(R, T)
        err = 0.0
        for i in range(3):
            for j in range(3):
                new = 0.5 * (R[i, j] + T[i, j])
                err = max(err, abs(new - R[i, j]))
                R[i, j] = new
        if err < 1e-15:
            return


@nb.njit(cache=True)
def _forces2(X, u, cells, grads, scale, mu, lam, out_f, out_w, out_s, want):
    """The forces of all cells into out_f (zeroed, scatter-add); returns Σ W_e; with ``want``
    the cells' energies into out_w and rotated stresses R σ_loc Rᵀ into out_s. 2D, in
    scalars: R = (c, −s; s, c), (c, s) ∝ (F₁₁ + F₂₂, F₂₁ − F₁₂)."""
    out_f[:] = 0.0
    total = 0.0
    for e in range(cells.shape[0]):
        f00 = f01 = f10 = f11 = 0.0
        for a in range(3):
            n = cells[e, a]
            x0, x1 = X[n, 0] + u[2 * n], X[n, 1] + u[2 * n + 1]
            g0, g1 = grads[e, a, 0], grads[e, a, 1]
            f00 += x0 * g0
            f01 += x0 * g1
            f10 += x1 * g0
            f11 += x1 * g1
        cc, ss = f00 + f11, f10 - f01
        nrm = np.sqrt(cc * cc + ss * ss)
        c, s = cc / nrm, ss / nrm
        # Rᵀ F (symmetric up to round-off for the polar R)
        u00 = c * f00 + s * f10 - 1.0
        u11 = -s * f01 + c * f11 - 1.0
        u01 = 0.5 * ((c * f01 + s * f11) + (-s * f00 + c * f10))
        tr = u00 + u11
        s00 = 2.0 * mu * u00 + lam * tr
        s11 = 2.0 * mu * u11 + lam * tr
        s01 = 2.0 * mu * u01
        we = 0.5 * scale[e] * (s00 * u00 + s11 * u11 + 2.0 * s01 * u01)
        total += we
        p00, p01 = c * s00 - s * s01, c * s01 - s * s11
        p10, p11 = s * s00 + c * s01, s * s01 + c * s11
        if want:
            out_w[e] = we
            out_s[e, 0, 0] = p00 * c - p01 * s
            out_s[e, 0, 1] = p00 * s + p01 * c
            out_s[e, 1, 0] = p10 * c - p11 * s
            out_s[e, 1, 1] = p10 * s + p11 * c
        w = scale[e]
        for a in range(3):
            n = cells[e, a]
            g0, g1 = grads[e, a, 0], grads[e, a, 1]
            out_f[2 * n] += w * (p00 * g0 + p01 * g1)
            out_f[2 * n + 1] += w * (p10 * g0 + p11 * g1)
    return total


@nb.njit(cache=True)
def _forces3(X, u, cells, grads, scale, mu, lam, out_f, out_w, out_s, want):
    """3D :func:`_forces2` (R by :func:`_polar3`)."""
    out_f[:] = 0.0
    total = 0.0
    F = np.empty((3, 3))
    R = np.empty((3, 3))
    T = np.empty((3, 3))
    E = np.empty((3, 3))
    P = np.empty((3, 3))
    for e in range(cells.shape[0]):
        for i in range(3):
            for j in range(3):
                F[i, j] = 0.0
        for a in range(4):
            n = cells[e, a]
            for i in range(3):
                xi = X[n, i] + u[3 * n + i]
                for j in range(3):
                    F[i, j] += xi * grads[e, a, j]
        _polar3(F, R, T, E)
        for i in range(3):
            for j in range(3):
                T[i, j] = R[0, i] * F[0, j] + R[1, i] * F[1, j] + R[2, i] * F[2, j]
        tr = T[0, 0] + T[1, 1] + T[2, 2] - 3.0
        w = 0.0
        for i in range(3):
            for j in range(3):
                E[i, j] = 0.5 * (T[i, j] + T[j, i]) - (1.0 if i == j else 0.0)
        for i in range(3):
            for j in range(3):
                sij = 2.0 * mu * E[i, j] + (lam * tr if i == j else 0.0)
                T[i, j] = sij
                w += sij * E[i, j]
        total += 0.5 * scale[e] * w
        for i in range(3):
            for j in range(3):
                P[i, j] = R[i, 0] * T[0, j] + R[i, 1] * T[1, j] + R[i, 2] * T[2, j]
        if want:
            out_w[e] = 0.5 * scale[e] * w
            for i in range(3):
                for j in range(3):
                    out_s[e, i, j] = P[i, 0] * R[j, 0] + P[i, 1] * R[j, 1] + P[i, 2] * R[j, 2]
        sc = scale[e]
        for a in range(4):
            n = cells[e, a]
            g0, g1, g2 = grads[e, a, 0], grads[e, a, 1], grads[e, a, 2]
            for i in range(3):
                out_f[3 * n + i] += sc * (P[i, 0] * g0 + P[i, 1] * g1 + P[i, 2] * g2)
    return total


class Corotational:
    """The corotational internal force of an :class:`ElasticModel` (P1; module docstring).

    Attributes:
        cells (nc, dim+1): the owned cells' node (block) indices; grads (nc, dim+1, dim)
        [1/m]: ∇N_a; scale (nc,) [m^dim]: α_e V_e. :attr:`energy` (nc,) [J; J/m in 2D] and
        :attr:`stress` (nc, dim, dim) [Pa]: per cell at the displacement of the last
        :meth:`force` call (recomputed on request: the step keeps only their sum).
    """

    def __init__(self, model: ElasticModel):
        if model.degree != 1:
            raise ValueError(f"corotational internal force: P1 only, the model has degree "
                             f"{model.degree}")
        V = model.V
        dim = model.dim
        nc = model.mesh.topology.index_map(dim).size_local
        self.model = model
        self.cells = np.ascontiguousarray(V.dofmap.list[:nc], dtype=np.int64)
        self.X = np.ascontiguousarray(V.tabulate_dof_coordinates()[:, :dim])
        xe = self.X[self.cells]  # (nc, nv, dim)
        J = np.transpose(xe[:, 1:] - xe[:, :1], (0, 2, 1))  # (nc, dim, dim): columns edges
        Jinv = np.linalg.inv(J)
        ref = np.vstack([-np.ones((1, dim)), np.eye(dim)])  # ∇ξ N_a (nv, dim)
        self.grads = np.ascontiguousarray(np.einsum("aj,ejk->eak", ref, Jinv))
        vol = np.abs(np.linalg.det(J)) / (2.0 if dim == 2 else 6.0)
        alpha_dofs = model.alpha.function_space.dofmap.list[:nc]
        self._alpha_dofs = alpha_dofs
        self.vol = vol
        self.scale = np.empty(nc)
        self.update_alpha()
        self.mu, self.lam = (float(v) for v in model.lame())
        self._energy = np.zeros(nc)
        self._stress = np.zeros((nc, dim, dim))
        self._w_local = 0.0
        self._u = None
        import dolfinx.fem as fem

        self._f = fem.Function(V)

    def update_alpha(self) -> None:
        """Re-read the model's α (after the coupling changed it)."""
        a = self.model.alpha.x.array[self._alpha_dofs].mean(axis=1)
        self.scale[:] = a * self.vol

    def force(self, u, out) -> None:
        """The internal force [N; N/m in 2D] at the displacement Function ``u`` into the PETSc
        Vec ``out`` (owned dofs, the layout of the lumped mass)."""
        from dolfinx import la

        u.x.scatter_forward()
        f = self._f
        self._u = u
        self._w_local = self._kernel(u.x.array, f.x.array, False)
        f.x.scatter_reverse(la.InsertMode.add)
        n = out.getLocalSize()
        out.array[:] = f.x.array[:n]

    def strain_energy(self) -> float:
        """Σ_e W_e [J; J/m in 2D] of the last :meth:`force` call (all ranks)."""
        from mpi4py import MPI

        return self.model.mesh.comm.allreduce(self._w_local, op=MPI.SUM)

    def _kernel(self, u: np.ndarray, f: np.ndarray, want: bool) -> float:
        kernel = _forces2 if self.model.dim == 2 else _forces3
        return float(kernel(self.X, u, self.cells, self.grads, self.scale, self.mu, self.lam,
                            f, self._energy, self._stress, want))

    def _per_cell(self) -> None:
        if self._u is None:
            raise RuntimeError("no force pass yet: call force() first")
        self._kernel(self._u.x.array, np.zeros_like(self._f.x.array), True)

    @property
    def stress(self) -> np.ndarray:
        """R σ_loc Rᵀ (nc, dim, dim) [Pa] of the owned cells at the last force pass's u."""
        self._per_cell()
        return self._stress

    @property
    def energy(self) -> np.ndarray:
        """W_e (nc,) [J; J/m in 2D] of the owned cells at the last force pass's u."""
        self._per_cell()
        return self._energy
