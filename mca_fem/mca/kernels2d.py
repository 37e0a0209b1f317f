"""Numba kernels of the 2D (plane strain) MCA law, one pass each.

A force evaluation is three passes over the automata (each parallel over automata, each
automaton summing over its own slots in slot order, so results do not depend on the thread
count):

1. :func:`mean_strain` -- ``ebar_i`` from the current geometry (linked pairs; unlinked pairs
   and empty slots count 0). In a step it is computed inside :func:`update_sides` (the side
   update of automaton i needs only ebar_i), bit for bit the same; the separate pass is for the
   forces after breaks.
2. :func:`update_sides` -- per side: tangential traction (exact finite-rotation increment),
   moment, friction cap on unlinked pairs; the automaton's Love--Weber stress (for an automaton
   with fewer than N_c sides, the tensor fitted to the tractions of the sides it has:
   :mod:`mca_fem.mca.surface`) and the J2 return that scales its sides.
3. :func:`pair_forces` -- forces and torques from both sides of every pair, the clipped tensile
   force of unlinked pairs, and the switching decision (marked, applied by
   :func:`apply_breaks` after the pass so that no slot is read while it is reset).

Shapes: N automata, slot capacity ``cap`` per automaton, slots of automaton i are
``i*cap .. (i+1)*cap - 1``. Positions x (N,2) [m], angle th (N,) [rad], per-slot arrays (N*cap,).
Stress (N,4) in the order xx, yy, xy, zz [Pa]. Forces are per unit thickness [N/m].

Unlinked pairs in contact (compressed, e < 0) carry their own normal law
(:func:`mca_fem.mca.law.contact_stress`: the P-wave modulus M = lam + 2G reached over a small
onset strain) and no share of the automaton's pressure (they are not in ebar). The force is
then continuous, with a continuous stiffness, where a contact opens or closes (e = 0). Counting compressed contacts in ebar, as a
first version did, makes the pressure term jump on and off with the contact and pumps energy
into a compacted rubble (docs/theory-mca.md, tests/mca/test_contact_energy.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mca_fem.mca import params as P
from mca_fem.mca.law import (contact_energy, contact_stress, pair_breaks, plastic_weight,
                              return_factor, strain_calibration, von_mises)
from mca_fem.mca.surface import fabric_stress_2d, plane_strain_zz, star_weights_2d

BREAKING = 3  # transient slot state: decided in pair_forces, applied in apply_breaks
DIM = 2


@njit(cache=True)  # a call: only automata with fewer than N_c linked pairs take it
def _weighted_ebar(i, x, x0, nbr, st, r0, cap, n_c, aw):
    """ebar of automaton i with fewer than N_c linked pairs: its star's weights into aw
    (:func:`mca_fem.mca.surface.star_weights_2d`), then ``(1/N_c) sum_k aw[k] e_k``."""
    star_weights_2d(i, x0, nbr, st, cap, n_c, P.LINKED, aw)
    acc = 0.0
    for k in range(i * cap, (i + 1) * cap):
        if st[k] != P.LINKED:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        acc += aw[k] * ((math.sqrt(dx * dx + dy * dy) - r0[k]) / r0[k])
    return acc / n_c


@njit(cache=True)
def _stress_scale(i, st, cap, n_c, aw):
    """The scale s of automaton i's weights (:func:`mca_fem.mca.surface.star_weights_2d`):
    sum of its linked slots' aw over N_c, 1 where they are the plain 1.0 (a complete star, a
    singular one). The stress measure's mean strain is ebar_i / s: half the fitted trace."""
    acc = 0.0
    plain = True
    for k in range(i * cap, (i + 1) * cap):
        if st[k] == P.LINKED:
            acc += aw[k]
            plain = plain and aw[k] == 1.0
    return 1.0 if plain else acc / n_c


@njit(cache=True, inline="always")
def _ebar_row(i, x, x0, nbr, st, r0, cap, n_c, aw):
    """ebar of automaton i and its slot weights into aw: one row of :func:`mean_strain` (and
    of :func:`apply_breaks`)."""
    fit = aw.shape[0] > 0
    acc = 0.0
    nl = 0
    for k in range(i * cap, (i + 1) * cap):
        s = st[k]
        if fit:
            aw[k] = 1.0
        if s == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        if s == P.LINKED:
            acc += (math.sqrt(dx * dx + dy * dy) - r0[k]) / r0[k]
            nl += 1
    return acc / n_c if nl >= n_c or not fit else _weighted_ebar(i, x, x0, nbr, st, r0, cap,
                                                                 n_c, aw)


@njit(parallel=True, cache=True)
def mean_strain(x, x0, nbr, st, r0, cap, n_c, ebar, aw):
    """Mean pair strain ``ebar (N,)`` of every automaton from the current positions, and the
    per-slot weights ``aw (N*cap,)`` of its pairs in it (1.0 for a star of N_c or more linked
    pairs: ``ebar = (1/N_c) sum e``; fewer: :func:`_weighted_ebar`, isochoric strain gives 0).
    x0 (N,2) [m]: the reference positions (the weights' directions). An empty aw (0,): the
    plain mean everywhere (``MCAModel.surface_strain = "plain"``), no weights read or written.
    """
    for i in prange(x.shape[0]):
        ebar[i] = _ebar_row(i, x, x0, nbr, st, r0, cap, n_c, aw)


@njit(parallel=True, cache=True)
def strain_pass(x, x0, nbr, st, r0, cap, n_c, ebar, aw, rl, th, th_prev, dth):
    """:func:`mean_strain` (ebar (N,), aw (N*cap,), bit for bit) that also keeps each used
    slot's length r [m] and strain e in ``rl`` (N*cap, 2) and each automaton's rotation since
    the last force pass ``dth = th - th_prev`` (N,) [rad] for :func:`sides_forces` (its sqrt
    and division are then done once per side and step; it reads no angle, so that it may
    advance them: its drift). Returns the number of used slots that are not linked (contacts,
    healing pairs: a state set from outside the solver's own switches): where it is not 0,
    :func:`sides_forces` does not apply and the caller takes the general passes."""
    n = x.shape[0]
    ucap = np.uint64(cap)
    other = 0
    fit = aw.shape[0] > 0
    for i in prange(n):
        dth[i] = th[i] - th_prev[i]
        acc = 0.0
        nl = 0
        k0 = np.uint64(i) * ucap
        for k in range(k0, k0 + ucap):
            s = st[k]
            if fit:
                aw[k] = 1.0
            if s == P.FREE:
                continue
            j = np.uint64(nbr[k])
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            r = math.sqrt(dx * dx + dy * dy)
            e = (r - r0[k]) / r0[k]
            rl[k, 0] = r
            rl[k, 1] = e
            if s == P.LINKED:
                acc += e
                nl += 1
            else:
                other += 1
        ebar[i] = (acc / n_c if nl >= n_c or not fit
                   else _weighted_ebar(i, x, x0, nbr, st, r0, cap, n_c, aw))
    return other


@njit(cache=True, inline="always")
def _side_stress_2d(g, lam, ebar):
    return g + 2.0 * lam * ebar


@njit(cache=True, inline="always")
def _strain_measure(e, ebar_pair, dev_plastic, shear, cal2, inv2g):
    """The strain criterion's squared measure of a side, compared with ecrit2 by its callers:
    cal2 (dev^2 + (shear / 2G)^2), dev = e - (DIM/3) ebar_pair + dev_plastic (e the pair
    strain, ebar_pair the mean of the two automata's mean strains, dev_plastic the plastic
    part of the total definition or 0, shear the side's shear traction [Pa] plus its plastic
    part; inv2g = 1/2G [1/Pa])."""
    dev = e - DIM / 3.0 * ebar_pair + dev_plastic
    t2 = (shear * shear) * (inv2g * inv2g)
    return cal2 * (dev * dev + t2)


CHUNK = 64  # automata per parallel task of update_sides (each task owns a small scratch)


@njit(cache=True, inline="always")
def _angle(sn, cs):
    """atan2(sn, cs) of a unit (cs, sn); by the asin series when cs > 0 and |sn| < 0.01
    (truncation < 1e-19 relative), which is the per-step case: no transcendental call."""
    if cs > 0.0 and abs(sn) < 0.01:
        s2 = sn * sn
        return sn * (1.0 + s2 * (1.0 / 6.0 + s2 * (0.075 + s2 * (5.0 / 112.0))))
    return math.atan2(sn, cs)


@njit(parallel=True, cache=True)
def update_sides(
    x, th, th_prev, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom, nprev, cap, area, n_c,
    ebar, zoff, back, eps_p, sig, sig_m, sig_eq, w_plastic, w_friction, x0, aw,
):
    """Advance every side's shear traction and moment, then stress and J2 return per automaton.

    Computes ebar and the slot weights aw first (as :func:`mean_strain`, bit for bit, in the
    same pass: the side update of automaton i needs only its own mean strain). Writes tau, mom, nprev, epl (plastic pair
    strain), gpl (plastic shear strain of the side, in the sign of tau), zoff (plastic offset
    of s_zz), back (back-stress, kinematic hardening), eps_p, sig (N,4), sig_m, sig_eq, and
    adds the energy removed by the return (w_plastic) and by friction slip (w_friction) per
    automaton [J/m].
    """
    n = x.shape[0]
    nchunk = (n + CHUNK - 1) // CHUNK
    for ch in prange(nchunk):
        geo = np.empty((cap, 4))  # per slot: n, r, e of the current geometry
        for i in range(ch * CHUNK, min(n, (ch + 1) * CHUNK)):
            _update_row(i, x, th, th_prev, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom,
                        nprev, cap, area, n_c, ebar, zoff, back, eps_p, sig, sig_m, sig_eq,
                        w_plastic, w_friction, geo, (x0, aw))


@njit(cache=True, inline="always")
def _update_row(i, x, th, th_prev, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom, nprev,
                cap, area, n_c, ebar, zoff, back, eps_p, sig, sig_m, sig_eq, w_plastic,
                w_friction, geo, wts):
    mi = mid[i]
    Gi = mat[mi, P.G]
    lami = mat[mi, P.LAM]
    mu_f = mat[mi, P.FRICTION]
    km = mat[mi, P.C_MOMENT] * Gi * rad[i]
    k0 = i * cap
    # (x0, aw) as one argument: a call of more than 30 arguments compiles as a *args call,
    # which Numba does not inline
    aw = wts[1]
    fit = aw.shape[0] > 0
    acc = 0.0
    nl = 0
    for k in range(k0, k0 + cap):  # geometry and mean strain (as mean_strain)
        s = st[k]
        if fit:
            aw[k] = 1.0
        if s == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        r = math.sqrt(dx * dx + dy * dy)
        e = (r - r0[k]) / r0[k]
        if s == P.LINKED:
            acc += e
            nl += 1
        c = k - k0
        geo[c, 0] = dx / r  # a division, as in the stored n_prev: p x n is round-off sensitive
        geo[c, 1] = dy / r
        geo[c, 2] = r
        geo[c, 3] = e
    full = nl >= n_c or not fit
    eb = acc / n_c if full else _weighted_ebar(i, x, wts[0], nbr, st, r0, cap, n_c, aw)
    ebar[i] = eb
    # the stress measure's mean strain: ebar / s at a surface (half the fitted trace)
    ebs = eb if full else eb / _stress_scale(i, st, cap, n_c, aw)
    p_i = 2.0 * lami * ebs
    p_f = 2.0 * lami * eb
    ri = rad[i]
    dth_i = th[i] - th_prev[i]
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    present = 0  # sides in the stress sum (linked, compressed contacts)
    linked = 0
    for k in range(k0, k0 + cap):
        s = st[k]
        if s == P.FREE:
            continue
        c = k - k0
        nx = geo[c, 0]
        ny = geo[c, 1]
        r = geo[c, 2]
        e = geo[c, 3]
        if s == P.CONTACT and e >= 0.0:  # open crack / separated bodies: state reset
            geo[c, 2] = -1.0  # not in the stress sum (read by the surface fabric below)
            if tau[k] != 0.0 or mom[k] != 0.0:  # energy left in the shear spring is lost
                w_friction[i] += area * r0[k] * tau[k] * tau[k] / (8.0 * Gi)
                if km > 0.0:
                    w_friction[i] += area * mom[k] * mom[k] / (4.0 * km)
            epl[k] = 0.0
            gpl[k] = 0.0
            tau[k] = 0.0
            mom[k] = 0.0
            nprev[k, 0] = nx
            nprev[k, 1] = ny
            continue
        j = nbr[k]
        px = nprev[k, 0]
        py = nprev[k, 1]
        dphi = _angle(px * ny - py * nx, px * nx + py * ny)
        rj = rad[j]
        frac = 0.5 if rj == ri else ri / (ri + rj)  # 0.5 is exact for equal radii
        qi = r * frac
        qj = r - qi
        dth_j = th[j] - th_prev[j]
        # the rotations' part summed first: for equal radii (qi = qj exactly) the two sides of
        # a pair then get the same dl bit for bit, so their tractions stay equal (sides_forces)
        dl = r * dphi - (qi * dth_i + qj * dth_j)
        mj = mid[j]
        # traction per unit slip [Pa/m] on the reference arms, so that the stored energy
        # area r0 tau^2 / (8G) changes by exactly the work of the mean traction on the slip
        # (one material: 2G / r0)
        if mj == mi:
            kt = 2.0 * Gi / r0[k]
        else:
            Gj = mat[mj, P.G]
            q0i = r0[k] * frac
            kt = 2.0 * Gi * Gj / ((r0[k] - q0i) * Gi + q0i * Gj)
        t_new = tau[k] + kt * dl
        m_new = mom[k] + km * (dth_j - dth_i)
        if s == P.CONTACT:
            g = contact_stress(lami + 2.0 * Gi, e, mat[mi, P.CONTACT_ONSET])  # no pressure share
            # one Coulomb cap for both sides: the pair's pressure and friction coefficient
            # (the two sides of a two-material contact must keep equal tractions: the
            # stored energy A r0 tau^2 (1/8G_i + 1/8G_j) is booked as a series spring)
            if mj == mi:
                press = -g
                mu_p = mu_f
            else:
                press = -0.5 * (g + contact_stress(mat[mj, P.LAM] + 2.0 * mat[mj, P.G], e,
                                                   mat[mj, P.CONTACT_ONSET]))
                mu_p = 0.5 * (mu_f + mat[mj, P.FRICTION])
            tcap = mu_p * press if press > 0.0 else 0.0
            # friction cap; dissipation = work of the mid-step traction on the slip minus
            # the change of stored energy: A r0 (t_old + t_cap)(t_trial - t_cap) / (8G)
            if abs(t_new) > tcap:
                t_cap = tcap if t_new > 0.0 else -tcap
                w_friction[i] += area * r0[k] * (tau[k] + t_cap) * (t_new - t_cap) / (8.0 * Gi)
                t_new = t_cap
            mcap = tcap * ri
            if abs(m_new) > mcap:
                m_cap = mcap if m_new > 0.0 else -mcap
                if km > 0.0:
                    w_friction[i] += area * (mom[k] + m_cap) * (m_new - m_cap) / (4.0 * km)
                m_new = m_cap
        else:
            g = 2.0 * Gi * (e - epl[k])
            linked += 1
        tau[k] = t_new
        mom[k] = m_new
        nprev[k, 0] = nx
        nprev[k, 1] = ny
        # the pressure share of the side as in the forces (aw: 1.0 in a complete star)
        sigma = g if s == P.CONTACT else g + (p_f * aw[k] if fit else p_f)
        wq = qi * area
        present += 1
        # wq (sigma n n + sym(t_new t n)), t = (-ny, nx)
        a = wq * (sigma * nx - t_new * ny)
        b = wq * (sigma * ny + t_new * nx)
        sxx += a * nx
        syy += b * ny
        sxy += 0.5 * (a * ny + b * nx)
    v = vol[i]
    fitted = present < n_c
    if fitted:  # missing neighbours: fit to the sides present (mca_fem.mca.surface)
        _surface_stress(i, rad, nbr, st, cap, area, geo, sxx, syy, sxy, v, zoff[i], lami, Gi,
                        sig)
    else:
        sig[i, 0] = sxx / v
        sig[i, 1] = syy / v
        sig[i, 2] = sxy / v
        sig[i, 3] = p_i + zoff[i]
    if mat[mi, P.YIELD] > 0.0:
        _return_map(i, x, rad, mid, mat, nbr, st, r0, epl, gpl, tau, mom, cap, area, ebs, zoff,
                    back, eps_p, sig, w_plastic, linked < n_c, fitted, geo, v, lami)
    sm = (sig[i, 0] + sig[i, 1] + sig[i, 3]) / 3.0
    sig_m[i] = sm
    sig_eq[i] = von_mises(sig[i, 0], sig[i, 1], sig[i, 3], 0.0, 0.0, sig[i, 2])


@njit(cache=True)  # a call: only surface automata take it, the bulk row stays as it was
def _surface_stress(i, rad, nbr, st, cap, area, geo, mxx, myy, mxy, v, zoff_i, lami, Gi, sig):
    """sig[i] of an automaton with missing neighbours: the fabric of its sides in the stress
    sum (geo: n, r per slot; r < 0 for an open contact) and the fit of
    :func:`mca_fem.mca.surface.fabric_stress_2d` to the Love--Weber sum (mxx, myy, mxy)
    [Pa m^2/m]; szz by :func:`mca_fem.mca.surface.plane_strain_zz`."""
    ri = rad[i]
    k0 = i * cap
    fxx = 0.0
    fyy = 0.0
    fxy = 0.0
    for k in range(k0, k0 + cap):
        c = k - k0
        if st[k] == P.FREE or geo[c, 2] < 0.0:
            continue
        rj = rad[nbr[k]]
        wq = geo[c, 2] * (0.5 if rj == ri else ri / (ri + rj)) * area
        fxx += wq * geo[c, 0] * geo[c, 0]
        fyy += wq * geo[c, 1] * geo[c, 1]
        fxy += wq * geo[c, 0] * geo[c, 1]
    sxx, syy, sxy = fabric_stress_2d(fxx, fyy, fxy, mxx, myy, mxy, v)
    sig[i, 0] = sxx
    sig[i, 1] = syy
    sig[i, 2] = sxy
    sig[i, 3] = plane_strain_zz(sxx, syy, zoff_i, lami, Gi)


# inlined: as a call per yielding automaton (~20 array arguments) it cost the 2D side pass
# 125 ns per automaton once gpl was added (yielding step at 0.67-0.78x of commit 485ff84)
@njit(cache=True, inline="always")
def _return_map(i, x, rad, mid, mat, nbr, st, r0, epl, gpl, tau, mom, cap, area, ebs, zoff,
                back, eps_p, sig, w_plastic, partial, fitted, geo, v, lami):
    """J2 radial return of automaton i on its sides (see theory: the deviatoric pair state is
    moved towards the back-stress by the fraction c of the return; what leaves the normal
    stress and the shear traction is booked as plastic strain, epl and gpl).

    ``partial``: fewer than N_c linked sides (missing neighbours or contacts in the sum). The
    stress the next pass computes from the sides is then not sm + (1 - c) xi: c is solved on
    that stress (:func:`_partial_return`), and the stress written is the one the pass will
    compute (``fitted``: by the surface fit, else the plain sum over ``v``). ``ebs``: the
    stress measure's mean strain of i (ebar_i in a complete star)."""
    mi = mid[i]
    Gi = mat[mi, P.G]
    H = mat[mi, P.HARD]
    kin = mat[mi, P.KINEMATIC] > 0.0
    km = mat[mi, P.C_MOMENT] * Gi * rad[i]
    sm = (sig[i, 0] + sig[i, 1] + sig[i, 3]) / 3.0
    bxx, byy, bxy, bzz = back[i, 0], back[i, 1], back[i, 2], back[i, 3]
    xxx = sig[i, 0] - sm - bxx
    xyy = sig[i, 1] - sm - byy
    xzz = sig[i, 3] - sm - bzz
    xxy = sig[i, 2] - bxy
    seq_rel = von_mises(xxx, xyy, xzz, 0.0, 0.0, xxy)
    c, d_eps = return_factor(seq_rel, eps_p[i], mat[mi, P.YIELD], H, Gi, kin)
    if c == 0.0:
        return
    if partial:
        y_now = mat[mi, P.YIELD] if kin else mat[mi, P.YIELD] + H * eps_p[i]
        c, d_eps, dxx, dyy, dxy, dzz = _partial_return(
            i, rad, nbr, st, cap, area, geo, epl, tau, ebs, zoff, back, v, lami, Gi, H, fitted,
            xxx, xyy, xzz, xxy, y_now)
        if c == 0.0:
            return
    two_thirds_2g = 2.0 * Gi * (2.0 / 3.0)
    w_removed = 0.0
    for k in range(i * cap, (i + 1) * cap):
        s = st[k]
        if s == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        r = math.sqrt(dx * dx + dy * dy)
        nx = dx / r
        ny = dy / r
        e = (r - r0[k]) / r0[k]
        if s == P.CONTACT:  # contacts are elastic (their own law)
            continue
        g = 2.0 * Gi * (e - epl[k])
        s_dev = g - two_thirds_2g * ebs
        b_nn = bxx * nx * nx + byy * ny * ny + 2.0 * bxy * nx * ny
        b_tn = -bxx * ny * nx + byy * nx * ny + bxy * (nx * nx - ny * ny)
        dg = c * (s_dev - b_nn)
        dt = c * (tau[k] - b_tn)
        g_new = g - dg
        t_new = tau[k] - dt
        m_new = (1.0 - c) * mom[k]
        w = area * r0[k] / (8.0 * Gi)
        w_removed += w * (g * g - g_new * g_new + tau[k] * tau[k] - t_new * t_new)
        if km > 0.0:
            w_removed += area * (mom[k] * mom[k] - m_new * m_new) / (4.0 * km)
        epl[k] += dg / (2.0 * Gi)
        gpl[k] += dt / (2.0 * Gi)
        tau[k] = t_new
        mom[k] = m_new
    # out-of-plane deviator s_zz = zoff - (4/3) G ebar, moved the same way
    szz_dev = zoff[i] - two_thirds_2g * ebs
    zoff[i] -= c * (szz_dev - bzz)
    w_plastic[i] += w_removed
    eps_p[i] += d_eps
    if partial:  # the stress the next pass computes from the sides
        sig[i, 0] -= c * dxx
        sig[i, 1] -= c * dyy
        sig[i, 2] -= c * dxy
        sig[i, 3] -= c * dzz
    else:  # deviatoric stress after the return: sm + b + (1 - c) xi
        sig[i, 0] = sm + bxx + (1.0 - c) * xxx
        sig[i, 1] = sm + byy + (1.0 - c) * xyy
        sig[i, 2] = bxy + (1.0 - c) * xxy
        sig[i, 3] = sm + bzz + (1.0 - c) * xzz
    if kin:
        hk = H * d_eps / seq_rel
        back[i, 0] = bxx + hk * xxx
        back[i, 1] = byy + hk * xyy
        back[i, 2] = bxy + hk * xxy
        back[i, 3] = bzz + hk * xzz


@njit(cache=True)  # a call: only automata with fewer than N_c linked sides take it
def _partial_return(i, rad, nbr, st, cap, area, geo, epl, tau, ebs, zoff, back, v, lami, Gi, H,
                    fitted, xxx, xyy, xzz, xxy, y_now):
    """Return factor c of automaton i solved on the stress the force pass computes from its
    sides. The return moves the relative side deviators (g - (4/3) G ebar - n.b.n, tau - t.b.n,
    z - (4/3) G ebar - b_zz) by -c times themselves; the stress of the sides is linear in them,
    so it moves by -c D, D (xx, yy, xy, zz) [Pa] the stress of the relative deviators alone (by
    the surface fit when ``fitted``, else their sum over v; contacts are elastic and not in D).
    c solves ``sigma_eq(xi - c dev D) = y_now + H d_eps`` with ``d_eps = c sigma_eq(dev D) /
    3G`` (the bulk return when dev D = xi); when no c in (0, 1] reaches it (the part of the
    stress the return cannot move exceeds the yield stress) c minimises sigma_eq(xi - c dev D),
    so that a body at rest does not return again. Returns (c, d_eps, D).
    """
    k0 = i * cap
    ri = rad[i]
    e43 = 2.0 * Gi * (2.0 / 3.0) * ebs
    bxx, byy, bxy, bzz = back[i, 0], back[i, 1], back[i, 2], back[i, 3]
    fxx = 0.0
    fyy = 0.0
    fxy = 0.0
    mxx = 0.0
    myy = 0.0
    mxy = 0.0
    for k in range(k0, k0 + cap):
        c = k - k0
        s = st[k]
        if s == P.FREE or geo[c, 2] < 0.0:
            continue
        nx = geo[c, 0]
        ny = geo[c, 1]
        rj = rad[nbr[k]]
        wq = geo[c, 2] * (0.5 if rj == ri else ri / (ri + rj)) * area
        fxx += wq * nx * nx
        fyy += wq * ny * ny
        fxy += wq * nx * ny
        if s != P.LINKED:
            continue
        rn = (2.0 * Gi * (geo[c, 3] - epl[k]) - e43
              - (bxx * nx * nx + byy * ny * ny + 2.0 * bxy * nx * ny))
        rt = tau[k] - (-bxx * ny * nx + byy * nx * ny + bxy * (nx * nx - ny * ny))
        a = wq * (rn * nx - rt * ny)
        b = wq * (rn * ny + rt * nx)
        mxx += a * nx
        myy += b * ny
        mxy += 0.5 * (a * ny + b * nx)
    rz = zoff[i] - e43 - bzz
    if fitted:
        dxx, dyy, dxy = fabric_stress_2d(fxx, fyy, fxy, mxx, myy, mxy, v)
        dzz = plane_strain_zz(dxx, dyy, rz, lami, Gi)
    else:
        dxx, dyy, dxy, dzz = mxx / v, myy / v, mxy / v, rz
    dm = (dxx + dyy + dzz) / 3.0
    pxx, pyy, pzz = dxx - dm, dyy - dm, dzz - dm
    a0 = 1.5 * (xxx * xxx + xyy * xyy + xzz * xzz + 2.0 * xxy * xxy)
    a1 = 1.5 * (xxx * pxx + xyy * pyy + xzz * pzz + 2.0 * xxy * dxy)
    a2 = 1.5 * (pxx * pxx + pyy * pyy + pzz * pzz + 2.0 * dxy * dxy)
    if a2 <= 0.0 or a1 <= 0.0:
        return 0.0, 0.0, dxx, dyy, dxy, dzz
    seq_d = math.sqrt(a2)
    h = H * seq_d / (3.0 * Gi)
    qa = a2 - h * h
    qb = a1 + y_now * h
    qc = a0 - y_now * y_now
    disc = qb * qb - qa * qc
    c = 2.0  # no root in (0, 1]
    if disc >= 0.0 and qb > 0.0:
        c = qc / (qb + math.sqrt(disc))  # the smaller root, in its stable form
    if not (0.0 < c <= 1.0):
        c = min(a1 / a2, 1.0)
    return c, c * seq_d / (3.0 * Gi), dxx, dyy, dxy, dzz


@njit(parallel=True, cache=True)
def pair_forces(
    x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area, ebar, sig_m,
    sig_eq, f, trq, fclip, check, heal, dt, aw,
):
    """Forces f (N,2) [N/m] and torques trq (N,) [N m/m] from the current pair state.

    The normal force of pair (i,j) on i is ``area * (sw_i + sw_j)/2 * n_ij`` with the weighted
    side stress ``sw_i = w_p (g_i + 2G (dim/3) ebar_i - 2G (dim/3) ebar_i) ... `` written as
    ``w_p g_i + aw_i(j) w_i lam dim ebar_i`` (the gradient of the weighted energy, coupling.md;
    aw (N*cap,) the slot weights of :func:`mean_strain`, 1.0 in a complete star);
    tangential ``w_p area (tau_i + tau_j)/2 t_ij``, moment ``w_p area (mom_i - mom_j)/2``.
    Unlinked pairs carry no tension: the clipped force is returned in fclip (N,2) for the
    energy balance. Linked pairs meeting the fracture criterion are marked BREAKING.
    Returns the number of pairs (sides) marked.

    Strain criterion (docs/theory-mca.md): ``cal^2 ((d + kp epl_bar)^2 + (tbar + 2G/cal
    gpl_bar)^2 / (2G)^2) > eps_crit^2`` with ``d = e - (2/3) ebar_pair``, the side means epl_bar,
    gpl_bar of the plastic strains and kp = 1/cal - 1 (total measure, CRIT_STRAIN); the elastic
    measure (CRIT_STRAIN_ELASTIC) drops the plastic terms. Both are the same while epl = gpl = 0.
    """
    n = x.shape[0]
    marked = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        marked[i] = _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom,
                                wp, cap, area, ebar, sig_m, sig_eq, f, trq, fclip, check, heal,
                                dt, aw)
    return marked.sum()


@njit(parallel=True, cache=True)
def forces_step(
    x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area, ebar, sig_m,
    sig_eq, f, trq, fclip, check, heal, dt, aw, v, om, th, th_prev, inv_m, inv_j, h, drift,
    x_new, vc, omc,
):
    """:func:`pair_forces`, then per automaton the step's closing half kick ``v += h f/m``,
    ``om += h trq/J`` (as :func:`mca_fem.mca.motion.kick`, bit for bit), in one parallel region.

    With ``drift`` also the next step's opening kick and drift (as
    :func:`mca_fem.mca.motion.kick_drift_2d`): the closing velocities are kept in vc (N,2),
    omc (N,), the new positions written to x_new (N,2) (x is read by the other automata's
    force rows), th_prev <- th and th advanced. Returns the number of sides marked; when it
    is not 0 the caller undoes the opening (v <- vc, om <- omc, th <- th_prev)."""
    n = x.shape[0]
    marked = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        marked[i] = _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom,
                                wp, cap, area, ebar, sig_m, sig_eq, f, trq, fclip, check, heal,
                                dt, aw)
        v[i, 0] += h * f[i, 0] * inv_m[i]
        v[i, 1] += h * f[i, 1] * inv_m[i]
        om[i] += h * trq[i] * inv_j[i]
        if drift:
            vc[i, 0] = v[i, 0]
            vc[i, 1] = v[i, 1]
            omc[i] = om[i]
            v[i, 0] += h * f[i, 0] * inv_m[i]
            v[i, 1] += h * f[i, 1] * inv_m[i]
            om[i] += h * trq[i] * inv_j[i]
            x_new[i, 0] = x[i, 0] + dt * v[i, 0]
            x_new[i, 1] = x[i, 1] + dt * v[i, 1]
            th_prev[i] = th[i]
            th[i] += dt * om[i]
    return marked.sum()


def one_pass_applies(model) -> bool:
    """True when a force evaluation of ``model`` may take the one-pass form (:func:`mean_strain`
    then :func:`sides_forces`) as long as no pair is in contact: 2D, every material elastic
    (no J2 return, so both sides of a pair keep equal tractions and opposite moments), a
    criterion that needs no stress of the neighbour (none or strain), one material and one
    radius in the region (the two sides of a pair then run the same arithmetic)."""
    mat = model.mat
    crit = mat[:, P.CRIT]
    crit_ok = (crit == P.CRIT_NONE) | (crit == P.CRIT_STRAIN) | (crit == P.CRIT_STRAIN_ELASTIC)
    return bool(model.dim == DIM and model.n > 0 and np.all(mat[:, P.YIELD] <= 0.0)
                and np.all(crit_ok) and np.all(model.mid == model.mid[0])
                and model.rad.min() == model.rad.max())


@njit(cache=True)
def _fill_geometry(i, x, nbr, st, cap, geo):
    """geo (cap, 4): n, r, e = 0 of the sides of automaton i as the side pass computes them
    (the surface fit reads n and r; no open contact here)."""
    k0 = i * cap
    for k in range(k0, k0 + cap):
        if st[k] == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        r = math.sqrt(dx * dx + dy * dy)
        geo[k - k0, 0] = dx / r
        geo[k - k0, 1] = dy / r
        geo[k - k0, 2] = r
        geo[k - k0, 3] = 0.0


@njit(cache=True)  # a call: only rows with a side beyond the criterion take it
def _mark_row(i, nbr, st, rl, tau, ebar, ucap, cal2, ecrit2, inv2g):
    """Mark BREAKING the linked sides of automaton i in tension beyond the strain criterion,
    from its new tractions (tau) and the strains of :func:`strain_pass` (rl): the measure of
    :func:`sides_forces`' loop, the same bits. Returns the number of sides marked."""
    k0 = np.uint64(i) * ucap
    marks = 0
    eb = ebar[i]
    for k in range(k0, k0 + ucap):
        if st[k] != P.LINKED:
            continue
        e = rl[k, 1]
        q = _strain_measure(e, 0.5 * (eb + ebar[np.uint64(nbr[k])]), 0.0, tau[k], cal2, inv2g)
        if (e > 0.0) & (q > ecrit2):
            st[k] = BREAKING
            marks += 1
    return marks


@njit(parallel=True, cache=True)
def sides_forces(x, dth, rad, vol, mid, mat, wi, nbr, mir, st, r0, epl, tau, mom, nprev, wp,
                 cap, area, n_c, ebar, rl, zoff, sig, sig_m, sig_eq, f, trq, fclip, check, aw,
                 vel, om, th, th_prev, inv_m, inv_j, h, dt, kick, drift, x_new, vc, omc):
    """:func:`update_sides` and :func:`pair_forces` in one pass over the pairs, for a region
    where :func:`one_pass_applies` holds and no slot is in contact; ebar (N,), aw (N*cap,),
    rl (N*cap, 2) and dth (N,) must hold the current :func:`strain_pass`.

    With ``kick`` the row then does the step's closing half kick ``vel += h f/m``, ``om += h
    trq/J`` (vel (N,2) [m/s], om (N,) [rad/s], inv_m, inv_j (N,), h = dt/2 [s]), and with
    ``drift`` also the next step's opening kick and drift, as :func:`forces_step` (bit for bit
    :mod:`mca_fem.mca.motion`'s kick and kick_drift_2d): the closing velocities into vc (N,2),
    omc (N,), the new positions into x_new (N,2) (x is read by the other rows), th_prev <- th
    and th advanced (no row reads th: the rotations come from dth). The step on more than one
    thread is then two parallel regions, strain_pass and this. Without ``kick`` vel, om, th,
    th_prev, x_new, vc, omc are not touched (any arrays of those shapes).

    Each automaton advances its own sides (tau, mom, nprev) and sums its stress (sig (N,4),
    sig_m, sig_eq) and its forces f (N,2) [N/m], torque trq (N,) [N m/m] from them: the
    mirror side of a linked pair is not read, since in such a region it holds the same
    traction and the opposite moment bit for bit (equal radii: the same dl on both sides,
    :func:`update_sides`). So the results are those of update_sides then pair_forces, bit for
    bit (``tests/mca/test_one_pass.py``). fclip is zeroed; linked sides meeting the fracture
    criterion are marked BREAKING when ``check``. Returns the number of sides marked.

    The row is the arithmetic of :func:`_update_row` (a linked side, one material, equal
    radii) and of :func:`_forces_row`, term by term (written out here: as an inlined call
    Numba's parfor pass refused it)."""
    n = x.shape[0]
    if n == 0:
        return 0
    # one material and one radius (one_pass_applies): its constants once
    mi = mid[0]
    Gi = mat[mi, P.G]
    lami = mat[mi, P.LAM]
    km = mat[mi, P.C_MOMENT] * Gi * rad[0]
    crit = int(mat[mi, P.CRIT])
    strain_crit = check and (crit == P.CRIT_STRAIN or crit == P.CRIT_STRAIN_ELASTIC)
    cal = strain_calibration(DIM, mat[mi, P.NU])
    cal2 = cal * cal
    ecrit = mat[mi, P.CRIT_A]
    ecrit2 = ecrit * ecrit
    inv2g = 1.0 / (2.0 * Gi)
    g2 = 2.0 * Gi
    lam2 = 2.0 * lami
    held = fclip.shape[0] > 0  # (held in 2D; no clipped force without contacts)
    fit = aw.shape[0] > 0  # the surface weights (else 1: the plain mean strain)
    ucap = np.uint64(cap)
    marked = 0  # a reduction: np.zeros(n) and its sum were two more parallel regions
    for i in prange(n):
        # unsigned slot and neighbour indices: no negative-index wraparound per access
        k0 = np.uint64(i) * ucap
        eb = ebar[i]
        p_s = lam2 * eb  # the side stress's pressure (update_sides), times the slot's weight
        p_f = wi[i] * 2.0 * lami * eb  # the weighted one of the forces (pair_forces)
        dth_i = dth[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        fx = 0.0
        fy = 0.0
        ti = 0.0
        present = 0
        marks = 0
        worst = 0.0
        for k in range(k0, k0 + ucap):
            if st[k] == P.FREE:
                continue
            j = np.uint64(nbr[k])
            dx = x[j, 0] - xi0
            dy = x[j, 1] - xi1
            r = rl[k, 0]
            e = rl[k, 1]
            r0k = r0[k]
            nx = dx / r
            ny = dy / r
            # the side update (update_sides, a linked side)
            px = nprev[k, 0]
            py = nprev[k, 1]
            dphi = _angle(px * ny - py * nx, px * nx + py * ny)
            qi = r * 0.5
            dth_j = dth[j]
            dl = r * dphi - (qi * dth_i + qi * dth_j)
            t_new = tau[k] + g2 / r0k * dl
            m_new = mom[k] + km * (dth_j - dth_i)
            tau[k] = t_new
            mom[k] = m_new
            nprev[k, 0] = nx
            nprev[k, 1] = ny
            gi = g2 * (e - epl[k])
            sigma = gi + (p_s * aw[k] if fit else p_s)
            wq = qi * area
            present += 1
            a = wq * (sigma * nx - t_new * ny)
            b = wq * (sigma * ny + t_new * nx)
            sxx += a * nx
            syy += b * ny
            sxy += 0.5 * (a * ny + b * nx)
            # the pair's forces (pair_forces; mirror side: tau[m] = t_new, mom[m] = -m_new)
            mk = np.uint64(mir[k])
            gj = g2 * (e - epl[mk])
            wpk = wp[k]
            pj = wi[j] * 2.0 * lami * ebar[j]
            swi = wpk * gi + (p_f * aw[k] if fit else p_f)
            swj = wpk * gj + (pj * aw[mk] if fit else pj)
            fn = area * 0.5 * (swi + swj)
            # pair_forces' 0.5 (tau + tau_m) is t_new and its w_p area 0.5 (mom - mom_m) is
            # (w_p area) m_new, exactly (halving a doubled number is exact)
            ft = wpk * area * t_new
            fx += fn * nx - ft * ny
            fy += fn * ny + ft * nx
            ti += qi * ft + wpk * area * m_new
            # the criterion's measure on every side in tension, the largest kept; tested
            # once per row (a conditional store per side cost ~10 %)
            qc = _strain_measure(e, 0.5 * (eb + ebar[j]), 0.0, t_new, cal2, inv2g)
            worst = max(worst, qc if e > 0.0 else 0.0)
        if strain_crit and worst > ecrit2:  # rare: the row's sides marked by _mark_row
            marks = _mark_row(i, nbr, st, rl, tau, ebar, ucap, cal2, ecrit2, inv2g)
        v = vol[i]
        if present < n_c:  # missing neighbours: fit to the sides present (mca.surface)
            geo = np.empty((cap, 4))
            _fill_geometry(i, x, nbr, st, cap, geo)
            _surface_stress(i, rad, nbr, st, cap, area, geo, sxx, syy, sxy, v, zoff[i], lami,
                            Gi, sig)
        else:
            sig[i, 0] = sxx / v
            sig[i, 1] = syy / v
            sig[i, 2] = sxy / v
            sig[i, 3] = p_s + zoff[i]
        sig_m[i] = (sig[i, 0] + sig[i, 1] + sig[i, 3]) / 3.0
        sig_eq[i] = von_mises(sig[i, 0], sig[i, 1], sig[i, 3], 0.0, 0.0, sig[i, 2])
        f[i, 0] = fx
        f[i, 1] = fy
        trq[i] = ti
        if held:
            fclip[i, 0] = 0.0
            fclip[i, 1] = 0.0
        marked += marks
        if kick:  # forces_step's tail, the same arithmetic
            vel[i, 0] += h * fx * inv_m[i]
            vel[i, 1] += h * fy * inv_m[i]
            om[i] += h * ti * inv_j[i]
            if drift:
                vc[i, 0] = vel[i, 0]
                vc[i, 1] = vel[i, 1]
                omc[i] = om[i]
                vel[i, 0] += h * fx * inv_m[i]
                vel[i, 1] += h * fy * inv_m[i]
                om[i] += h * ti * inv_j[i]
                x_new[i, 0] = xi0 + dt * vel[i, 0]
                x_new[i, 1] = xi1 + dt * vel[i, 1]
                th_prev[i] = th[i]
                th[i] += dt * om[i]
    return marked


@njit(cache=True, inline="always")  # inlined: a call per automaton costs ~10 % (kernels3d)
def _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area,
                ebar, sig_m, sig_eq, f, trq, fclip, check, heal, dt, aw):
    """Forces, torque, clipped force and switching marks of automaton i; returns its marks."""
    if True:
        mi = mid[i]
        Gi = mat[mi, P.G]
        lami = mat[mi, P.LAM]
        crit = int(mat[mi, P.CRIT])
        strain_crit = crit == P.CRIT_STRAIN or crit == P.CRIT_STRAIN_ELASTIC
        # the strain criterion with its constants taken out of the loop (docstring)
        cal = strain_calibration(DIM, mat[mi, P.NU])
        cal2 = cal * cal
        total = crit == P.CRIT_STRAIN
        yields = mat[mi, P.YIELD] > 0.0
        kp = plastic_weight(cal)
        g_over_cal = 2.0 * Gi / cal
        ecrit = mat[mi, P.CRIT_A]
        ecrit2 = ecrit * ecrit
        inv2g = 1.0 / (2.0 * Gi)
        p_i = wi[i] * 2.0 * lami * ebar[i]
        fit = aw.shape[0] > 0  # the surface weights (else 1: the plain mean strain)
        ri = rad[i]
        marks = 0
        fx = 0.0
        fy = 0.0
        ti = 0.0
        cx = 0.0
        cy = 0.0
        for k in range(i * cap, (i + 1) * cap):
            s = st[k]
            if s == P.FREE:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            r = math.sqrt(dx * dx + dy * dy)
            e = (r - r0[k]) / r0[k]
            if s == P.CONTACT and e >= 0.0:
                continue
            m = mir[k]
            nx = dx / r  # as in the side pass (sides_forces computes both with one n)
            ny = dy / r
            mj = mid[j]
            Gj = Gi if mj == mi else mat[mj, P.G]
            lamj = lami if mj == mi else mat[mj, P.LAM]
            if s == P.CONTACT:  # e < 0 here: the contact law, no pressure share
                gi = contact_stress(lami + 2.0 * Gi, e, mat[mi, P.CONTACT_ONSET])
                gj = contact_stress(lamj + 2.0 * Gj, e, mat[mj, P.CONTACT_ONSET])
                swi = wp[k] * gi
                swj = wp[k] * gj
            else:
                gi = 2.0 * Gi * (e - epl[k])
                gj = 2.0 * Gj * (e - epl[m])
                # the pressure shares aw (1.0 in a complete star: the same bits)
                pj = wi[j] * 2.0 * lamj * ebar[j]
                swi = wp[k] * gi + (p_i * aw[k] if fit else p_i)
                swj = wp[k] * gj + (pj * aw[m] if fit else pj)
            fn = area * 0.5 * (swi + swj)
            if check and s == P.CONTACT and mat[mi, P.HEAL_P] > 0.0:
                # healing: both sides see the same pair pressure, so they relink together
                if -fn / area >= mat[mi, P.HEAL_P]:
                    heal[k] += dt
                    if heal[k] >= mat[mi, P.HEAL_T]:
                        st[k] = P.HEALING
                        marks += 1
                else:
                    heal[k] = 0.0
            if s == P.CONTACT and fn > 0.0:
                cx += fn * nx
                cy += fn * ny
                fn = 0.0
            tbar = 0.5 * (tau[k] + tau[m])
            ft = wp[k] * area * tbar
            rj = rad[j]
            qi = r * (0.5 if rj == ri else ri / (ri + rj))
            fx += fn * nx - ft * ny
            fy += fn * ny + ft * nx
            ti += qi * ft + wp[k] * area * 0.5 * (mom[k] - mom[m])
            if check and s == P.LINKED and strain_crit:
                if e > 0.0:
                    dpl = 0.0
                    sh = tbar
                    if total and (yields or mat[mj, P.YIELD] > 0.0):  # plastic parts (exact
                        # zeros while elastic; none in a pair of two elastic materials)
                        dpl = kp * (0.5 * (epl[k] + epl[m]))
                        sh += g_over_cal * (0.5 * (gpl[k] + gpl[m]))
                    if _strain_measure(e, 0.5 * (ebar[i] + ebar[j]), dpl, sh, cal2,
                                       inv2g) > ecrit2:
                        st[k] = BREAKING
                        marks += 1
            elif check and s == P.LINKED and crit != P.CRIT_NONE:
                sig_n = 0.5 * (gi + 2.0 * lami * ebar[i] + gj + 2.0 * lamj * ebar[j])
                if pair_breaks(crit, mat[mi, P.CRIT_A], mat[mi, P.CRIT_B], DIM, mat[mi, P.NU],
                               Gi, e, 0.5 * (ebar[i] + ebar[j]), abs(tbar), sig_n,
                               0.5 * (sig_eq[i] + sig_eq[j]), 0.5 * (sig_m[i] + sig_m[j])):
                    st[k] = BREAKING
                    marks += 1
        f[i, 0] = fx
        f[i, 1] = fy
        trq[i] = ti
        fclip[i, 0] = cx
        fclip[i, 1] = cy
    return marks


@njit(parallel=True, cache=True)
def apply_breaks(x, rad, vol, mid, mat, wi, nbr, st, r0, epl, gpl, tau, mom, wp, cap, area, n_c,
                 ebar, w_broken, heal, x0, aw):
    """Unlink the sides marked BREAKING: reset them to the contact geometry (r0 = r_i + r_j,
    no plastic strain, traction or moment) and book the elastic energy released per automaton
    (stored energy just before minus just after, same geometry) in w_broken [J/m]. The mean
    strain after is that of the new linked set with its weights (:func:`mean_strain`, the same
    arithmetic), written to ebar and aw."""
    n = x.shape[0]
    for i in prange(n):
        mi = mid[i]
        Gi = mat[mi, P.G]
        lami = mat[mi, P.LAM]
        km = mat[mi, P.C_MOMENT] * Gi * rad[i]
        changed = False
        released = 0.0
        mod_c = lami + 2.0 * Gi  # contact modulus M
        onset = mat[mi, P.CONTACT_ONSET]
        for k in range(i * cap, (i + 1) * cap):
            if st[k] == P.HEALING:  # relinked in its contact geometry: contact law -> linked
                j = nbr[k]
                dx = x[j, 0] - x[i, 0]
                dy = x[j, 1] - x[i, 1]
                e_c = (math.sqrt(dx * dx + dy * dy) - r0[k]) / r0[k]
                if e_c < 0.0:
                    before = area * r0[k] * contact_energy(mod_c, e_c, onset)
                    after = area * r0[k] * Gi * e_c * e_c / 2.0  # (2G e)^2 / (8G)
                    released += wp[k] * (before - after)
                changed = True
                st[k] = P.LINKED
                heal[k] = 0.0
                gpl[k] = 0.0  # a contact slot may hold a stale one (contact slots never read it)
                continue
            if st[k] != BREAKING:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            r = math.sqrt(dx * dx + dy * dy)
            e_old = (r - r0[k]) / r0[k]
            g_old = 2.0 * Gi * (e_old - epl[k])
            before = area * r0[k] * (g_old * g_old + tau[k] * tau[k]) / (8.0 * Gi)
            if km > 0.0:
                before += area * mom[k] * mom[k] / (4.0 * km)
            r0[k] = rad[i] + rad[j]
            e_new = (r - r0[k]) / r0[k]
            after = 0.0
            if e_new < 0.0:  # a compressed contact from now on
                after = area * r0[k] * contact_energy(mod_c, e_new, onset)
            changed = True  # the pair leaves the mean strain
            released += wp[k] * (before - after)
            st[k] = P.CONTACT
            epl[k] = 0.0
            gpl[k] = 0.0
            tau[k] = 0.0
            mom[k] = 0.0
        if changed:
            e_after = _ebar_row(i, x, x0, nbr, st, r0, cap, n_c, aw)
            released += wi[i] * 0.5 * DIM * DIM * lami * vol[i] * (ebar[i] ** 2 - e_after ** 2)
            ebar[i] = e_after
            w_broken[i] += released


@njit(parallel=True, cache=True)
def stored_energy(x, th, rad, vol, mid, mat, wi, nbr, st, r0, epl, tau, mom, wp, cap, area, ebar,
                  out):
    """Stored elastic energy per automaton out (N,) [J/m] of the current state:
    ``sum_sides w_p area r0 (g^2 + tau^2) / (8G) + w_p area mom^2 / (4 k_m)
    + w_i (1/2) dim^2 lam V0 ebar^2`` (needs ebar of the current positions)."""
    n = x.shape[0]
    for i in prange(n):
        mi = mid[i]
        Gi = mat[mi, P.G]
        km = mat[mi, P.C_MOMENT] * Gi * rad[i]
        acc = 0.0
        for k in range(i * cap, (i + 1) * cap):
            s = st[k]
            if s == P.FREE:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            e = (math.sqrt(dx * dx + dy * dy) - r0[k]) / r0[k]
            if s == P.CONTACT and e >= 0.0:
                continue
            if s == P.CONTACT:
                side = area * r0[k] * (contact_energy(mat[mi, P.LAM] + 2.0 * Gi, e,
                                                      mat[mi, P.CONTACT_ONSET])
                                       + tau[k] * tau[k] / (8.0 * Gi))
            else:
                g = 2.0 * Gi * (e - epl[k])
                side = area * r0[k] * (g * g + tau[k] * tau[k]) / (8.0 * Gi)
            if km > 0.0:
                side += area * mom[k] * mom[k] / (4.0 * km)
            acc += wp[k] * side
        acc += wi[i] * 0.5 * DIM * DIM * mat[mi, P.LAM] * vol[i] * ebar[i] * ebar[i]
        out[i] = acc
