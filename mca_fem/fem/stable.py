"""Critical time step of the explicit (central-difference) scheme.

For the lumped system M ü + C u̇ + K u = f with the damping force taken at the half step, one
mode of frequency ω and damping rate η (= c/m) is stable iff

    Δt ≤ Δt_crit = (2/ω) (sqrt(1 + ξ²) − ξ),   ξ = η / (2ω)

(Jury's conditions on the two-step recurrence; ξ = 0 gives the classical 2/ω). ω_max is the
largest eigenvalue of M^-1/2 K M^-1/2, found with SLEPc Krylov–Schur to a relative residual of
1e-8 on the *unconstrained* K (supports only lower the frequencies: eigenvalue interlacing).
Damping: Rayleigh η(ω) = a0 + a1 ω², dashpots η ≤ max_i Σ_j |C_ij| / m_i.

A cheaper, proven upper bound of ω_max (:func:`frequency_bounds`, a growing zone's rebuilt
continuum, serial): with A = M^-1/2 K M^-1/2 and |A| its entrywise absolute value,
λ_max(A) ≤ ρ(A) ≤ ρ(|A|) (Wielandt), and for any positive x the Collatz–Wielandt ratio
max_i (|A| x)_i / x_i ≥ ρ(|A|) (|A| is non-negative). Power steps on |A| from x = 1 lower the
ratio towards ρ(|A|); x = 1 gives Gershgorin's row sums. On the main job's continuum the step
of ρ(|A|) is 0.94-0.95 of the eigen-solve's, of the first row sums 0.79-0.82, after 5 power
steps 0.92-0.93 (``tests/fem/test_stable_bound.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from petsc4py import PETSc

#: the steps [s] the limits asked within :func:`proving_step` must prove, innermost last
_PROVING: list[float] = []


@contextmanager
def proving_step(step: float) -> Iterator[None]:
    """Within: a serial :meth:`mca_fem.fem.explicit.ExplicitSolver.critical_dt` is the first
    proven lower bound of Δt_crit (:func:`frequency_bounds`) whose safety fraction covers
    ``step`` [s], and the eigen-solve's limit only where no bound does. Every test of a step
    ≤ ``step`` against the limit (Δ ≤ Δt_crit, Δ ≤ safety · Δt_crit) then answers as with the
    eigen-solve's limit: a growing zone's rebuild that continues its FE step (:mod:`mca_fem.
    zone_growth`) takes the same decisions without an eigen-solve."""
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a finite number > 0 [s], got {step!r}")
    _PROVING.append(float(step))
    try:
        yield
    finally:
        _PROVING.pop()


def step_to_prove() -> float | None:
    """The step [s] of the innermost :func:`proving_step`, None outside any."""
    return _PROVING[-1] if _PROVING else None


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


def frequency_bounds(K: PETSc.Mat, m: PETSc.Vec, steps: int = 30):
    """Proven upper bounds [rad/s] of ω_max, decreasing (each at most the one before): the
    square roots of the Collatz–Wielandt ratios of |M^-1/2 K M^-1/2| (module docstring) after
    0, 1, ..., ``steps`` power steps from x = 1; a generator (stop when one is good enough).
    K, m: serial PETSc (the whole matrix on this process); m > 0 (a lumped mass)."""
    import numpy as np
    import scipy.sparse as sp

    if K.getComm().getSize() != 1:
        raise ValueError("frequency_bounds needs a serial matrix (one process)")
    indptr, indices, vals = K.getValuesCSR()
    n = len(indptr) - 1
    with m.localForm() as loc:
        mass = np.array(loc.array[:n])
    if n == 0 or not np.all(mass > 0):
        raise ValueError("frequency_bounds needs positive lumped masses")
    s = 1.0 / np.sqrt(mass)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    a = sp.csr_matrix((np.abs(vals) * s[rows] * s[indices], indices, indptr), shape=(n, n))
    x = np.ones(n)
    best = math.inf
    for _ in range(steps + 1):
        y = a @ x
        # (1 + 1e-12): the ratio's own round-off, so that the bound stays a bound
        best = min(best, math.sqrt(float(np.max(y / x)) * (1.0 + 1e-12)))
        yield best
        top = float(y.max())
        if not (top > 0 and math.isfinite(top)):
            return
        x = y / top  # (|A| has a positive diagonal: x stays positive)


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
