"""Boundary conditions on groups of automata (fixed, velocity, force, spring, dashpot): the
groups, their checks and the per-step tables :func:`mca_fem.mca.motion.apply_bcs` reads."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from mca_fem.mca import motion
from mca_fem.mca import params as P

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

History = Callable[[float], float]


_BC_KINDS = {"fixed": P.BC_FIXED, "velocity": P.BC_VELOCITY, "force": P.BC_FORCE,
             "spring": P.BC_SPRING, "dashpot": P.BC_DASHPOT}


@dataclass
class BoundaryGroup:
    """A boundary group of a region (:func:`new_group`): its ``name``, ``kind`` (a
    ``params.BC_*`` code), ``value`` (dim,) (velocity or force vector; spring or dashpot
    constant in ``value[0]``) and ``history`` (time factor, None: 1)."""

    name: str
    kind: int
    value: np.ndarray
    history: History | None

    def scale(self, t: float) -> float:
        """The time factor of the group's value at time ``t`` [s] (1 without a history)."""
        return 1.0 if self.history is None else float(self.history(t))


def new_group(n: int, dim: int, bc_of: np.ndarray, groups: list[BoundaryGroup],
              automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
              history: History | None = None,
              name: str | None = None) -> tuple[np.ndarray, BoundaryGroup]:
    """The checked automata indices (M,) int64 and the record of a new boundary group (see
    :meth:`BoundaryConditions.add_bc`) for a region of ``n`` automata in ``dim`` dimensions
    whose automata already belong to the groups ``bc_of`` (n,) (−1: none) of ``groups``."""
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
    return idx, BoundaryGroup(name or f"{kind}-{len(groups)}", code, vec, history)


class BoundaryConditions:
    """Boundary-condition groups of :class:`mca_fem.mca.solver.MCASolver` (a mixin: the solver's
    ``model``, ``state``, ``dt`` and inverse masses)."""

    def add_bc(self, automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
               history: History | None = None,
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
        idx, group = new_group(self.model.n, self.model.dim, self._bc_of, self._groups,
                               automata, kind, value, history, name)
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
