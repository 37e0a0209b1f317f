"""Stable time step of explicit (velocity Verlet / leapfrog) integration of the automata.

For ``M ü = −K z`` velocity Verlet is stable for ``Δt < Δt_crit = 2 / ω_max`` with
``ω_max² = λ_max(M⁻¹K) = λ_max(D^{-1/2} K D^{-1/2})``, ``D = diag(M)``: translational and
rotational dofs together (the highest mode is usually a rotation mode). The functions return the
limit **without** any safety factor.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["critical_time_step", "max_eigenvalue", "gershgorin_time_step", "ONE_THREAD_DOFS"]

#: from this many dofs on the eigen-solve runs with one OpenBLAS thread: on issue 17's 3D
#: block (45,126 dofs) Lanczos took 2.4 s with two threads against 0.32 s with one (174 s
#: against 14 s for the whole build at load 10). Smaller systems keep the library's threads,
#: so that their limit stays the same to the last bit: the one-thread Lanczos sums in another
#: order (5e-15 relative on that block), and two validation runs of a growing zone on the
#: demo's quick plate and the Kalthoff-Winkler plate (tests/coupling/test_zone_growth.py
#: element groups, test_growth_crack.py) move outside their bounds with a limit changed in
#: its last bits (a fracture run is chaotic: rebound 4e-3 apart instead of 4e-7)
ONE_THREAD_DOFS = 40_000


def _check_mass(mass: np.ndarray, ndof: int) -> np.ndarray:
    m = np.asarray(mass, dtype=np.float64)
    if m.shape != (ndof,):
        raise ValueError(f"mass must have shape ({ndof},), got {m.shape}")
    if not np.all(np.isfinite(m) & (m > 0)):
        bad = int(np.flatnonzero(~(np.isfinite(m) & (m > 0)))[0])
        raise ValueError(f"mass must be finite and > 0 on every dof (dof {bad} is {m[bad]!r})")
    return m


def _scaled(k, mass: np.ndarray):
    """D^{-1/2} K D^{-1/2} (symmetric): a CSR matrix, or a LinearOperator for an operator K."""
    if k.ndim != 2 or k.shape[0] != k.shape[1]:
        raise ValueError(f"K must be a square matrix or operator, got shape {k.shape}")
    s = 1.0 / np.sqrt(_check_mass(mass, k.shape[0]))
    if isinstance(k, spla.LinearOperator):
        return spla.LinearOperator(
            k.shape, matvec=lambda v: s * (k @ (s * np.ravel(v))), dtype=np.float64
        )
    d = sp.diags(s)
    return sp.csr_matrix(d @ sp.csr_matrix(k) @ d)


def _power(a, n_iter: int) -> tuple[float, np.ndarray]:
    """``n_iter`` power iterations with the Rayleigh quotient, from a deterministic start vector.

    The start ``1 + 0.5 sin(1.7 k)`` has a component on every mode of a lattice in practice.
    Stops early only when the quotient is stationary to 1e-14. The quotient is a lower bound of
    λ_max that converges slowly on lattices, whose spectrum is dense at the top: the relative
    error decays roughly like 1/iterations (hex 20x20: 5e-3 after 10, 7e-5 after 100, 1e-6 only
    after ~1000 iterations at ν = 0.49), so a small change between iterations is not convergence.
    """
    v = 1.0 + 0.5 * np.sin(1.7 * np.arange(a.shape[0]))
    v /= np.linalg.norm(v)
    rq = 0.0
    for _ in range(n_iter):
        w = a @ v
        new = float(v @ w)
        nw = float(np.linalg.norm(w))
        if nw == 0.0:
            return 0.0, v
        v = w / nw
        if abs(new - rq) <= 1e-14 * abs(new):
            return new, v
        rq = new
    return rq, v


def max_eigenvalue(
    K: sp.spmatrix | spla.LinearOperator, mass: np.ndarray, tol: float = 1e-6, max_iter: int = 30
) -> float:
    """λ_max of M⁻¹K [1/s²], translational and rotational dofs together.

    ``max_iter`` power iterations (deterministic start) give a warm start; Lanczos
    (``scipy.sparse.linalg.eigsh``, ``which='LA'``, ARPACK residual tolerance ``tol``, started
    from that vector) converges it. Both give Rayleigh quotients, i.e. lower bounds of λ_max; the
    larger is returned. Checked against dense eigen-solves to 1e-10 (tests). Cost on a 40,000
    automaton hex body: ≈ 400–900 products with K at tol = 1e-6, ≈ 150–220 at tol = 1e-4 (Δt then
    still within 1e-5). From :data:`ONE_THREAD_DOFS` dofs on with one OpenBLAS thread
    (:mod:`mca_fem.mca.blas_threads`).
    """
    from mca_fem.mca.blas_threads import one_blas_thread

    a = _scaled(K, mass)
    threads = one_blas_thread() if a.shape[0] >= ONE_THREAD_DOFS else contextlib.nullcontext()
    with threads:  # short vector operations: threads cost more than they give
        lam_p, v = _power(a, max_iter)
        if a.shape[0] <= 3:
            dense = np.column_stack([a @ e for e in np.eye(a.shape[0])])
            return max(lam_p, float(np.linalg.eigvalsh(0.5 * (dense + dense.T))[-1]))
        lam_l = spla.eigsh(a, k=1, which="LA", v0=v, tol=tol, return_eigenvectors=False)[0]
    return max(lam_p, float(lam_l))


def critical_time_step(
    K: sp.spmatrix | spla.LinearOperator, mass: np.ndarray, tol: float = 1e-6, max_iter: int = 30
) -> float:
    """Stability limit Δt_crit = 2 / sqrt(λ_max(M⁻¹K)) of velocity Verlet [s], no safety factor.

    Parameters
    ----------
    K : (ndof, ndof) sparse matrix or scipy LinearOperator, symmetric positive semi-definite
        Linearised stiffness, e.g. :func:`mca_fem.mca.linear.linear_stiffness` or the
        matrix-free :func:`mca_fem.mca.linear.stiffness_operator` (faster on large models).
    mass : (ndof,) float64, > 0
        Lumped mass, e.g. :func:`mca_fem.mca.linear.lumped_mass` (same dof ordering).
    tol : float, in (0, 1)
        Residual tolerance of the Lanczos refinement (relative); the Ritz value error is smaller
        than ``tol`` (at tol = 1e-6 Δt_crit agrees with dense eigen-solves to 1e-10).
    max_iter : int, >= 1
        Power-iteration steps of the warm start.

    Returns
    -------
    dt : float [s]
        ``inf`` for a zero stiffness.
    """
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and 0 < tol < 1):
        raise ValueError(f"tol must lie in (0, 1), got {tol!r}")
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    lam = max_eigenvalue(K, mass, tol, max_iter)
    return math.inf if lam <= 0 else 2.0 / math.sqrt(lam)


def gershgorin_time_step(K: sp.spmatrix, mass: np.ndarray) -> float:
    """A safe (lower) bound of Δt_crit [s]: 2 / sqrt(max_i Σ_j |A_ij|), A = D^{-1/2} K D^{-1/2}.

    Gershgorin's theorem bounds λ_max from above, so this step never exceeds
    :func:`critical_time_step`; on MCA lattices it is 15–35 % smaller.
    """
    if isinstance(K, spla.LinearOperator):
        raise ValueError("K must be an explicit sparse matrix for the Gershgorin bound")
    a = _scaled(K, mass)
    bound = float(np.max(np.asarray(abs(a).sum(axis=1)).ravel()))
    return math.inf if bound <= 0 else 2.0 / math.sqrt(bound)
