"""The stiffness of a 2D model probed from the kernels themselves (issue 18, item 2).

:mod:`mca_fem.mca.linear` builds the linearised law of a regular packing (every pair at r0 = 2r);
a boundary-fitted body (:mod:`mca_fem.mca.rim_fit`) has pairs of their own rest length, which
that operator refuses. Here K = -df/dz (z the dofs in linear.py's order: translations (N, 2)
ravelled, then rotations (N,)) is read off the kernels' force evaluation about the reference
state, by columns: K_ij != 0 only where j lies within two bonds of i (a pair, or a pair of a
common neighbour through its mean strain), so the dofs of automata more than four bonds apart
are probed together (a greedy colouring of that graph: 28 colours on the hole bench's plate,
3 probes each); each probe is the odd part of the forces at +-eps z (the quadratic part of the geometry
cancels; relative error ~(eps/r)^2 + round-off/(eps r), eps = 1e-4 r: ~1e-8). The operator is
the kernels' own, with every term of the force law (fitted mean strain weights included), so it
need not be symmetric (a star whose pairs have different rest lengths: the pressure term is not
the gradient of the stored energy there).

:func:`fitted_time_step`: the stable step 2/omega_max of that operator with the model's masses
(the largest |eigenvalue| of M^-1/2 K M^-1/2, ARPACK).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

__all__ = ["kernel_stiffness", "fitted_time_step", "reach_pattern"]


def reach_pattern(n: int, bonds: np.ndarray) -> sp.csr_matrix:
    """(N, N) bool pattern of the automata within two bonds of each other (self included)."""
    b = np.asarray(bonds, np.int64)
    a = sp.coo_matrix((np.ones(2 * len(b)), (np.r_[b[:, 0], b[:, 1]], np.r_[b[:, 1], b[:, 0]])),
                      shape=(n, n)).tocsr()
    a = a + sp.identity(n, format="csr")
    r = (a @ a).tocsr()
    r.data[:] = 1.0
    return r


@njit(cache=True)
def _greedy(indptr, indices, n):
    colour = np.full(n, -1, np.int64)
    mark = np.full(n + 1, -1, np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            c = colour[indices[p]]
            if c >= 0:
                mark[c] = i
        c = 0
        while mark[c] == i:
            c += 1
        colour[i] = c
    return colour


def _forces(solver, saved: dict, z: np.ndarray) -> np.ndarray:
    """The kernels' generalised forces (2N + N,) at dofs z from the reference state."""
    from mca_fem.mca import analysis

    s = solver.state
    for name, arr in saved.items():
        getattr(s, name)[...] = arr
    analysis.impose(solver, z)
    return np.concatenate([s.f.ravel(), np.asarray(s.trq).ravel()])


def kernel_stiffness(model, eps: float = 1e-4, pair_weights: np.ndarray | None = None
                     ) -> sp.csr_matrix:
    """K (3N, 3N) [N/m, N, N m per m] of a 2D ``model`` about its reference state (module
    docstring); ``eps``: the probe amplitude over the lattice radius [-]; ``pair_weights``
    (N*cap,): the solver's per-slot weights ``state.wp`` (default 1)."""
    from mca_fem.mca.solver import MCASolver

    if model.dim != 2:
        raise ValueError("kernel_stiffness is 2D only")
    n = model.n
    solver = MCASolver(model, dt=1e-12, dt_crit=1.0)
    if pair_weights is not None:
        solver.set_weights(model.wi, model.wm, pair_weights)
    saved = {k: v.copy() for k, v in solver.state.arrays().items()}
    reach = reach_pattern(n, model.bonds)
    conflict = (reach @ reach).tocsr()
    colour = _greedy(conflict.indptr, conflict.indices.astype(np.int64), n)
    r = float(model.packing.radius)
    amp = np.array([eps * r, eps * r, eps])  # translations [m], rotation [rad]
    coo = reach.tocoo()
    ri, cj = coo.row, coo.col
    rows, cols, vals = [], [], []
    for c in range(int(colour.max()) + 1):  # ~40 colours x 3 dofs: set-up, not a time step
        sel = colour == c
        for d in range(3):
            z = np.zeros(3 * n)
            idx = np.flatnonzero(sel)
            z[2 * idx + d if d < 2 else 2 * n + idx] = amp[d]
            col = -(_forces(solver, saved, z) - _forces(solver, saved, -z)) / (2.0 * amp[d])
            m = colour[cj] == c
            i, j = ri[m], cj[m]
            jd = 2 * j + d if d < 2 else 2 * n + j
            for rr in (2 * i, 2 * i + 1, 2 * n + i):
                rows.append(rr)
                cols.append(jd)
                vals.append(col[rr])
    for name, arr in saved.items():
        getattr(solver.state, name)[...] = arr
    k = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n)).tocsr()
    k.eliminate_zeros()
    return k


def fitted_time_step(model, k: sp.spmatrix | None = None) -> float:
    """The stable step [s] of the leapfrog on the kernels' operator K (:func:`kernel_stiffness`)
    with the model's masses and inertias (coupling weights on the masses): 2 / sqrt(lambda_max)
    of M^-1/2 K M^-1/2 (largest |eigenvalue|; K's asymmetric part taken along)."""
    if k is None:
        k = kernel_stiffness(model)
    w = model.wi if model.wm is None else model.wm
    m = np.concatenate([np.repeat(model.mass * w, 2), model.inertia * w])
    s = sp.diags(1.0 / np.sqrt(m))
    a = (s @ k @ s).tocsr()
    lam = spla.eigs(a, k=1, which="LM", return_eigenvectors=False, tol=1e-8)
    return float(2.0 / np.sqrt(np.abs(lam[0])))
