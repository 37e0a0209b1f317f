"""Rigid planar walls in contact with the automata (supports, flat punches, inclined planes).

A wall is a half-space ``(x - p) . n < 0`` moving at a constant velocity. An automaton of radius
r whose centre is at distance d < r from the plane is pressed by it; the contact is the pair law
against the automaton's rigid mirror image (so its frequencies match those of a pair): normal
strain ``e = (d - r)/r`` with the P-wave modulus ``M = lam + 2G`` (energy ``A r M e^2 / 2``,
force ``-A M e n``), an incremental shear traction of stiffness ``2G/r`` per unit slip of the
contact point, capped by Coulomb friction ``|tau| <= mu p`` with the contact pressure
``p = -M e``. Energy: the stored wall energy joins
the elastic energy, the friction dissipation (mid-step traction times slip) the friction term,
and the work of a moving wall the boundary work (booked ``dt F_{n+1} . v`` per step; the energy
book turns it into the trapezoid with the walls' power of :func:`wall_power_2d`,
:meth:`mca_fem.mca.energy.EnergyBook.wall_half_step`).
"""

from __future__ import annotations

import math

from numba import njit, prange

from mca_fem.mca import params as P


@njit(parallel=True, cache=True)
def wall_forces_2d(x, v, th, th_prev, rad, mid, mat, area, wpt, wnr, wvel, wmu, wtau, dt, f, trq,
                   w_friction, w_bc):
    """Add the wall forces to f (N,2) and trq (N,); update the wall shear tractions wtau (N,W).

    Walls: points wpt (W,2) [m] (at the current time), unit normals wnr (W,2) pointing into
    the body, velocities wvel (W,2) [m/s], friction coefficients wmu (W,).
    w_bc (N,) accumulates the work done by moving walls [J/m].
    """
    for i in prange(x.shape[0]):
        mi = mid[i]
        G = mat[mi, P.G]
        M = mat[mi, P.LAM] + 2.0 * G
        r = rad[i]
        for w in range(wpt.shape[0]):
            nx, ny = wnr[w, 0], wnr[w, 1]
            d = (x[i, 0] - wpt[w, 0]) * nx + (x[i, 1] - wpt[w, 1]) * ny
            if d >= r:  # no contact: what the shear spring held is released (dissipated)
                if wtau[i, w] != 0.0:
                    w_friction[i] += area * r * wtau[i, w] ** 2 / (4.0 * G)
                    wtau[i, w] = 0.0
                continue
            e = (d - r) / r
            fn = -area * M * e
            tx, ty = -ny, nx
            # slip of the contact point (x - r n) relative to the wall in this step
            dl = dt * ((v[i, 0] - wvel[w, 0]) * tx + (v[i, 1] - wvel[w, 1]) * ty) - r * (th[i] - th_prev[i])
            old = wtau[i, w]
            trial = old + 2.0 * G * dl / r
            cap = wmu[w] * (-M * e)
            if abs(trial) > cap:
                c = cap if trial > 0.0 else -cap
                w_friction[i] += area * r * (old + c) * (trial - c) / (4.0 * G)
                trial = c
            wtau[i, w] = trial
            ft = -area * trial
            fx = fn * nx + ft * tx
            fy = fn * ny + ft * ty
            f[i, 0] += fx
            f[i, 1] += fy
            trq[i] += -r * ft  # (-r n) x (ft t) = -r ft z
            w_bc[i] += dt * (fx * wvel[w, 0] + fy * wvel[w, 1])


@njit(parallel=True, cache=True)
def wall_energy_2d(x, rad, mid, mat, area, wpt, wnr, wtau, out):
    """Stored energy of the wall contacts per automaton out (N,) [J/m]."""
    for i in prange(x.shape[0]):
        G = mat[mid[i], P.G]
        M = mat[mid[i], P.LAM] + 2.0 * G
        r = rad[i]
        acc = 0.0
        for w in range(wpt.shape[0]):
            d = (x[i, 0] - wpt[w, 0]) * wnr[w, 0] + (x[i, 1] - wpt[w, 1]) * wnr[w, 1]
            if d < r:
                e = (d - r) / r
                acc += 0.5 * area * r * M * e * e + area * r * wtau[i, w] ** 2 / (4.0 * G)
        out[i] = acc


@njit(parallel=True, cache=True)
def wall_forces_3d(x, v, q, q_prev, rad, mid, mat, area, wpt, wnr, wvel, wmu, wtau, dt, f, trq,
                   w_friction, w_bc):
    """3D counterpart of :func:`wall_forces_2d`; wtau (N,W,3) tangential traction vectors."""
    for i in prange(x.shape[0]):
        mi = mid[i]
        G = mat[mi, P.G]
        M = mat[mi, P.LAM] + 2.0 * G
        r = rad[i]
        # incremental rotation dR = q conj(q_prev)
        aw, ax, ay, az = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        bw, bx, by, bz = q_prev[i, 0], -q_prev[i, 1], -q_prev[i, 2], -q_prev[i, 3]
        rw = aw * bw - ax * bx - ay * by - az * bz
        rx = aw * bx + ax * bw + ay * bz - az * by
        ry = aw * by - ax * bz + ay * bw + az * bx
        rz = aw * bz + ax * by - ay * bx + az * bw
        for w in range(wpt.shape[0]):
            nx, ny, nz = wnr[w, 0], wnr[w, 1], wnr[w, 2]
            d = ((x[i, 0] - wpt[w, 0]) * nx + (x[i, 1] - wpt[w, 1]) * ny
                 + (x[i, 2] - wpt[w, 2]) * nz)
            if d >= r:  # no contact: what the shear spring held is released (dissipated)
                t2 = wtau[i, w, 0] ** 2 + wtau[i, w, 1] ** 2 + wtau[i, w, 2] ** 2
                if t2 > 0.0:
                    w_friction[i] += area * r * t2 / (4.0 * G)
                    for c in range(3):
                        wtau[i, w, c] = 0.0
                continue
            e = (d - r) / r
            fn = -area * M * e
            # contact point arm a = -r n rotated by dR, minus a
            ax0, ay0, az0 = -r * nx, -r * ny, -r * nz
            cx = ry * az0 - rz * ay0
            cy = rz * ax0 - rx * az0
            cz = rx * ay0 - ry * ax0
            ccx = ry * cz - rz * cy
            ccy = rz * cx - rx * cz
            ccz = rx * cy - ry * cx
            lx = dt * (v[i, 0] - wvel[w, 0]) + 2.0 * (rw * cx + ccx)
            ly = dt * (v[i, 1] - wvel[w, 1]) + 2.0 * (rw * cy + ccy)
            lz = dt * (v[i, 2] - wvel[w, 2]) + 2.0 * (rw * cz + ccz)
            ln = lx * nx + ly * ny + lz * nz
            lx -= ln * nx
            ly -= ln * ny
            lz -= ln * nz
            ox, oy, oz = wtau[i, w, 0], wtau[i, w, 1], wtau[i, w, 2]
            k = 2.0 * G / r
            tx, ty, tz = ox + k * lx, oy + k * ly, oz + k * lz
            cap = wmu[w] * (-M * e)
            tn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if tn > cap:
                s = cap / tn
                sx, sy, sz = tx * s, ty * s, tz * s
                w_friction[i] += area * r * ((ox + sx) * (tx - sx) + (oy + sy) * (ty - sy)
                                             + (oz + sz) * (tz - sz)) / (4.0 * G)
                tx, ty, tz = sx, sy, sz
            wtau[i, w, 0] = tx
            wtau[i, w, 1] = ty
            wtau[i, w, 2] = tz
            fx = fn * nx - area * tx
            fy = fn * ny - area * ty
            fz = fn * nz - area * tz
            f[i, 0] += fx
            f[i, 1] += fy
            f[i, 2] += fz
            # torque of the tangential force at the contact point -r n
            gx, gy, gz = -area * tx, -area * ty, -area * tz
            trq[i, 0] += ay0 * gz - az0 * gy
            trq[i, 1] += az0 * gx - ax0 * gz
            trq[i, 2] += ax0 * gy - ay0 * gx
            w_bc[i] += dt * (fx * wvel[w, 0] + fy * wvel[w, 1] + fz * wvel[w, 2])


@njit(parallel=True, cache=True)
def wall_energy_3d(x, rad, mid, mat, area, wpt, wnr, wtau, out):
    """Stored energy of the wall contacts per automaton out (N,) [J]."""
    for i in prange(x.shape[0]):
        G = mat[mid[i], P.G]
        M = mat[mid[i], P.LAM] + 2.0 * G
        r = rad[i]
        acc = 0.0
        for w in range(wpt.shape[0]):
            d = ((x[i, 0] - wpt[w, 0]) * wnr[w, 0] + (x[i, 1] - wpt[w, 1]) * wnr[w, 1]
                 + (x[i, 2] - wpt[w, 2]) * wnr[w, 2])
            if d < r:
                e = (d - r) / r
                t2 = wtau[i, w, 0] ** 2 + wtau[i, w, 1] ** 2 + wtau[i, w, 2] ** 2
                acc += 0.5 * area * r * M * e * e + area * r * t2 / (4.0 * G)
        out[i] = acc


@njit(parallel=True, cache=True)
def wall_power_2d(x, rad, mid, mat, area, wpt, wnr, wvel, wtau, out):
    """Power of the moving walls on the automata, per automaton out (N,) [W/m]: the forces of
    the last force pass (the shear tractions wtau (N,W) as stored, the normal force at x) dotted
    with the wall velocities wvel (W,2) [m/s]; walls at wpt (W,2), normals wnr (W,2)."""
    for i in prange(x.shape[0]):
        mi = mid[i]
        M = mat[mi, P.LAM] + 2.0 * mat[mi, P.G]
        r = rad[i]
        acc = 0.0
        for w in range(wpt.shape[0]):
            nx, ny = wnr[w, 0], wnr[w, 1]
            d = (x[i, 0] - wpt[w, 0]) * nx + (x[i, 1] - wpt[w, 1]) * ny
            if d < r:
                fn = -area * M * (d - r) / r
                ft = -area * wtau[i, w]
                acc += (fn * nx - ft * ny) * wvel[w, 0] + (fn * ny + ft * nx) * wvel[w, 1]
        out[i] = acc


@njit(parallel=True, cache=True)
def wall_power_3d(x, rad, mid, mat, area, wpt, wnr, wvel, wtau, out):
    """3D counterpart of :func:`wall_power_2d`; wtau (N,W,3), out (N,) [W]."""
    for i in prange(x.shape[0]):
        mi = mid[i]
        M = mat[mi, P.LAM] + 2.0 * mat[mi, P.G]
        r = rad[i]
        acc = 0.0
        for w in range(wpt.shape[0]):
            d = ((x[i, 0] - wpt[w, 0]) * wnr[w, 0] + (x[i, 1] - wpt[w, 1]) * wnr[w, 1]
                 + (x[i, 2] - wpt[w, 2]) * wnr[w, 2])
            if d < r:
                fn = -area * M * (d - r) / r
                for c in range(3):
                    acc += (fn * wnr[w, c] - area * wtau[i, w, c]) * wvel[w, c]
        out[i] = acc
