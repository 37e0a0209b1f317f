"""Numba kernels of the exact point–facet distance (segments in 2D, triangles in 3D): the
arithmetic of :func:`mca_fem.fem.point_location.facet_distance` (which calls them).

The NumPy rows they replace built (N·k, dim, dim) temporaries for a search over k candidate
facets per point (the nearest-facet distance of a coupled scene's set-up and of every growth
event). In 2D the kernels give the NumPy rows' values bit for bit; in 3D within 1e-12
relative (NumPy's ``einsum`` sums the three products of a dot product as (x₀y₀ + x₂y₂) + x₁y₁,
the kernels in order), tested in ``tests/fem/test_point_location.py``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["pair_distance", "nearest_of_candidates", "nearest_distance"]


@nb.njit(cache=True, inline="always", error_model="numpy")
def _segment(p0, p1, a0, a1, b0, b1):
    ab0, ab1 = b0 - a0, b1 - a1
    s = ((p0 - a0) * ab0 + (p1 - a1) * ab1) / (ab0 * ab0 + ab1 * ab1)
    s = min(max(s, 0.0), 1.0)
    d0, d1 = p0 - (a0 + s * ab0), p1 - (a1 + s * ab1)
    return math.sqrt(d0 * d0 + d1 * d1)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _segment3(p, a, b):
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    s = (((p[0] - a[0]) * ab0 + (p[1] - a[1]) * ab1) + (p[2] - a[2]) * ab2) / (
        (ab0 * ab0 + ab1 * ab1) + ab2 * ab2)
    s = min(max(s, 0.0), 1.0)
    d0 = p[0] - (a[0] + s * ab0)
    d1 = p[1] - (a[1] + s * ab1)
    d2 = p[2] - (a[2] + s * ab2)
    return math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _triangle(p, a, b, c):
    u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    v0, v1, v2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    ln = math.sqrt((n0 * n0 + n1 * n1) + n2 * n2)
    n0, n1, n2 = n0 / ln, n1 / ln, n2 / ln
    h = ((p[0] - a[0]) * n0 + (p[1] - a[1]) * n1) + (p[2] - a[2]) * n2
    q0, q1, q2 = p[0] - h * n0, p[1] - h * n1, p[2] - h * n2
    inside = True
    for e in range(3):
        if e == 0:
            x, y = a, b
        elif e == 1:
            x, y = b, c
        else:
            x, y = c, a
        e0, e1, e2 = y[0] - x[0], y[1] - x[1], y[2] - x[2]
        w0, w1, w2 = q0 - x[0], q1 - x[1], q2 - x[2]
        c0, c1, c2 = e1 * w2 - e2 * w1, e2 * w0 - e0 * w2, e0 * w1 - e1 * w0
        if ((c0 * n0 + c1 * n1) + c2 * n2) < 0.0:
            inside = False
    if inside:
        return abs(h)
    return min(min(_segment3(p, a, b), _segment3(p, b, c)), _segment3(p, c, a))


@nb.njit(cache=True, error_model="numpy")
def _distance(p, xf):
    if xf.shape[0] == 2:
        return _segment(p[0], p[1], xf[0, 0], xf[0, 1], xf[1, 0], xf[1, 1])
    return _triangle(p, xf[0], xf[1], xf[2])


@nb.njit(cache=True, error_model="numpy")
def pair_distance(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Distance (K,) [m] of points (K, dim) to facets (K, dim, dim), row by row."""
    out = np.empty(points.shape[0])
    for r in range(points.shape[0]):
        out[r] = _distance(points[r], facets[r])
    return out


@nb.njit(cache=True, error_model="numpy")
def nearest_of_candidates(points: np.ndarray, facets: np.ndarray, cand: np.ndarray
                          ) -> np.ndarray:
    """Smallest distance (N,) [m] of each point (N, dim) to its candidate facets
    ``facets[cand[i]]`` (cand (N, k) int64 into facets (F, dim, dim))."""
    n, k = cand.shape
    out = np.empty(n)
    for i in range(n):
        best = np.inf
        for m in range(k):
            d = _distance(points[i], facets[cand[i, m]])
            if d < best:
                best = d
        out[i] = best
    return out


@nb.njit(cache=True, error_model="numpy")
def simplex_distance_rows(cx: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (N,) [m] of each point (N, dim) to its affine simplex (N, dim+1, dim): 0 when
    no barycentric coordinate is negative (Cramer's rule), else the nearest facet's distance.
    Used for a collision tolerance only (:func:`mca_fem.fem.point_location.simplex_distance`):
    the barycentric coordinates here and LAPACK's agree to round-off, far below it."""
    n, nv, dim = cx.shape
    out = np.zeros(n)
    face = np.empty((dim, dim))
    for r in range(n):
        if dim == 2:
            a00, a01 = cx[r, 1, 0] - cx[r, 0, 0], cx[r, 2, 0] - cx[r, 0, 0]
            a10, a11 = cx[r, 1, 1] - cx[r, 0, 1], cx[r, 2, 1] - cx[r, 0, 1]
            b0, b1 = points[r, 0] - cx[r, 0, 0], points[r, 1] - cx[r, 0, 1]
            det = a00 * a11 - a01 * a10
            l1 = (b0 * a11 - a01 * b1) / det
            l2 = (a00 * b1 - b0 * a10) / det
            low = min(min(l1, l2), 1.0 - l1 - l2)
        else:
            a = np.empty((3, 3))
            for i in range(3):
                for j in range(3):
                    a[i, j] = cx[r, j + 1, i] - cx[r, 0, i]
            b = np.empty(3)
            for i in range(3):
                b[i] = points[r, i] - cx[r, 0, i]
            det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
                   - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
                   + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
            low = np.inf
            total = 0.0
            for k in range(3):  # Cramer: column k replaced by b
                m = a.copy()
                for i in range(3):
                    m[i, k] = b[i]
                lk = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                      - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                      + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det
                total += lk
                low = min(low, lk)
            low = min(low, 1.0 - total)
        if low >= 0.0:
            continue
        best = np.inf
        for skip in range(nv):
            m = 0
            for v in range(nv):
                if v != skip:
                    for c in range(dim):
                        face[m, c] = cx[r, v, c]
                    m += 1
            best = min(best, _distance(points[r], face))
        out[r] = best
    return out


# --------------------------------------------------------------------------- nearest facet (BVH)

_LEAF = 4  # facets per leaf of the bounding-volume tree


@nb.njit(cache=True, error_model="numpy")
def _build_tree(facets: np.ndarray):
    """A bounding-volume tree of the facets (F, dim, dim): nodes split at the median centre
    along their widest axis down to ``_LEAF`` facets. Returns (order (F,) facet ids in leaf
    order, lo (M, dim), hi (M, dim) node boxes [m], left (M,), right (M,) children (-1 at a
    leaf), start (M,), stop (M,) ranges into ``order``, node count M)."""
    nf, nv, dim = facets.shape
    centre = np.empty((nf, dim))
    for f in range(nf):
        for c in range(dim):
            s = 0.0
            for v in range(nv):
                s += facets[f, v, c]
            centre[f, c] = s / nv
    order = np.arange(nf)
    cap = 2 * nf + 1
    lo, hi = np.empty((cap, dim)), np.empty((cap, dim))
    left, right = np.full(cap, -1), np.full(cap, -1)
    start, stop = np.empty(cap, np.int64), np.empty(cap, np.int64)
    stack = np.empty(cap, np.int64)
    start[0], stop[0], count, top = 0, nf, 1, 1
    stack[0] = 0
    while top:
        top -= 1
        node = stack[top]
        a, b = start[node], stop[node]
        for c in range(dim):
            lo[node, c], hi[node, c] = np.inf, -np.inf
        for k in range(a, b):
            for v in range(nv):
                for c in range(dim):
                    x = facets[order[k], v, c]
                    lo[node, c] = min(lo[node, c], x)
                    hi[node, c] = max(hi[node, c], x)
        if b - a <= _LEAF:
            continue
        axis, width = 0, -1.0
        for c in range(dim):
            cmin, cmax = np.inf, -np.inf
            for k in range(a, b):
                cmin = min(cmin, centre[order[k], c])
                cmax = max(cmax, centre[order[k], c])
            if cmax - cmin > width:
                axis, width = c, cmax - cmin
        seg = order[a:b].copy()
        seg = seg[np.argsort(centre[seg, axis], kind="mergesort")]
        order[a:b] = seg
        mid = (a + b) // 2
        for child, (s0, s1) in ((count, (a, mid)), (count + 1, (mid, b))):
            start[child], stop[child] = s0, s1
            stack[top] = child
            top += 1
        left[node], right[node] = count, count + 1
        count += 2
    return order, lo, hi, left, right, start, stop, count


@nb.njit(cache=True, inline="always", error_model="numpy")
def _box_distance(p, lo, hi):
    s = 0.0
    for c in range(p.shape[0]):
        d = max(lo[c] - p[c], 0.0, p[c] - hi[c])
        s += d * d
    return math.sqrt(s)


@nb.njit(cache=True, error_model="numpy")
def nearest_distance(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Distance (N,) [m] of each point (N, dim) to the nearest of the facets (F, dim, dim):
    the minimum over the facets a bounding-volume tree cannot rule out (a box farther than the
    best distance so far, with a 1e-9 relative margin, holds no nearer facet), nearer boxes
    first. The same kernel measures every facet it visits, so the value is that of the
    brute-force minimum bit for bit; ``inf`` for no facet."""
    n = points.shape[0]
    out = np.full(n, np.inf)
    if facets.shape[0] == 0:
        return out
    order, lo, hi, left, right, start, stop, count = _build_tree(facets)
    stack = np.empty(count + 1, np.int64)
    for i in range(n):
        p = points[i]
        best = np.inf
        stack[0], top = 0, 1
        while top:
            top -= 1
            node = stack[top]
            if _box_distance(p, lo[node], hi[node]) > best * (1.0 + 1e-9):
                continue
            if left[node] < 0:
                for k in range(start[node], stop[node]):
                    d = _distance(p, facets[order[k]])
                    if d < best:
                        best = d
                continue
            l, r = left[node], right[node]
            dl = _box_distance(p, lo[l], hi[l])
            dr = _box_distance(p, lo[r], hi[r])
            if dl <= dr:  # the nearer child on top: popped first
                stack[top], stack[top + 1] = r, l
            else:
                stack[top], stack[top + 1] = l, r
            top += 2
        out[i] = best
    return out
