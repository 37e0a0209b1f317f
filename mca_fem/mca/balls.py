"""Rigid balls (a disc/cylinder in 2D, a sphere in 3D) moving at a constant velocity.

A ball of radius R, centre ``c(t) = c0 + t v``, presses an automaton of radius r whose centre is
at distance d from c when the gap ``g = d - R - r`` is negative. The contact is the normal part
of the wall law (:mod:`mca_fem.mca.walls`): strain ``e = g / r`` with the P-wave modulus
``M = lam + 2G``, energy ``A r M e^2 / 2``, force ``-A M e n`` along ``n = (x - c)/d``. The ball
is frictionless (no tangential force, no torque). Energy: the stored contact energy joins the
elastic energy and the work of the moving ball (force . v_ball dt, trapezoidal over the step)
the boundary work.

Kinematic and of infinite mass, like a flat punch: the body does not slow it down.
"""

from __future__ import annotations

import math

from numba import njit, prange

from mca_fem.mca import params as P


@njit(parallel=True, cache=True)
def ball_forces_2d(x, rad, mid, mat, area, bc, brad, bvel, dt, fb, w_bc):
    """Ball forces on the automata fb (N,B,2) [N/m] (in: those of the step's start, out: the
    new ones); w_bc (N,) accumulates the work of the moving balls over the step [J/m]
    (trapezoidal: ``dt v . (f_old + f_new)/2``, second order, so it closes the Verlet book).
    Balls: centres bc (B,2) [m] at the current time, radii brad (B,) [m], velocities
    bvel (B,2) [m/s]."""
    for i in prange(x.shape[0]):
        mi = mid[i]
        M = mat[mi, P.LAM] + 2.0 * mat[mi, P.G]
        r = rad[i]
        for b in range(bc.shape[0]):
            dx, dy = x[i, 0] - bc[b, 0], x[i, 1] - bc[b, 1]
            d = math.sqrt(dx * dx + dy * dy)
            g = d - brad[b] - r
            fx, fy = 0.0, 0.0
            if g < 0.0 and d > 0.0:
                fn = -area * M * g / r
                fx, fy = fn * dx / d, fn * dy / d
            # trapezoidal work of the step (fb holds the force of the step's start)
            w_bc[i] += 0.5 * dt * ((fb[i, b, 0] + fx) * bvel[b, 0]
                                   + (fb[i, b, 1] + fy) * bvel[b, 1])
            fb[i, b, 0] = fx
            fb[i, b, 1] = fy


@njit(parallel=True, cache=True)
def ball_forces_3d(x, rad, mid, mat, area, bc, brad, bvel, dt, fb, w_bc):
    """3D counterpart of :func:`ball_forces_2d`; fb (N,B,3) [N], w_bc [J]."""
    for i in prange(x.shape[0]):
        mi = mid[i]
        M = mat[mi, P.LAM] + 2.0 * mat[mi, P.G]
        r = rad[i]
        for b in range(bc.shape[0]):
            dx, dy, dz = x[i, 0] - bc[b, 0], x[i, 1] - bc[b, 1], x[i, 2] - bc[b, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            g = d - brad[b] - r
            fx, fy, fz = 0.0, 0.0, 0.0
            if g < 0.0 and d > 0.0:
                fn = -area * M * g / r
                fx, fy, fz = fn * dx / d, fn * dy / d, fn * dz / d
            w_bc[i] += 0.5 * dt * ((fb[i, b, 0] + fx) * bvel[b, 0] + (fb[i, b, 1] + fy) * bvel[b, 1]
                                   + (fb[i, b, 2] + fz) * bvel[b, 2])
            fb[i, b, 0] = fx
            fb[i, b, 1] = fy
            fb[i, b, 2] = fz


@njit(parallel=True, cache=True)
def ball_energy_2d(x, rad, mid, mat, area, bc, brad, out):
    """Stored energy of the ball contacts per automaton out (N,) [J/m]."""
    for i in prange(x.shape[0]):
        M = mat[mid[i], P.LAM] + 2.0 * mat[mid[i], P.G]
        r = rad[i]
        acc = 0.0
        for b in range(bc.shape[0]):
            dx, dy = x[i, 0] - bc[b, 0], x[i, 1] - bc[b, 1]
            g = math.sqrt(dx * dx + dy * dy) - brad[b] - r
            if g < 0.0:
                e = g / r
                acc += 0.5 * area * r * M * e * e
        out[i] = acc


@njit(parallel=True, cache=True)
def ball_energy_3d(x, rad, mid, mat, area, bc, brad, out):
    """Stored energy of the ball contacts per automaton out (N,) [J]."""
    for i in prange(x.shape[0]):
        M = mat[mid[i], P.LAM] + 2.0 * mat[mid[i], P.G]
        r = rad[i]
        acc = 0.0
        for b in range(bc.shape[0]):
            dx, dy, dz = x[i, 0] - bc[b, 0], x[i, 1] - bc[b, 1], x[i, 2] - bc[b, 2]
            g = math.sqrt(dx * dx + dy * dy + dz * dz) - brad[b] - r
            if g < 0.0:
                e = g / r
                acc += 0.5 * area * r * M * e * e
        out[i] = acc
