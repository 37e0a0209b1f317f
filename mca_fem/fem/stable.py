"""Critical time step of the explicit (central-difference) scheme.

For the lumped system M ü + C u̇ + K u = f with the damping force taken at the half step, one
mode of frequency ω and damping rate η (= c/m) is stable iff

    Δt ≤ Δt_crit = (2/ω) (sqrt(1 + ξ²) − ξ),   ξ = η / (2ω)

(Jury's conditions on the two-step recurrence; ξ = 0 gives the classical 2/ω). ω_max is the
largest eigenvalue of M^-1/2 K M^-1/2, found with SLEPc Krylov–Schur to a relative residual of
1e-8 on the *unconstrained* K (supports only lower the frequencies: eigenvalue interlacing).
Damping: Rayleigh η(ω) = a0 + a1 ω², dashpots η ≤ max_i Σ_j |C_ij| / m_i.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from petsc4py import PETSc


def max_frequency(K: PETSc.Mat, m: PETSc.Vec, tol: float = 1e-8) -> float:
    """ω_max [rad/s]: sqrt of the largest eigenvalue of M^-1/2 K M^-1/2 (K, m: PETSc)."""
    from slepc4py import SLEPc

    d = m.copy()
    d.sqrtabs()
    d.reciprocal()
    A = K.copy()
    A.diagonalScale(d, d)
    eps = SLEPc.EPS().create(K.getComm())
    eps.setOperators(A)
    eps.setProblemType(SLEPc.EPS.ProblemType.HEP)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.LARGEST_REAL)
    eps.setDimensions(1)
    eps.setTolerances(tol, 5000)
    eps.solve()
    if eps.getConverged() < 1:
        raise RuntimeError("SLEPc did not converge on the largest eigenvalue of M^-1 K")
    lam = eps.getEigenvalue(0).real
    eps.destroy()
    A.destroy()
    d.destroy()
    return math.sqrt(max(lam, 0.0))


def max_damping_rate(C: PETSc.Mat, m: PETSc.Vec) -> float:
    """max_i Σ_j |C_ij| / m_i [1/s] of a dashpot matrix C (PETSc) over lumped masses m."""
    import numpy as np
    from mpi4py import MPI

    indptr, _, vals = C.getValuesCSR()
    nrows = len(indptr) - 1
    rows = np.repeat(np.arange(nrows), np.diff(indptr))
    rowsum = np.bincount(rows, weights=np.abs(vals), minlength=nrows)
    local = float(np.max(rowsum / m.array)) if nrows else 0.0
    return C.getComm().tompi4py().allreduce(local, op=MPI.MAX)


def critical_dt(omega_max: float, eta: float = 0.0) -> float:
    """Δt_crit [s] = (2/ω)(sqrt(1+ξ²) − ξ) with ξ = η/(2ω); ω [rad/s], η [1/s]."""
    if omega_max <= 0:
        raise ValueError(f"omega_max must be > 0, got {omega_max}")
    xi = eta / (2.0 * omega_max)
    return 2.0 / omega_max * (math.sqrt(1.0 + xi * xi) - xi)
