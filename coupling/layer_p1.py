"""The Woodbury closing step with G read from the layer's P1 cells (issue #17, 3D block).

G_FE = [N; R] (:class:`mca_fem.coupling.layer.LayerMap`) has, per overlap automaton i in a
P1 cell of nv = dim + 1 nodes, translation rows v_i,c = Σ_a N_a v_a,c (nv entries each) and
rotation rows ω_i = ½ curl v: in 3D ω_x = Σ_a (b_a,y v_a,z − b_a,z v_a,y), ω_y =
Σ_a (b_a,z v_a,x − b_a,x v_a,z), ω_z = Σ_a (b_a,x v_a,y − b_a,y v_a,x), in 2D
ω = Σ_a (b_a,x v_a,y − b_a,y v_a,x), with b_a = ½ ∇N_a (2 nv entries each). As a CSR matrix
that is 36 entries per automaton in 3D (value, dof and factor position: 720 bytes); the cell
form holds the nv node numbers, nv shape values and nv·dim half gradients with the factor
position of each of the nv·dim dofs: 176 bytes. :func:`close_step_p1` is
:func:`mca_fem.coupling.layer_kernels.close_step_woodbury` with its two passes over G done
from the cell form (the same rows, the same multipliers and corrections; the sums in another
order, so equal to round-off, not bit for bit), the FE fields read once per automaton and
node, and its two sweeps over K's factor by supernodes (:func:`supernodal`,
:func:`sweeps_supernodal`): the columns of one row pattern (in a 3D layer mostly a node's
three dofs, 78 % of the entries in supernodes of ≥ 4 columns on the issue's block at h = d)
kept as dense blocks with one row index per block row, 8.4 instead of 12 bytes per entry
(docs/benchmarks.md, issue #17: the 3D block's closing step).

The coupled step takes this kernel in 3D (:data:`mca_fem.coupling.constraint.P1_DIMS`).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp



@numba.njit(cache=True)
def _rows(i, nodes, N, hg, qp, w, col, arr, out, o):
    """out[o : o + dim + nrot] = the rows of automaton i applied to an FE field: column
    ``col`` of w (the factor's order) where the dof is in K, ``arr`` (by FE dof) where it is
    not (0 when ``arr`` is empty); translations, then rotations."""
    nv, dim = hg.shape[1], hg.shape[2]
    full = arr.size > 0
    t0, t1, t2, r0, r1, r2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for a in range(nv):
        k = a * dim
        n = nodes[i, a] * dim
        q = qp[i, k]
        x = w[q, col] if q >= 0 else (arr[n] if full else 0.0)
        q = qp[i, k + 1]
        y = w[q, col] if q >= 0 else (arr[n + 1] if full else 0.0)
        na = N[i, a]
        bx, by = hg[i, a, 0], hg[i, a, 1]
        t0 += na * x
        t1 += na * y
        if dim == 3:
            q = qp[i, k + 2]
            z = w[q, col] if q >= 0 else (arr[n + 2] if full else 0.0)
            bz = hg[i, a, 2]
            t2 += na * z
            r0 += by * z - bz * y
            r1 += bz * x - bx * z
            r2 += bx * y - by * x
        else:
            r0 += bx * y - by * x
    out[o] = t0
    out[o + 1] = t1
    if dim == 3:
        out[o + 2] = t2
        out[o + 3] = r0
        out[o + 4] = r1
        out[o + 5] = r2
    else:
        out[o + 2] = r0


@numba.njit(cache=True)
def _scatter(i, N, hg, qp, y, w, col):
    """w[:, col] += Gᵀ y over automaton i's rows (y: its dim + nrot row values; dofs of
    infinite mass skipped)."""
    nv, dim = hg.shape[1], hg.shape[2]
    for a in range(nv):
        na = N[i, a]
        bx, by = hg[i, a, 0], hg[i, a, 1]
        if dim == 3:
            bz = hg[i, a, 2]
            c0 = na * y[0] + bz * y[4] - by * y[5]
            c1 = na * y[1] + bx * y[5] - bz * y[3]
            c2 = na * y[2] + by * y[3] - bx * y[4]
        else:
            c0 = na * y[0] - by * y[2]
            c1 = na * y[1] + bx * y[2]
            c2 = 0.0
        q = qp[i, a * dim]
        if q >= 0:
            w[q, col] += c0
        q = qp[i, a * dim + 1]
        if q >= 0:
            w[q, col] += c1
        if dim == 3:
            q = qp[i, a * dim + 2]
            if q >= 0:
                w[q, col] += c2


@numba.njit(cache=True)
def _supernode_starts(cp, ci):
    """First column of each fundamental supernode of L (strictly lower, CSC cp, ci with
    sorted rows), and m at the end: column j + 1 continues j's supernode when column j's
    rows are j + 1 followed by column j + 1's rows."""
    m = cp.size - 1
    starts = [0]
    for j in range(m - 1):
        a0, a1, b0, b1 = cp[j], cp[j + 1], cp[j + 1], cp[j + 2]
        same = a1 - a0 >= 1 and ci[a0] == j + 1 and a1 - a0 - 1 == b1 - b0
        if same:
            for p in range(b1 - b0):
                if ci[a0 + 1 + p] != ci[b0 + p]:
                    same = False
                    break
        if not same:
            starts.append(j + 1)
    starts.append(m)
    return np.array(starts, np.int32)


@numba.njit(cache=True)
def _supernode_blocks(cp, ci, cx, sps):
    """The dense blocks of each supernode s (columns c0..c1 − 1, nc of them): its triangle
    (nc × nc row-major, strictly lower, zeros elsewhere) and the rows below it (nr × nc
    row-major) at bx[bp[s] : bp[s + 1]], those rows' numbers at ri[rp[s] : rp[s + 1]]."""
    ns = sps.size - 1
    rp = np.zeros(ns + 1, np.int64)
    bp = np.zeros(ns + 1, np.int64)
    for s in range(ns):
        c0, c1 = sps[s], sps[s + 1]
        nc = c1 - c0
        nr = cp[c1] - cp[c1 - 1]
        rp[s + 1] = rp[s] + nr
        bp[s + 1] = bp[s] + nc * nc + nr * nc
    ri = np.empty(rp[ns], np.int32)
    bx = np.zeros(bp[ns])
    for s in range(ns):
        c0, c1 = sps[s], sps[s + 1]
        nc = c1 - c0
        last = c1 - 1
        nr = cp[last + 1] - cp[last]
        for k in range(nr):
            ri[rp[s] + k] = ci[cp[last] + k]
        for c in range(nc):
            p0 = cp[c0 + c]
            for c2 in range(c + 1, nc):  # the triangle's column c: rows c0 + c + 1 …
                bx[bp[s] + c2 * nc + c] = cx[p0 + c2 - c - 1]
            for k in range(nr):  # then the rows below the supernode
                bx[bp[s] + nc * nc + k * nc + c] = cx[p0 + nc - 1 - c + k]
    return rp, ri, bp, bx


def supernodal(Lp: np.ndarray, Li: np.ndarray, Lx: np.ndarray) -> tuple:
    """(sps, rp, ri, bp, bx) of :func:`sweeps_supernodal` for L strictly lower by rows (Lp, Li,
    Lx: K's factor in its own order, :attr:`mca_fem.coupling.layer_kernels.LayerFactor.
    own_order`): the fundamental supernodes (columns of one row pattern below them; in a 3D
    layer mostly a node's three dofs, and the separators' dense blocks) as dense blocks."""
    m = Lp.size - 1
    C = sp.csr_matrix((Lx, Li, Lp), shape=(m, m)).tocsc()
    C.sort_indices()
    cp, ci = C.indptr.astype(np.int64), C.indices.astype(np.int64)
    sps = _supernode_starts(cp, ci)
    return (sps,) + _supernode_blocks(cp, ci, np.ascontiguousarray(C.data), sps)


@numba.njit(cache=True)
def sweeps_supernodal(sps, rp, ri, bp, bx, dinv, w):
    """w[:, :2] ← K⁻¹ w[:, :2] in place, K = L D Lᵀ in the factor's own order with L by
    supernodes (:func:`supernodal`): the forward sweep scatters each supernode's block rows,
    the backward one gathers them (one index per block row, not per entry; a node's three
    dofs unrolled)."""
    ns = sps.size - 1
    mx = 1
    for s in range(ns):
        mx = max(mx, sps[s + 1] - sps[s])
    acc = np.empty((mx, 2))
    for s in range(ns):  # L y = w
        c0 = sps[s]
        nc = sps[s + 1] - c0
        b = bp[s]
        for c in range(nc):  # the triangle (unit diagonal)
            y0, y1 = w[c0 + c, 0], w[c0 + c, 1]
            for c2 in range(c + 1, nc):
                t = bx[b + c2 * nc + c]
                w[c0 + c2, 0] -= t * y0
                w[c0 + c2, 1] -= t * y1
        b += nc * nc
        if nc == 3:
            ya0, ya1 = w[c0, 0], w[c0, 1]
            yb0, yb1 = w[c0 + 1, 0], w[c0 + 1, 1]
            yc0, yc1 = w[c0 + 2, 0], w[c0 + 2, 1]
            for k in range(rp[s], rp[s + 1]):
                ta, tb, tc = bx[b], bx[b + 1], bx[b + 2]
                b += 3
                r = ri[k]
                w[r, 0] -= ta * ya0 + tb * yb0 + tc * yc0
                w[r, 1] -= ta * ya1 + tb * yb1 + tc * yc1
        elif nc == 2:  # a node's two dofs in 2D
            ya0, ya1 = w[c0, 0], w[c0, 1]
            yb0, yb1 = w[c0 + 1, 0], w[c0 + 1, 1]
            for k in range(rp[s], rp[s + 1]):
                ta, tb = bx[b], bx[b + 1]
                b += 2
                r = ri[k]
                w[r, 0] -= ta * ya0 + tb * yb0
                w[r, 1] -= ta * ya1 + tb * yb1
        else:
            for k in range(rp[s], rp[s + 1]):
                t0, t1 = 0.0, 0.0
                for c in range(nc):
                    t = bx[b + c]
                    t0 += t * w[c0 + c, 0]
                    t1 += t * w[c0 + c, 1]
                b += nc
                r = ri[k]
                w[r, 0] -= t0
                w[r, 1] -= t1
    for i in range(w.shape[0]):
        w[i, 0] *= dinv[i]
        w[i, 1] *= dinv[i]
    for s in range(ns - 1, -1, -1):  # Lᵀ x = D⁻¹ y
        c0 = sps[s]
        nc = sps[s + 1] - c0
        b = bp[s] + nc * nc
        if nc == 3:
            a00, a01 = w[c0, 0], w[c0, 1]
            a10, a11 = w[c0 + 1, 0], w[c0 + 1, 1]
            a20, a21 = w[c0 + 2, 0], w[c0 + 2, 1]
            for k in range(rp[s], rp[s + 1]):
                r = ri[k]
                y0, y1 = w[r, 0], w[r, 1]
                ta, tb, tc = bx[b], bx[b + 1], bx[b + 2]
                b += 3
                a00 -= ta * y0
                a01 -= ta * y1
                a10 -= tb * y0
                a11 -= tb * y1
                a20 -= tc * y0
                a21 -= tc * y1
            acc[0, 0], acc[0, 1], acc[1, 0], acc[1, 1] = a00, a01, a10, a11
            acc[2, 0], acc[2, 1] = a20, a21
        elif nc == 2:
            a00, a01 = w[c0, 0], w[c0, 1]
            a10, a11 = w[c0 + 1, 0], w[c0 + 1, 1]
            for k in range(rp[s], rp[s + 1]):
                r = ri[k]
                y0, y1 = w[r, 0], w[r, 1]
                ta, tb = bx[b], bx[b + 1]
                b += 2
                a00 -= ta * y0
                a01 -= ta * y1
                a10 -= tb * y0
                a11 -= tb * y1
            acc[0, 0], acc[0, 1], acc[1, 0], acc[1, 1] = a00, a01, a10, a11
        else:
            for c in range(nc):
                acc[c, 0] = w[c0 + c, 0]
                acc[c, 1] = w[c0 + c, 1]
            for k in range(rp[s], rp[s + 1]):
                r = ri[k]
                y0, y1 = w[r, 0], w[r, 1]
                for c in range(nc):
                    t = bx[b + c]
                    acc[c, 0] -= t * y0
                    acc[c, 1] -= t * y1
                b += nc
        b = bp[s]
        for c in range(nc - 1, -1, -1):  # the triangle, backwards
            a0, a1 = acc[c, 0], acc[c, 1]
            for c2 in range(c + 1, nc):
                t = bx[b + c2 * nc + c]
                a0 -= t * w[c0 + c2, 0]
                a1 -= t * w[c0 + c2, 1]
            w[c0 + c, 0] = a0
            w[c0 + c, 1] = a1


@numba.njit(cache=True)
def close_step_p1(idx, v, om, f, trq, vfe, afe, afine, nodes, N, hg, qp, inv, cols,
                  sps, rp, ri, bp, bx, dinv, h_m, h_fe, h_fine, mu_f_prev, rhs, w, mus, record):
    """:func:`mca_fem.coupling.layer_kernels.close_step_woodbury` with G in the cell form
    (module docstring), in place on the regions' arrays.

    Args:
        idx, v, om, f, trq, vfe, afe, afine, inv, cols, dinv, h_m, h_fe, h_fine, mu_f_prev,
            rhs, w, mus, record: as ``close_step_woodbury``.
        nodes (L, nv) int64: the FE nodes of each overlap automaton's cell; N (L, nv): the
            shape values at the automaton; hg (L, nv, dim): half the shape gradients [1/m];
            qp (L, nv·dim) int32: the factor position of dof node·dim + c (−1: infinite mass).
        sps, rp, ri, bp, bx: K's factor by supernodes (:func:`supernodal`).

    Returns:
        (work [J], max |g|, max |g − g_f|, max |g_after|), as ``close_step_woodbury``.
    """
    nL = idx.size
    dim = v.shape[1]
    nrot = om.shape[1]
    nt = nL * dim
    nr = dim + nrot
    m = w.shape[0]
    fine = afine.size > 0
    for q in range(m):  # the FE fields in the factor's order
        j = cols[q]
        w[q, 0] = 0.0
        w[q, 1] = 0.0
        w[q, 2] = vfe[j]
        w[q, 3] = afe[j]
        if fine:
            w[q, 4] = afine[j]
    t = np.empty(3 * nr)  # G v, G a, G a_fine of one automaton
    y0 = np.empty(nr)
    y1 = np.empty(nr)
    gmax, hmax = 0.0, 0.0
    for i in range(nL):  # g, g_f; w = Gᵀ D⁻¹ (g, g_f)
        a = idx[i]
        _rows(i, nodes, N, hg, qp, w, 2, vfe, t, 0)
        _rows(i, nodes, N, hg, qp, w, 3, afe, t, nr)
        if fine:
            _rows(i, nodes, N, hg, qp, w, 4, afine, t, 2 * nr)
        for c in range(nr):
            if c < dim:
                r = i * dim + c
                z, fc = v[a, c], f[a, c]
            else:
                r = nt + i * nrot + c - dim
                z, fc = om[a, c - dim], trq[a, c - dim]
            g = z - t[c]
            gf = h_m * inv[r] * fc - (h_fe * t[nr + c] + (h_fine * t[2 * nr + c] if fine
                                                           else 0.0))
            rhs[r, 0], rhs[r, 1] = g, gf
            gmax = max(gmax, abs(g))
            hmax = max(hmax, abs(g - gf))
            y0[c], y1[c] = g / inv[r], gf / inv[r]
        _scatter(i, N, hg, qp, y0, w, 0)
        _scatter(i, N, hg, qp, y1, w, 1)
    sweeps_supernodal(sps, rp, ri, bp, bx, dinv, w)
    work = 0.0
    none = vfe[:0]
    for i in range(nL):  # the automata: z += G w − g, f += μ_f / h_m
        a = idx[i]
        _rows(i, nodes, N, hg, qp, w, 0, none, t, 0)
        _rows(i, nodes, N, hg, qp, w, 1, none, t, nr)
        for c in range(nr):
            r = i * dim + c if c < dim else nt + i * nrot + c - dim
            dz0 = t[c] - rhs[r, 0]
            mu, mu_f = dz0 / inv[r], (t[nr + c] - rhs[r, 1]) / inv[r]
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
        for q in range(m):
            w[q, 2] = vfe[cols[q]]
        for i in range(nL):
            a = idx[i]
            _rows(i, nodes, N, hg, qp, w, 2, vfe, t, 0)
            for c in range(nr):
                z = v[a, c] if c < dim else om[a, c - dim]
                after = max(after, abs(z - t[c]))
    return work, gmax, hmax, after


def cell_form(layer, colpos: np.ndarray, dim: int, tol: float = 1e-12) -> tuple | None:
    """(nodes, N, hg, qp) of :func:`close_step_p1` for a layer map that carries its cells
    (``layer.nodes``, ``shape``, ``half_grad``), or None when it does not or when the cell
    form is not the map's G (checked on two random FE fields: relative ``tol``).

    Args:
        layer: :class:`mca_fem.coupling.layer.LayerMap`.
        colpos (ndof,): the factor position of each FE dof (−1: not in K).
        dim: 2 or 3.
    """
    nodes = getattr(layer, "nodes", None)
    if nodes is None:
        return None
    nodes = np.ascontiguousarray(nodes, np.int64)
    N = np.ascontiguousarray(layer.shape, np.float64)
    hg = np.ascontiguousarray(layer.half_grad, np.float64)
    L, nv = nodes.shape
    if N.shape != (L, nv) or hg.shape != (L, nv, dim) or L != len(layer.automata):
        return None
    dofs = (nodes[:, :, None] * dim + np.arange(dim)).reshape(L, nv * dim)
    qp = np.ascontiguousarray(colpos[dofs], np.int32)
    G = sp.vstack([layer.N, layer.R]).tocsr()
    rng = np.random.default_rng(0)
    for _ in range(2):
        x = rng.normal(size=G.shape[1])
        ref = G @ x
        V = x[dofs].reshape(L, nv, dim)
        t = np.einsum("la,lac->lc", N, V)
        bx, by = hg[:, :, 0], hg[:, :, 1]
        if dim == 3:
            bz = hg[:, :, 2]
            vx, vy, vz = V[:, :, 0], V[:, :, 1], V[:, :, 2]
            rot = np.stack([(by * vz - bz * vy).sum(1), (bz * vx - bx * vz).sum(1),
                            (bx * vy - by * vx).sum(1)], axis=1)
        else:
            rot = (bx * V[:, :, 1] - by * V[:, :, 0]).sum(1)[:, None]
        got = np.concatenate([t.ravel(), rot.ravel()])
        if not np.allclose(got, ref, rtol=0.0, atol=tol * max(np.abs(ref).max(), 1e-300)):
            return None
    return nodes, N, hg, qp


def kernel_arrays(layer, own_order: tuple, inv_rows: np.ndarray, dim: int) -> tuple | None:
    """(nodes, N, hg, qp, inv_rows, cols, sps, rp, ri, bp, bx, dinv) for
    :func:`close_step_p1`, or None where the map has no cell form (:func:`cell_form`).

    Args:
        layer: :class:`mca_fem.coupling.layer.LayerMap`.
        own_order: the Woodbury factor's (Lp, Li, Lx, dinv, colpos, cols)
            (:attr:`mca_fem.coupling.layer_kernels.LayerFactor.own_order`).
        inv_rows (rows,): the automata's inverse masses by row.
        dim: 2 or 3.
    """
    Lp, Li, Lx, dinv, colpos, cols = own_order
    form = cell_form(layer, colpos, dim)
    if form is None:
        return None
    return form + (inv_rows, cols) + supernodal(Lp, Li, Lx) + (dinv,)

