"""The 2D Woodbury closing step by automata instead of by rows (issue #17; growth events,
issue #14): :func:`close_step_2d` is
:func:`mca_fem.coupling.layer_kernels.close_step_woodbury` bit for bit, with G read per
automaton.

In 2D an overlap automaton i in a P1 triangle of nodes a < b < c has three constraint rows
whose FE entries sit on the same six dofs, in G's CSR order (rows sorted by column):

* the x translation row ``2i``: dofs 2a, 2b, 2c (slots 0, 2, 4 below);
* the y translation row ``2i + 1``: dofs 2a + 1, 2b + 1, 2c + 1 (slots 1, 3, 5);
* the rotation row ``2L + i``: all six, 2a, 2a + 1, 2b, 2b + 1, 2c, 2c + 1 (slots 0–5).

The CSR kernel reads, per entry, its value, its column and its factor position, and per row
two row pointers; it gathers each dof's FE values three times (once per row), twice per pass.
Here each automaton holds its 12 values in the CSR order (``cf`` (L, 12)), the factor
positions of its six dofs (``qs`` (L, 6) int32, −1: a dof of infinite mass, not in K) and
those dofs (``ds``, read only for such a dof): the six dofs' values are gathered once per
pass and the rows summed from them. Every sum, the accumulation into w and the work are done
entry by entry in the CSR kernel's order, so the floats are the same (tested bit for bit,
tests/coupling/test_rows2d_close.py). Measured on the main job's last layer (4,252 automata,
12,756 rows, K on 5,580 dofs): docs/benchmarks.md, "Growth events: the coupling side".

:func:`arrays_2d` builds the arrays from the CSR form and returns None where G has not this
pattern (then the CSR kernel stays).
"""

from __future__ import annotations

import numba
import numpy as np

from .layer_kernels import sweeps_one_copy


@numba.njit(cache=True)
def _gather(i, qs, ds, w, c0, arr0, arr1, arr2, fine, x0, x1, x2):
    """x0, x1 (, x2) (6,) ← the six dofs' values of automaton i: columns c0, c0 + 1
    (, c0 + 2) of w for a dof in K, else arr0, arr1 (, arr2) at its FE dof."""
    for s in range(6):
        q = qs[i, s]
        if q >= 0:
            x0[s] = w[q, c0]
            x1[s] = w[q, c0 + 1]
            if fine:
                x2[s] = w[q, c0 + 2]
        elif arr0.size > 0:
            j = ds[i, s]
            x0[s] = arr0[j]
            x1[s] = arr1[j]
            if fine:
                x2[s] = arr2[j]


@numba.njit(cache=True)
def close_step_2d(idx, v, om, f, trq, vfe, afe, afine, qs, ds, cf, inv, cols,
                  Lp, Li, Lx, dinv, h_m, h_fe, h_fine, mu_f_prev, rhs, w, mus, record):
    """:func:`mca_fem.coupling.layer_kernels.close_step_woodbury` in 2D with G by automata
    (module docstring), in place on the regions' arrays, the same floats.

    Args:
        idx, v, om, f, trq, vfe, afe, afine, inv, cols, Lp, Li, Lx, dinv, h_m, h_fe, h_fine,
            mu_f_prev, rhs, w, mus, record: as ``close_step_woodbury`` (v, f (N, 2); om, trq
            (N, 1) [rad/s, N m]; vfe, afe (ndof,) [m/s, m/s²]; w (m, 5) work).
        qs (L, 6) int32: factor position of each automaton's six dofs (−1: not in K);
        ds (L, 6) int64: those FE dofs; cf (L, 12): its rows' values in G's CSR order
            (x row 3, y row 3, rotation row 6) [-, 1/m] (:func:`arrays_2d`).

    Returns:
        (work of the multipliers [J/m], max |g|, max |g − g_f|, max |g_after|).
    """
    nL = idx.size
    nt = 2 * nL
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
    xv, xa, xf = np.empty(6), np.empty(6), np.zeros(6)
    gmax, hmax = 0.0, 0.0
    for i in range(nL):  # g, g_f by rows; w = Gᵀ D⁻¹ (g, g_f) scattered from each row
        a = idx[i]
        _gather(i, qs, ds, w, 2, vfe, afe, afine, fine, xv, xa, xf)
        for c in range(3):
            s0, s1, s2 = 0.0, 0.0, 0.0
            if c < 2:
                r = 2 * i + c
                z, fc = v[a, c], f[a, c]
                for e in range(3):
                    k, sl = 3 * c + e, 2 * e + c
                    s0 += cf[i, k] * xv[sl]
                    s1 += cf[i, k] * xa[sl]
                    if fine:
                        s2 += cf[i, k] * xf[sl]
            else:
                r = nt + i
                z, fc = om[a, 0], trq[a, 0]
                for e in range(6):
                    s0 += cf[i, 6 + e] * xv[e]
                    s1 += cf[i, 6 + e] * xa[e]
                    if fine:
                        s2 += cf[i, 6 + e] * xf[e]
            g = z - s0
            gf = h_m * inv[r] * fc - (h_fe * s1 + h_fine * s2)
            rhs[r, 0], rhs[r, 1] = g, gf
            gmax = max(gmax, abs(g))
            hmax = max(hmax, abs(g - gf))
            y0, y1 = g / inv[r], gf / inv[r]
            if c < 2:
                for e in range(3):
                    q = qs[i, 2 * e + c]
                    if q >= 0:
                        w[q, 0] += cf[i, 3 * c + e] * y0
                        w[q, 1] += cf[i, 3 * c + e] * y1
            else:
                for e in range(6):
                    q = qs[i, e]
                    if q >= 0:
                        w[q, 0] += cf[i, 6 + e] * y0
                        w[q, 1] += cf[i, 6 + e] * y1
    sweeps_one_copy(Lp, Li, Lx, dinv, w)
    work = 0.0
    none = vfe[:0]
    for i in range(nL):  # the automata: z += G w − g, f += μ_f / h_m
        a = idx[i]
        _gather(i, qs, ds, w, 0, none, none, none, False, xv, xa, xf)
        for c in range(3):
            t0, t1 = 0.0, 0.0
            if c < 2:
                r = 2 * i + c
                for e in range(3):
                    sl = 2 * e + c
                    if qs[i, sl] >= 0:
                        t0 += cf[i, 3 * c + e] * xv[sl]
                        t1 += cf[i, 3 * c + e] * xa[sl]
            else:
                r = nt + i
                for e in range(6):
                    if qs[i, e] >= 0:
                        t0 += cf[i, 6 + e] * xv[e]
                        t1 += cf[i, 6 + e] * xa[e]
            dz0 = t0 - rhs[r, 0]
            mu, mu_f = dz0 / inv[r], (t1 - rhs[r, 1]) / inv[r]
            work += (mu + mu_f_prev[r]) * (rhs[r, 0] - rhs[r, 1])
            mus[r, 0], mus[r, 1] = mu, mu_f
            if c < 2:
                v[a, c] += dz0
                f[a, c] += mu_f / h_m
            else:
                om[a, 0] += dz0
                trq[a, 0] += mu_f / h_m
    for q in range(m):  # the FE dofs of finite mass: v += w, a += w_f / h_fe
        vfe[cols[q]] += w[q, 0]
        afe[cols[q]] += w[q, 1] / h_fe
    after = 0.0
    if record:
        for i in range(nL):
            a = idx[i]
            for c in range(3):
                s0 = 0.0
                if c < 2:
                    for e in range(3):
                        s0 += cf[i, 3 * c + e] * vfe[ds[i, 2 * e + c]]
                    z = v[a, c]
                else:
                    for e in range(6):
                        s0 += cf[i, 6 + e] * vfe[ds[i, e]]
                    z = om[a, 0]
                after = max(after, abs(z - s0))
    return work, gmax, hmax, after


def arrays_2d(Gp: np.ndarray, Gi: np.ndarray, Gx: np.ndarray, colpos: np.ndarray,
              n_automata: int) -> tuple | None:
    """(qs, ds, cf) of :func:`close_step_2d` from G_FE's CSR arrays (rows 2i, 2i + 1: the
    translations of automaton i; row 2L + i: its rotation; columns sorted within rows) and
    the factor position of each FE dof ``colpos`` (ndof,) (−1: not in K); None where G has
    not the 2D P1 pattern of the module docstring (3, 3 and 6 entries on one triangle's six
    dofs)."""
    L = int(n_automata)
    Gp, Gi = np.asarray(Gp), np.asarray(Gi)
    if Gp.size != 3 * L + 1:
        return None
    cnt = np.diff(Gp)
    if np.any(cnt[: 2 * L] != 3) or np.any(cnt[2 * L:] != 6):
        return None
    split = int(Gp[2 * L])
    rot = Gi[split:].reshape(L, 6)
    tr = Gi[:split].reshape(L, 2, 3)
    even, odd = rot[:, 0::2], rot[:, 1::2]
    if not (np.array_equal(tr[:, 0], even) and np.array_equal(tr[:, 1], odd)
            and np.all(even % 2 == 0) and np.array_equal(odd, even + 1)
            and np.all(np.diff(even, axis=1) > 0)):
        return None
    ds = np.ascontiguousarray(rot, np.int64)
    qs = np.ascontiguousarray(np.asarray(colpos)[ds], np.int32)
    Gx = np.asarray(Gx, np.float64)
    cf = np.ascontiguousarray(np.concatenate([Gx[:split].reshape(L, 6),
                                              Gx[split:].reshape(L, 6)], axis=1))
    return qs, ds, cf
