"""The sparse solve of the consistent weights' system (2) (:mod:`.consistency`): iterated
Tikhonov on one factorisation of M Mᵀ + μ² I (SuperLU in 2D, MUMPS Cholesky in 3D)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["splu_solve", "cholesky_solve", "tikhonov_solve"]


def splu_solve(A: sp.csc_matrix) -> Callable[[np.ndarray], np.ndarray]:
    """Solve with A (R, R): SuperLU with the COLAMD column order (the 2D solver). The symmetric
    minimum-degree order (MMD_AT_PLUS_A) took 0.9 s at 6,700 unknowns but 9.9 s on a grown
    zone's 11,581 × 12,321 system (h = 4 d, M Mᵀ with 1.2 M entries), where COLAMD took 0.62 s
    and MUMPS Cholesky 0.77 s, the same solution to 1e-10 of |r|."""
    return spla.splu(A, permc_spec="COLAMD").solve


def cholesky_solve(A: sp.csr_matrix, ordering: int = 4) -> Callable[[np.ndarray], np.ndarray]:
    """Solve with the SPD matrix A (R, R): MUMPS sparse Cholesky through PETSc on this process
    (COMM_SELF), fill-reducing ``ordering`` (MUMPS ICNTL(7); 4 = PORD). The 3D solver: M Mᵀ
    has ~570 entries per row there (a tetrahedral node's 18 rows share pairs with its second
    neighbours), where SuperLU's factorisation took 49 s at 9,900 rows and this one 4–7 s."""
    from petsc4py import PETSc

    A = A.tocsr()
    A.sort_indices()
    mat = PETSc.Mat().createAIJ(A.shape, csr=(A.indptr.astype(PETSc.IntType),
                                              A.indices.astype(PETSc.IntType), A.data),
                                comm=PETSc.COMM_SELF)
    mat.setOption(PETSc.Mat.Option.SPD, True)
    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    ksp.setOperators(mat)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("cholesky")
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    pc.getFactorMatrix().setMumpsIcntl(7, ordering)
    ksp.setUp()
    b, x = mat.createVecLeft(), mat.createVecRight()

    def solve(rhs: np.ndarray) -> np.ndarray:
        b.array[:] = rhs
        ksp.solve(b, x)
        return x.array.copy()

    return solve



def tikhonov_solve(M: sp.csr_matrix, r: np.ndarray, damping: float, tol: float,
                   iterations: int, solver: str = "splu") -> np.ndarray:
    """The weight change δ (U,) of (2) for M (R, U), r (R,): iterated Tikhonov on the row
    space, δ ← δ + Mᵀ (M Mᵀ + μ² I)⁻¹ (r − M δ), μ² = damping · mean diag(M Mᵀ), one sparse
    factorisation (``solver``: "splu" or "cholesky", the dimension's
    :data:`mca_fem.coupling.consistency.SOLVERS`); the iterates tend to the smallest-norm
    solution, and stopping when max |r − M δ| ≤ tol leaves the directions the rows hardly constrain
    (nearly dependent rows) alone. Krylov solvers are no substitute here: CG on M Mᵀ and LSMR
    on M both stopped at a residual of 1e-5–1e-4 after 20,000 iterations on the 3D patch
    (9,900 rows), the nearly dependent rows make M Mᵀ that ill-conditioned."""
    A = (M @ M.T).tocsc()
    mu2 = damping * float(A.diagonal().mean())
    A = A + mu2 * sp.identity(A.shape[0], format="csc")
    if solver == "splu":
        apply_inverse = splu_solve(A)
    elif solver == "cholesky":
        apply_inverse = cholesky_solve(A)
    else:
        raise ValueError(f"solver must be 'splu' or 'cholesky', got {solver!r}")
    MT = M.T.tocsr()
    delta = np.zeros(M.shape[1])
    for _ in range(iterations):
        res = r - M @ delta
        if np.abs(res).max() <= tol:
            break
        delta = delta + MT @ apply_inverse(res)
    return delta
