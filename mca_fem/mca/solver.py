"""Time stepping of an MCA region: velocity Verlet, the force pass, switching.

Python only orchestrates here: every loop over automata or pairs is a Numba kernel
(:mod:`kernels2d`, :mod:`kernels3d`, :mod:`motion`, :mod:`topology`). The solver's other jobs
are mixins, one module each: boundary conditions (:mod:`.conditions`), walls and balls
(:mod:`.rigid`), contact search (:mod:`.contacts`), the energy book and stability check
(:mod:`.energy`), results and checkpoints (:mod:`.results`); the stable step is
:mod:`.time_step`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np
import numba
from numba import njit

from mca_fem.mca import kernels2d, kernels3d, local_forces, motion
from mca_fem.mca import params as P
from mca_fem.mca import threads, topology
from mca_fem.mca.conditions import BoundaryConditions, BoundaryGroup, History
from mca_fem.mca.contacts import MAX_SEARCH_INTERVAL, ContactSearch
from mca_fem.mca.energy import EnergyBook, UnstableRunError
from mca_fem.mca.model import MCAModel
from mca_fem.mca.results import Results
from mca_fem.mca.rigid import BallRecord, RigidBodies, WallRecord
from mca_fem.mca.state import MCAState, ensure_slot_state, hold_pair_weights, initial_state
from mca_fem.mca.time_step import (DEFAULT_SAFETY, MATRIX_FREE_ABOVE, checked_time_step,
                                   model_critical_time_step, model_safe_time_step)

__all__ = ["DEFAULT_SAFETY", "MATRIX_FREE_ABOVE", "MAX_SEARCH_INTERVAL", "History", "MCASolver",
           "UnstableRunError", "checked_time_step", "model_critical_time_step",
           "model_safe_time_step"]


@njit(cache=True)
def _power(fc, v):
    """sum_i fc_i . v_i (serial, fixed order)."""
    acc = 0.0
    for i in range(v.shape[0]):
        for d in range(v.shape[1]):
            acc += fc[i, d] * v[i, d]
    return acc


_NO_POINTS = np.zeros((0, 2))  # plain mean-strain weights (kernels2d)
_NO_POINTS.setflags(write=False)  # read-only as a model's x0: one kernel signature (_weight_points)
# a 3D state's gpl when not held (elastic, mca.state: empty (0, 3)) as the kernels get it: an
# empty array is C-contiguous to Numba whatever its order, a held (S, 3) one F, and each kernel
# would compile twice; these are F to Numba, and their row count is not the slot count (the
# kernels' "held" test), so they are never read or written (_kernel_gpl)
_NO_GPL_3D = (np.zeros((2, 3), order="F"), np.zeros((3, 3), order="F"))  # writable: as held
_NO_WEIGHTS = np.zeros(0)
_NO_TORQUES_3D = np.zeros((0, 3))  # the wall torques without walls (local_forces)


class MCASolver(BoundaryConditions, RigidBodies, ContactSearch, EnergyBook, Results):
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
        dt_crit: the region's stable step [s] when it is known (a zone grown on its lattice
            keeps its lattice's limit); default: computed by power iteration when needed.
    """

    def __init__(self, model: MCAModel, dt: float | None = None, safety: float = DEFAULT_SAFETY,
                 allow_unsafe: bool = False, contacts: bool | None = None,
                 contact_skin: float | None = None, state: MCAState | None = None,
                 checkpoint_dir: str | Path | None = None, dt_crit: float | None = None):
        self.model = model
        self._set_threads()
        self.state = state if state is not None else initial_state(model)
        ensure_slot_state(self.state, model)  # a given state: the slot arrays this model needs
        self.k = kernels2d if model.dim == 2 else kernels3d
        self.allow_unsafe = bool(allow_unsafe)
        # the stable step when known (a region grown on its lattice): no power iteration
        self._dt_crit: float | None = None if dt_crit is None else float(dt_crit)
        if not (0 < safety <= 1):
            raise ValueError(f"safety must lie in (0, 1], got {safety!r}")
        if (model.surface_strain == "fitted" and dt is None and dt_crit is None
                and max(mt.nu for mt in model.materials) > 0.45):
            # the eigen-solve of time_step reads the plain law (mca.linear's default); the
            # fitted weights stiffen a free surface's mode there (0.75 of the bulk table at 0.49)
            raise ValueError("surface_strain='fitted' with nu > 0.45: give dt (or dt_crit) "
                             "from mca.linear.linear_stiffness(..., surface_strain='fitted')")
        self.dt = self._checked_dt(dt, safety)
        fracture = bool(np.any(model.mat[:, P.CRIT] != P.CRIT_NONE))
        self.contacts = fracture if contacts is None else bool(contacts)
        self.skin = 0.5 * float(model.rad.max()) if contact_skin is None else float(contact_skin)
        if not self.skin > 0:
            raise ValueError(f"contact_skin must be > 0 [m], got {contact_skin!r}")
        self._next_search = 0
        self._groups: list[BoundaryGroup] = []
        self._bc_of = np.full(model.n, -1, np.int32)
        self._bc_idx = np.zeros(0, np.int64)
        self._bc_grp = np.zeros(0, np.int64)
        self._constrained = np.zeros(model.n, bool)
        self._fbc = np.zeros((model.n, model.dim))
        self._walls: list[WallRecord] = []
        self._stepping = False
        self._fuse: bool | None = None  # the force pass also kicks (True: and drifts; step)
        self._dq_fresh = False  # 3D: the drift stored the incremental rotations (step)
        self._fwall = np.zeros((0, model.dim))
        self._twall = np.zeros(0)
        self._balls: list[BallRecord] = []
        self._fball = np.zeros((0, 0, model.dim))  # (N, B, dim) ball forces on the automata
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else Path.cwd()
        self.refresh_weights()
        self._has_contacts = bool(np.any(self.state.st == P.CONTACT))  # before: fclip held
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

    @property
    def _has_contacts(self) -> bool:
        """:attr:`has_contacts` (set by the break, the contact search and a restore); setting it
        True gives the state its clipped-force array ``fclip`` (mca.state: a 3D state holds it
        only then)."""
        return self.__dict__.get("_contacts_flag", False)

    @_has_contacts.setter
    def _has_contacts(self, value: bool) -> None:
        self.__dict__["_contacts_flag"] = bool(value)
        if value:
            self._hold_fclip()

    def _hold_fclip(self) -> None:
        s = self.__dict__.get("state")
        if s is not None and s.fclip.shape[0] != s.x.shape[0]:
            s.fclip = np.zeros(s.x.shape)

    def _set_threads(self) -> None:
        """The thread count for this region when an entry point asked for the automatic one
        (:func:`mca_fem.mca.threads.for_region`, whose governor then follows the load from the
        step times; otherwise Numba's setting is kept)."""
        self._governor = threads.for_region(self.model.n)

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
        hold_pair_weights(self.state)[:] = wp
        self.refresh_weights()

    @property
    def dt_crit(self) -> float:
        """The stable time step [s] of the linearised model (power iteration, no safety factor)."""
        if self._dt_crit is None:
            self._dt_crit = model_critical_time_step(self.model)
        return self._dt_crit

    def _checked_dt(self, dt: float | None, safety: float) -> float:
        # a limit given to the solver (dt_crit=) is checked directly: no cheap bound first
        return checked_time_step(self.model, dt, safety, self.allow_unsafe, lambda: self.dt_crit,
                                 bound_first=self._dt_crit is None)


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

    @property
    def mean_weights(self) -> np.ndarray:
        """``surface_strain="fitted"`` (2D): the per-slot weights (N*cap,) of the mean strain in
        units of 1/N_c, written by every mean-strain pass (1.0 in a complete star;
        kernels2d.mean_strain) and read by the pair forces of both sides of a pair (a region
        with ghosts or images copies them with the other per-slot side state). "plain": empty
        (0,), the kernels' plain mean strain (3D: kernels3d, always plain)."""
        if self.model.surface_strain != "fitted":
            return _NO_WEIGHTS
        return self._scratch("aw", (self.state.st.shape[0],))

    @property
    def _weight_points(self) -> np.ndarray:
        """The reference positions the 2D mean-strain weights read: the model's x0 (N, 2) [m]
        with ``surface_strain="fitted"``, else an empty (0, 2) (plain weights)."""
        m = self.model
        if m.surface_strain != "fitted":
            return _NO_POINTS
        x0 = m.x0
        if x0.flags.writeable:  # always read-only to the kernels: one signature (packings are)
            x0 = x0.view()
            x0.flags.writeable = False
        return x0

    @property
    def _kernel_gpl(self) -> np.ndarray:
        """``state.gpl`` as the kernels get it: the state's own when held (3D (S, 3) Fortran
        order, 2D (S,)); a 3D one not held (empty): a Fortran-order stand-in (zeros) whose
        row count differs from the slot count S, which the kernels take for "not held"
        (Numba types an empty array C-contiguous: the kernels would compile a second
        signature)."""
        g = self.state.gpl
        if g.ndim == 1 or g.shape[0] > 0:
            return g
        return _NO_GPL_3D[int(self.state.st.shape[0] == 2)]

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
        gpl = self._kernel_gpl  # 3D not held: an F-order stand-in (one signature)
        if self._has_contacts:  # a state swapped in without its fclip
            self._hold_fclip()
        self._sync("positions")
        one_pass = self._one_pass()  # 2D: the side update inside the force pass, the same bits
        if one_pass:
            rl = self._scratch("rl", (s.st.shape[0], 2))  # slot lengths and strains
            dth = self._scratch("dth", (m.n,))  # rotations since the last pass
            aw = self.mean_weights
            if k.strain_pass(s.x, self._weight_points, s.nbr, s.st, s.r0, cap, n_c, s.ebar, aw,
                             rl, s.rot, s.rot_prev, dth):
                self._has_contacts = True  # contact states set from outside: the general passes
                one_pass = False
        if one_pass:
            fuse = self._fuse  # the closing kick (True: and the next opening, drift) inside
            w = ((self._scratch("x_alt", s.x.shape), self._scratch("vc", s.v.shape),
                  self._scratch("omc", s.om.shape)) if fuse is not None else (s.x, s.v, s.om))
            marked = k.sides_forces(s.x, dth, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.mir,
                                    s.st, s.r0, s.epl, s.tau, s.mom, s.nprev, s.wp, cap, area,
                                    n_c, s.ebar, rl, s.zoff, s.sig, s.sig_m, s.sig_eq, s.f,
                                    s.trq, s.fclip, True, aw, s.v, s.om, s.rot, s.rot_prev,
                                    self._inv_m, self._inv_j, 0.5 * self.dt, self.dt,
                                    fuse is not None, bool(fuse), *w)
            return self._after_pair_forces(marked)
        # the mean strain is computed in the side pass (kernels: mean_strain, bit for bit)
        if m.dim == 2:
            k.update_sides(s.x, s.rot, s.rot_prev, m.rad, m.vol, m.mid, m.mat, s.nbr, s.st, s.r0,
                           s.epl, gpl, s.tau, s.mom, s.nprev, cap, area, n_c, s.ebar, s.zoff,
                           s.back, s.eps_p, s.sig, s.sig_m, s.sig_eq, s.w_plastic, s.w_friction,
                           self._weight_points, self.mean_weights)
        else:
            k.update_sides(s.x, s.rot, s.rot_prev, m.rad, m.vol, m.mid, m.mat, s.nbr, s.st, s.r0,
                           s.epl, gpl, s.tau, s.mom, s.nprev, cap, area, n_c, s.ebar, s.back,
                           s.eps_p, s.sig, s.sig_m, s.sig_eq, s.w_plastic, s.w_friction,
                           self._scratch("dq", (s.x.shape[0], kernels3d.DQ_FIELDS)),
                           self._dq_fresh)
            self._dq_fresh = False
        self._sync("sides")
        args = (s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl, gpl, s.tau,
                s.mom, s.wp, cap, area, s.ebar, s.sig_m, s.sig_eq, s.f, s.trq, s.fclip)
        aw = (self.mean_weights,) if m.dim == 2 else ()  # 2D: the mean strain's slot weights
        if self._fuse is None:
            marked = k.pair_forces(*args, True, s.heal, self.dt if self._stepping else 0.0, *aw)
        else:  # with the closing kick (and the next opening kick and drift) in the same pass
            dq = ((self._scratch("dq", (s.x.shape[0], kernels3d.DQ_FIELDS)),) if m.dim == 3
                  else ())
            marked = k.forces_step(*args, True, s.heal, self.dt, *aw, s.v, s.om, s.rot,
                                   s.rot_prev,
                                   self._inv_m, self._inv_j, 0.5 * self.dt, self._fuse,
                                   self._scratch("x_alt", s.x.shape),
                                   self._scratch("vc", s.v.shape),
                                   self._scratch("omc", s.om.shape), *dq)
        return self._after_pair_forces(marked)

    def _after_pair_forces(self, marked: int) -> int:
        """The rest of :meth:`_forces`: mirror and apply this pass's switches, wall and ball
        forces; returns the number of sides switched."""
        s, m, k = self.state, self.model, self.k
        cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
        gpl = self._kernel_gpl  # 3D not held: an F-order stand-in (one signature)
        if marked:
            marked += topology.mirror_breaks(s.st, s.mir, cap)
        marked = self._sync("marks", marked)
        self._add_wall_forces(update=True)
        self._add_ball_forces(update=True)
        self._break_rows = self._rows_of_breaks() if marked else None
        if marked:
            aw = (self._weight_points, self.mean_weights) if m.dim == 2 else ()
            k.apply_breaks(s.x, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0, s.epl,
                           gpl, s.tau, s.mom, s.wp, cap, area, n_c, s.ebar, s.w_broken, s.heal,
                           *aw)
            self._has_contacts = True
        return int(marked)

    def _one_pass(self) -> bool:
        """True when this force pass runs as kernels2d.strain_pass + sides_forces: a serial 2D
        region of one elastic material and radius (kernels2d.one_pass_applies) and no contact
        pair; on the fused step (more than one thread) sides_forces also kicks and drifts."""
        if self.model.dim != 2 or self._has_contacts:
            return False
        cache = self.__dict__.get("_one_pass_of")
        if cache is None or cache[0] is not self.model:
            cache = self._one_pass_of = (self.model, kernels2d.one_pass_applies(self.model))
        return cache[1] and getattr(self._sync, "__func__", None) is vars(MCASolver)["_sync"]

    def _forces_after_breaks(self) -> None:
        """Forces of the state after this step's breaks, for the next opening kick.

        A break at t_{n+1} is taken as symmetric in time: the closing kick of step n uses the
        forces with the pair linked, the opening kick of step n+1 those without it (either
        choice alone leaves a one-sided O(F v dt) error in the energy book per break).

        The half-step kinetic energy ``1/2 M (v_n^2 - h^2 a_n^2)`` (h = dt/2) depends on the
        forces, so a break also changes it by ``h^2/2 sum (|F_after|^2 - |F_before|^2)/M`` (up to
        0.6 of the released energy for a pair mode at 0.8 dt_crit); that change is booked with
        the released energy, which closes the book to round-off for an isolated break.

        Where this pass's switches were collected (:meth:`_rows_of_breaks`) only the rows they
        change are recomputed (:mod:`mca_fem.mca.local_forces`: the same state bit for bit);
        otherwise, and in a region with a halo hook, every row."""
        rows = self.__dict__.pop("_break_rows", None)
        if rows is not None:
            self._local_forces_after_breaks(*rows)
            return
        s, m, k = self.state, self.model, self.k
        cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
        gpl = self._kernel_gpl  # 3D not held: an F-order stand-in (one signature)
        f_pre, t_pre = s.f.copy(), s.trq.copy()
        if m.dim == 2:
            aw = (self.mean_weights,)
            k.mean_strain(s.x, self._weight_points, s.nbr, s.st, s.r0, cap, n_c, s.ebar, *aw)
        else:
            aw = ()
            k.mean_strain(s.x, s.nbr, s.st, s.r0, cap, n_c, s.ebar)
        self._sync("sides")
        k.pair_forces(s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl, gpl,
                      s.tau, s.mom, s.wp, cap, area, s.ebar, s.sig_m, s.sig_eq, s.f, s.trq, s.fclip,
                      False, s.heal, 0.0, *aw)
        self._add_wall_forces(update=False)
        self._add_ball_forces(update=False)
        h2 = 0.25 * self.dt * self.dt
        n = m.n
        da = ((s.f**2).sum(axis=1) - (f_pre**2).sum(axis=1)) * self._inv_m
        da += ((s.trq**2).reshape(n, -1).sum(axis=1)
               - (t_pre**2).reshape(n, -1).sum(axis=1)) * self._inv_j
        s.w_broken += np.where(self._constrained, 0.0, 0.5 * h2 * da)


    def _rows_of_breaks(self) -> tuple[np.ndarray, int, int] | None:
        """(rows, na, nd) of this pass's marked switches (:func:`local_forces.break_rows`:
        the automata holding a switched slot ``rows[:na]``, with their neighbours
        ``rows[:nd]``), taken before they are applied; None where the forces after them are
        recomputed on every row (a region with a halo hook, ball forces not held)."""
        serial = getattr(self._sync, "__func__", None) is vars(MCASolver)["_sync"]
        n = self.model.n
        if not serial or (self._balls and self._fball.shape[0] != n):
            return None
        s = self.state
        cache = self.__dict__.setdefault("_work", {})
        flag = cache.get("brk_flag")
        if flag is None or flag.shape != (n,):
            flag = cache["brk_flag"] = np.zeros(n, np.uint8)
            cache["brk_rows"] = np.empty(n, np.int64)
        rows = cache["brk_rows"]
        na, nd = local_forces.break_rows(s.st, s.nbr, self.model.capacity, flag, rows)
        return rows, int(na), int(nd)

    def _local_forces_after_breaks(self, rows: np.ndarray, na: int, nd: int) -> None:
        """:meth:`_forces_after_breaks` on the rows the switches change: ebar of ``rows[:na]``,
        forces, wall and ball forces and the energy correction of ``rows[:nd]``."""
        s, m = self.state, self.model
        cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
        gpl = self._kernel_gpl  # 3D not held: an F-order stand-in (one signature)
        hh = 0.5 * (0.25 * self.dt * self.dt)
        walls, balls = bool(self._walls), bool(self._balls)
        if m.dim == 2:
            local_forces.forces_rows_2d(
                rows, na, nd, s.x, self._weight_points, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir,
                s.st, s.r0, s.epl, gpl, s.tau, s.mom, s.wp, cap, area, n_c, s.ebar, s.sig_m,
                s.sig_eq, s.f, s.trq, s.fclip, s.heal, self.mean_weights, walls, self._fwall,
                self._twall, balls, self._fball, self._inv_m, self._inv_j, self._constrained,
                hh, s.w_broken)
        else:
            kernels3d.forces_rows(
                rows, na, nd, s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl,
                gpl, s.tau, s.mom, s.wp, cap, area, n_c, s.ebar, s.sig_m, s.sig_eq, s.f,
                s.trq, s.fclip, s.heal, walls, self._fwall,
                self._twall if walls else _NO_TORQUES_3D, balls, self._fball,
                self._inv_m, self._inv_j, self._constrained, hh, s.w_broken)

    def _om2(self) -> np.ndarray:
        om = self.state.om
        return om.reshape(om.shape[0], -1)

    def _fusable(self) -> bool:
        """True when a step fuses its kicks and drift into the force pass (:meth:`step`): more
        than one Numba thread (fewer fork-joins; on one thread the separate kick and drift
        passes, which vectorise, were faster: fused 0.95x), a serial region (no halo hook) and
        no walls or balls (their forces join f after the pair forces)."""
        serial = getattr(self._sync, "__func__", None) is vars(MCASolver)["_sync"]
        return (serial and not self._walls and not self._balls
                and numba.get_num_threads() > 1)

    def step(self, n: int = 1) -> int:
        """Advance n steps; returns the number of pair sides that switched to unlinked.

        Velocity Verlet (:mod:`mca_fem.mca.motion`). In a serial region without walls or balls
        the closing half kick runs in the force pass, and so do the next step's opening kick
        and drift when no contact search or switch comes between them (kernels
        ``forces_step``; the automata with boundary conditions are redone serially in the
        unfused order): two parallel regions per step instead of 4 (2D) or 5 (3D), with the
        same arithmetic, so the same results bit for bit."""
        s, dt = self.state, self.dt
        h = 0.5 * dt
        broken = 0
        fused = self._fusable()
        if fused:
            drift = motion.kick_drift_2d if self.model.dim == 2 else self.k.kick_drift_dq
        else:
            drift = motion.kick_drift_2d if self.model.dim == 2 else motion.kick_drift_3d
        if self.e0 is None:
            self.e0 = self.total_energy()
        gov = self.__dict__.get("_governor")
        t_start = time.perf_counter() if gov is not None else 0.0
        self._stepping = True
        home, drifted = s.x, False  # drifted: this step's opening done by the last force pass
        try:
            for it in range(n):
                if not drifted:
                    if self.contacts and s.step >= self._next_search:
                        self._search_contacts()
                    drift(s.x, s.v, s.rot, s.rot_prev, s.om, s.f, s.trq, self._inv_m,
                          self._inv_j, h, dt, *(self._dq_arg() if fused else ()))
                    self._bcs(s.t + h, moved=True)
                    self._dq_after_bcs(fused)
                nxt = fused and it + 1 < n and not (self.contacts
                                                    and s.step + 1 >= self._next_search)
                self._fuse = nxt if fused else None
                try:
                    now = self._forces()
                finally:
                    self._fuse = None
                if not fused:
                    motion.kick(s.v, self._om2(), s.f, s.trq.reshape(s.trq.shape[0], -1),
                                self._inv_m, self._inv_j, h)
                drifted = nxt and not now
                if nxt and now:  # a switch: the opening kick needs the forces after it
                    s.v[:] = self._work["vc"]
                    s.om[:] = self._work["omc"]
                    s.rot[:] = s.rot_prev
                if drifted:
                    self._close_fused(s.t + dt)
                else:
                    self._bcs(s.t + dt, moved=False)
                if self._has_contacts:
                    s.w_clip[0] += dt * _power(s.fclip, self._work["vc"] if drifted else s.v)
                if now:
                    self._forces_after_breaks()
                    broken += now
                s.t += dt
                s.step += 1
        finally:
            self._stepping = False
            self._dq_fresh = False
            if fused and s.x is not home and self._work.get("x_alt") is home:
                # the positions live in the other buffer: back home
                self._work["x_alt"] = s.x
                home[:] = s.x
                s.x = home
        if gov is not None:
            gov.update(n, time.perf_counter() - t_start)
        return broken

    def _dq_arg(self) -> tuple:
        """The drift's extra argument in 3D (the incremental rotations it stores)."""
        if self.model.dim == 2:
            return ()
        self._dq_fresh = True
        return (self._scratch("dq", (self.model.n, kernels3d.DQ_FIELDS)),)

    def _dq_after_bcs(self, fused: bool) -> None:
        """Incremental rotations of the automata a boundary condition may have turned back."""
        if fused and self.model.dim == 3 and self._bc_idx.size:
            s = self.state
            self.k.dq_rows(self._bc_idx, s.rot, s.rot_prev, self._work["dq"])

    def _close_fused(self, t: float) -> None:
        """After a force pass that did the closing kick and the next opening kick and drift
        (positions in ``x_alt``): the automata with boundary conditions are redone in the
        unfused order (closing conditions at t, opening kick and drift, the conditions at
        t + dt/2), then the position buffers trade places."""
        s, w, n = self.state, self._work, self.model.n
        idx, om, omc = self._bc_idx, self._om2(), w["omc"].reshape(n, -1)
        rot, rot_prev = s.rot.reshape(n, -1), s.rot_prev.reshape(n, -1)
        if idx.size:
            motion.undo_opening(idx, s.v, om, rot, rot_prev, w["vc"], omc)
            self._bcs(t, moved=False)
            motion.kick_drift_rows(idx, s.x, w["x_alt"], s.v, rot, rot_prev, om, s.f,
                                   s.trq.reshape(n, -1), self._inv_m, self._inv_j,
                                   0.5 * self.dt, self.dt, w["vc"], omc)
        s.x, w["x_alt"] = w["x_alt"], s.x
        if idx.size:
            self._bcs(t + 0.5 * self.dt, moved=True)
            self._dq_after_bcs(True)
        self._dq_fresh = self.model.dim == 3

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

    # ------------------------------------------------------------------ energy and checks


    # ------------------------------------------------------------------ results and i/o


