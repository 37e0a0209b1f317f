"""Boundary conditions on groups of automata (fixed, velocity, rotation, force, spring,
dashpot): the groups, their checks and the per-step tables :func:`mca_fem.mca.motion.apply_bcs`
reads. Two kinds of group are applied here instead, vectorised over the group's automata: a
rigid rotation about a point (a position-dependent velocity, the spin prescribed) and fixed or
velocity supports that leave the spin free."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from mca_fem.mca import motion
from mca_fem.mca import params as P

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

History = Callable[[float], float]


_BC_KINDS = {"fixed": P.BC_FIXED, "velocity": P.BC_VELOCITY, "rotation": P.BC_VELOCITY,
             "force": P.BC_FORCE, "spring": P.BC_SPRING, "dashpot": P.BC_DASHPOT}


def rotation_matrix(omega: np.ndarray, angle: float) -> np.ndarray:
    """Q (dim, dim) of the rotation by ``angle`` [s] times the rate ``omega`` [rad/s] (2D:
    shape (1,), about z; 3D: (3,), Rodrigues)."""
    if omega.size == 1:
        a = float(omega[0]) * angle
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    w = float(np.linalg.norm(omega))
    if w == 0.0:
        return np.eye(3)
    k = omega / w
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(w * angle) * K + (1.0 - np.cos(w * angle)) * (K @ K)


def _turn_quaternions(q: np.ndarray, a: np.ndarray) -> np.ndarray:
    """exp(a/2) * q for unit quaternions q (M, 4) (w, x, y, z) and one rotation vector a (3,)
    [rad] (the convention of :func:`mca_fem.mca.motion.quat_rotate_by`), renormalised."""
    ang = float(np.linalg.norm(a))
    c = np.cos(0.5 * ang)
    ax, ay, az = (a * (np.sin(0.5 * ang) / ang)) if ang > 0 else 0.5 * a
    w0, x0, y0, z0 = q.T
    out = np.column_stack([c * w0 - ax * x0 - ay * y0 - az * z0,
                           c * x0 + ax * w0 + ay * z0 - az * y0,
                           c * y0 - ax * z0 + ay * w0 + az * x0,
                           c * z0 + ax * y0 - ay * x0 + az * w0])
    return out / np.linalg.norm(out, axis=1)[:, None]


@dataclass(frozen=True)
class RigidRotation:
    """The prescribed motion of a "rotation" group: x(t) = c + Q(ω τ(t))(X − c) from the
    reference position X, at the rate ω s(t) (s: the group's history), τ(t) = ∫₀ᵗ s [s]
    (``elapsed``; None: τ = t, the constant rate). ``centre`` (dim,) [m], ``omega`` (1,) in
    2D or (3,) in 3D [rad/s]."""

    centre: np.ndarray
    omega: np.ndarray
    elapsed: History | None = None

    def tau(self, t: float) -> float:
        """τ(t) [s]: the angle turned by time t over the rate."""
        return t if self.elapsed is None else float(self.elapsed(t))

    def step_velocity(self, x0: np.ndarray, t: float, dt: float) -> np.ndarray:
        """(M, dim) [m/s]: (x(t + Δt/2) − x(t − Δt/2))/Δt, the drift that lands on the path."""
        dq = rotation_matrix(self.omega, self.tau(t + 0.5 * dt)) \
            - rotation_matrix(self.omega, self.tau(t - 0.5 * dt))
        return (x0 - self.centre) @ dq.T / dt

    def velocity(self, x0: np.ndarray, t: float, rate: float) -> np.ndarray:
        """(M, dim) [m/s]: ω s(t) × (x(t) − c), ``rate`` = s(t)."""
        rel = (x0 - self.centre) @ rotation_matrix(self.omega, self.tau(t)).T
        if self.omega.size == 1:
            return rate * float(self.omega[0]) * np.column_stack([-rel[:, 1], rel[:, 0]])
        return rate * np.cross(self.omega, rel)


@dataclass
class BoundaryGroup:
    """A boundary group of a region (:func:`new_group`): its ``name``, ``kind`` (a
    ``params.BC_*`` code), ``value`` (dim,) (velocity or force vector; spring or dashpot
    constant in ``value[0]``; a rotation's rate ω in ``value[:1]`` (2D) or ``value`` (3D)),
    ``history`` (time factor, None: 1), ``rotation`` (a rigid rotation group's motion, kind
    ``BC_VELOCITY``) and ``hold_spin`` (fixed, velocity and rotation groups: prescribe the
    automata's rotation; False: it stays free)."""

    name: str
    kind: int
    value: np.ndarray
    history: History | None
    rotation: RigidRotation | None = None
    hold_spin: bool = True

    def scale(self, t: float) -> float:
        """The time factor of the group's value at time ``t`` [s] (1 without a history)."""
        return 1.0 if self.history is None else float(self.history(t))

    @property
    def in_kernel(self) -> bool:
        """True for the groups :func:`mca_fem.mca.motion.apply_bcs` applies (all but rotations
        and the free-spin fixed and velocity groups)."""
        return self.rotation is None and (self.hold_spin or self.kind not in (P.BC_FIXED,
                                                                               P.BC_VELOCITY))


def new_group(n: int, dim: int, bc_of: np.ndarray, groups: list[BoundaryGroup],
              automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
              history: History | None = None,
              name: str | None = None, centre: ArrayLike | None = None,
              elapsed: History | None = None,
              spin: str = "held") -> tuple[np.ndarray, BoundaryGroup]:
    """The checked automata indices (M,) int64 and the record of a new boundary group (see
    :meth:`BoundaryConditions.add_bc`) for a region of ``n`` automata in ``dim`` dimensions
    whose automata already belong to the groups ``bc_of`` (n,) (−1: none) of ``groups``."""
    if spin not in ("held", "free"):
        raise ValueError(f"spin must be 'held' or 'free', got {spin!r}")
    if spin == "free" and kind not in ("fixed", "velocity", "rotation"):
        raise ValueError(f"spin = 'free' applies to fixed, velocity and rotation conditions, "
                         f"not {kind!r}")
    if kind == "rotation":
        return _rotation_group(n, dim, bc_of, groups, automata, value, history, name, centre,
                               elapsed, spin)
    if kind not in _BC_KINDS:
        raise ValueError(f"kind must be one of {sorted(_BC_KINDS)}, got {kind!r}")
    idx = np.asarray(automata)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise ValueError(f"automata mask must have shape ({n},), got {idx.shape}")
        idx = np.flatnonzero(idx)
    idx = idx.astype(np.int64).ravel()
    if idx.size == 0:
        raise ValueError(f"boundary condition {name or kind!r} selects no automaton")
    if idx.min() < 0 or idx.max() >= n:
        raise ValueError(f"automata indices must lie in [0, {n - 1}]")
    taken = bc_of[idx] >= 0
    if taken.any():
        raise ValueError(f"automaton {int(idx[taken][0])} already has a boundary condition "
                         f"({groups[bc_of[idx[taken][0]]].name!r})")
    code = _BC_KINDS[kind]
    vec = np.zeros(dim)
    if code in (P.BC_VELOCITY, P.BC_FORCE):
        vec[:] = np.asarray(value, dtype=float).reshape(dim)
    elif code in (P.BC_SPRING, P.BC_DASHPOT):
        if value is None or not float(value) > 0:
            raise ValueError(f"{kind} boundary condition needs value > 0, got {value!r}")
        vec[0] = float(value)
    if not np.all(np.isfinite(vec)):
        raise ValueError(f"boundary condition value must be finite, got {value!r}")
    return idx, BoundaryGroup(name or f"{kind}-{len(groups)}", code, vec, history,
                              hold_spin=spin == "held")


def _rotation_group(n, dim, bc_of, groups, automata, value, history, name, centre, elapsed,
                    spin):
    label = name or f"rotation-{len(groups)}"
    omega = np.asarray(value if value is not None else np.nan, float).reshape(-1)
    c = np.asarray(centre if centre is not None else np.nan, float).reshape(-1)
    if omega.size != (1 if dim == 2 else 3) or c.size != dim or not (
            np.all(np.isfinite(omega)) and np.all(np.isfinite(c))):
        raise ValueError(f"rotation {label!r}: value (omega [rad/s]) needs "
                         f"{1 if dim == 2 else 3} and centre [m] {dim} finite numbers, got "
                         f"{value!r}, {centre!r}")
    if history is not None and elapsed is None:
        raise ValueError(f"rotation {label!r}: a history s(t) needs elapsed(t) = its integral "
                         "from 0 to t [s] (the angle is omega times it)")
    idx, group = new_group(n, dim, bc_of, groups, automata, "velocity", np.zeros(dim), history,
                           label, spin=spin)
    group.value[: omega.size] = omega
    group.rotation = RigidRotation(c, omega, elapsed)
    return idx, group


class BoundaryConditions:
    """Boundary-condition groups of :class:`mca_fem.mca.solver.MCASolver` (a mixin: the solver's
    ``model``, ``state``, ``dt`` and inverse masses)."""

    def add_bc(self, automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
               history: History | None = None,
               name: str | None = None, *, centre: ArrayLike | None = None,
               elapsed: History | None = None, spin: str = "held") -> int:
        """Put a boundary condition on some automata; returns the group id.

        Args:
            automata: indices (M,) or a bool mask (N,) of the automata.
            kind: "fixed" (v = 0, omega = 0); "velocity" (v = value history(t), omega = 0);
                "rotation" (a rigid rotation about ``centre`` at the rate value history(t):
                x = c + Q(value τ(t))(x0 − c), the spin value history(t));
                "force" (external force value history(t) per automaton [N; N/m in 2D]);
                "spring" (elastic support to the reference position, value = stiffness [N/m]);
                "dashpot" (viscous absorbing support, value = coefficient [N s/m]).
            value: vector (dim,) for velocity/force [m/s | N], scalar for spring/dashpot;
                rotation: omega [rad/s], (1,) or a number in 2D, (3,) in 3D.
            history: scalar function of time [s] multiplying value (default 1).
            centre: (dim,) [m], the centre of a rotation.
            elapsed: τ(t) = ∫₀ᵗ history [s] of a rotation with a history (required then).
            spin: "held" (default) or "free": fixed, velocity and rotation conditions leave the
                automata's rotation to the torques.
        """
        idx, group = new_group(self.model.n, self.model.dim, self._bc_of, self._groups,
                               automata, kind, value, history, name, centre, elapsed, spin)
        gid = len(self._groups)
        self._groups.append(group)
        self._bc_of[idx] = gid
        self._bc_idx = np.flatnonzero(self._bc_of >= 0)
        self._bc_grp = self._bc_of[self._bc_idx].astype(np.int64)
        constrained = np.array([g.kind in (P.BC_FIXED, P.BC_VELOCITY) for g in self._groups])
        self._constrained = (self._bc_of >= 0) & constrained[np.maximum(self._bc_of, 0)]
        return gid

    def _bcs(self, t: float, moved: bool) -> None:
        if self._bc_idx.size == 0:
            return
        s = self.state
        kinds, values, scales = self._bc_tables(t)
        n = self.model.n
        idx, grp, special = self._bc_split()
        if idx.size:
            motion.apply_bcs(idx, grp, kinds, values, scales, s.x, self.model.x0, s.v,
                             self._om2(), s.rot.reshape(n, -1), s.rot_prev.reshape(n, -1), s.f,
                             self._inv_m, self._inv_j, 0.5 * self.dt, self.dt, moved,
                             s.e_boundary, self._fbc)
        for g, rows in special:
            self._kinematic_rows(self._groups[g], rows, t, moved)

    def _bc_split(self):
        """(rows, groups) of the automata :func:`motion.apply_bcs` takes, and [(group id,
        rows)] of the groups applied here (rotations, free spins); cached per layout."""
        groups = tuple(self._groups)
        cache = getattr(self, "_bc_split_cache", None)  # holds the arrays it was made from
        if cache is None or cache[0][0] is not self._bc_idx or cache[0][1] is not self._bc_grp \
                or len(cache[0][2]) != len(groups) \
                or any(a is not b for a, b in zip(cache[0][2], groups)):
            key = (self._bc_idx, self._bc_grp, groups)
            in_k = np.array([g.in_kernel for g in self._groups], bool)
            mine = in_k[self._bc_grp]
            special = [(q, self._bc_idx[self._bc_grp == q]) for q in np.flatnonzero(~in_k)]
            cache = self._bc_split_cache = (key, self._bc_idx[mine], self._bc_grp[mine],
                                            [(int(q), r) for q, r in special if r.size])
        return cache[1:]

    def _kinematic_rows(self, group: BoundaryGroup, rows: np.ndarray, t: float,
                        moved: bool) -> None:
        """A rotation group or a free-spin fixed/velocity group on its automata ``rows`` (M,),
        as :func:`motion.apply_bcs` does the others: the velocity set to the target (after the
        drift also the position: the drift then lands on the prescribed path), the
        constraint's work booked as impulse times the half-step velocity; a held spin is set
        to the rotation's rate (its work booked the same way) and the orientation turned with
        it."""
        s, dt, h = self.state, self.dt, 0.5 * self.dt
        n = self.model.n
        inv_m = self._inv_m[rows]
        scale = group.scale(t)
        rot = group.rotation
        if rot is None:
            target = np.broadcast_to(group.value * scale if group.kind == P.BC_VELOCITY
                                     else np.zeros(self.model.dim), (rows.size, self.model.dim))
        elif moved:
            target = rot.step_velocity(self.model.x0[rows], t, dt)
        else:
            target = rot.velocity(self.model.x0[rows], t, scale)
        free = s.v[rows]
        v_half = 0.5 * (free - h * s.f[rows] * inv_m[:, None] + target)
        s.e_boundary[0] += float(np.sum((target - free) * v_half / inv_m[:, None]))
        if moved:
            s.x[rows] += dt * (target - free)
        s.v[rows] = target
        if rot is None or not group.hold_spin:  # free spin (held fixed/velocity: the kernel)
            return
        om = self._om2()
        inv_j = self._inv_j[rows]
        w_target = np.broadcast_to(rot.omega * scale, (rows.size, rot.omega.size))
        w_free = om[rows]
        trq = s.trq.reshape(n, -1)[rows]
        w_half = 0.5 * (w_free - h * trq * inv_j[:, None] + w_target)
        s.e_boundary[0] += float(np.sum((w_target - w_free) * w_half / inv_j[:, None]))
        om[rows] = w_target
        if moved:
            turn = rot.omega * (rot.tau(t + h) - rot.tau(t - h))
            r_now, r_prev = s.rot.reshape(n, -1), s.rot_prev.reshape(n, -1)
            if turn.size == 1:
                r_now[rows] = r_prev[rows] + turn[0]
            else:
                r_now[rows] = _turn_quaternions(r_prev[rows], turn)

    def _bc_tables(self, t: float):
        """Group kinds, values and the history scales at time t, as arrays for apply_bcs; the
        kinds are rebuilt only when the groups change, and only timed groups are evaluated."""
        groups = self._groups
        key = (len(groups), tuple(id(g) for g in groups))
        cache = getattr(self, "_bc_cache", None)
        if cache is None or cache[0] != key:
            kinds = np.array([g.kind for g in groups], np.int64)
            timed = [q for q, g in enumerate(groups) if g.history is not None]
            cache = self._bc_cache = (key, kinds, timed, np.ones(len(groups)))
        _, kinds, timed, scales = cache
        values = np.array([g.value for g in groups])  # small; the arrays may be edited in place
        for q in timed:
            scales[q] = groups[q].scale(t)
        return kinds, values, scales
