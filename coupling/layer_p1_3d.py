"""The 3D closing step in one pass per side of the solve (issue #17, the 3D block).

:func:`close_step_3d` is :func:`mca_fem.coupling.layer_p1.close_step_p1` specialised to
tetrahedra (4 nodes, 3 dofs each, 3 rotation rows), with the same floating-point operations in
the same order, so its results are those of ``close_step_p1`` bit for bit
(tests/coupling/test_p1_close_3d.py):

- one pass over the layer's automata forms both mismatches (G v and G a, and G a_fine with
  element groups, from one read of each node's factor positions, shape values and half
  gradients) and scatters both columns of Gᵀ D⁻¹ (g, g_f) (``close_step_p1``: three row
  passes and two scatters per automaton, each reading the cell again);
- every dof of the layer's cells has a row of the work array w: K's dofs in the factor's
  order first (the ``m`` rows the sweeps solve), then the dofs of infinite mass (supports),
  which hold the FE fields like the others and a zero correction, so the row passes have no
  branch on the dof's kind (``close_step_p1`` tests each position against −1);
- the carried impulses μ_f are written in place over the previous ones (read first, as the
  book needs them) and the closing multipliers μ are not stored: no (rows, 2) result array
  and no copy per step;
- the automata's inverse masses are read per automaton (inv_m, inv_j) instead of per row.

Inputs from :func:`arrays_3d` (built once per layer from ``layer_p1.kernel_arrays``).
"""

from __future__ import annotations

import numba
import numpy as np

from .layer_p1 import sweeps_supernodal


@numba.njit(cache=True, inline="always")
def _rows(i, N, hg, qx, w, col):
    """The six rows of automaton i (Σ N v, ½ curl v) applied to column ``col`` of w."""
    t0 = t1 = t2 = r0 = r1 = r2 = 0.0
    for k in range(4):
        na = N[i, k]
        bx, by, bz = hg[i, k, 0], hg[i, k, 1], hg[i, k, 2]
        x = w[qx[i, 3 * k], col]
        y = w[qx[i, 3 * k + 1], col]
        z = w[qx[i, 3 * k + 2], col]
        t0 += na * x
        t1 += na * y
        t2 += na * z
        r0 += by * z - bz * y
        r1 += bz * x - bx * z
        r2 += bx * y - by * x
    return t0, t1, t2, r0, r1, r2


@numba.njit(cache=True, inline="always")
def _scatter(i, N, hg, qx, w, col, y0, y1, y2, y3, y4, y5):
    """w[:, col] += Gᵀ y over automaton i's six rows."""
    for k in range(4):
        na = N[i, k]
        bx, by, bz = hg[i, k, 0], hg[i, k, 1], hg[i, k, 2]
        w[qx[i, 3 * k], col] += na * y0 + bz * y4 - by * y5
        w[qx[i, 3 * k + 1], col] += na * y1 + bx * y5 - bz * y3
        w[qx[i, 3 * k + 2], col] += na * y2 + by * y3 - bx * y4


@numba.njit(cache=True)
def close_step_3d(idx, v, om, f, trq, vfe, afe, afine, N, hg, qx, inv_m, inv_j, cols, m,
                  sps, rp, ri, bp, bx, dinv, h_m, h_fe, h_fine, mu_f, rhs, w, record):
    """The closing projection and the next opening kicks' carried force (the Woodbury form,
    module docstring), in place on the regions' arrays.

    Args:
        idx (L,) int64: the layer's automata; v, om, f, trq (n, 3): the automata's velocities
            [m/s], angular velocities [rad/s], forces [N] and torques [N m].
        vfe, afe (ndof,): FE velocity [m/s] and acceleration [m/s²]; afine (ndof,) the fine
            group's acceleration (empty: no element groups).
        N (L, 4), hg (L, 4, 3), qx (L, 12) int32: shape values, half gradients [1/m] and the
            w row of each cell dof (:func:`arrays_3d`).
        inv_m, inv_j (L,): the layer automata's inverse masses [1/kg] and inertias.
        cols (me,) int64: the FE dof of each w row (K's m dofs first); m: K's size.
        sps, rp, ri, bp, bx, dinv: K's factor by supernodes
            (:func:`mca_fem.coupling.layer_p1.supernodal`) and D⁻¹.
        h_m, h_fe, h_fine: the automata's, the FE's and the fine group's half steps [s].
        mu_f (rows,): the carried impulses [N s] of the last step, replaced by this step's.
        rhs (rows, 2), w (me, 5): work arrays.
        record: also return the mismatch left after the correction.

    Returns:
        (multipliers' work [J], max |g|, max |g − g_f|, max |g_after| (0 unless record)).
    """
    nL = idx.size
    nt = nL * 3
    me = w.shape[0]
    fine = afine.size > 0
    for q in range(me):  # the FE fields in w's order
        j = cols[q]
        w[q, 0] = 0.0
        w[q, 1] = 0.0
        w[q, 2] = vfe[j]
        w[q, 3] = afe[j]
        w[q, 4] = afine[j] if fine else 0.0
    gmax, hmax = 0.0, 0.0
    tv = np.empty(6)
    ta = np.empty(6)
    tf = np.zeros(6)
    y0 = np.empty(6)
    y1 = np.empty(6)
    for i in range(nL):  # g, g_f; w = Gᵀ D⁻¹ (g, g_f)
        a = idx[i]
        tv[0], tv[1], tv[2], tv[3], tv[4], tv[5] = _rows(i, N, hg, qx, w, 2)
        ta[0], ta[1], ta[2], ta[3], ta[4], ta[5] = _rows(i, N, hg, qx, w, 3)
        if fine:
            tf[0], tf[1], tf[2], tf[3], tf[4], tf[5] = _rows(i, N, hg, qx, w, 4)
        im, ij = inv_m[i], inv_j[i]
        for c in range(6):
            if c < 3:
                r, zz, fc, inv = i * 3 + c, v[a, c], f[a, c], im
            else:
                r, zz, fc, inv = nt + i * 3 + c - 3, om[a, c - 3], trq[a, c - 3], ij
            g = zz - tv[c]
            gf = h_m * inv * fc - (h_fe * ta[c] + (h_fine * tf[c] if fine else 0.0))
            rhs[r, 0], rhs[r, 1] = g, gf
            gmax = max(gmax, abs(g))
            hmax = max(hmax, abs(g - gf))
            y0[c], y1[c] = g / inv, gf / inv
        _scatter(i, N, hg, qx, w, 0, y0[0], y0[1], y0[2], y0[3], y0[4], y0[5])
        _scatter(i, N, hg, qx, w, 1, y1[0], y1[1], y1[2], y1[3], y1[4], y1[5])
    sweeps_supernodal(sps, rp, ri, bp, bx, dinv, w[:m])
    for q in range(m, me):  # the dofs of infinite mass: no correction
        w[q, 0] = 0.0
        w[q, 1] = 0.0
    work = 0.0
    for i in range(nL):  # the automata: z += G w − g, f += μ_f / h_m
        a = idx[i]
        tv[0], tv[1], tv[2], tv[3], tv[4], tv[5] = _rows(i, N, hg, qx, w, 0)
        ta[0], ta[1], ta[2], ta[3], ta[4], ta[5] = _rows(i, N, hg, qx, w, 1)
        im, ij = inv_m[i], inv_j[i]
        for c in range(6):
            r, inv = (i * 3 + c, im) if c < 3 else (nt + i * 3 + c - 3, ij)
            dz0 = tv[c] - rhs[r, 0]
            mu, mf = dz0 / inv, (ta[c] - rhs[r, 1]) / inv
            work += (mu + mu_f[r]) * (rhs[r, 0] - rhs[r, 1])
            mu_f[r] = mf
            if c < 3:
                v[a, c] += dz0
                f[a, c] += mf / h_m
            else:
                om[a, c - 3] += dz0
                trq[a, c - 3] += mf / h_m
    for q in range(m):  # the FE dofs of finite mass: v += w, a += w_f / h_fe
        vfe[cols[q]] += w[q, 0]
        afe[cols[q]] += w[q, 1] / h_fe
    after = 0.0
    if record:
        for q in range(me):
            w[q, 2] = vfe[cols[q]]
        for i in range(nL):
            a = idx[i]
            tv[0], tv[1], tv[2], tv[3], tv[4], tv[5] = _rows(i, N, hg, qx, w, 2)
            for c in range(6):
                zz = v[a, c] if c < 3 else om[a, c - 3]
                after = max(after, abs(zz - tv[c]))
    return work, gmax, hmax, after


def arrays_3d(p1: tuple, n_layer: int) -> tuple:
    """(N, hg, qx, inv_m, inv_j, cols, m, sps, rp, ri, bp, bx, dinv) of :func:`close_step_3d`
    from ``layer_p1.kernel_arrays``' (nodes, N, hg, qp, inv_rows, cols, sps, rp, ri, bp, bx,
    dinv) of a 3D layer of ``n_layer`` automata: the cell dofs outside K (qp = −1) get w rows
    after K's m, one per distinct FE dof."""
    nodes, N, hg, qp, inv_rows, cols, sps, rp, ri, bp, bx, dinv = p1
    if nodes.shape[1:] != (4,) or hg.shape[1:] != (4, 3):
        raise ValueError(f"arrays_3d: tetrahedra only, got nodes {nodes.shape}, "
                         f"half gradients {hg.shape}")
    m = cols.size
    dofs = (nodes[:, :, None] * 3 + np.arange(3)).reshape(nodes.shape[0], 12)
    out = qp < 0
    extra = np.unique(dofs[out])
    qx = np.array(qp, np.int32)
    qx[out] = (m + np.searchsorted(extra, dofs[out])).astype(np.int32)
    nt = 3 * n_layer
    inv_m = np.ascontiguousarray(inv_rows[:nt:3])
    inv_j = np.ascontiguousarray(inv_rows[nt::3])
    if not (np.array_equal(np.repeat(inv_m, 3), inv_rows[:nt])
            and np.array_equal(np.repeat(inv_j, 3), inv_rows[nt:])):
        raise ValueError("arrays_3d: the rows' inverse masses are not one per automaton")
    cols_ext = np.concatenate([cols, extra]).astype(np.int64)
    return (N, hg, qx, inv_m, inv_j, cols_ext, m, sps, rp, ri, bp, bx, dinv)
