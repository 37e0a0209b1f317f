"""Velocity compatibility in the overlap: strong (one constraint per overlap automaton).

Constraint rows, for each overlap automaton i (translation and rotation)::

    g = G z = [ v_i − Σ_I N_I(x_i) v_I ;  ω_i − ½ curl v(x_i) ] = 0,   z = (v_L, ω_L, v_FE)

with G = [I, −G_FE], G_FE = [N; R] (:class:`mca_fem.coupling.layer.LayerMap`). The
multipliers (impulses μ [N s]) solve S μ = −g with

    S = G M⁻¹ Gᵀ = diag(1/m_i, 1/J_i) + G_FE M_FE⁻¹ G_FEᵀ

(weighted lumped masses; dofs under a support or a prescribed velocity count as infinite mass).
S is sparse, symmetric positive definite (its MCA block is diagonal and > 0) and constant while
the layer does not move far, so it is factorised once; the correction z += M⁻¹ Gᵀ μ then makes
G z = 0 to round-off. In the conforming layer (N_I(x_i) = δ) S is diagonal in the translations.

Why strong and not weak/L2 with lumping: the lumped weak form leaves a velocity mismatch each
step that integrates into a displacement mismatch (spurious stress in the layer) and its
correction is not a projection, so it does work; the exact projection does no work on the
compatible velocities (the multipliers' work is booked and stays at round-off) and its cost here
is one pair of sparse triangular sweeps on the layer (:class:`.layer_kernels.LayerFactor`). Under MPI the same rows are
gathered and the factor replicated (:mod:`.distributed`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from .layer import LayerMap
from .layer_kernels import LayerFactor

#: where the serial coupled step takes the cell-form closing kernel
#: (:func:`mca_fem.coupling.layer_p1.close_step_p1`): 3D only. In 2D a P1 triangle's rows are
#: 12 entries per automaton and a node's 2 dofs make small supernodes: on the main job's plate
#: (744 rows, K 546 dofs) it took 36 µs against 32 µs for the CSR kernel (kernel alone, load
#: 9), so 2D keeps ``close_step_woodbury``'s floats, read by automata
#: (:func:`mca_fem.coupling.layer_rows2d.close_step_2d`, :attr:`VelocityConstraint.rows2d_arrays`).
P1_DIMS = (3,)


class VelocityConstraint:
    """Strong velocity (and rotation) compatibility of the overlap automata with the FE field.

    Args:
        layer: the automaton → FE map.
        inv_m (L,), inv_j (L,): inverse (weighted) masses and inertias of the overlap automata
            [1/kg, 1/(kg m²)] (2D: per unit thickness); 0 for automata under a kinematic BC.
        minv_fe (ndof,): inverse lumped FE masses per unrolled dof; 0 at constrained dofs.
        dim: 2 or 3.
        factor_form: the layer factor's form, "auto" (the cheaper), "direct" or "woodbury"
            (:meth:`mca_fem.coupling.layer_kernels.LayerFactor.for_layer`).
    """

    def __init__(self, layer: LayerMap, inv_m: np.ndarray, inv_j: np.ndarray,
                 minv_fe: np.ndarray, dim: int, factor_form: str = "auto"):
        self.layer = layer
        self.dim = dim
        self.nrot = 1 if dim == 2 else 3
        self.L = len(layer.automata)
        self.Gfe = layer.G
        self.inv_mca = np.concatenate([np.repeat(inv_m, dim), np.repeat(inv_j, self.nrot)])
        self.minv_fe = np.asarray(minv_fe, float)
        #: the layer factor (:class:`mca_fem.coupling.layer_kernels.LayerFactor`)
        self.factor = LayerFactor.for_layer(self.inv_mca, self.Gfe, self.minv_fe, dim,
                                             factor_form)
        self._kernel_arrays = None

    @property
    def GfeT_minv(self) -> sp.csr_matrix:
        """M_FE⁻¹ G_FEᵀ (ndof, rows) CSR, formed on first use (the 2D and 3D Woodbury closing
        kernels never read it; the direct kernel, :meth:`on_dofs` and the multi-rate substeps
        do)."""
        if getattr(self, "_GfeT_minv", None) is None:
            self._GfeT_minv = (sp.diags(self.minv_fe) @ self.Gfe.T).tocsr()
        return self._GfeT_minv

    @property
    def n_rows(self) -> int:
        """Constraint rows L·(dim + nrot)."""
        return self.Gfe.shape[0]

    @property
    def fe_dofs(self) -> np.ndarray:
        """FE unrolled dofs (int32) that any row touches."""
        if not hasattr(self, "_fe_dofs"):
            self._fe_dofs = np.unique(self.Gfe.indices).astype(np.int32)
        return self._fe_dofs

    def fe_rows(self, a: np.ndarray) -> np.ndarray:
        """G_FE a for an FE dof vector a (ndof,): the rows' FE part."""
        return self.Gfe @ a

    def on_dofs(self, dofs: np.ndarray
                ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
        """(rows, dv) for the FE dof subset ``dofs`` (local unrolled, sorted): rows(x) = G_FE x
        for x given on ``dofs`` only, dv(μ) = −(M⁻¹ G_FEᵀ μ)[dofs]; every FE dof the rows touch
        must be in ``dofs``."""
        G = self.Gfe[:, dofs].tocsr()
        A = self.GfeT_minv[dofs].tocsr()
        return (lambda x: G @ x), (lambda mu: -(A @ mu))

    def on_dofs_arrays(self, dofs: np.ndarray) -> tuple:
        """:meth:`on_dofs` as CSR arrays for the kernels (:mod:`.layer_kernels`): (Gp, Gi, Gx)
        of G_FE on ``dofs`` (rows, n) and (Ap, Ai, Ax) of M⁻¹ G_FEᵀ on ``dofs`` (n, rows),
        int64 indices."""
        i64 = np.int64
        G = self.Gfe[:, dofs].tocsr()
        A = self.GfeT_minv[dofs].tocsr()
        return (G.indptr.astype(i64), G.indices.astype(i64), np.ascontiguousarray(G.data),
                A.indptr.astype(i64), A.indices.astype(i64), np.ascontiguousarray(A.data))

    def displacement_mismatch(self, u_auto: np.ndarray, u_fe: np.ndarray) -> float:
        """max |u_i − Σ N_I(x_i) u_I| [m]; ``u_auto`` (L, dim) of the overlap automata."""
        return float(np.abs(u_auto.ravel() - self.layer.N @ u_fe).max(initial=0.0))

    def mca_vector(self, v: np.ndarray, om: np.ndarray) -> np.ndarray:
        """(v_L, ω_L) of the overlap automata flattened like the constraint rows."""
        idx = self.layer.automata
        return np.concatenate([v[idx].ravel(), om.reshape(om.shape[0], -1)[idx].ravel()])

    def mismatch(self, z_mca: np.ndarray, v_fe: np.ndarray) -> np.ndarray:
        """g = (v_L, ω_L) − G_FE v_FE, (L·(dim+nrot),) [m/s, rad/s]."""
        return z_mca - self.fe_rows(v_fe)

    def multipliers(self, g: np.ndarray) -> np.ndarray:
        """Impulses μ with S μ = −g; g (rows,) or (rows, k) for k right-hand sides at once
        (one pass through the factor)."""
        return -self.factor.solve(g)

    @property
    def kernel_arrays(self) -> tuple:
        """(Gp, Gi, Gx, inv_mca, Ap, Ai, Ax, dofs) for
        :func:`mca_fem.coupling.layer_kernels.close_step`: G_FE (rows, ndof) as CSR arrays,
        the rows' inverse automaton masses, M_FE⁻¹ G_FEᵀ on :attr:`fe_dofs` as CSR arrays and
        those dofs (int64)."""
        if self._kernel_arrays is None:
            i64 = np.int64
            G = sp.csr_matrix(self.Gfe)
            A = self.GfeT_minv[self.fe_dofs].tocsr()
            self._kernel_arrays = (G.indptr.astype(i64), G.indices.astype(i64),
                                   np.ascontiguousarray(G.data, np.float64), self.inv_mca,
                                   A.indptr.astype(i64), A.indices.astype(i64),
                                   np.ascontiguousarray(A.data, np.float64),
                                   self.fe_dofs.astype(i64))
        return self._kernel_arrays

    @property
    def woodbury_arrays(self) -> tuple | None:
        """(Gp, Gi, Gx, Gq, inv_mca, cols, Lp, Li, Lx, dinv) for
        :func:`mca_fem.coupling.layer_kernels.close_step_woodbury` (None unless the factor is
        the Woodbury form): G_FE as in :attr:`kernel_arrays`, each entry's position in K's
        factor (int32, −1: a dof of infinite mass), the FE dof of each position and the
        factor in its own order."""
        own = self.factor.own_order
        if own is None:
            return None
        if getattr(self, "_woodbury_arrays", None) is None:
            Gp, Gi, Gx, inv = self.kernel_arrays[:4]
            Lp, Li, Lx, dinv, colpos, cols = own
            self._woodbury_arrays = (Gp, Gi, Gx, colpos[Gi].astype(np.int32), inv, cols,
                                     Lp, Li, Lx, dinv)
        return self._woodbury_arrays

    @property
    def rows2d_arrays(self) -> tuple | None:
        """(qs, ds, cf, inv_mca, cols, Lp, Li, Lx, dinv) for
        :func:`mca_fem.coupling.layer_rows2d.close_step_2d` (the 2D Woodbury closing step by
        automata, the same floats as :attr:`woodbury_arrays`' kernel): None unless the layer
        is 2D, the factor the Woodbury form and G_FE of the one-triangle pattern
        (:func:`mca_fem.coupling.layer_rows2d.arrays_2d`)."""
        own = self.factor.own_order
        if own is None or self.dim != 2:
            return None
        if not hasattr(self, "_rows2d_arrays"):
            from .layer_rows2d import arrays_2d

            G = sp.csr_matrix(self.Gfe)
            Lp, Li, Lx, dinv, colpos, cols = own
            form = arrays_2d(G.indptr, G.indices, G.data, colpos, self.L)
            self._rows2d_arrays = (None if form is None
                                   else form + (self.inv_mca, cols, Lp, Li, Lx, dinv))
        return self._rows2d_arrays

    @property
    def p1_arrays(self) -> tuple | None:
        """(nodes, N, hg, qp, inv_mca, cols, sps, rp, ri, bp, bx, dinv) for
        :func:`mca_fem.coupling.layer_p1.close_step_p1`: the layer's rows in their cell form
        (:func:`mca_fem.coupling.layer_p1.cell_form`) with the Woodbury factor by supernodes
        (:func:`mca_fem.coupling.layer_p1.supernodal`); None unless
        the factor is the Woodbury form, the map carries its cells (checked against G) and the
        layer's dimension is in :data:`P1_DIMS`."""
        own = self.factor.own_order
        if own is None:
            return None
        if not hasattr(self, "_p1_arrays"):
            from .layer_p1 import kernel_arrays

            self._p1_arrays = (kernel_arrays(self.layer, own, self.inv_mca, self.dim)
                               if self.dim in P1_DIMS else None)
        return self._p1_arrays

    @property
    def p1_3d_arrays(self) -> tuple | None:
        """(N, hg, qx, inv_m, inv_j, cols, m, sps, rp, ri, bp, bx, dinv) for
        :func:`mca_fem.coupling.layer_p1_3d.close_step_3d` (:attr:`p1_arrays` of a 3D layer,
        :func:`mca_fem.coupling.layer_p1_3d.arrays_3d`); None where :attr:`p1_arrays` is None
        or the layer is not 3D."""
        if not hasattr(self, "_p1_3d_arrays"):
            from .layer_p1_3d import arrays_3d

            p1 = self.p1_arrays
            self._p1_3d_arrays = (None if p1 is None or self.dim != 3
                                  else arrays_3d(p1, self.L))
        return self._p1_3d_arrays

    def corrections(self, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The automata's velocity changes M⁻¹ Gᵀ μ: dv_L (L, dim), dω_L (L, nrot); the FE's
        come from :meth:`on_dofs`."""
        dz = self.inv_mca * mu
        n = self.L * self.dim
        return dz[:n].reshape(self.L, self.dim), dz[n:].reshape(self.L, self.nrot)

    def impulses(self, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constraint impulses Gᵀ μ on the automata [N s]: (L, dim), (L, nrot)."""
        n = self.L * self.dim
        return mu[:n].reshape(self.L, self.dim), mu[n:].reshape(self.L, self.nrot)
