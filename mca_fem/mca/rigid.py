"""Rigid planar walls and rigid balls acting on the automata: their records, the force passes
(Numba kernels :mod:`mca_fem.mca.walls`, :mod:`mca_fem.mca.balls`) and the forces on them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.mca import balls, walls

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


@dataclass
class WallRecord:
    """A rigid planar wall of a region (:meth:`RigidBodies.add_wall`): a ``point`` of its
    plane at t = 0 [m], its unit ``normal`` (dim,) pointing into the body, its constant
    ``velocity`` (dim,) [m/s] and the Coulomb ``friction`` coefficient of the automata on it."""

    point: np.ndarray
    normal: np.ndarray
    velocity: np.ndarray
    friction: float


@dataclass
class BallRecord:
    """A rigid frictionless ball (2D: disc) of a region (:meth:`RigidBodies.add_ball`): its
    ``center`` (dim,) at t = 0 [m], ``radius`` [m] and constant ``velocity`` (dim,) [m/s]."""

    center: np.ndarray
    radius: float
    velocity: np.ndarray


class RigidBodies:
    """Walls and balls of :class:`mca_fem.mca.solver.MCASolver` (a mixin)."""

    def add_wall(self, point: ArrayLike, normal: ArrayLike, friction: float = 0.0,
                 velocity: ArrayLike | None = None) -> int:
        """Add a rigid planar wall; returns its index.

        Args:
            point (dim,): a point of the plane at t = 0 [m].
            normal (dim,): normal pointing into the body (normalised here).
            friction: Coulomb coefficient mu >= 0 of the automata sliding on it.
            velocity (dim,): constant wall velocity [m/s] (a moving punch); default at rest.
        """
        dim = self.model.dim
        p = np.asarray(point, float).reshape(dim)
        nrm = np.asarray(normal, float).reshape(dim)
        vel = np.zeros(dim) if velocity is None else np.asarray(velocity, float).reshape(dim)
        if not np.linalg.norm(nrm) > 0:
            raise ValueError(f"wall normal must be a non-zero vector, got {normal!r}")
        if not (math.isfinite(friction) and friction >= 0):
            raise ValueError(f"wall friction must be a finite number >= 0, got {friction!r}")
        if not (np.isfinite(p).all() and np.isfinite(vel).all()):
            raise ValueError("wall point and velocity must be finite")
        self._walls.append(WallRecord(p, nrm / np.linalg.norm(nrm), vel, float(friction)))
        s, n = self.state, self.model.n
        extra = np.zeros((n, 1)) if dim == 2 else np.zeros((n, 1, 3))
        s.wtau = np.concatenate([s.wtau, extra], axis=1)
        self._fwall = np.zeros((n, dim))
        self._twall = np.zeros(n) if dim == 2 else np.zeros((n, 3))
        self._forces()
        return len(self._walls) - 1

    def add_ball(self, center: ArrayLike, radius: float, velocity: ArrayLike | None = None) -> int:
        """Add a rigid frictionless ball (2D: disc) of radius [m] with centre ``center``
        (dim,) at t = 0 [m], moving at the constant ``velocity`` (dim,) [m/s] (default at
        rest); returns its index (see :mod:`mca_fem.mca.balls`)."""
        dim = self.model.dim
        c = np.asarray(center, float).reshape(dim)
        vel = np.zeros(dim) if velocity is None else np.asarray(velocity, float).reshape(dim)
        if not (np.isfinite(c).all() and np.isfinite(vel).all()):
            raise ValueError("ball center and velocity must be finite")
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"ball radius must be a finite number > 0 [m], got {radius!r}")
        self._balls.append(BallRecord(c, float(radius), vel))
        self._fball = np.zeros((self.model.n, len(self._balls), dim))
        self._forces()
        return len(self._balls) - 1

    def ball_force(self, k: int) -> np.ndarray:
        """Force of the automata on ball k (dim,) [N; N/m in 2D] at the last force pass."""
        return -self._fball[:, k].sum(axis=0)

    def _add_ball_forces(self, update: bool) -> None:
        """Ball forces into f; ``update`` recomputes them (once a step) and books the work."""
        if not self._balls:
            return
        s, m = self.state, self.model
        if update or self._fball.shape[0] != m.n:
            if self._fball.shape[0] != m.n:
                self._fball = np.zeros((m.n, len(self._balls), m.dim))
            t = s.t + self.dt if self._stepping else s.t
            kern = balls.ball_forces_2d if m.dim == 2 else balls.ball_forces_3d
            kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area,
                 np.array([b.center + t * b.velocity for b in self._balls]),
                 np.array([b.radius for b in self._balls]),
                 np.array([b.velocity for b in self._balls]),
                 self.dt if self._stepping and update else 0.0, self._fball, s.w_walls)
        s.f += self._fball.sum(axis=1)

    def _wall_arrays(self, t: float):
        pts = np.array([w.point + t * w.velocity for w in self._walls])
        nrm = np.array([w.normal for w in self._walls])
        vel = np.array([w.velocity for w in self._walls])
        mu = np.array([w.friction for w in self._walls])
        return pts, nrm, vel, mu

    def _add_wall_forces(self, update: bool) -> None:
        """Wall forces into f and trq; ``update`` advances the wall tractions (once a step)."""
        if not self._walls:
            return
        s, m = self.state, self.model
        if update:
            pts, nrm, vel, mu = self._wall_arrays(s.t + self.dt if self._stepping else s.t)
            self._fwall[:] = 0.0
            self._twall[:] = 0.0
            kern = walls.wall_forces_2d if m.dim == 2 else walls.wall_forces_3d
            kern(s.x, s.v, s.rot, s.rot_prev, m.rad, m.mid, m.mat, m.packing.contact_area, pts,
                 nrm, vel, mu, s.wtau, self.dt if self._stepping else 0.0, self._fwall,
                 self._twall, s.w_friction, s.w_walls)
        s.f += self._fwall
        s.trq += self._twall

    def wall_forces(self) -> np.ndarray:
        """Force of the rigid walls on each automaton (N, dim) [N; N/m in 2D] at the last
        force pass (all walls summed), global order."""
        return self._fwall
