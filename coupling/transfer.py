"""The constraint's impulses into both regions: the one transfer object of the common-step
(:class:`mca_fem.coupling.stepper.CoupledSolver`), multi-rate
(:class:`mca_fem.coupling.multirate.MultiRateSolver`) and distributed
(:class:`mca_fem.coupling.distributed.DistributedConstraint`) couplers.

A multiplier vector μ [N s] (one entry per constraint row) acts on the automata through the
solver's public entry points (:meth:`mca_fem.mca.solver.MCASolver.correct_velocities`,
:meth:`~mca_fem.mca.solver.MCASolver.add_forces`) and on the FE layer dofs through
:meth:`mca_fem.fem.ExplicitSolver.correct_velocity` and the acceleration array. The constraint
may be the serial :class:`mca_fem.coupling.constraint.VelocityConstraint` or the distributed one:
both give ``corrections``, ``impulses``, ``fe_dofs`` and ``on_dofs``.
"""

from __future__ import annotations

import numpy as np


class ConstraintTransfer:
    """Velocity corrections and carried constraint forces of the multipliers μ.

    Args:
        constraint: the velocity constraint (serial or distributed).
        fe: the :class:`mca_fem.fem.ExplicitSolver` of the FE region.
        mca: the :class:`mca_fem.mca.solver.MCASolver` (or parallel) of the automata.
    """

    def __init__(self, constraint, fe, mca):
        self.constraint, self.fe, self.mca = constraint, fe, mca
        self._dv_on_layer = None

    @property
    def automata(self) -> np.ndarray:
        """(L,) int64: the overlap automata (local rows) the constraint acts on."""
        return self.constraint.layer.automata

    @property
    def fe_dofs(self) -> np.ndarray:
        """(n,) int32: the local unrolled FE dofs any constraint row touches (sorted)."""
        return self.constraint.fe_dofs

    def fe_dv(self, mu: np.ndarray) -> np.ndarray:
        """−(M⁻¹ G_FEᵀ μ) on :attr:`fe_dofs` [m/s]: the FE part of the correction by μ."""
        if self._dv_on_layer is None:  # the constraint is fixed once built
            self._dv_on_layer = self.constraint.on_dofs(self.fe_dofs)[1]
        return self._dv_on_layer(mu)

    def correct_mca(self, mu: np.ndarray) -> None:
        """The automata's velocities and spins += M⁻¹ Gᵀ μ."""
        dv, dom = self.constraint.corrections(mu)
        self.mca.correct_velocities(self.automata, dv, dom)

    def correct(self, mu: np.ndarray) -> None:
        """Both regions' velocities += M⁻¹ Gᵀ μ (the FE supports stay imposed)."""
        self.correct_mca(mu)
        self.fe.correct_velocity(self.fe_dofs, self.fe_dv(mu))

    def carry_mca(self, mu: np.ndarray, h: float) -> None:
        """The impulse μ on the automata as the force μ / h [N] of their next opening kick
        (half step ``h`` [s])."""
        f, t = self.constraint.impulses(mu)
        self.mca.add_forces(self.automata, f / h, t / h)

    def carry_fe(self, mu: np.ndarray, h: float) -> None:
        """The impulse μ on the FE layer dofs as the acceleration of their next opening kick
        (half step ``h`` [s]): ``fe.state.a`` += −M⁻¹ G_FEᵀ μ / h."""
        self.fe.state.a.x.array[self.fe_dofs] += self.fe_dv(mu) / h

    def carry(self, mu: np.ndarray, h_mca: float, h_fe: float) -> None:
        """:meth:`carry_mca` and :meth:`carry_fe` (each region's own half step)."""
        self.carry_mca(mu, h_mca)
        self.carry_fe(mu, h_fe)
