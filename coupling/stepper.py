"""The coupled FEM + MCA step (common step, k = 1), serial.

One step, each region by its own velocity-Verlet pieces, then the transfer::

    fe.step(1); mca.step(1)       # half-kick, drift, forces, half-kick (each region unconstrained)
    constrain()                   # μ from the mismatch of the kicked velocities; correct both

The opening half-kick of the next step must also keep the velocities compatible before the
drift. For a constant linear constraint the impulse it needs equals the force part μ_f of the
closing correction (RATTLE for linear constraints), so that force μ_f / h is added to the
regions' force/acceleration arrays (``mca.state.f``, ``trq``; ``fe.state.a``) after the
correction and used by their next opening kick; the regions' force passes overwrite it.

Energy of the coupled system at t_n (the half-step measure velocity Verlet conserves)::

    E = Σ ½ m (v_n² − h² a_n²) + W_FE(u_n) + W_MCA(x_n) − W_μ,     h = Δt/2

with the total accelerations (constraint forces included) and the multipliers' work
W_μ = Σ μ · G v_{n+½} (zero for an exact projection; booked to show it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import layer_kernels, layer_p1, layer_p1_3d, layer_rows2d
from .constraint import VelocityConstraint
from .transfer import ConstraintTransfer
from .layer import (BoxZone, LayerWeights, apply_weights, balance_inline_pairs, build_layer_map,
                    compute_weights)

_EMPTY = np.zeros(0)

if TYPE_CHECKING:
    from mca_fem.fem.explicit import ExplicitSolver
    from mca_fem.mca.solver import MCASolver


@dataclass
class StepRecord:
    """Per-step mismatch norms [m/s, rad/s, max abs over the constraint rows]: ``predicted``
    after the unconstrained kicks, ``half`` left after the opening kick (before the drift),
    ``after`` left after the correction."""

    predicted: float
    half: float
    after: float


@dataclass
class CoupledSolver:
    """FE region + MCA region + strong velocity constraint in the overlap, common step Δt.

    Build with :meth:`create`. Attributes: ``fe`` (:class:`mca_fem.fem.ExplicitSolver`),
    ``mca`` (:class:`mca_fem.mca.solver.MCASolver`), ``weights``, ``constraint``, ``dt`` [s],
    ``w_multiplier`` (multipliers' work [J]), ``records`` (one :class:`StepRecord` per step when
    ``record=True``), ``transfer`` (the :class:`ConstraintTransfer` of the multipliers into
    both regions).
    """

    fe: object
    mca: object
    weights: LayerWeights
    constraint: VelocityConstraint
    dt: float
    record: bool = True
    w_multiplier: float = 0.0
    records: list = field(default_factory=list)
    step_count: int = 0
    transfer: ConstraintTransfer = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.transfer = ConstraintTransfer(self.constraint, self.fe, self.mca)

    @classmethod
    def create(cls, fe: ExplicitSolver, mca: MCASolver, zone: BoxZone, *, dt: float | None = None,
               safety: float = 0.9,
               floor: float = 1e-3, floor_energy: bool = False, inline_axis: int | None = None,
               record: bool = True) -> "CoupledSolver":
        """Couple two unweighted solvers (built before the weights change their masses).

        Args:
            fe: ExplicitSolver of the FE region (P1; its mesh stops at the pure-MCA zone).
            mca: MCASolver of the automata (zone plus overlap).
            zone: pure-MCA zone and overlap width.
            dt: common step [s]; default ``safety`` × the smaller of the two regions' Δt_crit.
            floor: mass-weight floor of the overlap automata (:func:`compute_weights`).
            inline_axis: for a slab layer whose α varies along this axis only, balance the
                weights of the pairs along the kink lines (:func:`balance_inline_pairs`).
        """
        dt_lim = min(fe.dt_crit, mca.dt_crit)
        dt = safety * dt_lim if dt is None else float(dt)
        if not (math.isfinite(dt) and 0 < dt <= dt_lim):
            raise ValueError(f"dt = {dt!r} s must lie in (0, {dt_lim:.6g}] s (the smaller "
                             f"region limit: FE {fe.dt_crit:.6g} s, MCA {mca.dt_crit:.6g} s)")
        fe.dt = mca.dt = dt
        weights = compute_weights(fe.model, mca.model, mca.state, zone, floor, floor_energy)
        if inline_axis is not None:
            balance_inline_pairs(weights, mca.model, mca.state, inline_axis)
        apply_weights(weights, fe, mca)
        idx = np.flatnonzero(weights.overlap)
        layer = build_layer_map(fe.model, np.asarray(mca.model.x0)[idx], idx, weights.cells[idx])
        inv_m, inv_j = mca.model.inverse_masses()
        kinematic = mca.constrained[idx]
        minv = np.where(fe.mass > 0, 1.0 / fe.mass, 0.0)
        minv[fe.constrained_dofs] = 0.0
        con = VelocityConstraint(layer, np.where(kinematic, 0.0, inv_m[idx]),
                                 np.where(kinematic, 0.0, inv_j[idx]), minv, mca.model.dim)
        self = cls(fe, mca, weights, con, dt, record)
        self.initialise()
        return self

    # -- pieces -------------------------------------------------------------------------
    @property
    def h(self) -> float:
        return 0.5 * self.dt

    def _z(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.mca.state
        return self.constraint.mca_vector(s.v, s.om), self.fe.state.v.x.array

    def _force_mismatch(self) -> np.ndarray:
        """g_f = h G M⁻¹ F: the mismatch the current forces' half kick makes."""
        s, c = self.mca.state, self.constraint
        acc = c.inv_mca * c.mca_vector(s.f, s.trq)
        return self.h * (acc - c.fe_rows(self.fe.state.a.x.array))

    def _force_part(self) -> tuple[np.ndarray, np.ndarray]:
        """(g_f, μ_f): mismatch h G M⁻¹ F of the current forces and the impulse cancelling it."""
        g_f = self._force_mismatch()
        return g_f, self.constraint.multipliers(g_f)

    def _carry(self, mu_f: np.ndarray) -> None:
        """Add the constraint force μ_f / h to the regions' force arrays (next opening kick)."""
        self.transfer.carry(mu_f, self.h, self.h)
        self._mu_f = mu_f

    def initialise(self) -> None:
        """Project the current velocities onto the constraint (initial condition, not booked)
        and set the carried constraint force for the first opening kick."""
        g = self.constraint.mismatch(*self._z())
        self.transfer.correct(self.constraint.multipliers(g))
        _, mu_f = self._force_part()
        self._carry(mu_f)
        self.e0 = self.energies()["total"]

    def fused(self) -> bool:
        """Whether :meth:`constrain` runs as one kernel (:func:`.layer_kernels.close_step`):
        a serial constraint (:class:`VelocityConstraint`) on a one-process FE region (and
        C-contiguous automata arrays, written in place)."""
        c = self.constraint
        if getattr(self, "_fused_for", None) is not c:
            s = self.mca.state
            self._fused = (isinstance(c, VelocityConstraint)
                           and self.fe.model.mesh.comm.size == 1
                           and all(a.flags.c_contiguous for a in (s.v, s.om, s.f, s.trq)))
            self._fused_for = c
        return self._fused

    def close_kernel(self, h_mca: float, h_fe: float, a_fine: np.ndarray | None = None,
                     h_fine: float = 0.0, record: bool = False) -> tuple:
        """The closing constraint step of a serial coupled step in one kernel call
        (:func:`.layer_kernels.close_step`): project the velocities onto the constraint and
        carry the next opening kicks' constraint force (automata half step ``h_mca``, FE
        ``h_fe``, the fine group's acceleration ``a_fine`` (ndof,) [m/s²] with ``h_fine`` [s]
        when element groups step the layer). Returns (multipliers' work [J], max |g|,
        max |g − g_f|, max |g_after|) and keeps μ_f in :attr:`mu_f`."""
        c, s = self.constraint, self.mca.state
        if getattr(self, "_work", None) is None or self._work[0] is not c:
            n = c.n_rows
            self._work = (c, np.asarray(c.layer.automata, np.int64), np.empty((n, 2)),
                          np.empty((n, 2)), np.empty((n, 2)))
        _, idx, rhs, y, mus = self._work[:5]
        st = self.fe.state
        fa = getattr(self, "_fe_arrays", None)
        if fa is None or fa[0] is not st.v or fa[1] is not st.a:  # dolfinx's x costs µs
            fa = self._fe_arrays = (st.v, st.a, st.v.x.array, st.a.x.array)
        n_auto = s.v.shape[0]
        p3 = c.p1_3d_arrays
        if p3 is not None:  # 3D: the cell form in one pass per side of the solve (.layer_p1_3d)
            if len(self._work) < 6:
                self._work += (np.empty((p3[5].size, 5)),)
            mf = self._mu_f  # replaced in place by the kernel: an array of its own
            if not (mf.base is None and mf.flags.c_contiguous and mf.dtype == np.float64):
                mf = self._mu_f = np.array(mf, dtype=np.float64)
            if mf.size != c.n_rows:
                raise ValueError(f"carried impulses of {mf.size} rows for a layer of {c.n_rows}")
            return layer_p1_3d.close_step_3d(
                idx, s.v, s.om.reshape(n_auto, -1), s.f, s.trq.reshape(n_auto, -1), fa[2],
                fa[3], _EMPTY if a_fine is None else a_fine, *p3, h_mca, h_fe, h_fine, mf, rhs,
                self._work[5], record)
        p1 = c.p1_arrays
        if p1 is not None:  # Woodbury with G read from the layer's cells (.layer_p1)
            if len(self._work) < 6:
                self._work += (np.empty((p1[5].size, 5)),)
            out = layer_p1.close_step_p1(
                idx, s.v, s.om.reshape(n_auto, -1), s.f, s.trq.reshape(n_auto, -1), fa[2],
                fa[3], _EMPTY if a_fine is None else a_fine, *p1, h_mca, h_fe, h_fine,
                self._mu_f, rhs, self._work[5], mus, record)
            self._mu_f = mus[:, 1].copy()
            return out
        r2 = c.rows2d_arrays
        if r2 is not None:  # 2D Woodbury, G by automata (.layer_rows2d): the CSR kernel's floats
            if len(self._work) < 6:
                self._work += (np.empty((r2[4].size, 5)),)
            out = layer_rows2d.close_step_2d(
                idx, s.v, s.om.reshape(n_auto, -1), s.f, s.trq.reshape(n_auto, -1), fa[2],
                fa[3], _EMPTY if a_fine is None else a_fine, *r2, h_mca, h_fe, h_fine,
                self._mu_f, rhs, self._work[5], mus, record)
            self._mu_f = mus[:, 1].copy()
            return out
        wb = c.woodbury_arrays
        if wb is not None:  # Woodbury: two passes over G, two sweeps over K's factor
            if len(self._work) < 6:
                self._work += (np.empty((wb[5].size, 5)),)
            out = layer_kernels.close_step_woodbury(
                idx, s.v, s.om.reshape(n_auto, -1), s.f, s.trq.reshape(n_auto, -1), fa[2],
                fa[3], _EMPTY if a_fine is None else a_fine, *wb, h_mca, h_fe, h_fine,
                self._mu_f, rhs, self._work[5], mus, record)
            self._mu_f = mus[:, 1].copy()
            return out
        out = layer_kernels.close_step(
            idx, s.v, s.om.reshape(n_auto, -1), s.f, s.trq.reshape(n_auto, -1), fa[2], fa[3],
            _EMPTY if a_fine is None else a_fine, *c.kernel_arrays, h_mca, h_fe, h_fine,
            self._mu_f, *c.factor.arrays, rhs, y, mus, record)
        self._mu_f = mus[:, 1].copy()
        return out

    @property
    def mu_f(self) -> np.ndarray:
        """The carried impulses μ_f [N s] (rows,) of the next opening kicks (the 3D kernel
        overwrites this array in place at the next closing step: copy it to keep it)."""
        return self._mu_f

    def constrain(self) -> StepRecord | None:
        """Correct both regions' velocities after their closing kicks; book the work."""
        if self.fused():
            work, g, g_half, after = self.close_kernel(self.h, self.h, record=self.record)
            self.w_multiplier += work
            return StepRecord(g, g_half, after) if self.record else None
        c = self.constraint
        g = c.mismatch(*self._z())
        g_f = self._force_mismatch()
        mus = c.multipliers(np.column_stack([g, g_f]))  # both in one pass through the factor
        mu, mu_f = np.ascontiguousarray(mus[:, 0]), np.ascontiguousarray(mus[:, 1])
        g_half = g - g_f  # G v_{n+1/2}: what the opening kick left
        self.w_multiplier += float(np.dot(mu + self._mu_f, g_half))
        self.transfer.correct(mu)
        self._carry(mu_f)
        if not self.record:  # the diagnostics cost a product and three reductions
            return None
        after = c.mismatch(*self._z())
        return StepRecord(float(np.abs(g).max(initial=0.0)), float(np.abs(g_half).max(initial=0.0)),
                          float(np.abs(after).max(initial=0.0)))

    def step(self, n: int = 1) -> None:
        """Advance n common steps."""
        for _ in range(n):
            self.fe.step(1)
            self.mca.step(1)
            rec = self.constrain()
            self.step_count += 1
            if self.record:
                self.records.append(rec)

    # -- diagnostics ----------------------------------------------------------------------
    def energies(self) -> dict[str, float]:
        """Coupled energy book [J] (2D: J/m) at t_n: FE and MCA half-step kinetic, FE strain,
        MCA stored, multipliers' work, total (= the four energies) and balance (total − W_μ)."""
        fe, h = self.fe, self.h
        m = fe.mass
        v, a = fe.state.v.x.array, fe.state.a.x.array
        kin_fe = 0.5 * float(np.sum(m * (v * v - h * h * a * a)))
        if getattr(fe, "_corot", None) is not None:  # finite rotations: Σ W_e at u_n
            strain = fe.full_step_energies()[1]
        else:
            u = fe.state.u.x.petsc_vec
            ku = u.duplicate()
            fe.K.mult(u, ku)
            strain = 0.5 * float(ku.dot(u))
            ku.destroy()
        kin_mca = self.mca.kinetic_energy(half_step=True)
        el_mca = self.mca.stored_energy()
        total = kin_fe + strain + kin_mca + el_mca
        return {"fe_kinetic": kin_fe, "fe_strain": strain, "mca_kinetic": kin_mca,
                "mca_elastic": el_mca, "multiplier_work": self.w_multiplier, "total": total,
                "balance": total - self.w_multiplier}

    def displacement_mismatch(self) -> float:
        """max |u_i − Σ N_I(x_i) u_I| over the overlap automata [m]."""
        idx, m = self.constraint.layer.automata, self.mca
        u_l = m.state.x[idx] - np.asarray(m.model.x0)[idx]
        return self.constraint.displacement_mismatch(u_l, self.fe.state.u.x.array)
