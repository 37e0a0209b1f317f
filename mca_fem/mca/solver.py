"""Time stepping of an MCA region: velocity Verlet, boundary conditions, switching, energy.

Python only orchestrates here: every loop over automata or pairs is a Numba kernel
(:mod:`kernels2d`, :mod:`kernels3d`, :mod:`motion`, :mod:`topology`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
from numba import njit

from mca_fem.mca import kernels2d, kernels3d, motion
from mca_fem.mca import params as P
from mca_fem.mca import balls, topology, walls
from mca_fem.mca.model import MCAModel
from mca_fem.mca.state import MCAState, initial_state, load_state, save_state

History = Callable[[float], float]
_BC_KINDS = {"fixed": P.BC_FIXED, "velocity": P.BC_VELOCITY, "force": P.BC_FORCE,
             "spring": P.BC_SPRING, "dashpot": P.BC_DASHPOT}
DEFAULT_SAFETY = 0.9
MAX_SEARCH_INTERVAL = 100  # steps: a body at rest now may be fast before the next contact search


class UnstableRunError(RuntimeError):
    """The run went unstable (NaN or energy growth); ``checkpoint`` names the saved state."""

    def __init__(self, message: str, checkpoint: Path | None):
        super().__init__(message)
        self.checkpoint = checkpoint


@dataclass
class _Group:
    name: str
    kind: int
    value: np.ndarray
    history: History | None

    def scale(self, t: float) -> float:
        return 1.0 if self.history is None else float(self.history(t))


@dataclass
class _Wall:
    point: np.ndarray
    normal: np.ndarray
    velocity: np.ndarray
    friction: float


@dataclass
class _Ball:
    center: np.ndarray
    radius: float
    velocity: np.ndarray


@njit(cache=True)
def _power(fc, v):
    """sum_i fc_i . v_i (serial, fixed order)."""
    acc = 0.0
    for i in range(v.shape[0]):
        for d in range(v.shape[1]):
            acc += fc[i, d] * v[i, d]
    return acc


@njit(cache=True)
def _init_new_slots(x, rad, nbr, slots, st, r0, epl, tau, mom, nprev, wp):
    """Per-slot state of newly inserted contact pairs: unlinked, contact geometry."""
    dim = x.shape[1]
    for q in range(slots.shape[0]):
        for side in range(2):
            k = slots[q, side]
            i = k // (st.shape[0] // x.shape[0])
            j = nbr[k]
            st[k] = P.CONTACT
            r0[k] = rad[i] + rad[j]
            epl[k] = 0.0
            wp[k] = 1.0
            dist = 0.0
            for d in range(dim):
                dist += (x[j, d] - x[i, d]) ** 2
            dist = math.sqrt(dist)
            for d in range(dim):
                nprev[k, d] = (x[j, d] - x[i, d]) / dist
            if tau.ndim == 1:
                tau[k] = 0.0
                mom[k] = 0.0
            else:
                for d in range(3):
                    tau[k, d] = 0.0
                    mom[k, d] = 0.0


MATRIX_FREE_ABOVE = 20_000  # automata: above this the stable step uses the matrix-free operator


def _linearised(model: MCAModel, matrix_free: bool = False):
    """Stiffness (assembled, or matrix-free) and weighted lumped mass of the linearised law;
    for several materials the one with the largest c_p stands for all (an estimate for
    multi-material bodies). The mass carries the mass weight (``model.wm``, else ``wi``)."""
    from mca_fem.mca.linear import linear_stiffness, lumped_mass, stiffness_operator

    cp = [mt.c_p for mt in model.materials]
    mat = model.materials[int(np.argmax(cp))]
    build = stiffness_operator if matrix_free else linear_stiffness
    kmat = build(model.x0, model.bonds, model.packing, mat, model.c_moment)
    mass = lumped_mass(model.packing, mat)
    wm = model.wi if getattr(model, "wm", None) is None else model.wm
    w = np.concatenate([np.repeat(wm, model.dim), np.repeat(wm, model.n_rot)])
    return kmat, mass * w


def model_critical_time_step(model: MCAModel) -> float:
    """Stable step [s] of the model's linearised law (translations and rotations together, the
    coupling weights on the masses): power iteration refined by Lanczos, no safety factor.

    Large models use the matrix-free operator (memory O(pairs) instead of O(nnz K)) and a
    Lanczos tolerance of 1e-4 on lambda_max; the Ritz value is a lower bound of lambda_max, so
    the step is reduced by that tolerance to stay on the safe side."""
    from mca_fem.mca.stable_step import critical_time_step

    if model.n > MATRIX_FREE_ABOVE:
        tol = 1e-4
        return critical_time_step(*_linearised(model, matrix_free=True), tol=tol) * (1 - tol)
    return critical_time_step(*_linearised(model))


def model_safe_time_step(model: MCAModel) -> float:
    """A cheap lower bound of the stable step [s] (Gershgorin); 0 for large models, whose
    assembled stiffness would cost more than the matrix-free eigen-solve."""
    from mca_fem.mca.stable_step import gershgorin_time_step

    if model.n > MATRIX_FREE_ABOVE:
        return 0.0
    return gershgorin_time_step(*_linearised(model))


def checked_time_step(model: MCAModel, dt: float | None, safety: float, allow_unsafe: bool,
                      dt_crit: Callable[[], float]) -> float:
    """The step [s] a solver of ``model`` runs at: ``safety * dt_crit()`` when ``dt`` is None,
    else ``dt`` checked (finite, > 0, and <= dt_crit() unless ``allow_unsafe``; a step below
    the cheap Gershgorin bound needs no eigen-solve, so ``dt_crit`` is called only when
    needed). Raises ValueError with the ratio to the limit."""
    if dt is None:
        return safety * dt_crit()
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
    if dt <= model_safe_time_step(model):  # below a bound: no eigen-solve needed
        return float(dt)
    crit = dt_crit()
    if dt > crit and not allow_unsafe:
        raise ValueError(
            f"dt = {dt:.6g} s exceeds the stable limit dt_crit = {crit:.6g} s of this "
            f"model (ratio {dt / crit:.3f}); use dt <= dt_crit or allow_unsafe=True")
    return float(dt)


class MCASolver:
    """Explicit dynamics of one MCA region.

    The model is not changed by a run: what changes lives in ``state`` or the solver (slots
    grown by the contact search and coupling weights give the solver a new ``model``, a copy).

    Args:
        model: the automata (see :func:`mca_fem.mca.model.build_model`).
        dt: time step [s]; default ``safety * dt_crit``.
        safety: fraction of the computed stable step used when dt is not given.
        allow_unsafe: accept dt > dt_crit (stability studies); the run is then watched for NaN
            and energy growth and stops with a checkpoint (:class:`UnstableRunError`).
        contact_skin: gap [m] below which new contact pairs are taken into the slots; default
            half a radius. Contact search runs when fracture is possible or ``contacts=True``.
        state: start from this state instead of the unstressed one.
        checkpoint_dir: where an unstable run saves its state (default: current folder).
    """

    def __init__(self, model: MCAModel, dt: float | None = None, safety: float = DEFAULT_SAFETY,
                 allow_unsafe: bool = False, contacts: bool | None = None,
                 contact_skin: float | None = None, state: MCAState | None = None,
                 checkpoint_dir: str | Path | None = None):
        self.model = model
        self.state = state if state is not None else initial_state(model)
        self.k = kernels2d if model.dim == 2 else kernels3d
        self.allow_unsafe = bool(allow_unsafe)
        self._dt_crit: float | None = None
        if not (0 < safety <= 1):
            raise ValueError(f"safety must lie in (0, 1], got {safety!r}")
        self.dt = self._checked_dt(dt, safety)
        fracture = bool(np.any(model.mat[:, P.CRIT] != P.CRIT_NONE))
        self.contacts = fracture if contacts is None else bool(contacts)
        self.skin = 0.5 * float(model.rad.max()) if contact_skin is None else float(contact_skin)
        if not self.skin > 0:
            raise ValueError(f"contact_skin must be > 0 [m], got {contact_skin!r}")
        self._next_search = 0
        self._groups: list[_Group] = []
        self._bc_of = np.full(model.n, -1, np.int32)
        self._bc_idx = np.zeros(0, np.int64)
        self._bc_grp = np.zeros(0, np.int64)
        self._constrained = np.zeros(model.n, bool)
        self._fbc = np.zeros((model.n, model.dim))
        self._walls: list[_Wall] = []
        self._stepping = False
        self._fwall = np.zeros((0, model.dim))
        self._twall = np.zeros(0)
        self._balls: list[_Ball] = []
        self._fball = np.zeros((0, 0, model.dim))  # (N, B, dim) ball forces on the automata
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else Path.cwd()
        self.refresh_weights()
        self._forces()
        self.e0: float | None = None  # set at the first step (after initial conditions)
        self._has_contacts = bool(np.any(self.state.st == P.CONTACT))

    # ------------------------------------------------------------------ set-up

    @property
    def constrained(self) -> np.ndarray:
        """(N,) bool, read-only: the automata under a kinematic condition ("fixed" or
        "velocity" boundary groups), whose velocities the boundary conditions set (a
        distributed region: its local rows, owned then ghosts; ghosts False)."""
        view = self._constrained.view()
        view.flags.writeable = False
        return view

    @property
    def has_contacts(self) -> bool:
        """True once the region may hold contact pairs (a pair in the contact state, or a
        break or a contact insertion happened since the start): the step then books the work
        of the clipped tensile contact forces. Saved and restored with the checkpoint."""
        return self._has_contacts

    def refresh_weights(self) -> None:
        """Recompute the inverse masses from ``model.wi`` / ``model.wm``."""
        self._inv_m, self._inv_j = self.model.inverse_masses()

    def set_weights(self, wi: np.ndarray, wm: np.ndarray | None, wp: np.ndarray) -> None:
        """Put coupling weights into the region: energy weights ``wi`` (N,) and mass weights
        ``wm`` (N,) (None: ``wi``) on the automata, pair-side weights ``wp`` (N·cap,) into
        ``state.wp``; the inverse masses are refreshed (the forces are not re-evaluated: call
        :meth:`compute_forces`). ``model`` becomes a copy carrying the weights; the model the
        solver was built with is not changed."""
        self.model = replace(self.model, wi=np.array(wi, dtype=float),
                             wm=None if wm is None else np.array(wm, dtype=float))
        self.state.wp[:] = wp
        self.refresh_weights()

    @property
    def dt_crit(self) -> float:
        """The stable time step [s] of the linearised model (power iteration, no safety factor)."""
        if self._dt_crit is None:
            self._dt_crit = model_critical_time_step(self.model)
        return self._dt_crit

    def _checked_dt(self, dt: float | None, safety: float) -> float:
        return checked_time_step(self.model, dt, safety, self.allow_unsafe, lambda: self.dt_crit)

    def add_bc(self, automata: np.ndarray, kind: str, value=None, history: History | None = None,
               name: str | None = None) -> int:
        """Put a boundary condition on some automata; returns the group id.

        Args:
            automata: indices (M,) or a bool mask (N,) of the automata.
            kind: "fixed" (v = 0, omega = 0); "velocity" (v = value history(t), omega = 0);
                "force" (external force value history(t) per automaton [N; N/m in 2D]);
                "spring" (elastic support to the reference position, value = stiffness [N/m]);
                "dashpot" (viscous absorbing support, value = coefficient [N s/m]).
            value: vector (dim,) for velocity/force [m/s | N], scalar for spring/dashpot.
            history: scalar function of time [s] multiplying value (default 1).
        """
        if kind not in _BC_KINDS:
            raise ValueError(f"kind must be one of {sorted(_BC_KINDS)}, got {kind!r}")
        idx = np.asarray(automata)
        if idx.dtype == bool:
            if idx.shape != (self.model.n,):
                raise ValueError(f"automata mask must have shape ({self.model.n},), got {idx.shape}")
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64).ravel()
        if idx.size == 0:
            raise ValueError(f"boundary condition {name or kind!r} selects no automaton")
        if idx.min() < 0 or idx.max() >= self.model.n:
            raise ValueError(f"automata indices must lie in [0, {self.model.n - 1}]")
        taken = self._bc_of[idx] >= 0
        if taken.any():
            raise ValueError(f"automaton {int(idx[taken][0])} already has a boundary condition "
                             f"({self._groups[self._bc_of[idx[taken][0]]].name!r})")
        code = _BC_KINDS[kind]
        vec = np.zeros(self.model.dim)
        if code in (P.BC_VELOCITY, P.BC_FORCE):
            vec[:] = np.asarray(value, dtype=float).reshape(self.model.dim)
        elif code in (P.BC_SPRING, P.BC_DASHPOT):
            if value is None or not float(value) > 0:
                raise ValueError(f"{kind} boundary condition needs value > 0, got {value!r}")
            vec[0] = float(value)
        if not np.all(np.isfinite(vec)):
            raise ValueError(f"boundary condition value must be finite, got {value!r}")
        gid = len(self._groups)
        self._groups.append(_Group(name or f"{kind}-{gid}", code, vec, history))
        self._bc_of[idx] = gid
        self._bc_idx = np.flatnonzero(self._bc_of >= 0)
        self._bc_grp = self._bc_of[self._bc_idx].astype(np.int64)
        constrained = np.array([g.kind in (P.BC_FIXED, P.BC_VELOCITY) for g in self._groups])
        self._constrained = (self._bc_of >= 0) & constrained[np.maximum(self._bc_of, 0)]
        return gid

    def add_wall(self, point, normal, friction: float = 0.0, velocity=None) -> int:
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
        self._walls.append(_Wall(p, nrm / np.linalg.norm(nrm), vel, float(friction)))
        s, n = self.state, self.model.n
        extra = np.zeros((n, 1)) if dim == 2 else np.zeros((n, 1, 3))
        s.wtau = np.concatenate([s.wtau, extra], axis=1)
        self._fwall = np.zeros((n, dim))
        self._twall = np.zeros(n) if dim == 2 else np.zeros((n, 3))
        self._forces()
        return len(self._walls) - 1

    def add_ball(self, center, radius: float, velocity=None) -> int:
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
        self._balls.append(_Ball(c, float(radius), vel))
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

    def correct_velocities(self, automata: np.ndarray, dv: np.ndarray,
                           domega: np.ndarray | None = None) -> None:
        """Velocity correction (coupling constraints): ``state.v[automata] += dv`` (M, dim)
        [m/s] and, when given, ``state.om[automata] += domega`` [rad/s], domega (M,) or
        (M, 1) in 2D, (M, 3) in 3D; ``automata`` (M,) int indices (local rows of a
        distributed region)."""
        s = self.state
        s.v[automata] += dv
        if domega is not None:
            s.om[automata] += domega.reshape((len(automata),) + s.om.shape[1:])

    def add_forces(self, automata: np.ndarray, force: np.ndarray,
                   torque: np.ndarray | None = None) -> None:
        """Add forces to the force arrays the next opening kick uses (a coupling constraint's
        force, carried over the step): ``state.f[automata] += force`` (M, dim) [N; N/m in 2D]
        and ``state.trq[automata] += torque`` (M,) or (M, 1) in 2D, (M, 3) in 3D [N m]. The
        next force pass overwrites them."""
        s = self.state
        s.f[automata] += force
        if torque is not None:
            s.trq[automata] += torque.reshape((len(automata),) + s.trq.shape[1:])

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

    # ------------------------------------------------------------------ stepping

    def _sync(self, stage: str, count: int = 0) -> int:
        """Hook between kernel passes for a distributed region (:mod:`mca_fem.mca.parallel`):
        "positions" before the forces, "sides" before the pair forces, "marks" after them
        (returns the global number of marked sides). Serial: nothing to do."""
        return count

    def _sum(self, a: np.ndarray) -> float:
        """Sum of a per-automaton array over the region (hook for a distributed region)."""
        return float(a.sum())

    def _total(self, value: float) -> float:
        """Sum of a per-process accumulator over the region (hook for a distributed region)."""
        return value

    def _scratch(self, name: str, shape: tuple) -> np.ndarray:
        """A work array of the kernels, kept between steps (re-made when the layout changes)."""
        cache = self.__dict__.setdefault("_work", {})
        a = cache.get(name)
        if a is None or a.shape != shape:
            a = cache[name] = np.empty(shape)
        return a

    def compute_forces(self) -> int:
        """The force pass at the current positions: pair states, stresses, the forces
        ``state.f`` (N, dim) [N; N/m in 2D] and torques ``state.trq`` [N m], wall and ball
        forces, then this pass's pair breaks. Returns the number of pair sides that switched
        (marked) in this pass (summed over the ranks of a distributed region)."""
        return self._forces()

    def _forces(self) -> int:
        """:meth:`compute_forces` (the step calls this name; a test hooks it)."""
        s, m, k = self.state, self.model, self.k
        cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
        self._sync("positions")
        # the mean strain is computed in the side pass (kernels: mean_strain, bit for bit)
        if m.dim == 2:
            k.update_sides(s.x, s.rot, s.rot_prev, m.rad, m.vol, m.mid, m.mat, s.nbr, s.st, s.r0,
                           s.epl, s.tau, s.mom, s.nprev, cap, area, n_c, s.ebar, s.zoff, s.back,
                           s.eps_p, s.sig, s.sig_m, s.sig_eq, s.w_plastic, s.w_friction)
        else:
            k.update_sides(s.x, s.rot, s.rot_prev, m.rad, m.vol, m.mid, m.mat, s.nbr, s.st, s.r0,
                           s.epl, s.tau, s.mom, s.nprev, cap, area, n_c, s.ebar, s.back, s.eps_p,
                           s.sig, s.sig_m, s.sig_eq, s.w_plastic, s.w_friction,
                           self._scratch("dq", (s.x.shape[0], 5)))
        self._sync("sides")
        args = (s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl, s.tau, s.mom,
                s.wp, cap, area, s.ebar, s.sig_m, s.sig_eq, s.f, s.trq, s.fclip)
        marked = k.pair_forces(*args, True, s.heal, self.dt if self._stepping else 0.0)
        if marked:
            marked += topology.mirror_breaks(s.st, s.mir, cap)
        marked = self._sync("marks", marked)
        self._add_wall_forces(update=True)
        self._add_ball_forces(update=True)
        if marked:
            k.apply_breaks(s.x, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0, s.epl, s.tau,
                           s.mom, s.wp, cap, area, n_c, s.ebar, s.w_broken, s.heal)
            self._has_contacts = True
        return int(marked)

    def _forces_after_breaks(self) -> None:
        """Forces of the state after this step's breaks, for the next opening kick.

        A break at t_{n+1} is taken as symmetric in time: the closing kick of step n uses the
        forces with the pair linked, the opening kick of step n+1 those without it (either
        choice alone leaves a one-sided O(F v dt) error in the energy book per break).

        The half-step kinetic energy ``1/2 M (v_n^2 - h^2 a_n^2)`` (h = dt/2) depends on the
        forces, so a break also changes it by ``h^2/2 sum (|F_after|^2 - |F_before|^2)/M`` (up to
        0.6 of the released energy for a pair mode at 0.8 dt_crit); that change is booked with
        the released energy, which closes the book to round-off for an isolated break."""
        s, m, k = self.state, self.model, self.k
        cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
        f_pre, t_pre = s.f.copy(), s.trq.copy()
        k.mean_strain(s.x, s.nbr, s.st, s.r0, cap, n_c, s.ebar)
        self._sync("sides")
        k.pair_forces(s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl, s.tau,
                      s.mom, s.wp, cap, area, s.ebar, s.sig_m, s.sig_eq, s.f, s.trq, s.fclip,
                      False, s.heal, 0.0)
        self._add_wall_forces(update=False)
        self._add_ball_forces(update=False)
        h2 = 0.25 * self.dt * self.dt
        n = m.n
        da = ((s.f**2).sum(axis=1) - (f_pre**2).sum(axis=1)) * self._inv_m
        da += ((s.trq**2).reshape(n, -1).sum(axis=1)
               - (t_pre**2).reshape(n, -1).sum(axis=1)) * self._inv_j
        s.w_broken += np.where(self._constrained, 0.0, 0.5 * h2 * da)

    def _bcs(self, t: float, moved: bool) -> None:
        if self._bc_idx.size == 0:
            return
        s = self.state
        kinds, values, scales = self._bc_tables(t)
        n = self.model.n
        motion.apply_bcs(self._bc_idx, self._bc_grp, kinds, values, scales, s.x, self.model.x0,
                         s.v, self._om2(), s.rot.reshape(n, -1), s.rot_prev.reshape(n, -1), s.f,
                         self._inv_m, self._inv_j, 0.5 * self.dt, self.dt, moved, s.e_boundary,
                         self._fbc)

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

    def _om2(self) -> np.ndarray:
        om = self.state.om
        return om.reshape(om.shape[0], -1)

    def step(self, n: int = 1) -> int:
        """Advance n steps; returns the number of pair sides that switched to unlinked."""
        s, dt = self.state, self.dt
        h = 0.5 * dt
        broken = 0
        drift = motion.kick_drift_2d if self.model.dim == 2 else motion.kick_drift_3d
        if self.e0 is None:
            self.e0 = self.total_energy()
        self._stepping = True
        for _ in range(n):
            if self.contacts and s.step >= self._next_search:
                self._search_contacts()
            drift(s.x, s.v, s.rot, s.rot_prev, s.om, s.f, s.trq, self._inv_m, self._inv_j, h, dt)
            self._bcs(s.t + h, moved=True)
            now = self._forces()
            motion.kick(s.v, self._om2(), s.f, s.trq.reshape(s.trq.shape[0], -1), self._inv_m,
                        self._inv_j, h)
            self._bcs(s.t + dt, moved=False)
            if self._has_contacts:
                s.w_clip[0] += dt * _power(s.fclip, s.v)
            if now:
                self._forces_after_breaks()
                broken += now
            s.t += dt
            s.step += 1
        self._stepping = False
        return broken

    def run(self, t_end: float, check_every: int = 100,
            on_check: Callable[["MCASolver"], None] | None = None) -> None:
        """Step until time t_end [s]; every ``check_every`` steps check stability (NaN, energy
        growth) and call ``on_check(solver)``."""
        if not (math.isfinite(t_end) and t_end > self.state.t):
            raise ValueError(f"t_end must be a finite time > the current t = {self.state.t} s")
        while self.state.t < t_end - 0.5 * self.dt:
            left = int(math.ceil((t_end - self.state.t) / self.dt - 0.5))
            self.step(min(check_every, max(left, 1)))
            self.check_stability()
            if on_check is not None:
                on_check(self)

    # ------------------------------------------------------------------ contacts

    def _search_contacts(self) -> None:
        s, m = self.state, self.model
        cap = m.capacity
        new, overflow = topology.find_new_contacts(s.x, m.rad, s.nbr, s.mir, s.count, cap,
                                                   self.skin)
        while overflow or (new.shape[0] and self._needs_room(new)):  # grow until all fit
            self._grow_slots(self.model.capacity + max(2, self.model.capacity // 4))
            new, overflow = topology.find_new_contacts(s.x, m.rad, s.nbr, s.mir, s.count,
                                                       self.model.capacity, self.skin)
        if new.shape[0]:
            slots = np.empty((new.shape[0], 2), np.int64)
            topology.insert_pairs(s.nbr, s.mir, s.count, self.model.capacity, new, slots)
            if (slots < 0).any():
                raise RuntimeError("contact insertion left pairs without a slot (capacity bug)")
            _init_new_slots(s.x, m.rad, s.nbr, slots, s.st, s.r0, s.epl, s.tau, s.mom, s.nprev,
                            s.wp)
            s.heal[slots.ravel()] = 0.0
            self._has_contacts = True
        vmax = float(np.sqrt((s.v**2).sum(axis=1).max())) if m.n else 0.0
        steps = self.skin / (2.0 * max(vmax, 1e-300) * self.dt)
        self._next_search = s.step + max(1, min(int(steps), MAX_SEARCH_INTERVAL))

    def _needs_room(self, new: np.ndarray) -> bool:
        add = np.bincount(new.ravel(), minlength=self.model.n)
        return bool(np.any(self.state.count + add > self.model.capacity))

    def _grow_slots(self, new_cap: int) -> None:
        s = self.state
        nbr, mir, perm = topology.resize_slots(s.nbr, s.mir, s.count, self.model.capacity, new_cap)
        used = perm >= 0
        for name in ("st", "r0", "epl", "tau", "mom", "nprev", "wp", "heal"):
            old = getattr(s, name)
            arr = np.zeros((perm.shape[0],) + old.shape[1:], old.dtype)
            arr[used] = old[perm[used]]
            setattr(s, name, arr)
        s.nbr, s.mir = nbr, mir
        self.model = replace(self.model, capacity=new_cap)  # the caller's model is not changed

    # ------------------------------------------------------------------ energy and checks

    def stored_energy(self) -> float:
        """Elastic energy stored in the pairs at the current state [J] (2D: J/m)."""
        s, m = self.state, self.model
        out = np.empty(m.n)
        if m.dim == 2:
            self.k.stored_energy(s.x, s.rot, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0,
                                 s.epl, s.tau, s.mom, s.wp, m.capacity, m.packing.contact_area,
                                 s.ebar, out)
        else:
            self.k.stored_energy(s.x, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0, s.epl,
                                 s.tau, s.mom, s.wp, m.capacity, m.packing.contact_area, s.ebar,
                                 out)
        total = self._sum(out)
        if self._walls:
            pts, nrm, _, _ = self._wall_arrays(s.t)
            kern = walls.wall_energy_2d if m.dim == 2 else walls.wall_energy_3d
            kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area, pts, nrm, s.wtau, out)
            total += self._sum(out)
        if self._balls:
            kern = balls.ball_energy_2d if m.dim == 2 else balls.ball_energy_3d
            kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area,
                 np.array([b.center + s.t * b.velocity for b in self._balls]),
                 np.array([b.radius for b in self._balls]), out)
            total += self._sum(out)
        return total

    def kinetic_energy(self, half_step: bool = True) -> float:
        """Kinetic energy [J] of translation and rotation.

        ``half_step=True`` gives ``1/2 v_{n-1/2} . M v_{n+1/2}`` (the measure the Verlet scheme
        conserves with W(u_n)), computed as ``1/2 M (v_n^2 - (h a_n)^2)`` on free automata.
        """
        s = self.state
        m_eff = 1.0 / self._inv_m
        j_eff = 1.0 / self._inv_j
        v2 = (s.v**2).sum(axis=1)
        w2 = (self._om2() ** 2).sum(axis=1)
        if half_step:
            h = 0.5 * self.dt
            free = ~self._constrained
            a2 = (((s.f + self._fbc) * self._inv_m[:, None]) ** 2).sum(axis=1)
            b2 = ((s.trq.reshape(self.model.n, -1) * self._inv_j[:, None]) ** 2).sum(axis=1)
            v2 = v2 - np.where(free, h * h * a2, 0.0)
            w2 = w2 - np.where(free, h * h * b2, 0.0)
        return float(0.5 * self._sum(m_eff * v2) + 0.5 * self._sum(j_eff * w2))

    def energies(self) -> dict[str, float]:
        """The energy book [J] (2D: J per metre of thickness).

        kinetic, elastic: from the state; plastic, friction, broken: energy removed from storage
        by the return map, friction slip and pair breaks; clipped: work of the tensile contact
        forces not applied; boundary, external, absorbed: work of constraints, external forces
        and springs, dashpots. ``residual = kinetic + elastic + plastic + friction + broken +
        clipped + absorbed - boundary - external - initial``.
        """
        s = self.state
        book = {
            "kinetic": self.kinetic_energy(),
            "elastic": self.stored_energy(),
            "plastic": self._sum(s.w_plastic),
            "friction": self._sum(s.w_friction),
            "broken": self._sum(s.w_broken),
            "clipped": self._total(float(s.w_clip[0])),
            "boundary": self._total(float(s.e_boundary[0])) + self._sum(s.w_walls),
            "external": self._total(float(s.e_boundary[1])),
            "absorbed": self._total(float(s.e_boundary[2])),
            "initial": self.e0 if self.e0 is not None else self.total_energy(),
        }
        book["residual"] = (book["kinetic"] + book["elastic"] + book["plastic"] + book["friction"]
                            + book["broken"] + book["clipped"] + book["absorbed"]
                            - book["boundary"] - book["external"] - book["initial"])
        return book

    def total_energy(self) -> float:
        """Kinetic (half-step) plus stored elastic energy [J]."""
        return self.kinetic_energy() + self.stored_energy()

    def check_stability(self, growth: float = 0.5) -> None:
        """Stop with a checkpoint when the state is not finite or the energy balance residual
        exceeds ``growth`` times the energy put in (an unstable run gains energy)."""
        s = self.state
        finite = bool(np.isfinite(s.x).all() and np.isfinite(s.v).all())
        book = self.energies() if finite else None
        scale = 0.0
        if book is not None:
            scale = abs(book["initial"]) + abs(book["boundary"]) + abs(book["external"])
        bad = (not finite) or not math.isfinite(book["residual"]) or (
            scale > 0 and book["residual"] > growth * scale)
        if bad:
            path = self.save(self.checkpoint_dir / f"unstable-step{s.step}.npz")
            why = "non-finite positions or velocities" if not finite else (
                f"energy grew by {book['residual']:.3e} J (balance scale {scale:.3e} J)")
            raise UnstableRunError(
                f"MCA run unstable at step {s.step} (t = {s.t:.6g} s, dt/dt_crit = "
                f"{self.dt / self.dt_crit:.3f}): {why}; state saved to {path}", path)

    # ------------------------------------------------------------------ results and i/o

    @property
    def whole_model(self) -> MCAModel:
        """The model of the whole region in global automaton order (a distributed region holds
        only its local rows in ``model``)."""
        return self.model

    def snapshot(self, names: tuple[str, ...] | None = None) -> "MCASolver":
        """A solver-shaped view of the whole region for results and records (``model``: the
        whole model, ``state``: the named state arrays in global order). Serial: the solver
        itself; a distributed region gathers (:meth:`ParallelMCASolver.snapshot`)."""
        return self

    def wall_forces(self) -> np.ndarray:
        """Force of the rigid walls on each automaton (N, dim) [N; N/m in 2D] at the last
        force pass (all walls summed), global order."""
        return self._fwall

    def linked_sides(self) -> int:
        """Pair sides in the linked state over the whole region (each linked pair counts 2)."""
        return int(np.count_nonzero(self.state.st == P.LINKED))

    def damage(self) -> np.ndarray:
        """Fraction of each automaton's initial bonds that are no longer linked (N,)."""
        s = self.state
        rows = np.repeat(np.arange(self.model.n), self.model.capacity)
        linked = np.bincount(rows, weights=(s.st == P.LINKED), minlength=self.model.n)
        initial = np.bincount(self.model.bonds.ravel(), minlength=self.model.n)
        return np.where(initial > 0, 1.0 - linked / np.maximum(initial, 1), 0.0)

    def fragments(self) -> np.ndarray:
        """Fragment id (N,) int: connected components of the linked pairs (largest first)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        s, n = self.state, self.model.n
        rows = np.repeat(np.arange(n), self.model.capacity)
        keep = s.st == P.LINKED
        g = coo_matrix((np.ones(keep.sum()), (rows[keep], s.nbr[keep])), shape=(n, n))
        _, labels = connected_components(g, directed=False)
        sizes = np.bincount(labels)
        order = np.argsort(-sizes, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        return rank[labels]

    def save(self, path: str | Path) -> Path:
        """Checkpoint the state (bit-exact) with the run settings needed to restart."""
        meta = {"dt": self.dt, "e0": self.e0, "capacity": self.model.capacity,
                "next_search": self._next_search, "dim": self.model.dim, "n": self.model.n,
                "has_contacts": self._has_contacts}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return save_state(self.state, path, meta)

    def restore(self, path: str | Path) -> None:
        """Continue from a checkpoint written by :meth:`save` for the same model."""
        state, meta = load_state(path)
        if meta.get("n") != self.model.n or meta.get("dim") != self.model.dim:
            raise ValueError(f"checkpoint {path} is for n={meta.get('n')}, dim={meta.get('dim')}, "
                             f"not this model (n={self.model.n}, dim={self.model.dim})")
        self.state = state
        if int(meta["capacity"]) != self.model.capacity:
            self.model = replace(self.model, capacity=int(meta["capacity"]))
        self.dt = float(meta["dt"])
        self.e0 = float(meta["e0"])
        self._next_search = int(meta["next_search"])
        # a checkpoint without the flag (older files): derived from the pair states
        flag = meta.get("has_contacts")
        self._has_contacts = (bool(np.any(state.st == P.CONTACT)) if flag is None
                              else bool(flag))
