"""Numba kernels of the constraint step on the layer's rows (issue #17): the layer factor's
triangular sweeps and the fused closing step of the coupled solvers.

The layer system S μ = −g (:mod:`.constraint`) is factorised once by SuperLU,
Pr S Pc = L U (a symmetric fill-reducing order, no pivoting: S is SPD). :class:`LayerFactor`
keeps L and U as CSC arrays and solves with two column sweeps in Numba. Measured on the
bench strip's layer (1,200 rows, 11.7k factor entries) and the main job's (1,344 rows), two
right-hand sides: docs/benchmarks.md (SuperLU's own ``solve`` costs its Python and
supernode dispatch on top of the same flops).

:func:`close_step` is the whole closing constraint step of a serial coupled step in one call:
the mismatch of the kicked velocities g = z − G v_FE, the opening kicks' mismatch
g_f = h_m M⁻¹ F_L − G (h_fe a_FE + h_fine a_fine), one two-column solve, the velocity
corrections of both regions (z += M⁻¹ Gᵀ μ) and the carried constraint force μ_f / h of the
next opening kicks (automata: f, trq += μ_f / h_m; FE: a += −M⁻¹ G_FEᵀ μ_f / h_fe). The loops
are over the layer's rows, its automata and its FE dofs only.

:func:`close_step_woodbury` is the same step when the factor is the Woodbury form (every row
of finite mass; 3D, and 2D where it is the cheaper, :data:`WOODBURY_G_COST`): with
w = K⁻¹ Gᵀ D⁻¹ g the FE correction is w itself and the automata's G w − g, so the step is two passes over G and two sweeps over K's factor (one int32 copy of
L in its own order) instead of four G products, the sweeps and two permutations; the
corrected automata velocities are G of the corrected FE velocities to round-off, whatever
the solve's residual (docs/benchmarks.md, issue #17: 3D).

Row order (as :class:`mca_fem.coupling.constraint.VelocityConstraint`): for the L overlap
automata, translations first (row i·dim + c), then rotations (L·dim + i·nrot + c).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@numba.njit(cache=True)
def _sweeps(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, b, y, x):
    """x = S⁻¹ b with P S Pᵀ = L D Lᵀ: L strictly lower by rows (Rp, Ri, Rx: CSR) and by
    columns (Cp, Ci, Cx: CSC), dinv = 1 / diag(D), y[perm[i]] = b[i]; b, y (work), x: (n, k)
    C-contiguous. Both sweeps gather (a dot product per row of L, then of Lᵀ)."""
    n, k = b.shape
    for i in range(n):
        for c in range(k):
            y[perm[i], c] = b[i, c]
    if k == 2:  # the coupled steps' two right-hand sides: two accumulators
        for i in range(n):  # L y' = y
            s0, s1 = y[i, 0], y[i, 1]
            for p in range(Rp[i], Rp[i + 1]):
                j = Ri[p]
                s0 -= Rx[p] * y[j, 0]
                s1 -= Rx[p] * y[j, 1]
            y[i, 0], y[i, 1] = s0, s1
        for j in range(n - 1, -1, -1):  # Lᵀ w = D⁻¹ y'
            s0, s1 = y[j, 0] * dinv[j], y[j, 1] * dinv[j]
            for p in range(Cp[j], Cp[j + 1]):
                i = Ci[p]
                s0 -= Cx[p] * y[i, 0]
                s1 -= Cx[p] * y[i, 1]
            y[j, 0], y[j, 1] = s0, s1
    elif k == 1:  # the multi-rate substeps' one right-hand side
        for i in range(n):
            s0 = y[i, 0]
            for p in range(Rp[i], Rp[i + 1]):
                s0 -= Rx[p] * y[Ri[p], 0]
            y[i, 0] = s0
        for j in range(n - 1, -1, -1):
            s0 = y[j, 0] * dinv[j]
            for p in range(Cp[j], Cp[j + 1]):
                s0 -= Cx[p] * y[Ci[p], 0]
            y[j, 0] = s0
    else:
        for i in range(n):
            for p in range(Rp[i], Rp[i + 1]):
                for c in range(k):
                    y[i, c] -= Rx[p] * y[Ri[p], c]
        for j in range(n - 1, -1, -1):
            for c in range(k):
                y[j, c] *= dinv[j]
            for p in range(Cp[j], Cp[j + 1]):
                for c in range(k):
                    y[j, c] -= Cx[p] * y[Ci[p], c]
    for i in range(n):  # x = Pᵀ w
        for c in range(k):
            x[i, c] = y[perm[i], c]


@numba.njit(cache=True)
def _csr_times(Ap, Ai, Ax, b, out):
    """out = A b for A (m, n) CSR, b (n, k), out (m, k)."""
    k = b.shape[1]
    for r in range(Ap.size - 1):
        for c in range(k):
            out[r, c] = 0.0
        for p in range(Ap[r], Ap[r + 1]):
            a, j = Ax[p], Ai[p]
            for c in range(k):
                out[r, c] += a * b[j, c]


@numba.njit(cache=True)
def _layer_solve(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, Wp, Wi, Wx, Tp, Ti, Tx, drow, b, y, x):
    """x = S⁻¹ b (b, y (work), x: (rows, k)): directly with the factor of S when ``drow`` is
    empty, else by the Woodbury identity S⁻¹ = D⁻¹ − D⁻¹ G (M + Gᵀ D⁻¹ G)⁻¹ Gᵀ D⁻¹ with the
    factor of K = M + Gᵀ D⁻¹ G (W: G (rows, cols) CSR, T: Gᵀ CSR, drow = 1/D)."""
    if drow.size == 0:
        _sweeps(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, b, y, x)
        return
    n, k = b.shape
    for i in range(n):
        for c in range(k):
            y[i, c] = drow[i] * b[i, c]
    m = Tp.size - 1
    r = np.empty((m, k))
    w = np.empty((m, k))
    wy = np.empty((m, k))
    _csr_times(Tp, Ti, Tx, y, r)
    _sweeps(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, r, wy, w)
    _csr_times(Wp, Wi, Wx, w, x)
    for i in range(n):
        for c in range(k):
            x[i, c] = y[i, c] - drow[i] * x[i, c]


def _csr_arrays(A) -> tuple:
    A = sp.csr_matrix(A)
    A.sort_indices()
    return A.indptr.astype(np.int64), A.indices.astype(np.int64), np.ascontiguousarray(A.data)


_NONE = (np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0))


def _ldl(S) -> tuple:
    """(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm) of P S Pᵀ = L D Lᵀ for the SPD matrix S: SuperLU
    with a symmetric order and no pivoting gives Pr S Pc = L U with Pc = Prᵀ and U = D Lᵀ (to
    round-off, S being symmetric), so only L (strictly lower, by rows and by columns) and D
    are kept."""
    S = sp.csc_matrix(S)
    if S.shape[0] != S.shape[1]:
        raise ValueError(f"S must be square, got shape {S.shape}")
    # S is SPD: no pivoting, a symmetric fill-reducing order (measured on a 5,031-row
    # layer: 234k factor entries, against 306k for the default COLAMD with pivoting)
    lu = spla.splu(S, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    if not np.array_equal(lu.perm_r, lu.perm_c):
        raise RuntimeError("the layer factor pivoted off the diagonal: S is not SPD "
                           "(check the masses of the layer's automata and FE dofs)")
    d = lu.U.diagonal()
    if not np.all(d > 0):
        raise RuntimeError(f"the layer factor has {np.count_nonzero(~(d > 0))} pivots "
                           "<= 0: S is not positive definite")
    Lo = sp.tril(sp.csr_matrix(lu.L), k=-1, format="csr")
    Lo.sort_indices()
    Lc = Lo.tocsc()
    Lc.sort_indices()
    i64 = np.int64
    return (Lo.indptr.astype(i64), Lo.indices.astype(i64), Lo.data.copy(),
            Lc.indptr.astype(i64), Lc.indices.astype(i64), Lc.data.copy(), 1.0 / d,
            np.asarray(lu.perm_r, i64))


#: The 2D choice of :meth:`LayerFactor.for_layer`: the Woodbury closing step costs about this
#: many factor entries more per entry of G than the direct one (its two passes over G gather
#: and scatter two columns each), so it is taken where nnz(K's factor) + this · nnz(G) is below
#: nnz(S's factor). Fitted to the closing steps of both kernels (CPU, one thread) on the
#: conforming strip (288–1,632 rows), the main job's plate (744) and the Kalthoff–Winkler
#: plate (921–2,286): about 1.2 ns per factor entry either way, 2.5 ns (direct) against 4.8 ns
#: (Woodbury) per entry of G (docs/benchmarks.md, issue #17, 2026-12-25b).
WOODBURY_G_COST = 2.0


class LayerFactor:
    """The SPD layer matrix S (n, n) factorised once (L D Lᵀ, :func:`_ldl`); :meth:`solve`
    in Numba. :meth:`for_layer` may factorise the FE side instead (Woodbury).

    Args:
        S: the sparse SPD layer matrix (any scipy sparse format).
    """

    def __init__(self, S):
        self.n = S.shape[0]
        self._arrays = _ldl(S) + _NONE + _NONE + (np.zeros(0),)
        #: factor entries (L D Lᵀ counted as L + U, as SuperLU's)
        self.nnz = 2 * int(self._arrays[0][-1]) + self.n
        #: "direct" (S factorised) or "woodbury" (the FE-side matrix factorised)
        self.kind = "direct"
        #: the Woodbury form's arrays for :func:`close_step_woodbury` (None: direct)
        self.own_order = None

    @classmethod
    def for_layer(cls, inv_rows: np.ndarray, G, minv_cols: np.ndarray, dim: int,
                  form: str = "auto") -> "LayerFactor":
        """The factor of S = diag(inv_rows) + G diag(minv_cols) Gᵀ (rows, rows).

        When no row has an infinite mass (every inv_rows > 0), S⁻¹ may be applied by the
        Woodbury identity with the factor of K = diag(1/minv) + Gᵀ diag(1/inv_rows) G on the
        FE columns with a finite mass (:func:`close_step_woodbury`). ``form`` "auto" takes it
        in 3D always (measured on a 3D layer of 15,282 rows and 7,866 FE dofs: 1.3 M factor
        entries against 14.1 M for S, 1.7–2.1 ms against 20 ms per two-column solve, the same
        residual) and in 2D where its estimated cost is the lower (:data:`WOODBURY_G_COST`:
        the Kalthoff–Winkler layer at r = 0.5 mm, 2,286 rows, 844 FE dofs: 11.5k entries
        against 118k, 68 against 163 µs per closing step; the conforming strip keeps S's
        10.5k against 15.7k); otherwise (automata under a kinematic condition in the layer)
        S itself. "direct" and "woodbury" force a form (the latter raises where it cannot).

        Args:
            inv_rows (rows,): the automata's inverse masses by row [1/kg, 1/(kg m²)].
            G: (rows, ncols) sparse; minv_cols (ncols,): inverse FE masses (0: constrained).
            dim: 2 or 3.
            form: "auto", "direct" or "woodbury".
        """
        if form not in ("auto", "direct", "woodbury"):
            raise ValueError(f"form must be 'auto', 'direct' or 'woodbury', got {form!r}")
        inv_rows = np.asarray(inv_rows, np.float64)
        minv_cols = np.asarray(minv_cols, np.float64)
        G = sp.csr_matrix(G)
        finite = bool(np.all(inv_rows > 0))
        if form == "woodbury" and not finite:
            raise ValueError("form 'woodbury' needs every row of finite mass (inv_rows > 0)")

        def direct() -> "LayerFactor":
            return cls(sp.diags(inv_rows) + G @ sp.diags(minv_cols) @ G.T)

        if form == "direct" or not finite:
            return direct()
        wood = cls._woodbury(inv_rows, G, minv_cols)
        if form == "woodbury" or dim == 3:
            return wood
        # 2D: S's factor has at least S's entries; factorise it only where that could win
        cost = wood.nnz + WOODBURY_G_COST * G.nnz
        S = sp.diags(inv_rows) + G @ sp.diags(minv_cols) @ G.T
        if sp.csr_matrix(S).nnz >= cost:
            return wood
        d = cls(S)
        return d if d.nnz <= cost else wood

    @classmethod
    def _woodbury(cls, inv_rows: np.ndarray, G: sp.csr_matrix,
                  minv_cols: np.ndarray) -> "LayerFactor":
        """The Woodbury form (every inv_rows > 0): the factor of K on the finite-mass FE
        columns, for :func:`_layer_solve` and :func:`close_step_woodbury`."""
        cols = np.unique(G.indices)
        cols = cols[minv_cols[cols] > 0]
        Gf = G[:, cols].tocsr()
        K = sp.diags(1.0 / minv_cols[cols]) + Gf.T @ sp.diags(1.0 / inv_rows) @ Gf
        self = cls.__new__(cls)
        self.n = inv_rows.size
        ldl = _ldl(K)
        self._arrays = ldl + _csr_arrays(Gf) + _csr_arrays(Gf.T) + (1.0 / inv_rows,)
        self.nnz = 2 * int(ldl[0][-1]) + cols.size
        self.kind = "woodbury"
        # the same factor for close_step_woodbury: K's own order, one int32 copy of L, and
        # where each FE dof sits in it (−1: infinite mass, not in K)
        perm = ldl[7]
        colpos = np.full(G.shape[1], -1, np.int64)
        colpos[cols] = perm
        cols_f = np.empty(cols.size, np.int64)
        cols_f[perm] = cols
        i32 = np.int32
        self.own_order = (ldl[0].astype(i32), ldl[1].astype(i32), ldl[2], ldl[6], colpos,
                          cols_f)
        return self

    @property
    def arrays(self) -> tuple:
        """(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, Wp, Wi, Wx, Tp, Ti, Tx, drow): the factor for
        the kernels' :func:`_layer_solve`."""
        return self._arrays

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x with S x = b; b (n,) or (n, k) → x of the same shape."""
        b = np.asarray(b, np.float64)
        if b.shape[0] != self.n or b.ndim not in (1, 2):
            raise ValueError(f"b must have shape ({self.n},) or ({self.n}, k), got {b.shape}")
        b2 = np.ascontiguousarray(b.reshape(self.n, -1))
        x = np.empty_like(b2)
        _layer_solve(*self._arrays, b2, np.empty_like(b2), x)
        return x.reshape(b.shape)


@numba.njit(cache=True)
def _rows_of(Gp, Gi, Gx, a, scale, out, c):
    """out[:, c] = scale · (G a) (G CSR over the rows)."""
    for r in range(Gp.size - 1):
        s = 0.0
        for p in range(Gp[r], Gp[r + 1]):
            s += Gx[p] * a[Gi[p]]
        out[r, c] = scale * s


@numba.njit(cache=True)
def close_step(idx, v, om, f, trq, vfe, afe, afine, Gp, Gi, Gx, inv, Ap, Ai, Ax, dofs,
               h_m, h_fe, h_fine, mu_f_prev, Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm,
               Wp, Wi, Wx, Tp, Ti, Tx, drow, rhs, y, mus, record):
    """The closing constraint step (module docstring), in place on the regions' arrays.

    Args:
        idx (L,): overlap automata; v (N, dim), om (N, nrot), f (N, dim), trq (N, nrot): the
            automata's velocities, spins, forces, torques (2D views).
        vfe, afe (ndof,): FE velocity and acceleration; afine (ndof,) or empty: the fine
            group's acceleration (element groups), weighted by ``h_fine``.
        Gp, Gi, Gx: G_FE (rows, ndof) CSR; inv (rows,): the automata's inverse masses by row;
        Ap, Ai, Ax: M_FE⁻¹ G_FEᵀ on ``dofs`` (CSR, one row per entry of ``dofs``).
        h_m, h_fe, h_fine: the automata's, the FE's and the fine group's half steps [s].
        mu_f_prev (rows,): the carried impulses of the last step (the multipliers' work).
        rhs, y, mus (rows, 2): work arrays; on return mus[:, 0] = μ, mus[:, 1] = μ_f.
        record: also measure the mismatch left after the correction.

    Returns:
        (work of the multipliers Σ (μ + μ_f,prev) · (g − g_f) [J], max |g|, max |g − g_f|,
        max |g_after| (0 unless ``record``)).
    """
    nL = idx.size
    dim = v.shape[1]
    nrot = om.shape[1]
    nt = nL * dim
    _rows_of(Gp, Gi, Gx, vfe, 1.0, rhs, 0)
    _rows_of(Gp, Gi, Gx, afe, h_fe, rhs, 1)
    if afine.size > 0:
        _rows_of(Gp, Gi, Gx, afine, h_fine, y, 1)
        for r in range(rhs.shape[0]):
            rhs[r, 1] += y[r, 1]
    for i in range(nL):
        a = idx[i]
        for c in range(dim):
            r = i * dim + c
            rhs[r, 0] = v[a, c] - rhs[r, 0]
            rhs[r, 1] = h_m * inv[r] * f[a, c] - rhs[r, 1]
        for c in range(nrot):
            r = nt + i * nrot + c
            rhs[r, 0] = om[a, c] - rhs[r, 0]
            rhs[r, 1] = h_m * inv[r] * trq[a, c] - rhs[r, 1]
    work, gmax, hmax = 0.0, 0.0, 0.0
    for r in range(rhs.shape[0]):
        gmax = max(gmax, abs(rhs[r, 0]))
        hmax = max(hmax, abs(rhs[r, 0] - rhs[r, 1]))
    _layer_solve(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, Wp, Wi, Wx, Tp, Ti, Tx, drow, rhs, y, mus)
    for r in range(mus.shape[0]):  # S μ = −g
        mus[r, 0] = -mus[r, 0]
        mus[r, 1] = -mus[r, 1]
        work += (mus[r, 0] + mu_f_prev[r]) * (rhs[r, 0] - rhs[r, 1])
    for i in range(nL):  # the automata: v += M⁻¹ μ, f += μ_f / h_m
        a = idx[i]
        for c in range(dim):
            r = i * dim + c
            v[a, c] += inv[r] * mus[r, 0]
            f[a, c] += mus[r, 1] / h_m
        for c in range(nrot):
            r = nt + i * nrot + c
            om[a, c] += inv[r] * mus[r, 0]
            trq[a, c] += mus[r, 1] / h_m
    for q in range(dofs.size):  # the FE layer dofs: v += −M⁻¹ Gᵀ μ, a += −M⁻¹ Gᵀ μ_f / h_fe
        s0, s1 = 0.0, 0.0
        for p in range(Ap[q], Ap[q + 1]):
            s0 += Ax[p] * mus[Ai[p], 0]
            s1 += Ax[p] * mus[Ai[p], 1]
        vfe[dofs[q]] += -s0
        afe[dofs[q]] += -s1 / h_fe
    after = 0.0
    if record:
        _rows_of(Gp, Gi, Gx, vfe, 1.0, y, 0)
        for i in range(nL):
            a = idx[i]
            for c in range(dim):
                r = i * dim + c
                after = max(after, abs(v[a, c] - y[r, 0]))
            for c in range(nrot):
                r = nt + i * nrot + c
                after = max(after, abs(om[a, c] - y[r, 0]))
    return work, gmax, hmax, after


@numba.njit(cache=True)
def _act_rows(Gp, Gi, Gx, idx, v, om, f, trq, inv, h, g_half, dv, sign, rhs):
    """rhs[:, 0] = z − (g_half + G_act dv) + sign · h M⁻¹ F_L over the rows."""
    nL = idx.size
    dim = v.shape[1]
    nrot = om.shape[1]
    nt = nL * dim
    for i in range(nL):
        a = idx[i]
        for c in range(dim + nrot):
            if c < dim:
                r = i * dim + c
                z, fc = v[a, c], f[a, c]
            else:
                r = nt + i * nrot + c - dim
                z, fc = om[a, c - dim], trq[a, c - dim]
            s = 0.0
            for p in range(Gp[r], Gp[r + 1]):
                s += Gx[p] * dv[Gi[p]]
            rhs[r, 0] = z - (g_half[r] + s) + sign * (h * inv[r] * fc)


@numba.njit(cache=True)
def substep_kick(idx, v, om, f, trq, inv, h, g_half, Gp, Gi, Gx, dv, Ap, Ai, Ax,
                 Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, Wp, Wi, Wx, Tp, Ti, Tx, drow, rhs, y, mu):
    """One fine-step constraint of the multi-rate step (returns "substep",
    :class:`mca_fem.coupling.multirate.MultiRateSolver`), in place: the mismatch
    g = z − (g_half + G_act dv) + h M⁻¹ F_L of the closing kick of the last substep and the
    opening kick of the next, S μ = −g, the active FE dofs' velocity change dv += −M⁻¹ Gᵀ μ
    and the automata's carried force f, trq += μ / h.

    Args:
        idx, v, om, f, trq, inv: as :func:`close_step`; h: the automata's half step [s].
        g_half (rows,): G v̂ of the FE opening velocity; dv (n_act,): the active dofs'
            velocity change so far [m/s]; Gp, Gi, Gx: G on the active dofs (rows, n_act) CSR;
            Ap, Ai, Ax: M⁻¹ Gᵀ on the active dofs (n_act, rows) CSR.
        rhs, y, mu (rows, 1): work; on return mu[:, 0] = μ.
    """
    _act_rows(Gp, Gi, Gx, idx, v, om, f, trq, inv, h, g_half, dv, 1.0, rhs)
    _layer_solve(Rp, Ri, Rx, Cp, Ci, Cx, dinv, perm, Wp, Wi, Wx, Tp, Ti, Tx, drow, rhs, y, mu)
    for r in range(mu.shape[0]):
        mu[r, 0] = -mu[r, 0]
    for q in range(dv.size):
        s = 0.0
        for p in range(Ap[q], Ap[q + 1]):
            s += Ax[p] * mu[Ai[p], 0]
        dv[q] += -s
    nL = idx.size
    dim = v.shape[1]
    nrot = om.shape[1]
    nt = nL * dim
    for i in range(nL):
        a = idx[i]
        for c in range(dim):
            f[a, c] += mu[i * dim + c, 0] / h
        for c in range(nrot):
            trq[a, c] += mu[nt + i * nrot + c, 0] / h


@numba.njit(cache=True)
def drift_residual(idx, v, om, f, trq, inv, h, g_half, Gp, Gi, Gx, dv, rhs):
    """max |z − h M⁻¹ F_L − (g_half + G_act dv)|: the constraint residual of the last fine
    drift (arguments as :func:`substep_kick`)."""
    _act_rows(Gp, Gi, Gx, idx, v, om, f, trq, inv, h, g_half, dv, -1.0, rhs)
    m = 0.0
    for r in range(rhs.shape[0]):
        m = max(m, abs(rhs[r, 0]))
    return m


@numba.njit(cache=True)
def _sweeps_one_copy(Lp, Li, Lx, dinv, w):
    """w ← K⁻¹ w in place, K = L D Lᵀ in the factor's own order: L strictly lower by rows
    (Lp, Li, Lx; int32 indices), dinv = 1 / diag(D); w (m, 2). The forward sweep gathers
    along the rows of L, the backward one scatters along the same rows (one copy of L)."""
    m = Lp.size - 1
    for i in range(m):  # L y = w
        s0, s1 = w[i, 0], w[i, 1]
        for p in range(Lp[i], Lp[i + 1]):
            j = Li[p]
            s0 -= Lx[p] * w[j, 0]
            s1 -= Lx[p] * w[j, 1]
        w[i, 0], w[i, 1] = s0, s1
    for i in range(m):
        w[i, 0] *= dinv[i]
        w[i, 1] *= dinv[i]
    for i in range(m - 1, -1, -1):  # Lᵀ x = D⁻¹ y: x[i] is final, scatter it down
        s0, s1 = w[i, 0], w[i, 1]
        for p in range(Lp[i], Lp[i + 1]):
            j = Li[p]
            w[j, 0] -= Lx[p] * s0
            w[j, 1] -= Lx[p] * s1


#: the public name of :func:`_sweeps_one_copy` (the 2D kernel by automata,
#: :mod:`mca_fem.coupling.layer_rows2d`, sweeps the same factor)
sweeps_one_copy = _sweeps_one_copy


@numba.njit(cache=True)
def close_step_woodbury(idx, v, om, f, trq, vfe, afe, afine, Gp, Gi, Gx, Gq, inv, cols,
                        Lp, Li, Lx, dinv, h_m, h_fe, h_fine, mu_f_prev, rhs, w, mus, record):
    """:func:`close_step` for a Woodbury layer factor (every row of finite mass), with two
    passes over G and two sweeps over the factor of K = M + Gᵀ D⁻¹ G (D = diag(inv)).

    With w = K⁻¹ Gᵀ D⁻¹ g (G on the FE dofs of finite mass), S⁻¹ g = D⁻¹ (g − G w), so the
    multipliers μ = −D⁻¹ (g − G w) give the automata's correction D μ = G w − g and the FE's
    −M⁻¹ Gᵀ μ = M⁻¹ (Gᵀ D⁻¹ g − (K − M) w) = w: the corrected automata velocities are G of the
    corrected FE velocities, whatever the solve's round-off. The same for the opening kicks'
    mismatch g_f (carried force μ_f / h).

    Args:
        idx, v, om, f, trq, vfe, afe, afine, Gp, Gi, Gx, inv, h_m, h_fe, h_fine, mu_f_prev,
            record: as :func:`close_step` (G over all FE dofs, int64 CSR).
        Gq (nnz(G),) int32: the factor position of each entry's FE dof (−1: a dof of
            infinite mass, not in K); cols (m,) int64: the FE dof of each factor position.
        Lp, Li, Lx, dinv: K's factor in its own order (:func:`_sweeps_one_copy`).
        rhs, mus (rows, 2), w (m, 5): work (columns 2–4 take v_FE, a_FE and the fine
            acceleration in the factor's order: the G passes gather from m rows instead of
            the whole FE field); on return mus[:, 0] = μ, mus[:, 1] = μ_f.

    Returns:
        as :func:`close_step`.
    """
    nL = idx.size
    dim = v.shape[1]
    nrot = om.shape[1]
    nt = nL * dim
    m = w.shape[0]
    fine = afine.size > 0
    for q in range(m):  # the FE fields in the factor's order (compact gathers below)
        j = cols[q]
        w[q, 0] = 0.0
        w[q, 1] = 0.0
        w[q, 2] = vfe[j]
        w[q, 3] = afe[j]
        if fine:
            w[q, 4] = afine[j]
    gmax, hmax = 0.0, 0.0
    for i in range(nL):  # g, g_f by rows; w = Gᵀ D⁻¹ (g, g_f) scattered from each row
        a = idx[i]
        for c in range(dim + nrot):
            if c < dim:
                r = i * dim + c
                z, fc = v[a, c], f[a, c]
            else:
                r = nt + i * nrot + c - dim
                z, fc = om[a, c - dim], trq[a, c - dim]
            s0, s1, s2 = 0.0, 0.0, 0.0
            for p in range(Gp[r], Gp[r + 1]):
                q = Gq[p]
                if q >= 0:
                    s0 += Gx[p] * w[q, 2]
                    s1 += Gx[p] * w[q, 3]
                    if fine:
                        s2 += Gx[p] * w[q, 4]
                else:  # a dof of infinite mass (its velocity may be prescribed)
                    j = Gi[p]
                    s0 += Gx[p] * vfe[j]
                    s1 += Gx[p] * afe[j]
                    if fine:
                        s2 += Gx[p] * afine[j]
            g = z - s0
            gf = h_m * inv[r] * fc - (h_fe * s1 + h_fine * s2)
            rhs[r, 0], rhs[r, 1] = g, gf
            gmax = max(gmax, abs(g))
            hmax = max(hmax, abs(g - gf))
            y0, y1 = g / inv[r], gf / inv[r]
            for p in range(Gp[r], Gp[r + 1]):
                q = Gq[p]
                if q >= 0:
                    w[q, 0] += Gx[p] * y0
                    w[q, 1] += Gx[p] * y1
    _sweeps_one_copy(Lp, Li, Lx, dinv, w)
    work = 0.0
    for i in range(nL):  # the automata: z += G w − g, f += μ_f / h_m
        a = idx[i]
        for c in range(dim + nrot):
            r = i * dim + c if c < dim else nt + i * nrot + c - dim
            t0, t1 = 0.0, 0.0
            for p in range(Gp[r], Gp[r + 1]):
                q = Gq[p]
                if q >= 0:
                    t0 += Gx[p] * w[q, 0]
                    t1 += Gx[p] * w[q, 1]
            dz0 = t0 - rhs[r, 0]
            mu, mu_f = dz0 / inv[r], (t1 - rhs[r, 1]) / inv[r]
            work += (mu + mu_f_prev[r]) * (rhs[r, 0] - rhs[r, 1])
            mus[r, 0], mus[r, 1] = mu, mu_f
            if c < dim:
                v[a, c] += dz0
                f[a, c] += mu_f / h_m
            else:
                om[a, c - dim] += dz0
                trq[a, c - dim] += mu_f / h_m
    for q in range(m):  # the FE dofs of finite mass: v += w, a += w_f / h_fe
        vfe[cols[q]] += w[q, 0]
        afe[cols[q]] += w[q, 1] / h_fe
    after = 0.0
    if record:
        for i in range(nL):
            a = idx[i]
            for c in range(dim + nrot):
                r = i * dim + c if c < dim else nt + i * nrot + c - dim
                s0 = 0.0
                for p in range(Gp[r], Gp[r + 1]):
                    s0 += Gx[p] * vfe[Gi[p]]
                z = v[a, c] if c < dim else om[a, c - dim]
                after = max(after, abs(z - s0))
    return work, gmax, hmax, after
