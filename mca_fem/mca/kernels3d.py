"""Numba kernels of the 3D MCA law; same passes as :mod:`mca_fem.mca.kernels2d`.

Orientation: unit quaternions q (N,4) = (w, x, y, z); the incremental rotation since the last
force evaluation is ``dR_i = q_i conj(q_prev_i)`` (exact, world frame). Per side the shear
traction ``tau (N*cap, 3)`` is the traction on the owning automaton, tangent to the pair, and is
carried objectively: the minimal rotation taking n_prev to n, then the twist about n of the
pair's incremental rotations (the mean of the two twist angles); the minimal rotation is applied
as two reflections, and small angles go by series (exact to round-off). The moment
``mom (N*cap, 3)`` (bending and twist) and the plastic shear strain ``gpl (N*cap, 3)`` of a
linked side (what the J2 return took out of tau, over 2G) are carried the same way. Stress
(N,6) in the order xx, yy, zz, yz, xz, xy.

The side pass is compiled with FMA contraction (``SIDES_FASTMATH``) and takes, for an elastic
row whose sides are all linked to automata of its material and radius with small incremental
rotations, a branch-free slot loop over a structure-of-arrays scratch that vectorises
(:func:`_fast_row`; every other row: :func:`_update_row`, the same tractions bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mca_fem.mca import params as P
from mca_fem.mca.local_forces import rigid_and_book, square_sum
from mca_fem.mca.motion import quat_rotate_by
from mca_fem.mca.law import (contact_energy, contact_stress, pair_breaks, plastic_weight,
                              return_factor, strain_calibration, von_mises)

BREAKING = 3
DIM = 3


@njit(cache=True, inline="always")
def _dq(q, q_prev, i):
    """Incremental rotation q_i conj(q_prev_i) as (w, x, y, z) with w >= 0."""
    aw, ax, ay, az = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    bw, bx, by, bz = q_prev[i, 0], -q_prev[i, 1], -q_prev[i, 2], -q_prev[i, 3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True, inline="always")
def _rotate(w, ux, uy, uz, vx, vy, vz):
    """Rotate vector v by the unit quaternion (w, u)."""
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    ccx = uy * cz - uz * cy
    ccy = uz * cx - ux * cz
    ccz = ux * cy - uy * cx
    return vx + 2.0 * (w * cx + ccx), vy + 2.0 * (w * cy + ccy), vz + 2.0 * (w * cz + ccz)


@njit(cache=True, inline="always")
def _atan2_pos(y, x):
    """atan2(y, x); a series when 0 < |y| < 0.01 x (error < 1e-16 relative), which is the
    per-step case and avoids the transcendental call in the hot loop."""
    if x <= 0.0:
        return math.atan2(y, x)
    t = y / x
    if abs(t) < 0.01:
        t2 = t * t
        return t * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0))))
    return math.atan2(y, x)


@njit(cache=True, inline="always")
def _cos_sin(a):
    """(cos a, sin a), by series for |a| < 0.01 (error < 1e-17)."""
    if abs(a) < 0.01:
        a2 = a * a
        return (1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0))),
                a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0)))))
    return math.cos(a), math.sin(a)


@njit(cache=True, inline="always")
def _rotvec(w, x, y, z):
    """Rotation vector of the unit quaternion (w >= 0, x, y, z)."""
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-300:
        return 2.0 * x, 2.0 * y, 2.0 * z
    a = 2.0 * _atan2_pos(s, w) / s
    return a * x, a * y, a * z


@njit(cache=True, inline="always")
def _ebar_row(i, x, nbr, st, r0, cap, n_c):
    """ebar of automaton i: one row of :func:`mean_strain` (and of the forces after breaks,
    :mod:`mca_fem.mca.local_forces`)."""
    acc = 0.0
    for k in range(i * cap, (i + 1) * cap):
        s = st[k]
        if s == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        if s == P.LINKED:  # unlinked pairs carry their own contact law (kernels2d)
            acc += (math.sqrt(dx * dx + dy * dy + dz * dz) - r0[k]) / r0[k]
    return acc / n_c


@njit(parallel=True, cache=True)
def mean_strain(x, nbr, st, r0, cap, n_c, ebar):
    """Mean pair strain ``ebar (N,)`` of every automaton from the current positions."""
    for i in prange(x.shape[0]):
        ebar[i] = _ebar_row(i, x, nbr, st, r0, cap, n_c)


CHUNK = 64  # automata per parallel task of update_sides (each task owns a small scratch)
SIMD_SLOTS = 16  # field stride of the slot scratch of _fast_row (rows of more slots: _update_row)


@njit(cache=True, inline="always")
def _small_rotvec_factor(s2):
    """2 asin(s)/s for the vector part s = sqrt(s2) of a unit quaternion with w >= 0, by series
    when s2 < 1e-4 (truncation < 1e-21); -1.0 otherwise (caller uses atan2)."""
    if s2 < 1e-4:
        return 2.0 + s2 * (1.0 / 3.0 + s2 * (0.15 + s2 * (5.0 / 56.0 + s2 * (35.0 / 576.0))))
    return -1.0


# FMA contraction only (LLVM `contract`): deterministic for a given compile and independent of
# array addresses (no reassociation, so no vectorised reduction peeled to an alignment). The
# geometry (and so ebar, as mean_strain's) and the incremental rotations stay IEEE-strict in
# their own non-inlined functions: the same bits as mean_strain and the drift's store_dq. Every
# function the sides call is inlined (mca.law) or declares fastmath=False: Numba compiles a
# callee that sets no flags with its first caller's, and keeps that one overload per signature.
SIDES_FASTMATH = {"contract"}


@njit(parallel=True, cache=True, fastmath=SIDES_FASTMATH)
def update_sides(
    x, q, q_prev, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom, nprev, cap, area, n_c,
    ebar, back, eps_p, sig, sig_m, sig_eq, w_plastic, w_friction, dq, dq_ready,
):
    """3D counterpart of :func:`mca_fem.mca.kernels2d.update_sides` (no s_zz: full 3D stress).

    Also computes ``ebar`` (as :func:`mean_strain`, bit for bit) in the same pass: a side update
    of automaton i needs only its own mean strain. ``dq (N,4)``: the incremental rotation of
    every automaton (:func:`store_dq`), computed here first unless ``dq_ready`` (the
    drift stored it: :func:`kick_drift_dq`, :func:`forces_step`; one parallel region less)."""
    n = x.shape[0]
    nchunk = (n + CHUNK - 1) // CHUNK
    if not dq_ready:
        for ch in prange(nchunk):  # incremental rotations, once per automaton (not per side)
            _dq_rows(q, q_prev, dq, ch * CHUNK, min(n, (ch + 1) * CHUNK))
    for ch in prange(nchunk):
        i0 = ch * CHUNK
        i1 = min(n, i0 + CHUNK)
        # n, r, e of each slot (fields contiguous, _geometry_rows; SIMD_SLOTS spare columns
        # for _fast_row's whole-vector copies)
        geo = np.empty((_GEO_FIELDS, geometry_stride(cap)))
        buf = np.zeros(_NF * SIMD_SLOTS)
        _geometry_rows(i0, i1, x, nbr, st, r0, cap, n_c, ebar, geo)
        for i in range(i0, i1):
            if _fast_row(i, rad, vol, mid, mat, nbr, st, r0, epl, tau, mom, nprev, cap, area, ebar,
                         sig, sig_m, sig_eq, dq, geo, (i - i0) * cap, buf):
                continue
            _update_row(i, x, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom, nprev, cap,
                        area, n_c, ebar, back, eps_p, sig, sig_m, sig_eq, w_plastic, w_friction,
                        dq, geo, (i - i0) * cap)


@njit(cache=True, fastmath=False)  # explicit: Numba lets a callee inherit the caller's flags
def _dq_rows(q, q_prev, dq, i0, i1):
    """:func:`store_dq` for the automata i0 <= i < i1 (IEEE-strict: not inlined)."""
    for i in range(i0, i1):
        store_dq(q, q_prev, dq, i)


_GEO_FIELDS = 8  # n (3), r, e, and the differences d (3) of the vectorised geometry
GEO_STRIDE = CHUNK * SIMD_SLOTS + SIMD_SLOTS  # field stride of geo for rows of <= SIMD_SLOTS


@njit(cache=True)
def geometry_stride(cap):
    """Columns of the side pass's slot geometry of one task: :data:`GEO_STRIDE` for rows of at
    most SIMD_SLOTS slots (the vectorised geometry), else a task's slots + SIMD_SLOTS."""
    return GEO_STRIDE if cap <= SIMD_SLOTS else CHUNK * cap + SIMD_SLOTS


# IEEE-strict and not inlined (fastmath explicit, see _dq_rows); error_model numpy, as in a
# parallel loop: the lanes of free slots divide by zero (never read), and Python's check of
# every division would keep the loop scalar
@njit(cache=True, fastmath=False, error_model="numpy")
def _geometry_rows(i0, i1, x, nbr, st, r0, cap, n_c, ebar, geo):
    """Slot geometry of the automata i0 <= i < i1 (at most CHUNK) into geo (_GEO_FIELDS,
    :func:`geometry_stride`): the direction n = d/r, the length r [m] and the strain e of slot
    k at column (i - i0) cap + k - i cap; ebar[i] as :func:`mean_strain`, the same bits (the
    same IEEE operations; mean_strain and the force pass compute the lengths so too).

    With the field stride GEO_STRIDE (rows of <= SIMD_SLOTS slots) the differences d = x_j -
    x_i are gathered first, then r, n and e are computed in one loop over all the task's slots
    (a free slot computes 0/0, never read), which vectorises: the constant stride tells
    LLVM that the fields do not overlap."""
    if geo.shape[1] == GEO_STRIDE:
        _geometry_vector(i0, i1, x, nbr, st, r0, cap, n_c, ebar, geo.reshape(geo.size))
        return
    for i in range(i0, i1):
        k0 = i * cap
        g0 = (i - i0) * cap
        acc = 0.0
        for k in range(k0, k0 + cap):
            s = st[k]
            if s == P.FREE:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            e = (r - r0[k]) / r0[k]
            if s == P.LINKED:
                acc += e
            c = g0 + k - k0
            geo[0, c] = dx / r  # a division, as in the stored n_prev: p x n is round-off sensitive
            geo[1, c] = dy / r
            geo[2, c] = dz / r
            geo[3, c] = r
            geo[4, c] = e
        ebar[i] = acc / n_c


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _geometry_vector(i0, i1, x, nbr, st, r0, cap, n_c, ebar, g):
    """:func:`_geometry_rows` on the flat view g of a geo (_GEO_FIELDS, GEO_STRIDE)."""
    T = GEO_STRIDE
    k00 = i0 * cap
    for i in range(i0, i1):  # the differences (a free slot: the automaton itself, d = 0)
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        for k in range(i * cap, (i + 1) * cap):
            j = nbr[k] if st[k] != P.FREE else i  # a free slot's nbr is never read
            c = k - k00
            g[5 * T + c] = x[j, 0] - xi0
            g[6 * T + c] = x[j, 1] - xi1
            g[7 * T + c] = x[j, 2] - xi2
    nk = np.uint64((i1 - i0) * cap)
    uk = np.uint64(k00)
    for c in range(nk):  # vectorised: sqrt and four divisions per slot
        dx = g[5 * T + c]
        dy = g[6 * T + c]
        dz = g[7 * T + c]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        rr = r0[uk + c]
        g[c] = dx / r  # a division, as in the stored n_prev: p x n is round-off sensitive
        g[T + c] = dy / r
        g[2 * T + c] = dz / r
        g[3 * T + c] = r
        g[4 * T + c] = (r - rr) / rr
    for i in range(i0, i1):  # ebar: linked slots in slot order, as mean_strain
        acc = 0.0
        for k in range(i * cap, (i + 1) * cap):
            if st[k] == P.LINKED:
                acc += g[4 * T + k - k00]
        ebar[i] = acc / n_c


DQ_FIELDS = 4  # columns of the incremental-rotation array dq (N, DQ_FIELDS): w, x, y, z


@njit(cache=True, inline="always")
def store_dq(q, q_prev, dq, i):
    """dq[i] <- the incremental rotation q_i conj(q_prev_i) as (w >= 0, x, y, z) (the twist's
    1/w is recomputed where it is used: the same bits, 8 B per automaton less held)."""
    w, a, b, c = _dq(q, q_prev, i)
    dq[i, 0] = w
    dq[i, 1] = a
    dq[i, 2] = b
    dq[i, 3] = c


@njit(parallel=True, cache=True)
def kick_drift_dq(x, v, q, q_prev, om, f, trq, inv_m, inv_j, h, dt, dq):
    """:func:`mca_fem.mca.motion.kick_drift_3d` (same arithmetic) and the incremental rotation
    dq (N,4) of every automaton stored in the same parallel region (see :func:`update_sides`)."""
    for i in prange(x.shape[0]):
        for d in range(3):
            v[i, d] += h * f[i, d] * inv_m[i]
            om[i, d] += h * trq[i, d] * inv_j[i]
            x[i, d] += dt * v[i, d]
        for c in range(4):
            q_prev[i, c] = q[i, c]
        quat_rotate_by(q, i, om[i, 0], om[i, 1], om[i, 2], dt)
        store_dq(q, q_prev, dq, i)


@njit(cache=True)
def dq_rows(idx, q, q_prev, dq):
    """:func:`store_dq` for the automata idx (B,) (serial: those a boundary condition turned)."""
    for b in range(idx.shape[0]):
        store_dq(q, q_prev, dq, idx[b])


@njit(cache=True, inline="always")
def _twist_dq(dq, i, nx, ny, nz):
    """Twist angle about n of the incremental rotation dq[i] (as _twist)."""
    y = dq[i, 1] * nx + dq[i, 2] * ny + dq[i, 3] * nz
    w = dq[i, 0]
    if w > 0.0:
        t = y * (1.0 / w)  # as y times a stored 1/w: the same bits
        if abs(t) < 0.01:
            t2 = t * t
            return 2.0 * t * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0))))
    return 2.0 * math.atan2(y, dq[i, 0])


@njit(cache=True, inline="always")
def _update_row(i, x, rad, vol, mid, mat, nbr, st, r0, epl, gpl, tau, mom, nprev, cap, area,
                n_c, ebar, back, eps_p, sig, sig_m, sig_eq, w_plastic, w_friction, dq, geo, g0):
    """Side update of automaton i from its slot geometry geo[:, g0:g0 + cap] (_geometry_rows)."""
    mi = mid[i]
    Gi = mat[mi, P.G]
    lami = mat[mi, P.LAM]
    mu_f = mat[mi, P.FRICTION]
    km = mat[mi, P.C_MOMENT] * Gi * rad[i]
    yields = mat[mi, P.YIELD] > 0.0  # only a yielding automaton's sides hold a plastic shear
    has_gpl = gpl.shape[0] == st.shape[0]  # held only when a material yields (mca.state;
    # not held: the solver passes an F-order stand-in of another length, one signature)
    has_epl = epl.shape[0] > 0  # the same
    k0 = i * cap
    eb = ebar[i]
    p_i = 3.0 * lami * eb
    iw, ix, iy, iz = dq[i, 0], dq[i, 1], dq[i, 2], dq[i, 3]
    ri = rad[i]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for k in range(k0, k0 + cap):
        s = st[k]
        if s == P.FREE:
            continue
        c = g0 + k - k0
        nx = geo[0, c]
        ny = geo[1, c]
        nz = geo[2, c]
        r = geo[3, c]
        e = geo[4, c]
        if s == P.CONTACT and e >= 0.0:  # open: energy left in the shear spring is lost
            t2 = tau[k, 0] ** 2 + tau[k, 1] ** 2 + tau[k, 2] ** 2
            m2 = mom[k, 0] ** 2 + mom[k, 1] ** 2 + mom[k, 2] ** 2
            if t2 > 0.0 or m2 > 0.0:
                w_friction[i] += area * r0[k] * t2 / (8.0 * Gi)
                if km > 0.0:
                    w_friction[i] += area * m2 / (4.0 * km)
            if has_epl:
                epl[k] = 0.0
            for d in range(3):
                tau[k, d] = 0.0
                mom[k, d] = 0.0
            if has_gpl:
                for d in range(3):
                    gpl[k, d] = 0.0
            nprev[k, 0] = nx
            nprev[k, 1] = ny
            nprev[k, 2] = nz
            continue
        j = nbr[k]
        px = nprev[k, 0]
        py = nprev[k, 1]
        pz = nprev[k, 2]
        jw, jx, jy, jz = dq[j, 0], dq[j, 1], dq[j, 2], dq[j, 3]
        rj = rad[j]
        frac = 0.5 if rj == ri else ri / (ri + rj)  # 0.5 is exact for equal radii
        qi = r * frac
        qj = r - qi
        aix, aiy, aiz = _rotate(iw, ix, iy, iz, px, py, pz)
        ajx, ajy, ajz = _rotate(jw, jx, jy, jz, px, py, pz)
        # slip: the tangent part of r n - qi dR_i p - qj dR_j p (r n has none)
        bx = qi * aix + qj * ajx
        by = qi * aiy + qj * ajy
        bz = qi * aiz + qj * ajz
        bn = bx * nx + by * ny + bz * nz
        lx = bn * nx - bx
        ly = bn * ny - by
        lz = bn * nz - bz
        psi = 0.5 * (_twist_dq(dq, i, nx, ny, nz) + _twist_dq(dq, j, nx, ny, nz))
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
        # carry tau and mom: the minimal rotation p -> n (two reflections, about the planes
        # normal to p and to p + n: R v = v + 2 (v.p) n - (v.(p + n)) / (1 + p.n) (p + n)),
        # then the twist psi about n
        hx = px + nx
        hy = py + ny
        hz = pz + nz
        inv1c = 1.0 / (1.0 + (px * nx + py * ny + pz * nz))
        cs, sn = _cos_sin(psi)
        t0x, t0y, t0z = tau[k, 0], tau[k, 1], tau[k, 2]
        vp = 2.0 * (t0x * px + t0y * py + t0z * pz)
        vh = (t0x * hx + t0y * hy + t0z * hz) * inv1c
        ax = t0x + vp * nx - vh * hx
        ay = t0y + vp * ny - vh * hy
        az = t0z + vp * nz - vh * hz
        dd = ax * nx + ay * ny + az * nz  # round-off normal part: removed (tangent traction)
        ax -= dd * nx
        ay -= dd * ny
        az -= dd * nz
        ox = ax * cs + (ny * az - nz * ay) * sn
        oy = ay * cs + (nz * ax - nx * az) * sn
        oz = az * cs + (nx * ay - ny * ax) * sn
        tx = ox + kt * lx
        ty = oy + kt * ly
        tz = oz + kt * lz
        if yields and s == P.LINKED:  # the plastic shear turns as tau (zero ones: skipped)
            g0x, g0y, g0z = gpl[k, 0], gpl[k, 1], gpl[k, 2]
            if g0x != 0.0 or g0y != 0.0 or g0z != 0.0:
                vp = 2.0 * (g0x * px + g0y * py + g0z * pz)
                vh = (g0x * hx + g0y * hy + g0z * hz) * inv1c
                gx = g0x + vp * nx - vh * hx
                gy = g0y + vp * ny - vh * hy
                gz = g0z + vp * nz - vh * hz
                dd = gx * nx + gy * ny + gz * nz
                gx -= dd * nx
                gy -= dd * ny
                gz -= dd * nz
                gpl[k, 0] = gx * cs + (ny * gz - nz * gy) * sn
                gpl[k, 1] = gy * cs + (nz * gx - nx * gz) * sn
                gpl[k, 2] = gz * cs + (nx * gy - ny * gx) * sn
        m0x, m0y, m0z = mom[k, 0], mom[k, 1], mom[k, 2]
        vp = 2.0 * (m0x * px + m0y * py + m0z * pz)
        vh = (m0x * hx + m0y * hy + m0z * hz) * inv1c
        ax = m0x + vp * nx - vh * hx
        ay = m0y + vp * ny - vh * hy
        az = m0z + vp * nz - vh * hz
        ee = (ax * nx + ay * ny + az * nz) * (1.0 - cs)  # the twist keeps the normal part
        mcx = ax * cs + (ny * az - nz * ay) * sn + ee * nx
        mcy = ay * cs + (nz * ax - nx * az) * sn + ee * ny
        mcz = az * cs + (nx * ay - ny * ax) * sn + ee * nz
        # relative incremental rotation dR_j conj(dR_i): bending and twist
        rw = jw * iw + jx * ix + jy * iy + jz * iz
        rx = -jw * ix + jx * iw - jy * iz + jz * iy
        ry = -jw * iy + jx * iz + jy * iw - jz * ix
        rz = -jw * iz - jx * iy + jy * ix + jz * iw
        if rw < 0.0:
            rw, rx, ry, rz = -rw, -rx, -ry, -rz
        fr = _small_rotvec_factor(rx * rx + ry * ry + rz * rz)
        if fr > 0.0:
            vx, vy, vz = fr * rx, fr * ry, fr * rz
        else:
            vx, vy, vz = _rotvec(rw, rx, ry, rz)
        mx = mcx + km * vx
        my = mcy + km * vy
        mz = mcz + km * vz
        if s == P.CONTACT:
            g = contact_stress(lami + 2.0 * Gi, e, mat[mi, P.CONTACT_ONSET])  # no pressure share
            # one Coulomb cap for both sides (kernels2d: a two-material contact keeps equal
            # tractions on its sides, as its series-spring energy book assumes)
            if mj == mi:
                press = -g
                mu_p = mu_f
            else:
                press = -0.5 * (g + contact_stress(mat[mj, P.LAM] + 2.0 * mat[mj, P.G], e,
                                                   mat[mj, P.CONTACT_ONSET]))
                mu_p = 0.5 * (mu_f + mat[mj, P.FRICTION])
            tcap = mu_p * press if press > 0.0 else 0.0
            tn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if tn > tcap:  # friction cap, dissipation as in kernels2d (mid-step traction)
                sc = tcap / tn
                cx, cy, cz = tx * sc, ty * sc, tz * sc
                w_friction[i] += area * r0[k] * ((ox + cx) * (tx - cx) + (oy + cy) * (ty - cy)
                                                 + (oz + cz) * (tz - cz)) / (8.0 * Gi)
                tx, ty, tz = cx, cy, cz
            mn = math.sqrt(mx * mx + my * my + mz * mz)
            mcap = tcap * ri
            if mn > mcap:
                sc = mcap / mn
                if km > 0.0:
                    cx, cy, cz = mx * sc, my * sc, mz * sc
                    w_friction[i] += area * ((mcx + cx) * (mx - cx) + (mcy + cy) * (my - cy)
                                             + (mcz + cz) * (mz - cz)) / (4.0 * km)
                mx *= sc
                my *= sc
                mz *= sc
        else:
            g = 2.0 * Gi * (e - epl[k]) if has_epl else 2.0 * Gi * e
        tau[k, 0] = tx
        tau[k, 1] = ty
        tau[k, 2] = tz
        mom[k, 0] = mx
        mom[k, 1] = my
        mom[k, 2] = mz
        nprev[k, 0] = nx
        nprev[k, 1] = ny
        nprev[k, 2] = nz
        # Love-Weber: wq (sigma n n + sym(t n)) = sym(wq n u), u = sigma n + t
        sigma = g if s == P.CONTACT else g + p_i
        wq = qi * area
        ux = sigma * nx + tx
        uy = sigma * ny + ty
        uz = sigma * nz + tz
        wx = wq * nx
        wy = wq * ny
        wz = wq * nz
        s0 += wx * ux
        s1 += wy * uy
        s2 += wz * uz
        s3 += 0.5 * (wy * uz + wz * uy)
        s4 += 0.5 * (wx * uz + wz * ux)
        s5 += 0.5 * (wx * uy + wy * ux)
    v = vol[i]
    sig[i, 0] = s0 / v
    sig[i, 1] = s1 / v
    sig[i, 2] = s2 / v
    sig[i, 3] = s3 / v
    sig[i, 4] = s4 / v
    sig[i, 5] = s5 / v
    if mat[mi, P.YIELD] > 0.0:
        _return_map(i, x, rad, mid, mat, nbr, st, r0, epl, gpl, tau, mom, cap, area, ebar, back,
                    eps_p, sig, w_plastic)
    sig_m[i] = (sig[i, 0] + sig[i, 1] + sig[i, 2]) / 3.0
    sig_eq[i] = von_mises(sig[i, 0], sig[i, 1], sig[i, 2], sig[i, 3], sig[i, 4], sig[i, 5])


_NF = 34  # fields of that scratch (see _fast_row; field 12 is not used)


# error_model numpy, as in update_sides' parallel loop (a lane past the row's slots may divide
# by zero: never read back): the same code when the function is called alone (tests)
@njit(cache=True, inline="always", error_model="numpy")
def _fast_row(i, rad, vol, mid, mat, nbr, st, r0, epl, tau, mom, nprev, cap, area, ebar, sig,
              sig_m, sig_eq, dq, geo, g0, buf):
    """:func:`_update_row` of an elastic automaton whose used slots are all linked to automata of
    its material and radius, with every incremental rotation small enough for the series (the
    per-step case); returns False, having written nothing, when the row is not such a row.

    The slot state is gathered into the structure of arrays ``buf`` (_NF fields of SIMD_SLOTS):
    the neighbours' rotations dq[j] slot by slot, the row's own fields (geometry, nprev, tau,
    mom, r0, epl) as contiguous runs, since a compact row's used slots are its first ones and the
    slot vectors are held in Fortran order (a row that is not compact goes to _update_row);
    the carry runs branch-free over the slots (a loop that vectorises: the series' ranges are
    checked per slot and any miss sends the whole row to _update_row), then the new tractions
    and moments are scattered back and the stress summed in slot order."""
    S = SIMD_SLOTS
    mi = mid[i]
    if mat[mi, P.YIELD] > 0.0 or cap > S or dq[i, 0] <= 0.0:
        return False
    ri = rad[i]
    has_epl = epl.shape[0] > 0
    k0 = i * cap
    m = 0
    for k in range(k0, k0 + cap):  # the checks, and the neighbours' rotations
        s = st[k]
        if s == P.FREE:
            continue
        j = nbr[k]
        if s != P.LINKED or mid[j] != mi or rad[j] != ri or k != k0 + m:  # a compact row
            return False
        buf[8 * S + m] = dq[j, 0]
        buf[9 * S + m] = dq[j, 1]
        buf[10 * S + m] = dq[j, 2]
        buf[11 * S + m] = dq[j, 3]
        m += 1
    # the row's own slot state: its used slots are its first m, so each field is one
    # contiguous run (the slot vectors are held in Fortran order, mca.state), copied in whole
    # vectors of 8 (the lanes past m take the next row's slots, or whatever the scratch
    # held: computed and never read back), so that the carry's vector loads are not stalled
    # on scalar stores still in flight; unsigned indices, so that no negative-index
    # wraparound is emitted per access
    mp = (m + 7) & ~7  # whole vectors of 8 lanes
    um = np.uint64(mp if k0 + mp <= r0.shape[0] else m)  # geo holds SIMD_SLOTS extra columns
    uk = np.uint64(k0)
    ug = np.uint64(g0)
    for f in range(5):
        uf = np.uint64(f)
        ub = np.uint64(f * S)
        for c in range(np.uint64(mp)):
            buf[ub + c] = geo[uf, ug + c]
    for d in range(3):
        ud = np.uint64(d)
        b5 = np.uint64((5 + d) * S)
        b13 = np.uint64((13 + d) * S)
        b16 = np.uint64((16 + d) * S)
        for c in range(um):
            buf[b5 + c] = nprev[uk + c, ud]
        for c in range(um):
            buf[b13 + c] = tau[uk + c, ud]
        for c in range(um):
            buf[b16 + c] = mom[uk + c, ud]
    b19 = np.uint64(19 * S)
    b20 = np.uint64(20 * S)
    for c in range(um):
        buf[b19 + c] = r0[uk + c]
    for c in range(um):
        buf[b20 + c] = epl[uk + c] if has_epl else 0.0  # e - 0.0 is e: the same bits
    Gi = mat[mi, P.G]
    km = mat[mi, P.C_MOMENT] * Gi * ri
    p_i = 3.0 * mat[mi, P.LAM] * ebar[i]
    iw, ix, iy, iz = dq[i, 0], dq[i, 1], dq[i, 2], dq[i, 3]
    iiw = 1.0 / iw  # iw > 0 (checked above): as store_dq's 1/w once was, the same bits
    um = np.uint64(m)
    for c in range(mp):  # the carry, branch-free
        nx = buf[c]
        ny = buf[S + c]
        nz = buf[2 * S + c]
        r = buf[3 * S + c]
        e = buf[4 * S + c]
        px = buf[5 * S + c]
        py = buf[6 * S + c]
        pz = buf[7 * S + c]
        jw = buf[8 * S + c]
        jx = buf[9 * S + c]
        jy = buf[10 * S + c]
        jz = buf[11 * S + c]
        jiw = 1.0 / jw  # jw = 0 gives inf here: the slot misses (jw > 0 below)
        qi = r * 0.5
        qj = r - qi
        aix, aiy, aiz = _rotate(iw, ix, iy, iz, px, py, pz)
        ajx, ajy, ajz = _rotate(jw, jx, jy, jz, px, py, pz)
        bx = qi * aix + qj * ajx
        by = qi * aiy + qj * ajy
        bz = qi * aiz + qj * ajz
        bn = bx * nx + by * ny + bz * nz
        lx = bn * nx - bx
        ly = bn * ny - by
        lz = bn * nz - bz
        ti = (ix * nx + iy * ny + iz * nz) * iiw
        tj = (jx * nx + jy * ny + jz * nz) * jiw
        ti2 = ti * ti
        tj2 = tj * tj
        psi = 0.5 * (2.0 * ti * (1.0 - ti2 * (1.0 / 3.0 - ti2 * (0.2 - ti2 * (1.0 / 7.0))))
                     + 2.0 * tj * (1.0 - tj2 * (1.0 / 3.0 - tj2 * (0.2 - tj2 * (1.0 / 7.0)))))
        kt = 2.0 * Gi / buf[19 * S + c]
        hx = px + nx
        hy = py + ny
        hz = pz + nz
        inv1c = 1.0 / (1.0 + (px * nx + py * ny + pz * nz))
        a2 = psi * psi
        cs = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0)))
        sn = psi * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0))))
        t0x = buf[13 * S + c]
        t0y = buf[14 * S + c]
        t0z = buf[15 * S + c]
        vp = 2.0 * (t0x * px + t0y * py + t0z * pz)
        vh = (t0x * hx + t0y * hy + t0z * hz) * inv1c
        ax = t0x + vp * nx - vh * hx
        ay = t0y + vp * ny - vh * hy
        az = t0z + vp * nz - vh * hz
        dd = ax * nx + ay * ny + az * nz
        ax -= dd * nx
        ay -= dd * ny
        az -= dd * nz
        tx = ax * cs + (ny * az - nz * ay) * sn + kt * lx
        ty = ay * cs + (nz * ax - nx * az) * sn + kt * ly
        tz = az * cs + (nx * ay - ny * ax) * sn + kt * lz
        m0x = buf[16 * S + c]
        m0y = buf[17 * S + c]
        m0z = buf[18 * S + c]
        vp = 2.0 * (m0x * px + m0y * py + m0z * pz)
        vh = (m0x * hx + m0y * hy + m0z * hz) * inv1c
        ax = m0x + vp * nx - vh * hx
        ay = m0y + vp * ny - vh * hy
        az = m0z + vp * nz - vh * hz
        ee = (ax * nx + ay * ny + az * nz) * (1.0 - cs)
        rw = jw * iw + jx * ix + jy * iy + jz * iz
        rx = -jw * ix + jx * iw - jy * iz + jz * iy
        ry = -jw * iy + jx * iz + jy * iw - jz * ix
        rz = -jw * iz - jx * iy + jy * ix + jz * iw
        s2 = rx * rx + ry * ry + rz * rz
        fr = 2.0 + s2 * (1.0 / 3.0 + s2 * (0.15 + s2 * (5.0 / 56.0 + s2 * (35.0 / 576.0))))
        buf[21 * S + c] = tx
        buf[22 * S + c] = ty
        buf[23 * S + c] = tz
        buf[24 * S + c] = ax * cs + (ny * az - nz * ay) * sn + ee * nx + km * (fr * rx)
        buf[25 * S + c] = ay * cs + (nz * ax - nx * az) * sn + ee * ny + km * (fr * ry)
        buf[26 * S + c] = az * cs + (nx * ay - ny * ax) * sn + ee * nz + km * (fr * rz)
        sigma = 2.0 * Gi * (e - buf[20 * S + c]) + p_i
        wq = qi * area
        ux = sigma * nx + tx
        uy = sigma * ny + ty
        uz = sigma * nz + tz
        wx = wq * nx
        wy = wq * ny
        wz = wq * nz
        buf[27 * S + c] = wx * ux
        buf[28 * S + c] = wy * uy
        buf[29 * S + c] = wz * uz
        buf[30 * S + c] = 0.5 * (wy * uz + wz * uy)
        buf[31 * S + c] = 0.5 * (wx * uz + wz * ux)
        buf[32 * S + c] = 0.5 * (wx * uy + wy * ux)
        ok = (abs(ti) < 0.01) & (abs(tj) < 0.01) & (jw > 0.0) & (abs(psi) < 0.01) \
            & (rw >= 0.0) & (s2 < 1e-4)
        buf[33 * S + c] = 0.0 if ok else 1.0
    miss = 0.0
    for c in range(m):
        miss += buf[33 * S + c]
    if miss != 0.0:
        return False
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for d in range(3):  # scatter: contiguous runs, as the gather
        ud = np.uint64(d)
        bt = np.uint64((21 + d) * S)
        bm = np.uint64((24 + d) * S)
        bn = np.uint64(d * S)
        for c in range(um):
            tau[uk + c, ud] = buf[bt + c]
        for c in range(um):
            mom[uk + c, ud] = buf[bm + c]
        for c in range(um):
            nprev[uk + c, ud] = buf[bn + c]
    for c in range(m):  # the stress, summed in slot order
        s0 += buf[27 * S + c]
        s1 += buf[28 * S + c]
        s2 += buf[29 * S + c]
        s3 += buf[30 * S + c]
        s4 += buf[31 * S + c]
        s5 += buf[32 * S + c]
    v = vol[i]
    sig[i, 0] = s0 / v
    sig[i, 1] = s1 / v
    sig[i, 2] = s2 / v
    sig[i, 3] = s3 / v
    sig[i, 4] = s4 / v
    sig[i, 5] = s5 / v
    sig_m[i] = (sig[i, 0] + sig[i, 1] + sig[i, 2]) / 3.0
    sig_eq[i] = von_mises(sig[i, 0], sig[i, 1], sig[i, 2], sig[i, 3], sig[i, 4], sig[i, 5])
    return True


# inlined: as a call per yielding automaton (~20 array arguments) it cost the 2D side pass
# 125 ns per automaton once gpl was added (yielding step at 0.67-0.78x of commit 485ff84)
@njit(cache=True, inline="always")
def _return_map(i, x, rad, mid, mat, nbr, st, r0, epl, gpl, tau, mom, cap, area, ebar, back,
                eps_p, sig, w_plastic):
    """J2 radial return of automaton i on its sides (3D); books the plastic strains epl, gpl."""
    mi = mid[i]
    Gi = mat[mi, P.G]
    H = mat[mi, P.HARD]
    kin = mat[mi, P.KINEMATIC] > 0.0
    km = mat[mi, P.C_MOMENT] * Gi * rad[i]
    sm = (sig[i, 0] + sig[i, 1] + sig[i, 2]) / 3.0
    b = back[i]
    xi = np.empty(6)
    for c in range(6):
        xi[c] = sig[i, c] - (sm if c < 3 else 0.0) - b[c]
    seq_rel = von_mises(xi[0], xi[1], xi[2], xi[3], xi[4], xi[5])
    c, d_eps = return_factor(seq_rel, eps_p[i], mat[mi, P.YIELD], H, Gi, kin)
    if c == 0.0:
        return
    w_removed = 0.0
    for k in range(i * cap, (i + 1) * cap):
        s = st[k]
        if s == P.FREE:
            continue
        j = nbr[k]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        nx = dx / r
        ny = dy / r
        nz = dz / r
        e = (r - r0[k]) / r0[k]
        if s == P.CONTACT:  # contacts are elastic (their own law)
            continue
        g = 2.0 * Gi * (e - epl[k])
        s_dev = g - 2.0 * Gi * ebar[i]
        # back-stress times n: (b n)
        bnx = b[0] * nx + b[5] * ny + b[4] * nz
        bny = b[5] * nx + b[1] * ny + b[3] * nz
        bnz = b[4] * nx + b[3] * ny + b[2] * nz
        b_nn = bnx * nx + bny * ny + bnz * nz
        dg = c * (s_dev - b_nn)
        g_new = g - dg
        t_old2 = tau[k, 0] ** 2 + tau[k, 1] ** 2 + tau[k, 2] ** 2
        tx = tau[k, 0] - c * (tau[k, 0] - (bnx - b_nn * nx))
        ty = tau[k, 1] - c * (tau[k, 1] - (bny - b_nn * ny))
        tz = tau[k, 2] - c * (tau[k, 2] - (bnz - b_nn * nz))
        m_old2 = mom[k, 0] ** 2 + mom[k, 1] ** 2 + mom[k, 2] ** 2
        w = area * r0[k] / (8.0 * Gi)
        w_removed += w * (g * g - g_new * g_new + t_old2 - (tx * tx + ty * ty + tz * tz))
        if km > 0.0:
            w_removed += area * m_old2 * (1.0 - (1.0 - c) ** 2) / (4.0 * km)
        epl[k] += dg / (2.0 * Gi)
        inv2g = 1.0 / (2.0 * Gi)
        gpl[k, 0] += (tau[k, 0] - tx) * inv2g
        gpl[k, 1] += (tau[k, 1] - ty) * inv2g
        gpl[k, 2] += (tau[k, 2] - tz) * inv2g
        tau[k, 0] = tx
        tau[k, 1] = ty
        tau[k, 2] = tz
        for d in range(3):
            mom[k, d] *= 1.0 - c
    w_plastic[i] += w_removed
    eps_p[i] += d_eps
    for cc in range(6):
        sig[i, cc] = (sm if cc < 3 else 0.0) + b[cc] + (1.0 - c) * xi[cc]
    if kin:
        hk = H * d_eps / seq_rel
        for cc in range(6):
            back[i, cc] = b[cc] + hk * xi[cc]


@njit(parallel=True, cache=True)
def pair_forces(
    x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area, ebar, sig_m,
    sig_eq, f, trq, fclip, check, heal, dt,
):
    """Forces f (N,3) [N], torques trq (N,3) [N m] and clipped tensile contact forces fclip;
    marks linked pairs meeting the fracture criterion as BREAKING; returns the count. The strain
    criterion is that of :func:`mca_fem.mca.kernels2d.pair_forces` (d = e - ebar_pair; the
    pair's mean traction and plastic shear are ``(tau_k - tau_m)/2``, ``(gpl_k - gpl_m)/2``)."""
    n = x.shape[0]
    marked = np.zeros(n, dtype=np.int16)  # marks of a row <= its slots; 2 B per automaton
    for i in prange(n):
        marked[i] = _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom,
                                wp, cap, area, ebar, sig_m, sig_eq, f, trq, fclip, check, heal,
                                dt)
    return marked.sum()


@njit(parallel=True, cache=True)
def forces_step(
    x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area, ebar, sig_m,
    sig_eq, f, trq, fclip, check, heal, dt, v, om, q, q_prev, inv_m, inv_j, h, drift, x_new,
    vc, omc, dq,
):
    """:func:`pair_forces` and the closing half kick of every automaton in one parallel region,
    with ``drift`` also the next step's opening kick and drift into x_new and the incremental
    rotation dq: as :func:`mca_fem.mca.kernels2d.forces_step` (q, q_prev (N,4) in place of
    th, th_prev; vc (N,3), omc (N,3) keep the closing velocities)."""
    n = x.shape[0]
    marked = np.zeros(n, dtype=np.int16)  # marks of a row <= its slots; 2 B per automaton
    for i in prange(n):
        marked[i] = _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom,
                                wp, cap, area, ebar, sig_m, sig_eq, f, trq, fclip, check, heal,
                                dt)
        for d in range(3):
            v[i, d] += h * f[i, d] * inv_m[i]
            om[i, d] += h * trq[i, d] * inv_j[i]
        if drift:
            for d in range(3):
                vc[i, d] = v[i, d]
                omc[i, d] = om[i, d]
                v[i, d] += h * f[i, d] * inv_m[i]
                om[i, d] += h * trq[i, d] * inv_j[i]
                x_new[i, d] = x[i, d] + dt * v[i, d]
            for c in range(4):
                q_prev[i, c] = q[i, c]
            quat_rotate_by(q, i, om[i, 0], om[i, 1], om[i, 2], dt)
            store_dq(q, q_prev, dq, i)
    return marked.sum()


@njit(cache=True, inline="always")  # inlined: a call per automaton costs ~10 %
def _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap, area,
                ebar, sig_m, sig_eq, f, trq, fclip, check, heal, dt):
    """Forces, torques, clipped forces and switching marks of automaton i; returns its marks."""
    if True:
        mi = mid[i]
        Gi = mat[mi, P.G]
        lami = mat[mi, P.LAM]
        crit = int(mat[mi, P.CRIT])
        strain_crit = crit == P.CRIT_STRAIN or crit == P.CRIT_STRAIN_ELASTIC
        # the strain criterion with its constants taken out of the loop (pair_forces)
        cal = strain_calibration(DIM, mat[mi, P.NU])
        cal2 = cal * cal
        total = crit == P.CRIT_STRAIN
        yields = mat[mi, P.YIELD] > 0.0
        kp = plastic_weight(cal)
        g_over_cal = 2.0 * Gi / cal
        ecrit = mat[mi, P.CRIT_A]
        ecrit2 = ecrit * ecrit
        inv2g = 1.0 / (2.0 * Gi)
        has_epl = epl.shape[0] > 0  # held only when a material yields (mca.state)
        has_wp = wp.shape[0] > 0  # held only with coupling weights; else 1 (1.0 * a is a)
        p_i = wi[i] * 3.0 * lami * ebar[i]
        ri = rad[i]
        plastic = False  # the total measure's plastic parts: only when a material yields
        if total:
            for mm in range(mat.shape[0]):
                if mat[mm, P.YIELD] > 0.0:
                    plastic = True
        k0 = i * cap
        in_bits = cap <= 64  # the strain criterion's breaks as bits of a row (else: marked)
        bits = np.uint64(0)
        marks = 0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for k in range(k0, k0 + cap):
            s = st[k]
            if s == P.FREE:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            e = (r - r0[k]) / r0[k]
            if s == P.CONTACT and e >= 0.0:
                continue
            m = mir[k]
            wk = wp[k] if has_wp else 1.0
            inv = 1.0 / r
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            mj = mid[j]
            Gj = Gi if mj == mi else mat[mj, P.G]
            lamj = lami if mj == mi else mat[mj, P.LAM]
            if s == P.CONTACT:  # e < 0 here: the contact law, no pressure share
                gi = contact_stress(lami + 2.0 * Gi, e, mat[mi, P.CONTACT_ONSET])
                gj = contact_stress(lamj + 2.0 * Gj, e, mat[mj, P.CONTACT_ONSET])
                swi = wk * gi
                swj = wk * gj
            else:
                if has_epl:
                    gi = 2.0 * Gi * (e - epl[k])
                    gj = 2.0 * Gj * (e - epl[m])
                else:  # e - 0.0 is e: the same bits
                    gi = 2.0 * Gi * e
                    gj = 2.0 * Gj * e
                swi = wk * gi + p_i
                swj = wk * gj + wi[j] * 3.0 * lamj * ebar[j]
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
                cz += fn * nz
                fn = 0.0
            hx = 0.5 * (tau[k, 0] - tau[m, 0])
            hy = 0.5 * (tau[k, 1] - tau[m, 1])
            hz = 0.5 * (tau[k, 2] - tau[m, 2])
            a = wk * area
            ftx = a * hx
            fty = a * hy
            ftz = a * hz
            rj = rad[j]
            qi = r * (0.5 if rj == ri else ri / (ri + rj))
            fx += fn * nx + ftx
            fy += fn * ny + fty
            fz += fn * nz + ftz
            tx += qi * (ny * ftz - nz * fty) + a * 0.5 * (mom[k, 0] - mom[m, 0])
            ty += qi * (nz * ftx - nx * ftz) + a * 0.5 * (mom[k, 1] - mom[m, 1])
            tz += qi * (nx * fty - ny * ftx) + a * 0.5 * (mom[k, 2] - mom[m, 2])
            if check and s == P.LINKED and crit != P.CRIT_NONE:
                if strain_crit:
                    # evaluated for either sign of e and tested once (a vibrating lattice flips
                    # the sign at random), the break kept as a bit of the row and marked after
                    # the loop (a store into st in the loop cost the pass ~25 %): the same
                    # decisions
                    dev = e - 0.5 * (ebar[i] + ebar[j])
                    ux, uy, uz = hx, hy, hz
                    if plastic and (yields or mat[mj, P.YIELD] > 0.0):  # plastic parts
                        dev += kp * (0.5 * (epl[k] + epl[m]))
                        ux += g_over_cal * (0.5 * (gpl[k, 0] - gpl[m, 0]))
                        uy += g_over_cal * (0.5 * (gpl[k, 1] - gpl[m, 1]))
                        uz += g_over_cal * (0.5 * (gpl[k, 2] - gpl[m, 2]))
                    t2 = (ux * ux + uy * uy + uz * uz) * (inv2g * inv2g)
                    brk = (e > 0.0) & (cal2 * (dev * dev + t2) > ecrit2)
                    if in_bits:
                        bits |= np.uint64(brk) << np.uint64(k - k0)
                    elif brk:
                        st[k] = BREAKING
                        marks += 1
                else:
                    sig_n = 0.5 * (gi + 3.0 * lami * ebar[i] + gj + 3.0 * lamj * ebar[j])
                    if pair_breaks(crit, mat[mi, P.CRIT_A], mat[mi, P.CRIT_B], DIM,
                                   mat[mi, P.NU], Gi, e, 0.5 * (ebar[i] + ebar[j]),
                                   math.sqrt(hx * hx + hy * hy + hz * hz), sig_n,
                                   0.5 * (sig_eq[i] + sig_eq[j]), 0.5 * (sig_m[i] + sig_m[j])):
                        st[k] = BREAKING
                        marks += 1
        if bits:
            for k in range(k0, k0 + cap):
                if (bits >> np.uint64(k - k0)) & np.uint64(1):
                    st[k] = BREAKING
                    marks += 1
        f[i, 0] = fx
        f[i, 1] = fy
        f[i, 2] = fz
        trq[i, 0] = tx
        trq[i, 1] = ty
        trq[i, 2] = tz
        if fclip.shape[0]:  # held once the region may hold contacts (mca.state); else all 0
            fclip[i, 0] = cx
            fclip[i, 1] = cy
            fclip[i, 2] = cz
    return marks


@njit(parallel=True, cache=True)
def apply_breaks(x, rad, vol, mid, mat, wi, nbr, st, r0, epl, gpl, tau, mom, wp, cap, area, n_c,
                 ebar, w_broken, heal):
    """Unlink the sides marked BREAKING and book the released energy (see kernels2d)."""
    n = x.shape[0]
    has_gpl = gpl.shape[0] == st.shape[0]  # optional slot arrays (mca.state): gpl, epl, heal
    # may be empty (gpl: an F-order stand-in of another length, MCASolver._kernel_gpl)
    has_epl = epl.shape[0] > 0
    has_wp = wp.shape[0] > 0  # 1 when not held (mca.state)
    for i in prange(n):
        mi = mid[i]
        Gi = mat[mi, P.G]
        lami = mat[mi, P.LAM]
        km = mat[mi, P.C_MOMENT] * Gi * rad[i]
        d_ebar = 0.0
        released = 0.0
        mod_c = lami + 2.0 * Gi  # contact modulus M
        onset = mat[mi, P.CONTACT_ONSET]
        for k in range(i * cap, (i + 1) * cap):
            if st[k] == P.HEALING:  # relinked in its contact geometry: contact law -> linked
                j = nbr[k]
                dx = x[j, 0] - x[i, 0]
                dy = x[j, 1] - x[i, 1]
                dz = x[j, 2] - x[i, 2]
                e_c = (math.sqrt(dx * dx + dy * dy + dz * dz) - r0[k]) / r0[k]
                if e_c < 0.0:
                    before = area * r0[k] * contact_energy(mod_c, e_c, onset)
                    after = area * r0[k] * Gi * e_c * e_c / 2.0  # (2G e)^2 / (8G)
                    released += (wp[k] if has_wp else 1.0) * (before - after)
                d_ebar += e_c / n_c
                st[k] = P.LINKED
                heal[k] = 0.0  # HEALING: a healing material, whose state holds heal
                if has_gpl:
                    for d in range(3):  # a contact slot may hold a stale one (never read there)
                        gpl[k, d] = 0.0
                continue
            if st[k] != BREAKING:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            e_old = (r - r0[k]) / r0[k]
            g_old = 2.0 * Gi * (e_old - epl[k]) if has_epl else 2.0 * Gi * e_old
            t2 = tau[k, 0] ** 2 + tau[k, 1] ** 2 + tau[k, 2] ** 2
            before = area * r0[k] * (g_old * g_old + t2) / (8.0 * Gi)
            if km > 0.0:
                before += area * (mom[k, 0] ** 2 + mom[k, 1] ** 2 + mom[k, 2] ** 2) / (4.0 * km)
            r0[k] = rad[i] + rad[j]
            e_new = (r - r0[k]) / r0[k]
            after = 0.0
            if e_new < 0.0:  # a compressed contact from now on
                after = area * r0[k] * contact_energy(mod_c, e_new, onset)
            d_ebar -= e_old / n_c  # the pair leaves the mean strain
            released += (wp[k] if has_wp else 1.0) * (before - after)
            st[k] = P.CONTACT
            if has_epl:
                epl[k] = 0.0
            for d in range(3):
                tau[k, d] = 0.0
                mom[k, d] = 0.0
            if has_gpl:
                for d in range(3):
                    gpl[k, d] = 0.0
        if d_ebar != 0.0 or released != 0.0:
            e_after = ebar[i] + d_ebar
            released += wi[i] * 0.5 * DIM * DIM * lami * vol[i] * (ebar[i] ** 2 - e_after ** 2)
            ebar[i] = e_after
            w_broken[i] += released


@njit(parallel=True, cache=True)
def stored_energy(x, rad, vol, mid, mat, wi, nbr, st, r0, epl, tau, mom, wp, cap, area, ebar,
                  out):
    """Stored elastic energy per automaton out (N,) [J] (see kernels2d.stored_energy)."""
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
            dz = x[j, 2] - x[i, 2]
            e = (math.sqrt(dx * dx + dy * dy + dz * dz) - r0[k]) / r0[k]
            if s == P.CONTACT and e >= 0.0:
                continue
            t2 = tau[k, 0] ** 2 + tau[k, 1] ** 2 + tau[k, 2] ** 2
            if s == P.CONTACT:
                side = area * r0[k] * (contact_energy(mat[mi, P.LAM] + 2.0 * Gi, e,
                                                      mat[mi, P.CONTACT_ONSET])
                                       + t2 / (8.0 * Gi))
            else:
                g = 2.0 * Gi * (e - epl[k]) if epl.shape[0] else 2.0 * Gi * e
                side = area * r0[k] * (g * g + t2) / (8.0 * Gi)
            if km > 0.0:
                side += area * (mom[k, 0] ** 2 + mom[k, 1] ** 2 + mom[k, 2] ** 2) / (4.0 * km)
            acc += (wp[k] if wp.shape[0] else 1.0) * side
        acc += wi[i] * 0.5 * DIM * DIM * mat[mi, P.LAM] * vol[i] * ebar[i] * ebar[i]
        out[i] = acc


@njit(cache=True)
def forces_rows(rows, na, nd, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp,
                cap, area, n_c, ebar, sig_m, sig_eq, f, trq, fclip, heal, walls, fwall, twall,
                balls, fball, inv_m, inv_j, constrained, hh, w_broken):
    """The forces after a step's breaks on the rows they change
    (:func:`mca_fem.mca.local_forces.forces_rows_2d` in 3D): ebar of ``rows[:na]`` as
    :func:`mean_strain` (a full recompute: :func:`apply_breaks` updates ebar by increments),
    then f, trq (N,3), fclip of ``rows[:nd]`` as :func:`pair_forces` without the check, their
    stored wall (fwall (N,3), twall (N,3)) and ball (fball (N,B,3)) forces when ``walls`` /
    ``balls`` and their energy correction ``hh (|F|^2 - |F_pre|^2)/M`` into w_broken (N,) [J]
    (hh = dt^2/8 [s^2]; none on a ``constrained`` automaton)."""
    for a in range(na):
        i = rows[a]
        ebar[i] = _ebar_row(i, x, nbr, st, r0, cap, n_c)
    for a in range(nd):
        i = rows[a]
        fpre = square_sum(f, i)
        tpre = square_sum(trq, i)
        _forces_row(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap,
                    area, ebar, sig_m, sig_eq, f, trq, fclip, False, heal, 0.0)
        rigid_and_book(i, f, trq, fpre, tpre, walls, fwall, twall, balls, fball, inv_m, inv_j,
                       constrained, hh, w_broken)
