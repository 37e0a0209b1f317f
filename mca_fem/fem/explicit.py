"""Explicit elastodynamics: central difference in velocity-Verlet form on a lumped-mass model.

One step (u_n, v_n, a_n) -> n+1, Δt fixed:

    v_{n+1/2} = v_n + Δt/2 a_n                (half kick; prescribed velocities imposed)
    u_{n+1}   = u_n + Δt v_{n+1/2}             (drift)
    a_{n+1}   = M^-1 [f_ext(t_{n+1}) − K u_{n+1} − C v_{n+1/2}]   (C: dashpots + Rayleigh)
    v_{n+1}   = v_{n+1/2} + Δt/2 a_{n+1}       (half kick; prescribed velocities imposed)

K u is one PETSc mat-vec with the stored stiffness (default; ``internal_force='assemble'``
assembles the precompiled form into a reused vector). Energies: the half-step energy
E_{n+1/2} = ½ v_{n+1/2}ᵀ M v_{n+1/2} + ½ u_nᵀ K u_{n+1} is conserved exactly by the undamped,
unforced scheme; with forces F_n (external, reactions, damping) E_{n+1/2} − E_{n−1/2} =
½ Δt F_n · (v_{n+1/2} + v_{n−1/2}), which is how the works are booked. Δt_crit: see
:mod:`mca_fem.fem.stable`; the default step is SAFETY · Δt_crit.

Contacts (``contacts=``, e.g. :class:`mca_fem.fem.rigid_contact.RigidContact`): ``drift`` after
the FE drift, ``add_forces`` in the force pass, ``kick`` after the last half kick; ``omega2()``
joins ω_max² in Δt_crit; ``energies.rigid`` is their half-step energy (bodies' kinetic + stored
contact), ``energies.impactor_work`` the work of their prescribed motions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from petsc4py import PETSc

from . import stable
from .bcs import BC, resolve
from .model import ElasticModel

#: Default safety factor on Δt_crit (exact for the linear lumped system to SLEPc's 1e-8): 0.9
#: leaves room for the coupled layer's stiffness, the dashpot bound and geometric nonlinearity.
SAFETY = 0.9


def _round_down(x: float, digits: int) -> float:
    """x rounded down to ``digits`` significant digits: the default step is then the same on
    every rank count (Δt_crit itself differs between partitions at SLEPc's 1e-8 tolerance)."""
    e = math.floor(math.log10(x)) - digits + 1
    return math.floor(x / 10.0**e) * 10.0**e


@dataclass
class State:
    """u [m], v [m/s], a [m/s^2] (dolfinx Functions on model.V), time t [s], step count."""

    u: object
    v: object
    a: object
    t: float = 0.0
    step: int = 0

    @classmethod
    def zeros(cls, model: ElasticModel) -> "State":
        import dolfinx.fem as fem

        return cls(*(fem.Function(model.V, name=n) for n in ("u", "v", "a")))


@dataclass
class Energies:
    """Energy accounts [J] at the half step t_{n+1/2} (totals over all ranks).

    ``half_step`` is the scheme's conserved energy; ``balance`` = half_step + absorbed −
    external_work − support_work (constant to round-off for linear models). Full-step kinetic
    and strain energies: :meth:`ExplicitSolver.full_step_energies` and the history.
    """

    half_step: float = 0.0
    external_work: float = 0.0
    support_work: float = 0.0
    absorbed: float = 0.0
    rigid: float = 0.0  # contacts: half-step kinetic energy of their bodies + stored contact
    impactor_work: float = 0.0  # contacts: work of the bodies moving at a prescribed velocity

    @property
    def balance(self) -> float:
        return (self.half_step + self.rigid + self.absorbed - self.external_work
                - self.support_work - self.impactor_work)


@dataclass
class RunResult:
    """Outcome of :meth:`ExplicitSolver.run`: status 'ok' or 'unstable', steps done, time."""

    status: str
    steps: int
    t: float
    message: str = ""


@dataclass
class _Work:
    """Work vectors (PETSc) of the stepper."""

    f: object
    ku: object
    tmp: object
    fext: object
    fdamp: object
    v_prev: object
    extras: dict = field(default_factory=dict)


class ExplicitSolver:
    """Explicit elastodynamics of an :class:`ElasticModel` with supports and loads.

    Args:
        model: the FE model.
        bcs: supports and loads (:mod:`mca_fem.fem.bcs` records), by group name.
        dt: time step [s]; default SAFETY * dt_crit. A step above SAFETY * dt_crit raises
            ``ValueError`` unless ``allow_unsafe``; then growth/NaN stops the run cleanly.
        rayleigh: (a0 [1/s], a1 [s]) of the Rayleigh damping C = a0 M + a1 K.
        internal_force: 'matvec' (stored K, default), 'assemble' (form into a vector) or
            'corotational' (finite rotations, P1: :mod:`mca_fem.fem.corotational`).
        track_energy: book the energy accounts every step (a few dot products).
        contacts: force hooks on the boundary (:class:`mca_fem.fem.rigid_contact.RigidContact`),
            attached here; their frequency bound enters Δt_crit.
    """

    def __init__(self, model: ElasticModel, bcs: Sequence[BC] = (), *, dt: float | None = None,
                 safety: float = SAFETY, allow_unsafe: bool = False,
                 rayleigh: tuple[float, float] = (0.0, 0.0), internal_force: str = "matvec",
                 track_energy: bool = True, contacts: Sequence = ()):
        if internal_force not in ("matvec", "assemble", "corotational"):
            raise ValueError(f"internal_force must be 'matvec', 'assemble' or 'corotational', "
                             f"got {internal_force!r}")
        if not (0 < safety <= 1):
            raise ValueError(f"safety factor must be in (0, 1], got {safety}")
        self.model = model
        self.bcs = resolve(model, bcs)
        self.rayleigh = tuple(float(x) for x in rayleigh)
        self.internal_force = internal_force
        self.track_energy, self.book_half_step = track_energy, True  # coupled runs: no half_step
        self.allow_unsafe = allow_unsafe
        self.K = model.assemble_stiffness()
        self.m = model.lumped_mass()
        self.minv = self.m.copy()
        self.minv.reciprocal()
        self._corot = None
        if internal_force == "corotational":  # finite rotations (fem/corotational.py)
            from .corotational import Corotational

            self._corot = Corotational(model)
        self.contacts = tuple(contacts)
        for c in self.contacts:
            c.attach(model, self.m)
        self.safety = safety
        self.dt_crit = self.critical_dt()
        self.dt = self._check_dt(dt)
        self.state = State.zeros(model)
        self.energies = Energies()
        self.history: list[tuple[float, ...]] = []
        self._w = _Work(*(self.m.duplicate() for _ in range(6)))
        self._fixed, self._driven = self._split_constraints()
        self._form_int = None
        self.initialise()

    # -- set-up -------------------------------------------------------------------------
    def critical_dt(self) -> float:
        """Δt_crit [s] of this model (no safety factor), including damping and the contacts'
        frequency bound (ω² ≤ ω_K² + Σ ω_c²: the eigenvalues of a sum of symmetric matrices).
        Within :func:`stable.proving_step` (serial) a proven lower bound of it when one covers
        that step (no eigen-solve; ``limit_is_bound`` then True)."""
        dash, (a0, a1) = self.bcs.dashpot, self.rayleigh
        eta = 0.0 if dash is None else stable.max_damping_rate(dash, self.m)

        def limit(omega: float) -> float:
            if self.contacts:
                omega = math.sqrt(omega**2 + sum(c.omega2() for c in self.contacts))
            return stable.critical_dt(omega, a0 + a1 * omega**2 + eta)

        step, self.limit_is_bound = stable.step_to_prove(), True
        if step is not None and self.model.mesh.comm.size == 1:
            for omega in stable.frequency_bounds(self.K, self.m):
                if self.safety * limit(omega) >= step:
                    return limit(omega)
        self.limit_is_bound = False
        return limit(stable.max_frequency(self.K, self.m))

    def reassemble(self) -> None:
        """Rebuild K, the lumped mass and Δt_crit after ``model.alpha`` (or the mesh) changed;
        the state is kept, the step is re-checked against the new limit."""
        self.K.destroy()
        self.K = self.model.assemble_stiffness()
        self.m = self.model.lumped_mass()
        self.minv = self.m.copy()
        self.minv.reciprocal()
        self._w.extras.pop("m_local", None)
        if self._corot is not None:
            self._corot.update_alpha()
        self.dt_crit = self.critical_dt()
        self.dt = self._check_dt(self.dt)
        self.compute_acceleration(self.state.t, self._w.v_prev)

    def _check_dt(self, dt: float | None) -> float:
        safe = self.safety * self.dt_crit
        if dt is None:
            return _round_down(safe, 6)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
        if dt > safe and not self.allow_unsafe:
            raise ValueError(
                f"dt = {dt:.6g} s exceeds the safe step {safe:.6g} s (= {self.safety} x "
                f"dt_crit = {self.dt_crit:.6g} s); pass allow_unsafe=True to run anyway"
            )
        return float(dt)

    def _split_constraints(self):
        cs = self.bcs.constraints
        free = [c.history is None and c.motion is None and not np.any(c.values) for c in cs]
        fixed = [c.dofs for c, f in zip(cs, free) if f]
        driven = [c for c, f in zip(cs, free) if not f]
        fx = np.unique(np.concatenate(fixed)) if fixed else np.zeros(0, np.int32)
        return fx.astype(np.int32), driven

    @property
    def driven_supports(self) -> tuple:
        """The support records (``dofs``, ``values``, ``history``) of a driven velocity."""
        return tuple(self._driven)

    @property
    def has_driven_supports(self) -> bool:
        """True when a support prescribes a non-zero or timed velocity (``support_work``)."""
        return bool(self._driven)

    @property
    def external_force(self) -> PETSc.Vec:
        """PETSc Vec (the lumped mass's layout) of the loads f_ext(t) [N; N/m in 2D] at the
        last :meth:`compute_acceleration` (unset without loads)."""
        return self._w.fext

    @property
    def previous_velocity(self) -> PETSc.Vec:
        """PETSc Vec of v_{n−½} [m/s] (the velocity of the last drift): the damping force and
        the works of the next step use it; a checkpoint stores it."""
        return self._w.v_prev

    @property
    def initial_energy(self) -> float:
        """Full-step kinetic plus strain energy [J; J/m in 2D] at :meth:`initialise`."""
        return self._e0

    @initial_energy.setter
    def initial_energy(self, value: float) -> None:
        self._e0 = float(value)

    @property
    def constrained_dofs(self) -> np.ndarray:
        """Local unrolled dofs (incl. ghosts) with a support or a prescribed velocity."""
        return np.unique(np.concatenate([self._fixed] + [c.dofs for c in self._driven]))

    def set_initial(self, u0: np.ndarray | float | None = None,
                    v0: np.ndarray | float | None = None, t0: float = 0.0) -> None:
        """Set u(t0) [m] and v(t0) [m/s] (arrays over the local dofs incl. ghosts, or None)."""
        s = self.state
        for fn, val in ((s.u, u0), (s.v, v0)):
            fn.x.array[:] = 0.0 if val is None else val
        s.t, s.step = float(t0), 0
        self.initialise()

    def initialise(self) -> None:
        """Impose the supports on the state, compute a(t) and reset the energy accounts."""
        s, w = self.state, self._w
        self._impose(s.v, s.t)
        s.u.x.array[self._fixed] = 0.0
        self.compute_acceleration(s.t, s.v.x.petsc_vec)
        u, v = s.u.x.petsc_vec, s.v.x.petsc_vec
        v.copy(w.v_prev)
        w.v_prev.axpy(-0.5 * self.dt, s.a.x.petsc_vec)  # v_{-1/2}
        kin, strain = self._kinetic(v), self._strain(u)
        # E_{-1/2} = ½ v_{-1/2} M v_{-1/2} + ½ u_{-1} K u_0 with u_{-1} = u_0 - Δt v_{-1/2}
        e_half = self._kinetic(w.v_prev) + strain - 0.5 * self.dt * w.ku.dot(w.v_prev)
        for c in self.contacts:
            c.start(self.dt)
        self.energies = Energies(half_step=e_half, rigid=self._rigid_half())
        self._e0 = kin + strain + sum(c.kinetic() + c.stored() for c in self.contacts)
        self.history = [self._row(s.t)]

    # -- the step from named pieces --------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance n steps of Δt."""
        for _ in range(n):
            self._one_step()

    def _one_step(self) -> None:
        s, dt = self.state, self.dt
        u, v, a = s.u.x.petsc_vec, s.v.x.petsc_vec, s.a.x.petsc_vec
        self.half_kick(v, a, s.t + 0.5 * dt)
        if self.track_energy:
            self._book_works(v)
        self.drift(u, v)
        if self.track_energy and self.book_half_step:
            self._half_step_energy(u, v)
        for c in self.contacts:  # their bodies' half kick and drift; the work of the moving
            self.energies.impactor_work += c.drift(dt, s.t + dt)
        s.t += dt
        s.step += 1
        v.copy(self._w.v_prev)  # v_{n+1/2}: damping force and works of the next step
        self.compute_acceleration(s.t, v)
        self.half_kick(v, a, s.t)
        if self.contacts:
            for c in self.contacts:
                c.kick(dt)
            self.energies.rigid = self._rigid_half()

    def _rigid_half(self) -> float:
        return sum(c.half_step_energy() for c in self.contacts)

    def half_kick(self, v: PETSc.Vec, a: PETSc.Vec, t: float) -> None:
        """v += Δt/2 a, then prescribed velocities at time t [s]."""
        v.axpy(0.5 * self.dt, a)
        self._impose(self.state.v, t)

    def drift(self, u: PETSc.Vec, v: PETSc.Vec) -> None:
        """u += Δt v."""
        u.axpy(self.dt, v)

    def compute_acceleration(self, t: float, v_half: PETSc.Vec) -> None:
        """The force pass: ``state.a`` = M⁻¹ (f_ext(t) − K u − C v_half) [m/s²] at the current
        displacement ``state.u``, zero at constrained dofs; also sets :attr:`external_force`.

        Args:
            t: time [s] of the loads' histories.
            v_half: PETSc Vec of the velocity [m/s] the damping force acts on (v_{n+½}).
        """
        w, s = self._w, self.state
        self._internal(s.u, w.ku)
        w.f.set(0.0)
        if self.bcs.loads:
            self._external(t, w.fext)
            w.f.axpy(1.0, w.fext)
        w.f.axpy(-1.0, w.ku)
        if self.contacts:
            self._contact_forces(t)
            w.f.axpy(1.0, w.extras["fc"])
        if self._damped():
            self._damping(v_half, w.fdamp)
            w.f.axpy(-1.0, w.fdamp)
        s.a.x.petsc_vec.pointwiseMult(w.f, self.minv)
        if self.track_energy:
            self._store_free_accel()
        s.a.x.array[self._fixed] = 0.0
        for c in self._driven:
            s.a.x.array[c.dofs] = 0.0

    def _contact_forces(self, t: float) -> None:
        """The contacts' nodal forces at the current u into the work vector ``extras['fc']``
        (owned dofs; one collective per contact)."""
        w = self._w
        if "fc" not in w.extras:
            w.extras["fc"] = self.m.duplicate()
            w.extras["fc_buf"] = np.zeros(w.extras["fc"].getLocalSize())
        buf = w.extras["fc_buf"]
        buf[:] = 0.0
        u_own = self.state.u.x.array[: buf.size]
        for c in self.contacts:
            c.add_forces(t, u_own, buf)
        w.extras["fc"].setArray(buf)

    def _strain(self, u) -> float:
        """Strain energy [J] at the displacement of the last force pass (``w.ku`` = its
        internal force): ½ uᵀKu, or the corotational Σ W_e."""
        if self._corot is not None:
            return self._corot.strain_energy()
        return 0.5 * self._w.ku.dot(u)

    def _internal(self, u, out) -> None:
        if self._corot is not None:
            self._corot.force(u, out)
            return
        if self.internal_force == "matvec":
            self.K.mult(u.x.petsc_vec, out)
            return
        import dolfinx.fem as fem
        import dolfinx.fem.petsc as fpetsc
        from petsc4py import PETSc

        if self._form_int is None:
            self._form_int = fem.form(self.model.stiffness_form(u=u))
        u.x.scatter_forward()
        with out.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(out, self._form_int)
        out.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    def _external(self, t: float, out) -> None:
        out.set(0.0)
        for load in self.bcs.loads:
            out.axpy(1.0 if load.history is None else float(load.history(t)), load.vec)

    def _damped(self) -> bool:
        return self.bcs.dashpot is not None or any(self.rayleigh)

    def _damping(self, v, out) -> None:
        """out = (C_dash + a0 M + a1 K) v."""
        a0, a1 = self.rayleigh
        out.set(0.0)
        if self.bcs.dashpot is not None:
            self.bcs.dashpot.mult(v, out)
        if a0:
            tmp = self._w.tmp
            tmp.pointwiseMult(self.m, v)
            out.axpy(a0, tmp)
        if a1:
            tmp = self._w.tmp
            self.K.mult(v, tmp)
            out.axpy(a1, tmp)

    def _impose(self, v_fn, t: float) -> None:
        arr = v_fn.x.array
        arr[self._fixed] = 0.0
        for c in self._driven:
            arr[c.dofs] = self._prescribed(c, t)

    def _prescribed(self, c, t: float) -> np.ndarray:
        """The velocities [m/s] the driven constraint ``c`` prescribes at time t [s]."""
        if c.motion is not None:  # a position-dependent motion (bcs.Rotation)
            return c.motion(t, self.dt)
        return c.values * (1.0 if c.history is None else float(c.history(t)))

    def half_step_external_work(self, h: float) -> float:
        """h f_ext(t_n) · v_{n−½} [J] with v_{n−½} = v_n − h a_n: what the load does from the half
        step to t_n in the trapezoidal account. ``external_work`` books F_n · (u_{n+1} − u_{n−1})/2
        at each step (the account of the staggered measure at t_{n−½}); a measure taken at t_n,
        ½ m (v_n² − h² a_n²), needs this term added (and its value at the start taken off).
        0 without loads. Collective under MPI."""
        if not self.bcs.loads:
            return 0.0
        s, w = self.state, self._w
        w.tmp.waxpy(-h, s.a.x.petsc_vec, s.v.x.petsc_vec)
        return h * w.fext.dot(w.tmp)

    def half_step_support_work(self) -> float:
        """The driven supports' work [J; J/m in 2D] from the half step t_{n−½} to t_n, for a
        measure taken at t_n (:meth:`half_step_external_work` for the supports).

        ``support_work`` books ½ Δt r_n · (v_{n+½} + v_{n−½}) at each step, the account of the
        half-step measure (to t_{n+½} after the step to t_{n+1}). The measure at t_n,
        ½ m (v_n² − h² a_n²) on the free dofs and ½ m g(t_n)² on the driven ones (h = Δt/2,
        g the prescribed velocity), differs from the half-step one by what this returns:
        ``h g(t_n − h) · (−M a_free,n) + ½ m (g(t_n)² − g(t_n − h)²)`` summed over the owned
        driven dofs (≈ h g · r). 0 without driven supports; collective under MPI."""
        total = 0.0
        if self._driven:
            nown = self.model.V.dofmap.index_map.size_local * self.model.V.dofmap.index_map_bs
            m, t, h = self._mass_view(), self.state.t, 0.5 * self.dt
            for c, ma in zip(self._driven, self._w.extras.get("ma", [])):
                own = c.dofs < nown
                d = c.dofs[own]
                g_now, g_half = self._prescribed(c, t)[own], self._prescribed(c, t - h)[own]
                total += float(h * np.dot(g_half, -ma[own])
                               + 0.5 * np.dot(m[d], g_now * g_now - g_half * g_half))
        comm = self.model.mesh.comm
        if comm.size == 1:
            return total
        from mpi4py import MPI

        return comm.allreduce(total, op=MPI.SUM)

    # -- coupling hooks ----------------------------------------------------------------------
    def correct_velocity(self, dofs: np.ndarray, dv: np.ndarray) -> None:
        """v[dofs] += dv [m/s] (local unrolled dofs incl. ghosts; the coupling's constraint step).

        Call after :meth:`step`; supports stay imposed (their entries are reset to the support).
        """
        self.state.v.x.array[dofs] += dv
        self._impose(self.state.v, self.state.t)

    @property
    def mass(self) -> np.ndarray:
        """Lumped masses [kg] per local unrolled dof incl. ghosts, shape (n_local*dim,)."""
        return self._mass_local()

    def _mass_local(self) -> np.ndarray:
        with self.m.localForm() as loc:
            return loc.array.copy()

    # -- energies ------------------------------------------------------------------------------
    def _kinetic(self, v) -> float:
        t = self._w.tmp
        t.pointwiseMult(self.m, v)
        return 0.5 * t.dot(v)

    def _store_free_accel(self) -> None:
        """Keep M a at driven dofs (owned) before zeroing: the reactions need it."""
        if not self._driven:
            return
        arr = self.state.a.x.array
        self._w.extras["ma"] = [arr[c.dofs] * self._mass_view()[c.dofs] for c in self._driven]

    def _mass_view(self) -> np.ndarray:
        if "m_local" not in self._w.extras:
            self._w.extras["m_local"] = self._mass_local()
        return self._w.extras["m_local"]

    def _book_works(self, v_half) -> None:
        """Works of the forces F_n at t_n over the step: ½ Δt F_n · (v_{n+1/2} + v_{n−1/2})."""
        w, e, dt = self._w, self.energies, self.dt
        w.tmp.waxpy(1.0, v_half, w.v_prev)  # v_{n+1/2} + v_{n-1/2}
        if self.bcs.loads:
            e.external_work += 0.5 * dt * w.fext.dot(w.tmp)
        if self._damped():
            e.absorbed += 0.5 * dt * w.fdamp.dot(w.tmp)
        if self._driven:
            e.support_work += self._support_work(v_half)

    def _support_work(self, v_half) -> float:
        """Work of the reactions r = M (v_{n+1/2} − v_{n−1/2})/Δt − M a_free at the owned driven
        dofs (summed over the ranks; serially no collective)."""
        w = self._w
        if "own" not in w.extras:  # each driven constraint's owned dofs (mask, dofs), once
            nown = self.model.V.dofmap.index_map.size_local * self.model.V.dofmap.index_map_bs
            w.extras["own"] = [(c.dofs < nown, c.dofs[c.dofs < nown]) for c in self._driven]
        vh, vp, m = self.state.v.x.array, w.v_prev.getArray(readonly=True), self._mass_view()
        total = 0.0
        for (own, d), ma in zip(w.extras["own"], w.extras.get("ma", [])):
            r = m[d] * (vh[d] - vp[d]) / self.dt - ma[own]
            total += 0.5 * self.dt * float(np.dot(r, vh[d] + vp[d]))
        comm = self.model.mesh.comm
        return total if comm.size == 1 else comm.allreduce(total)

    def _half_step_energy(self, u_new, v_half) -> None:
        e, w = self.energies, self._w
        if self._corot is not None:  # W(u_n) + ½ f_n·(u_{n+1} − u_n): ½ u_n K u_{n+1} if linear
            e.half_step = (self._kinetic(v_half) + self._corot.strain_energy()
                           + 0.5 * self.dt * w.ku.dot(v_half))
            return
        ku_old_dot = w.ku.dot(u_new)  # ½ u_n K u_{n+1}
        e.half_step = self._kinetic(v_half) + 0.5 * ku_old_dot

    def full_step_energies(self) -> tuple[float, float]:
        """(kinetic ½ vMv, strain ½ uKu) [J] of the current full-step state."""
        s = self.state
        return self._kinetic(s.v.x.petsc_vec), self._strain(s.u.x.petsc_vec)

    def _row(self, t: float) -> tuple[float, ...]:
        e = self.energies
        kin, strain = self.full_step_energies()
        rigid_kin = sum(c.kinetic() for c in self.contacts)
        contact = sum(c.stored() for c in self.contacts)
        return (t, kin, strain, e.half_step, e.external_work, e.support_work, e.absorbed,
                rigid_kin, contact, e.rigid, e.impactor_work)

    def energy_table(self) -> dict[str, np.ndarray]:
        """The recorded energy history as columns [s or J] (see ``HISTORY_COLUMNS``)."""
        h = np.array(self.history, dtype=float).reshape(-1, len(self.HISTORY_COLUMNS))
        return {name: h[:, k] for k, name in enumerate(self.HISTORY_COLUMNS)}

    #: kinetic, strain: the FE's full-step energies; rigid_kinetic, contact: the contacts'
    #: bodies' kinetic and the stored contact energy (full step); rigid: their half-step sum
    HISTORY_COLUMNS = ("t", "kinetic", "strain", "half_step", "external_work", "support_work",
                       "absorbed", "rigid_kinetic", "contact", "rigid", "impactor_work")

    # -- runs ------------------------------------------------------------------------------------
    def run(self, steps: int, *, record_every: int = 0, check_every: int = 50,
            on_failure: Callable[[ExplicitSolver], object] | None = None) -> RunResult:
        """Run ``steps`` steps; append an energy row every ``record_every`` steps (0: never).

        Every ``check_every`` steps u and v are checked for NaN/inf and for growth (full-step
        energy > 1e3 x the energy put in); then the run stops with status 'unstable', the
        state left as it is, and ``on_failure(self)`` is called (e.g. to write a checkpoint).
        """
        for k in range(1, steps + 1):
            self._one_step()
            if record_every and k % record_every == 0:
                self.history.append(self._row(self.state.t))
            if check_every and k % check_every == 0:
                msg = self._instability()
                if msg:
                    if on_failure is not None:
                        on_failure(self)
                    return RunResult("unstable", k, self.state.t, msg)
        return RunResult("ok", steps, self.state.t)

    def _instability(self) -> str:
        s = self.state
        nu, nv = s.u.x.petsc_vec.norm(), s.v.x.petsc_vec.norm()
        if not (math.isfinite(nu) and math.isfinite(nv)):
            return f"NaN/inf in the state at step {s.step} (t = {s.t:.6g} s)"
        kin, strain = self.full_step_energies()
        kin += sum(c.kinetic() + c.stored() for c in self.contacts)
        e = self.energies
        # the kinematic bodies' work of the next step too: it is booked with the step's
        # starting force, one step after their first touch put energy in
        scale = (abs(self._e0) + abs(e.external_work) + abs(e.support_work)
                 + abs(e.impactor_work) + self.dt * sum(c.power() for c in self.contacts)
                 + 1e-300)
        if kin + strain > 1e3 * scale:
            return (f"energy grew to {kin + strain:.3g} J (> 1e3 x {scale:.3g} J put in) at "
                    f"step {s.step}: dt = {self.dt:.4g} s vs dt_crit = {self.dt_crit:.4g} s")
        return ""
