"""Multi-rate coupled stepping (issue #5): the FE region at its own step Δ, the automata
subcycled k times per FE step with δ = Δ / k, the strong velocity constraint of
:mod:`.constraint` kept at every fine step.

The FE field's kinematics inside one of its steps are those of its velocity-Verlet step: the
displacement is the linear interpolation between u_n and u_{n+1} (constant velocity v_{n+½}).
The overlap automata are tied to that interpolated field at each fine step. Two ways to return
the layer's reaction to the FE (``returns``):

- ``"substep"`` (default): the constraint is the exact projection at every fine time, so the
  layer's impulse of each substep goes into the FE velocity at once (only the layer dofs change
  between FE steps; their extra displacement is added to u before the FE's own step). This is
  the impulse multiple-time-step method on the constrained system: the FE stiffness force kicks
  with Δ/2 at the FE step ends, the automata's pair forces (incl. those on the slaved layer
  automata) with δ/2 at the fine step ends, all positions drift with δ. Symplectic and
  time-reversible; k = 1 is :class:`mca_fem.coupling.CoupledSolver` (same operations).
- ``"end"`` (classic subcycling): during the substeps the layer automata are driven
  kinematically by the FE's step velocity (the FE side held fixed: infinite FE mass); the
  impulses that took are accumulated and given to the FE velocity at the end of its step, where
  the full projection closes the step. Momentum is kept; energy is not (measured, docs).

Element groups (:meth:`MultiRateSolver.use_element_groups`, :mod:`.graded`): on a graded mesh
the FE stiffness splits into the fine cells' part (the layer and the cells next to it), which
kicks with the automata at every fine step (δ/2 a_fine at each fine step end, on the fine dofs),
and the far field's, which kicks with Δ/2 at the FE step ends; every dof drifts with its
current velocity, so the far-field nodes move linearly inside a step (their kinematics
interpolated at the group boundary). The same impulse method with one more force group; k = 1
is again the common step. The book's FE kinetic term becomes ½ m (v² − (Δ/2 a + δ/2 a_fine)²).

One FE step (state between steps: compatible velocities; ``fe.state.a`` and ``mca.state.f``
hold the free forces plus the constraint force of the next opening kicks, as in the common-step
solver)::

    v̂ = v_FE + Δ/2 a_FE                      (the FE's opening kick, a copy)
    for j in 0 … k−1:
        (j > 0) μ from the mismatch of [closing kick of j−1 + opening kick of j]; the MCA part
                is carried into mca.state.f, the FE part into v̂ ("substep") or into the
                accumulated impulse ("end")
        mca.step(1)                           (kick, drift δ, forces, kick)
        û += δ (v̂ − v_FE,n+½)                 (the layer dofs' extra drift)
    fe.state.u += û; fe.step(1); fe.v += v̂ − v_FE,n+½ (or the accumulated impulse)
    exact projection at T_{n+1}; carry the next opening kicks' constraint force

Energy (the common-step book with each region's own half step)::

    E = Σ_FE ½ m (v² − (Δ/2)² a²) + Σ_MCA ½ m (v² − (δ/2)² a²) + ½ uᵀKu + W_MCA

total accelerations (constraint forces included), at the FE step times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from . import graded, layer_kernels, state_kernels
from .layer import BoxZone
from .stepper import CoupledSolver

if TYPE_CHECKING:
    from mca_fem.fem.explicit import ExplicitSolver
    from mca_fem.mca.solver import MCASolver
    
    from .constraint import VelocityConstraint
    from .layer import LayerWeights

RETURNS = ("substep", "end")
#: the fine-step drift, in smallest radii, above which a coupled state counts as unstable
#: (:meth:`MultiRateSolver.check_state`)
DRIFT_LIMIT = 5.0


def substeps(dt_far: float, dt_fine: float) -> int:
    """k = ceil(Δt_far / Δt_fine) (a relative 1e-12 of slack against round-off)."""
    return max(1, int(math.ceil(dt_far / dt_fine * (1.0 - 1e-12))))


@dataclass
class MultiRateSolver:
    """FE region at step Δ (``dt``), automata at δ = Δ / ``k`` (``dt_fine``), strong velocity
    constraint at every fine step. Build with :meth:`create`.

    Attributes: ``coupled`` (the :class:`CoupledSolver` holding regions, weights and
    constraint; its ``step`` is not used), ``k``, ``dt``, ``dt_fine``, ``returns``,
    ``mismatch_drift`` (largest constraint residual of the last fine drift of each FE step
    [m/s, rad/s]; recorded for k > 1 only, k = 1 is the common step's projection),
    ``step_count`` (FE steps).
    """

    coupled: CoupledSolver
    k: int
    dt: float
    returns: str = "substep"
    mismatch_drift: float = 0.0
    step_count: int = 0
    groups: graded.ElementGroups | None = None
    fine_crit: float = math.nan
    external_work: float = 0.0

    @classmethod
    def create(cls, fe: ExplicitSolver, mca: MCASolver, zone: BoxZone, *, k: int | None = None,
               dt: float | None = None,
               safety: float = 0.9, returns: str = "substep", fine_ratio: float | None = None,
               **kw: Any) -> "MultiRateSolver":
        """Couple two unweighted solvers (as :meth:`CoupledSolver.create`, whose keywords
        ``floor``, ``floor_energy``, ``inline_axis`` pass through).

        Args:
            dt: the FE step Δ [s]; default ``safety`` × the FE region's Δt_crit, the weighted
                one (after the layer's weights) where that is the smaller.
            k: substeps of the automata per FE step; default ceil(Δ / (safety · Δt_crit,MCA)).
                δ = Δ / k must not exceed the MCA region's Δt_crit.
            returns: ``"substep"`` or ``"end"`` (module docstring).
            fine_ratio: put the layer's elements and those up to this height ratio into the
                fine group (:meth:`use_element_groups`); then ``dt`` is ignored and ``k`` is
                the forced substep count (default: from the groups' limits).
        """
        if returns not in RETURNS:
            raise ValueError(f"returns must be one of {RETURNS}, got {returns!r}")
        if fine_ratio is not None:
            return cls._create_graded(fe, mca, zone, k, safety, returns, fine_ratio, kw)
        fe_crit, mca_crit = fe.dt_crit, mca.dt_crit  # unweighted limits (before the weights)
        auto_dt, auto_k = dt is None, k is None
        dt = safety * fe_crit if dt is None else float(dt)
        if not (math.isfinite(dt) and 0 < dt <= fe_crit):
            raise ValueError(f"dt = {dt!r} s must lie in (0, {fe_crit:.6g}] s (FE Δt_crit)")
        k = substeps(dt, safety * mca_crit) if k is None else int(k)
        if k < 1 or dt / k > mca_crit:
            raise ValueError(f"k = {k}: the fine step dt/k = {dt / max(k, 1):.6g} s must not "
                             f"exceed the MCA Δt_crit {mca_crit:.6g} s (k >= "
                             f"{substeps(dt, mca_crit)})")
        cs = CoupledSolver.create(fe, mca, zone, dt=dt / k, record=False, **kw)
        if auto_dt and safety * cs.fe.dt_crit < dt:  # the weighted layer's limit is lower
            dt = safety * cs.fe.dt_crit  # (the 3D block at h = d: 4.48e-8 s against 4.77e-8 s)
            k = substeps(dt, safety * mca_crit) if auto_k else k
            cs.dt = dt / k
        self = cls(cs, k, dt, returns)
        self.initialise()
        return self

    @classmethod
    def _create_graded(cls, fe, mca, zone, k, safety, returns, ratio, kw) -> "MultiRateSolver":
        mca_crit = mca.dt_crit  # unweighted (before the weights)
        common = safety * min(fe.dt_crit, mca_crit)
        cs = CoupledSolver.create(fe, mca, zone, dt=common, record=False, **kw)
        self = cls(cs, 1, common, returns)
        self.use_element_groups(ratio, safety=safety, k=k, mca_crit=mca_crit)
        return self

    def use_element_groups(self, ratio: float = graded.DEFAULT_RATIO, *, safety: float = 0.9,
                           k: int | None = None, mca_crit: float | None = None,
                           coarse_safety: float = graded.COARSE_SAFETY) -> bool:
        """Step the FE region in two element groups (:mod:`mca_fem.coupling.graded`): the
        layer's cells and those up to ``ratio`` × its height with the automata at δ, the rest
        (the far field) at Δ = k δ. k: default floor(Δt_crit,coarse / Δt_crit,fine) with
        Δt_crit,fine = min(FE fine group, automata) and Δ = safety · min(Δt_crit,coarse,
        k Δt_crit,fine); a forced k gives Δ = min(k · safety · Δt_crit,fine, safety ·
        Δt_crit,coarse). ``mca_crit``: the automata's unweighted limit [s] (default
        ``mca.dt_crit``). Returns False (nothing changed) when every cell is fine.

        Call after the weights are applied (on a :meth:`create`-d solver); re-initialises.
        """
        fe = self.fe
        if self.returns != "substep":
            raise ValueError("element groups need returns='substep'")
        if fe.internal_force != "matvec" or fe.rayleigh[1] != 0.0:
            raise ValueError("element groups need the stored stiffness (internal_force="
                             "'matvec') and no stiffness-proportional Rayleigh damping "
                             f"(got {fe.internal_force!r}, a1 = {fe.rayleigh[1]!r})")
        if fe.has_driven_supports:
            raise ValueError("element groups: the FE region has supports with a prescribed "
                             "velocity, whose work the split step does not book; use fixed "
                             "supports or one FE step for all cells (no fine_ratio)")
        groups = graded.split(fe.model, ratio)
        if not groups.has_coarse:
            groups.K_fine.destroy()
            groups.K_coarse.destroy()
            return False
        mca_crit = self.mca.dt_crit if mca_crit is None else float(mca_crit)
        fine_crit = min(mca_crit, groups.dt_crit_fine)
        if k is None:
            k, dt = graded.substep_count(coarse_safety * groups.dt_crit_coarse,
                                         safety * fine_crit)
        else:
            k = int(k)
            if k < 1:
                raise ValueError(f"k = {k}: the substep count must be >= 1")
            dt = min(k * safety * fine_crit, coarse_safety * groups.dt_crit_coarse)
        fe.K.destroy()
        fe.K = groups.K_coarse
        fe.dt_crit = groups.dt_crit_coarse
        self.groups, self.k, self.dt = groups, k, dt
        self.fine_crit = fine_crit
        self._fine_setup()
        self._act = None  # the active dofs now include the fine cells' dofs
        self.initialise()
        return True

    # -- shortcuts -----------------------------------------------------------------------
    @property
    def fe(self) -> ExplicitSolver:
        return self.coupled.fe

    @property
    def mca(self) -> MCASolver:
        return self.coupled.mca

    @property
    def constraint(self) -> VelocityConstraint:
        return self.coupled.constraint

    @property
    def weights(self) -> LayerWeights:
        return self.coupled.weights

    @property
    def dt_fine(self) -> float:
        return self.dt / self.k

    @property
    def H(self) -> float:
        """FE half step Δ/2 [s]."""
        return 0.5 * self.dt

    @property
    def h(self) -> float:
        """MCA half step δ/2 [s]."""
        return 0.5 * self.dt_fine

    def _mca_z(self) -> np.ndarray:
        s = self.mca.state
        return self.constraint.mca_vector(s.v, s.om)

    def _mca_kick(self) -> np.ndarray:
        """What the automata's next half kick adds to their constraint rows (δ/2 M⁻¹ F)."""
        s, c = self.mca.state, self.constraint
        return self.h * c.inv_mca * c.mca_vector(s.f, s.trq)

    def _kinematic(self, g: np.ndarray) -> np.ndarray:
        """Impulses that cancel the mismatch g with the FE held fixed (the automata driven)."""
        c = self.constraint
        inv = c.inv_mca
        return np.where(inv > 0, -g / np.where(inv > 0, inv, 1.0), 0.0)

    def _open_mismatch(self) -> np.ndarray:
        """What the next opening kicks (FE Δ/2, automata and fine elements δ/2) add to the
        constraint rows; it depends on the forces only, not on the velocities."""
        c = self.constraint
        return self._mca_kick() - c.fe_rows(self._fe_open_kick())

    def _fe_open_kick(self) -> np.ndarray:
        """The FE velocity change of the next opening kicks: Δ/2 a (+ δ/2 a_fine) (ndof,)."""
        a = self.fe.state.a.x.array
        if self.groups is None:
            return self.H * a
        return self.H * a + self.h * self._a_fine

    # -- the fine element group ------------------------------------------------------------
    def _fine_setup(self) -> None:
        """Work functions of the fine group's force: the displacement it is evaluated at and
        its acceleration (ghosted, dolfinx Functions on the FE space)."""
        import dolfinx.fem as dfem

        V = self.fe.model.V
        self._u_fine = dfem.Function(V)
        self._af_fn = dfem.Function(V)
        self._a_fine = np.zeros_like(self.fe.state.u.x.array)
        bs = V.dofmap.index_map_bs
        nodes = np.unique(V.dofmap.list[self.groups.fine].ravel())
        if V.mesh.comm.size > 1:  # an owned node of a fine cell held by other ranks only
            import dolfinx.la as dla

            mark = dfem.Function(V)  # its owner must step it with the fine group too
            mark.x.array[nodes * bs] = 1.0
            mark.x.scatter_reverse(dla.InsertMode.add)
            mark.x.scatter_forward()
            nodes = np.flatnonzero(mark.x.array[::bs] > 0)
        #: unrolled local dofs of the fine cells on any rank (the fine force reads only
        #: these), sorted
        self._fine_dofs = (nodes[:, None] * bs + np.arange(bs)).ravel()
        minv = np.where(self.fe.mass > 0, 1.0 / np.where(self.fe.mass > 0, self.fe.mass, 1.0),
                        0.0)
        minv[self.fe.constrained_dofs] = 0.0  # supports and driven dofs: no fine kick
        self._minus_minv_fine = -minv[self._fine_dofs]
        self._a_zero = np.zeros_like(self._a_fine)

    def _fine_acceleration(self, u_fine: np.ndarray) -> np.ndarray:
        """a_fine = −M⁻¹ K_fine u [m/s²] on the fine dofs (0 at supported and driven dofs) for
        the displacement ``u_fine`` [m] given on the fine dofs (both (n_fine_dofs,))."""
        fd = self._fine_dofs
        self._u_fine.x.array[fd] = u_fine
        self.groups.K_fine.mult(self._u_fine.x.petsc_vec, self._af_fn.x.petsc_vec)
        self._af_fn.x.scatter_forward()  # K_fine u on the ghosts too
        return self._af_fn.x.array[fd] * self._minus_minv_fine

    def _store_fine(self, a_fine: np.ndarray) -> None:
        """Keep the fine acceleration as a local dof vector (the book and the opening kick)."""
        self._a_fine = self._a_zero.copy()
        self._a_fine[self._fine_dofs] = a_fine

    def half_step_external_work(self) -> float:
        """The loads' work from the last drift to T_n, Δ/2 F_n · (v_n − kick) [J]: what the
        book at T_n adds to :attr:`external_work` (element groups; the FE solver's own account
        otherwise, :meth:`mca_fem.fem.ExplicitSolver.half_step_external_work`). Collective."""
        fe = self.fe
        if not fe.bcs.loads:
            return 0.0
        n = self._owned_dofs()
        v_last = fe.state.v.x.array[:n] - self._fe_open_kick()[:n]
        return self._fe_sum(self.H * float(np.dot(fe.external_force.array[:n], v_last)))

    def refresh_fine_forces(self) -> None:
        """Recompute the fine group's acceleration from the current FE displacement (after a
        state was loaded: a restart). Nothing without element groups."""
        if self.groups is not None:
            self._store_fine(self._fine_acceleration(self.fe.state.u.x.array[self._fine_dofs]))

    def _carry_open(self, mu: np.ndarray | None = None) -> None:
        """Constraint force of the next opening kicks into both regions' force arrays, from
        compatible velocities (RATTLE for a linear constraint); ``mu``: its multipliers when
        already solved for (:meth:`_one_step` solves them with the closing projection)."""
        if mu is None:
            mu = self.constraint.multipliers(self._open_mismatch())
        self.coupled.transfer.carry(mu, self.h, self.H)

    def initialise(self) -> None:
        """Set the regions to their steps, recompute the free forces, project the current
        velocities onto the constraint (not booked) and carry the first opening kicks'
        constraint force."""
        fe, mca, c = self.fe, self.mca, self.constraint
        fe.dt, mca.dt = self.dt, self.dt_fine
        fe.initialise()  # free accelerations a(u) at the FE step (the coarse group's)
        self._sync_fe()
        self.refresh_fine_forces()
        mca.compute_forces()  # free forces f(x) (drops the carried constraint force)
        g = c.mismatch(self._mca_z(), fe.state.v.x.array)
        self.coupled.transfer.correct(c.multipliers(g))
        self._carry_open()
        self.e0 = self.energies()["total"]

    def _sync_fe(self) -> None:
        """Current ghost values of the FE velocity and acceleration (the FE step updates the
        owned dofs; the constraint rows of a distributed run read ghosts). Serial: nothing."""
        serial = getattr(self, "_serial", None)
        if serial is None:  # dolfinx's mesh.comm costs µs per FE step
            serial = self._serial = self.fe.model.mesh.comm.size == 1
        if not serial:
            sync = getattr(self.constraint, "sync_fe", None)  # both in one scatter
            if sync is not None:
                sync(self.fe.state.v.x.array, self.fe.state.a.x.array)
                return
            self.fe.state.v.x.scatter_forward()
            self.fe.state.a.x.scatter_forward()

    def _active_setup(self) -> None:
        """The FE dofs whose velocity changes between FE steps (the layer's; with element
        groups also the fine cells'), the constraint restricted to them, and where the fine
        dofs sit among them."""
        c = self.constraint
        act = c.fe_dofs if self.groups is None else np.union1d(self._fine_dofs, c.fe_dofs)
        self._act = np.asarray(act, dtype=np.int32)
        self._rows_act, self._dv_act = c.on_dofs(self._act)
        self._act_arrays = (c.on_dofs_arrays(self._act)
                            if self.coupled.fused() and self.returns == "substep" else None)
        if self.groups is not None:
            self._fine_in_act = np.searchsorted(self._act, self._fine_dofs)

    # -- the step --------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance n FE steps (n·k MCA substeps)."""
        for _ in range(n):
            self._one_step()

    def check_state(self) -> str:
        """Why the current state cannot be stepped on ("" when it can): a non-finite automaton
        position or velocity or FE velocity, or an automaton whose fine-step drift |v| δ
        exceeds ``DRIFT_LIMIT`` smallest radii (an unstable run passes it tens of steps before
        its numbers overflow; a drift of one radius per step is a fast but valid scene, which
        :mod:`mca_fem.mca.validity` warns of: a 5,000 m/s disc moves 1.02 r per step). The runner
        calls it after every FE step (:class:`mca_fem.runner.steppers.CoupledStepper`): one
        Numba pass (:func:`.state_kernels.max_speed2_finite`; NumPy's five reductions took
        93 µs against a 26.9 ms step on the 3D block at h = d, and 31 µs of a 1.5 ms step on
        the Kalthoff–Winkler plate at r = 0.5 mm). Collective under MPI."""
        s, model = self.mca.state, self.mca.model
        memo = getattr(self, "_check_memo", None)
        if memo is None or memo[0] is not model:  # the model is fixed for a solver
            rad = np.asarray(model.rad)
            self._check_memo = memo = (model, float(rad.min()) if rad.size else math.inf,
                                       self.fe.model.mesh.comm)
        _, r_min, comm = memo
        v2 = state_kernels.max_speed2_finite(s.x, s.v, self.fe.state.v.x.array)
        code = 2 if v2 < 0.0 else 1 if math.sqrt(v2) * self.dt_fine > DRIFT_LIMIT * r_min else 0
        if comm.size > 1:
            from mpi4py import MPI

            code = comm.allreduce(code, op=MPI.MAX)
        if code == 2:
            return "non-finite positions or velocities"
        if code == 1:
            return (f"an automaton drifts more than {DRIFT_LIMIT:g} times the smallest radius "
                    f"{r_min:.3g} m in one fine step of {self.dt_fine:.4g} s (speed above "
                    f"{DRIFT_LIMIT * r_min / self.dt_fine:.3g} m/s): the state grows without "
                    "bound")
        return ""

    def _one_step(self) -> None:
        fe, mca = self.fe, self.mca
        if self.k == 1 and self.groups is None:  # the common step: no substep, no fine group
            mca.step(1)
            fe.step(1)
            self._sync_fe()
            self._close()
            self.step_count += 1
            return
        c = self.constraint
        fine = self.groups is not None
        if getattr(self, "_act", None) is None:  # on the first step, and after grouping
            self._active_setup()
        act, rows, dv_of = self._act, self._rows_act, self._dv_act
        if fine and fe.bcs.loads:  # the load's kick at T_n does Δ F_n · v_n (symmetric kicks)
            self.external_work += self.dt * fe.external_force.dot(fe.state.v.x.petsc_vec)
        # only the active dofs (layer; with element groups the fine cells') change between FE
        # steps: their velocity change dv and extra displacement du live on them
        v_half = fe.state.v.x.array + self.H * fe.state.a.x.array  # FE opening kick (copy)
        g_half = c.fe_rows(v_half)  # the rows' FE part at the opening velocity
        dv = np.zeros(act.size)
        du = np.zeros(act.size)
        if fine:
            fi, fd = self._fine_in_act, self._fine_dofs
            u_fine, vh_fine = fe.state.u.x.array[fd], v_half[fd]
            dv[fi] += self.h * self._a_fine[fd]  # the fine elements' opening kick
        mu_end = np.zeros(c.n_rows)
        for j in range(self.k):
            if j > 0:  # closing kick of j−1 (done) + opening kick of j (pending)
                if fine:
                    a_f = self._fine_acceleration(u_fine + (j * self.dt_fine) * vh_fine + du[fi])
                    dv[fi] += self.dt_fine * a_f
                if self._act_arrays is not None:  # one kernel: mismatch, solve, dv, carry
                    self._substep_kernel(g_half, dv)
                else:
                    g = self._mca_z() - (g_half + rows(dv)) + self._mca_kick()
                    if self.returns == "substep":
                        mu = c.multipliers(g)
                        dv += dv_of(mu)
                    else:
                        mu = self._kinematic(g)
                        mu_end += mu
                    self.coupled.transfer.carry_mca(mu, self.h)
            mca.step(1)
            if self.returns == "substep" and (j > 0 or fine):
                du += self.dt_fine * dv
            if self.k > 1 and j == self.k - 1:
                # drift residual G v_{j+½} of the last fine drift (velocity after the closing
                # kick less it), a sample per FE step
                self.mismatch_drift = max(self.mismatch_drift, self._drift_residual(g_half, dv))
        if self.returns == "substep":
            fe.state.u.x.array[act] += du
        fe.step(1)
        self._sync_fe()
        extra = dv if self.returns == "substep" else dv_of(mu_end)
        if fine:  # the fine elements' closing kick at u_{n+1}
            a_f = self._fine_acceleration(fe.state.u.x.array[fd])
            self._store_fine(a_f)
            extra[fi] += self.h * a_f
        fe.correct_velocity(act, extra)
        self._close()
        self.step_count += 1

    def _close(self) -> None:
        """The closing projection at T_{n+1} and the next opening kicks' constraint force, in
        one solve (one kernel for a serial constraint,
        :meth:`mca_fem.coupling.CoupledSolver.close_kernel`)."""
        if self.coupled.fused():
            self.coupled.close_kernel(self.h, self.H, None if self.groups is None
                                      else self._a_fine, self.h)
            return
        c = self.constraint
        if hasattr(c, "close_mismatch"):  # distributed: both right-hand sides in one gather
            s = self.mca.state
            mus = c.multipliers(c.close_mismatch(s.v, s.om, s.f, s.trq, self.fe.state.v.x.array,
                                                  self._fe_open_kick(), self.h))
        else:
            g = c.mismatch(self._mca_z(), self.fe.state.v.x.array)
            mus = c.multipliers(np.column_stack([g, self._open_mismatch()]))
        self.coupled.transfer.correct(np.ascontiguousarray(mus[:, 0]))
        self._carry_open(np.ascontiguousarray(mus[:, 1]))

    def _kernel_args(self) -> tuple:
        """(idx, v, om, f, trq, inv_mca) of the automata for :mod:`.layer_kernels` (2D views)."""
        s, c = self.mca.state, self.constraint
        n = s.v.shape[0]
        return (np.asarray(c.layer.automata, np.int64), s.v, s.om.reshape(n, -1), s.f,
                s.trq.reshape(n, -1), c.inv_mca)

    def _substep_kernel(self, g_half: np.ndarray, dv: np.ndarray) -> None:
        """:func:`.layer_kernels.substep_kick` on the active dofs (dv changed in place)."""
        Gp, Gi, Gx, Ap, Ai, Ax = self._act_arrays
        n = self.constraint.n_rows
        if getattr(self, "_sub_work", None) is None or self._sub_work[0].shape[0] != n:
            self._sub_work = tuple(np.empty((n, 1)) for _ in range(3))
        layer_kernels.substep_kick(*self._kernel_args(), self.h, g_half, Gp, Gi, Gx, dv,
                                   Ap, Ai, Ax, *self.constraint.factor.arrays, *self._sub_work)

    def _drift_residual(self, g_half: np.ndarray, dv: np.ndarray) -> float:
        """max |G v_{j+½}| after the last fine drift [m/s, rad/s]."""
        if self._act_arrays is not None:
            Gp, Gi, Gx = self._act_arrays[:3]
            rhs = np.empty((self.constraint.n_rows, 1))
            return float(layer_kernels.drift_residual(*self._kernel_args(), self.h, g_half,
                                                      Gp, Gi, Gx, dv, rhs))
        g_d = self._mca_z() - self._mca_kick() - (g_half + self._rows_act(dv))
        return float(np.abs(g_d).max(initial=0))

    # -- diagnostics -------------------------------------------------------------------------
    def energies(self) -> dict[str, float]:
        """Energy book [J] (2D: J/m) at the FE step time: FE half-step kinetic (Δ/2), MCA
        half-step kinetic (δ/2), FE strain, MCA stored, total."""
        fe = self.fe
        n = self._owned_dofs()
        m, v = fe.mass[:n], fe.state.v.x.array[:n]
        kick = self._fe_open_kick()[:n]  # Δ/2 a (+ δ/2 a_fine)
        kin_fe = self._fe_sum(0.5 * float(np.sum(m * (v * v - kick * kick))))
        strain = self._strain_energy()
        kin_mca = self.mca.kinetic_energy(half_step=True)
        el_mca = self.mca.stored_energy()
        return {"fe_kinetic": kin_fe, "fe_strain": strain, "mca_kinetic": kin_mca,
                "mca_elastic": el_mca, "total": kin_fe + strain + kin_mca + el_mca}

    def _strain_energy(self) -> float:
        """½ uᵀ K u [J] of the FE region (with element groups fe.K is the coarse part)."""
        u = self.fe.state.u.x.petsc_vec
        ku = u.duplicate()
        strain = 0.0
        for K in (self.fe.K,) if self.groups is None else (self.fe.K, self.groups.K_fine):
            K.mult(u, ku)
            strain += 0.5 * float(ku.dot(u))
        ku.destroy()
        return strain

    def _owned_dofs(self) -> int:
        """Owned unrolled FE dofs on this rank (they come first in the local arrays)."""
        dm = self.fe.model.V.dofmap
        return dm.index_map.size_local * dm.index_map_bs

    def _fe_sum(self, value):
        """Sum of a per-rank FE quantity (float or array) over the ranks."""
        comm = self.fe.model.mesh.comm
        return value if comm.size == 1 else comm.allreduce(value)

    def full_step_energy(self) -> float:
        """½ vᵀMv + strain + stored energies [J] with the full-step velocities (no half-step
        correction): the plain measure, O(Δ²) oscillating."""
        fe = self.fe
        n = self._owned_dofs()
        v = fe.state.v.x.array[:n]
        e = self.energies()
        return (self._fe_sum(0.5 * float(np.sum(fe.mass[:n] * v * v))) + e["fe_strain"]
                + self.mca.kinetic_energy(half_step=False) + e["mca_elastic"])

    def momentum(self) -> np.ndarray:
        """Linear momentum (dim,) [kg m/s] (2D: per unit thickness) of FE plus automata."""
        fe, mca = self.fe, self.mca
        dim = mca.model.dim
        n = self._owned_dofs()
        p = self._fe_sum((fe.mass[:n] * fe.state.v.x.array[:n]).reshape(-1, dim).sum(axis=0))
        v = mca.snapshot(("v",)).state.v  # the whole region (gathered when distributed)
        whole_inv_m, _ = mca.whole_model.inverse_masses()
        return p + (v / whole_inv_m[:, None]).sum(axis=0)

    def displacement_mismatch(self) -> float:
        """max |u_i − Σ N_I(x_i) u_I| over the overlap automata [m]."""
        return self.coupled.displacement_mismatch()
