"""Stress of automata with missing neighbours (free surfaces, crack faces, region edges).

The Love--Weber average ``sigma V = sum_j q_j A (t_j (x) n_j)`` (t_j the traction of side j) is
exact for a complete neighbour star, whose fabric ``F = sum_j q_j A n_j (x) n_j`` is ``V I``.
An automaton with missing neighbours keeps the same sum but divides by the full cell volume: the
missing sides count as faces of zero traction in *their own* directions, which a free surface
does not have (a flat hexagonal face misses the bonds at 60 and 120 deg, whose faces carry the
surface-parallel stress in the continuum). Its stress is then diluted: 17-25 % of the hoop
stress at the rim of a hole (docs/theory-mca.md, "Surface automata").

Here the stress of such an automaton is the symmetric tensor S whose tractions S n_j best fit
(least squares, weights q_j A) the tractions of the sides it has:
``min_S sum_j q_j A |S n_j - t_j|^2``, whose normal equations are ``sym(S F) = M`` with
``M = sym(sum_j q_j A t_j (x) n_j)`` (the Love--Weber sum itself). In the eigenframe of F this
is ``S_ab = M_ab / ((f_a + f_b)/2)``. A complete star gives back the Love--Weber stress; any
neighbour subset whose tractions come from one tensor gives that tensor exactly. Directions in
which the automaton has (almost) no side -- a chain, a corner automaton -- are not determined by
its tractions: the eigenvalues of F are floored at ``KAPPA * V``, i.e. such a direction counts
as a traction-free face as in the plain average.

Numba helpers, inlined into the side pass of :mod:`mca_fem.mca.kernels2d`. The 3D counterpart
(``sym(S F) = M`` in the eigenframe of the 3 x 3 fabric) is :mod:`mca_fem.mca.surface3d`.
"""

from __future__ import annotations

import math

from numba import njit

#: floor of the fabric's eigenvalues, fraction of the cell volume V (a complete star: 1)
KAPPA = 0.1


@njit(cache=True, inline="always")
def fabric_stress_2d(fxx: float, fyy: float, fxy: float, mxx: float, myy: float, mxy: float,
                     v: float) -> tuple[float, float, float]:
    """In-plane stress (sxx, syy, sxy) [Pa] solving ``sym(S F) = M`` (module docstring).

    Args:
        fxx, fyy, fxy: fabric ``sum_j q_j A n_j n_j`` of the sides present [m^2 per m in 2D].
        mxx, myy, mxy: Love--Weber sum ``sym(sum_j q_j A t_j n_j)`` [Pa m^2 per m].
        v: cell volume V [m^2 per m]; F's eigenvalues are floored at ``KAPPA * v``.
    """
    h = 0.5 * (fxx - fyy)
    rr = math.sqrt(h * h + fxy * fxy)
    mean = 0.5 * (fxx + fyy)
    if rr > 0.0:
        c2 = h / rr
        s2 = fxy / rr
    else:
        c2 = 1.0
        s2 = 0.0
    c = math.sqrt(max(0.0, 0.5 * (1.0 + c2)))  # eigenvector (c, s) of the larger eigenvalue
    s = math.sqrt(max(0.0, 0.5 * (1.0 - c2)))
    if s2 < 0.0:
        s = -s
    floor = KAPPA * v
    f1 = max(mean + rr, floor)
    f2 = max(mean - rr, floor)
    cc, ss, cs = c * c, s * s, c * s
    m11 = cc * mxx + ss * myy + 2.0 * cs * mxy
    m22 = ss * mxx + cc * myy - 2.0 * cs * mxy
    m12 = cs * (myy - mxx) + (cc - ss) * mxy
    a11 = m11 / f1
    a22 = m22 / f2
    a12 = 2.0 * m12 / (f1 + f2)
    sxx = cc * a11 + ss * a22 - 2.0 * cs * a12
    syy = ss * a11 + cc * a22 + 2.0 * cs * a12
    sxy = cs * (a11 - a22) + (cc - ss) * a12
    return sxx, syy, sxy


@njit(cache=True, inline="always")
def plane_strain_zz(sxx: float, syy: float, zoff: float, lam: float, g: float) -> float:
    """Out-of-plane stress [Pa] of an automaton whose in-plane stress is (sxx, syy): plane
    strain with the plastic offset ``zoff = -2G eps_p,zz`` [Pa] (volume-preserving flow):
    ``tr eps = (sxx + syy + zoff) / (2 (lam + G))``, ``szz = lam tr eps + zoff``. For a complete
    star it equals the kernels' ``lam dim ebar + zoff``; with missing neighbours it replaces the
    mean strain ebar, which counts missing sides as unstrained."""
    return lam * (sxx + syy + zoff) / (2.0 * (lam + g)) + zoff


# the fabric of a star is singular below this (det M / (tr M / 3)^3): a chain, a corner of two
# sides; such an automaton keeps the plain weights (1/N_c each)
WEIGHT_DET_MIN = 1e-6


@njit(cache=True)  # a call: only automata with fewer than N_c linked pairs take it
def star_weights_2d(i, x0, nbr, st, cap, n_c, linked, aw):
    """Per-slot weights of the mean strain of automaton i with fewer than N_c linked pairs:
    ``ebar_i = (1/N_c) sum_k aw[k] e_k`` over its linked slots, written to ``aw`` (N*cap,) in
    units of 1/N_c (a complete star: 1.0 each, not computed here). Returns the scale s of the
    weights (the stress measure's mean strain is ebar_i / s; 1 where the plain weights stay).

    ``aw_k = N_c s a_k``, ``a_k = c . M^-1 v_k``, v_k = (n_x^2, n_y^2, 2 n_x n_y) of the slot's
    reference direction (x0 (N,2) [m]: x0[j] - x0[i]), M = sum_k v_k v_k^T, c = (1/2, 1/2, 0):
    sum a_k e_k is half the trace of the strain tensor fitted (least squares) to the pair
    strains e_k = n.eps.n, so an isochoric affine strain gives ebar = 0 as in the bulk. The
    forces are the gradient of the stored energy, so the side k of the pair carries the share
    aw_k of the automaton's pressure; s makes the automaton's own pressure shares balance as
    the continuum's pressure does on its faces (sum_k (aw_k s - 1) n_k = 0 in least squares:
    s^2 = (sum n_k).(sum a_k n_k) / (N_c |sum a_k n_k|^2); 1/2 for every star of the hex
    lattice with three independent directions), so that a surface automaton in a uniform
    field with a free face is in equilibrium; a star whose pressures balance anyway (sum a n =
    0) takes s^2 = sum a / (N_c sum a^2) (the shares closest to 1). The weights depend on the
    reference directions and the linked set only (constant between breaks: the forces stay
    the gradient of the stored energy). Where M is singular (fewer than three independent
    directions) the plain weights 1.0 are kept; x0 or aw empty: nothing is written (the
    model's plain mean strain). ``linked`` is the code of a linked slot (params.LINKED)."""
    k0 = i * cap
    if x0.shape[0] == 0 or aw.shape[0] == 0:
        return 1.0
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for k in range(k0, k0 + cap):
        aw[k] = 1.0
        if st[k] != linked:
            continue
        j = nbr[k]
        dx = x0[j, 0] - x0[i, 0]
        dy = x0[j, 1] - x0[i, 1]
        r2 = dx * dx + dy * dy
        v0 = dx * dx / r2
        v1 = dy * dy / r2
        v2 = 2.0 * dx * dy / r2
        m00 += v0 * v0
        m01 += v0 * v1
        m02 += v0 * v2
        m11 += v1 * v1
        m12 += v1 * v2
        m22 += v2 * v2
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    tr = (m00 + m11 + m22) / 3.0
    if not det > WEIGHT_DET_MIN * tr * tr * tr:
        return 1.0
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    # y = M^-1 c, c = (1/2, 1/2, 0) (M symmetric: its adjugate is the cofactor matrix)
    y0 = 0.5 * (c00 + c01) / det
    y1 = 0.5 * (c01 + c11) / det
    y2 = 0.5 * (c02 + c12) / det
    s1x = s1y = s2x = s2y = sa = sa2 = 0.0
    for k in range(k0, k0 + cap):
        if st[k] != linked:
            continue
        j = nbr[k]
        dx = x0[j, 0] - x0[i, 0]
        dy = x0[j, 1] - x0[i, 1]
        r2 = dx * dx + dy * dy
        a = (y0 * dx * dx + y1 * dy * dy + y2 * 2.0 * dx * dy) / r2
        aw[k] = a
        rr = math.sqrt(r2)
        s1x += dx / rr
        s1y += dy / rr
        s2x += a * dx / rr
        s2y += a * dy / rr
        sa += a
        sa2 += a * a
    q = s2x * s2x + s2y * s2y
    s2 = (s1x * s2x + s1y * s2y) / (n_c * q) if q > 1e-6 * sa * sa else 0.0
    if not 0.0 < s2 <= 1.0:
        s2 = sa / (n_c * sa2)
    sc = math.sqrt(s2)
    for k in range(k0, k0 + cap):
        if st[k] == linked:
            aw[k] = n_c * sc * aw[k]
    return sc
