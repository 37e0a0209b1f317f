"""Velocity-Verlet pieces for translation and rotation (Numba), and boundary conditions.

One step of length dt, ``h = dt/2``:

    kick_drift   v += h f/m ; x += dt v ; rotation += dt omega   (all automata)
    apply_bcs    constrained automata: v, omega (and x) set to the prescribed motion
    forces       (kernels2d / kernels3d)
    kick         v += h f/m
    apply_bcs    again, at the end of the step

Rotations: 2D angle ``th (N,)``, omega (N,); 3D unit quaternion ``q (N,4)`` (w, x, y, z) with the
world-frame angular velocity omega (N,3), updated by the exact exponential map
``q <- exp(dt omega / 2) q`` and renormalised. The previous orientation is kept for the exact
incremental rotations of the pair law.
"""

from __future__ import annotations

import math

from numba import njit, prange

from mca_fem.mca import params as P


@njit(parallel=True, cache=True)
def kick_drift_2d(x, v, th, th_prev, om, f, trq, inv_m, inv_j, h, dt):
    """Half kick then drift for every automaton (2D)."""
    for i in prange(x.shape[0]):
        v[i, 0] += h * f[i, 0] * inv_m[i]
        v[i, 1] += h * f[i, 1] * inv_m[i]
        om[i] += h * trq[i] * inv_j[i]
        x[i, 0] += dt * v[i, 0]
        x[i, 1] += dt * v[i, 1]
        th_prev[i] = th[i]
        th[i] += dt * om[i]


@njit(cache=True, inline="always")
def quat_rotate_by(q, i, wx, wy, wz, dt):
    """q[i] <- exp(dt w / 2) * q[i], renormalised (q (N,4), w [rad/s], dt [s])."""
    a = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    if a > 0.0:
        s = math.sin(0.5 * a) / (a / dt)
        c = math.cos(0.5 * a)
        ax, ay, az = wx * s, wy * s, wz * s
    else:
        c, ax, ay, az = 1.0, 0.5 * dt * wx, 0.5 * dt * wy, 0.5 * dt * wz
    w0, x0, y0, z0 = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    nw = c * w0 - ax * x0 - ay * y0 - az * z0
    nx = c * x0 + ax * w0 + ay * z0 - az * y0
    ny = c * y0 - ax * z0 + ay * w0 + az * x0
    nz = c * z0 + ax * y0 - ay * x0 + az * w0
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[i, 0] = nw * inv
    q[i, 1] = nx * inv
    q[i, 2] = ny * inv
    q[i, 3] = nz * inv


@njit(parallel=True, cache=True)
def kick_drift_3d(x, v, q, q_prev, om, f, trq, inv_m, inv_j, h, dt):
    """Half kick then drift for every automaton (3D, spheres: isotropic inertia)."""
    for i in prange(x.shape[0]):
        for d in range(3):
            v[i, d] += h * f[i, d] * inv_m[i]
            om[i, d] += h * trq[i, d] * inv_j[i]
            x[i, d] += dt * v[i, d]
        for c in range(4):
            q_prev[i, c] = q[i, c]
        quat_rotate_by(q, i, om[i, 0], om[i, 1], om[i, 2], dt)


@njit(cache=True)
def undo_opening(idx, v, om, rot, rot_prev, vc, omc):
    """Undo the opening kick and drift of a fused force pass on the automata idx (B,):
    v <- vc (N,dim), om <- omc (N, n_rot), rot <- rot_prev (N, 1 or 4); serial."""
    for b in range(idx.shape[0]):
        i = idx[b]
        for d in range(v.shape[1]):
            v[i, d] = vc[i, d]
        for d in range(om.shape[1]):
            om[i, d] = omc[i, d]
        for c in range(rot.shape[1]):
            rot[i, c] = rot_prev[i, c]


@njit(cache=True)
def kick_drift_rows(idx, x, x_new, v, rot, rot_prev, om, f, trq, inv_m, inv_j, h, dt, vc, omc):
    """The opening kick and drift of :func:`kick_drift_2d` / :func:`kick_drift_3d` (same
    arithmetic) on the automata idx only, serial: positions into x_new (N,dim), rot (N, 1 or 4)
    and om (N, n_rot) in place; vc, omc (the closing velocities) first take v, om."""
    dim = x.shape[1]
    for b in range(idx.shape[0]):
        i = idx[b]
        for d in range(dim):
            vc[i, d] = v[i, d]
        for d in range(om.shape[1]):
            omc[i, d] = om[i, d]
        for d in range(dim):
            v[i, d] += h * f[i, d] * inv_m[i]
            x_new[i, d] = x[i, d] + dt * v[i, d]
        for d in range(om.shape[1]):
            om[i, d] += h * trq[i, d] * inv_j[i]
        for c in range(rot.shape[1]):
            rot_prev[i, c] = rot[i, c]
        if rot.shape[1] == 1:
            rot[i, 0] += dt * om[i, 0]
        else:
            quat_rotate_by(rot, i, om[i, 0], om[i, 1], om[i, 2], dt)


@njit(parallel=True, cache=True)
def kick(v, om, f, trq, inv_m, inv_j, h):
    """Half kick v += h f/m, omega += h torque/J for every automaton (2D or 3D).

    omega and trq are (N,) in 2D and (N,3) in 3D; pass them reshaped to (N, n_rot)."""
    dim = v.shape[1]
    nr = om.shape[1]
    for i in prange(v.shape[0]):
        for d in range(dim):
            v[i, d] += h * f[i, d] * inv_m[i]
        for d in range(nr):
            om[i, d] += h * trq[i, d] * inv_j[i]


@njit(cache=True)
def apply_bcs(idx, grp, kinds, values, scales, x, x0, v, om, rot, rot_prev, f, inv_m, inv_j, h,
              dt, moved, energy, fbc):
    """Boundary conditions on the listed automata after a half kick (serial: few automata).

    Args:
        idx (B,): automata with a boundary condition; grp (B,): their group.
        kinds (G,), values (G, dim), scales (G,): group kind (``params.BC_*``), vector value,
            and the current value of its time history.
        x0 (N,dim): reference positions (springs). om (N, n_rot). f (N,dim): internal forces.
        rot, rot_prev (N, 1 or 4): orientation now and at the last force evaluation.
        moved: True after the kick that precedes the drift (x and the orientation are corrected
            to the prescribed motion too), False after the closing kick.
        energy (3,): accumulates [boundary work by constraints, external work, absorbed] [J].
        fbc (N,dim): receives the boundary force of force, spring and dashpot automata (for the
            half-step kinetic energy, which needs every force of the kick).
    Work is booked as impulse times the velocity over the half step, the measure that pairs with
    the half-step energy of velocity Verlet: external, spring and dashpot impulses ``h F`` times
    v_{n+1/2} (for a constant force exactly F . (x_{n+1} - x_n)); constraint impulses
    ``m (v_target - v_free)`` times the mean of the velocity before the kick and the target.
    """
    dim = x.shape[1]
    nr = om.shape[1]
    for b in range(idx.shape[0]):
        i = idx[b]
        g = grp[b]
        kind = kinds[g]
        s = scales[g]
        m = 1.0 / inv_m[i]
        if kind == P.BC_FIXED or kind == P.BC_VELOCITY:
            for d in range(dim):
                target = values[g, d] * s if kind == P.BC_VELOCITY else 0.0
                free = v[i, d]
                # velocity over this half step: mean of the one before the kick and the target
                # (steady: the target itself; a step change of the target: exact kinetic energy)
                v_half = 0.5 * (free - h * f[i, d] * inv_m[i] + target)
                energy[0] += m * (target - free) * v_half
                if moved:
                    x[i, d] += dt * (target - free)
                v[i, d] = target
            for d in range(nr):
                om[i, d] = 0.0
            if moved:  # no rotation: undo the drift's rotation
                for c in range(rot.shape[1]):
                    rot[i, c] = rot_prev[i, c]
        elif kind == P.BC_FORCE or kind == P.BC_SPRING or kind == P.BC_DASHPOT:
            for d in range(dim):
                if kind == P.BC_FORCE:
                    fe = values[g, d] * s
                elif kind == P.BC_SPRING:
                    fe = -values[g, 0] * (x[i, d] - x0[i, d])
                else:
                    fe = -values[g, 0] * (v[i, d] - h * f[i, d] * inv_m[i])
                old = v[i, d]
                new = old + h * fe * inv_m[i]
                work = h * fe * (new if moved else old - h * f[i, d] * inv_m[i])
                fbc[i, d] = fe
                if kind == P.BC_DASHPOT:
                    energy[2] -= work
                else:  # external force; a spring's energy is booked as its (negative) work
                    energy[1] += work
                if moved:
                    x[i, d] += dt * (new - old)
                v[i, d] = new
