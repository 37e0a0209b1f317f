"""Is a run still inside the range the automata's laws are written for?

Checked at record points (vectorised over the pairs and automata, no kernel), three measures:

``step strain``
    the largest pair strain increment per step, ``|v_j - v_i| dt / r0`` over the pairs in use
    (linked and contact). The laws are incremental: the fracture criteria are checked once per
    step, the tangential law and friction integrate the slip per step, a contact's C1 onset
    (``contact_onset`` e_s = 2e-3 by default) is meant to be crossed over several steps, and
    the contact search assumes that no automaton moves more than a quarter of its radius
    between two searches. Limit :data:`STEP_STRAIN_MAX`.
``contact overlap``
    the deepest contact overlap ``r_i + r_j - |x_j - x_i|`` over the smaller radius. The contact
    law is a small-strain law of two touching automata; an overlap of a tenth of the radius
    (pair strain -5 %) is far past it. Limit :data:`OVERLAP_MAX`.
``stress``
    ``max(sigma_eq, |sigma_m|)`` of an automaton against its material's scale: a tenth of E
    (an elastic strain of order 10 %, beyond the small-strain law), or ten times the strength of
    a stress or Drucker--Prager fracture criterion when that is lower. Limit
    :data:`STRESS_OVER_E_MAX`, :data:`STRESS_OVER_STRENGTH_MAX`.

The disc impact of ``mca-fem demo`` (20 m/s) stays within a fifth of every limit; a disc at
5,000 m/s passes all three in its first microsecond (tests/scenes/test_validity_warnings.py).
"""

from __future__ import annotations

import numpy as np

from mca_fem.mca import params as P

__all__ = ["STEP_STRAIN_MAX", "OVERLAP_MAX", "STRESS_OVER_E_MAX", "STRESS_OVER_STRENGTH_MAX",
           "RangeWarning", "measures", "RangeWatch"]

STEP_STRAIN_MAX = 0.02  #: pair strain increment per step [-]
OVERLAP_MAX = 0.1  #: contact overlap over the smaller radius [-]
STRESS_OVER_E_MAX = 0.1  #: automaton stress over Young's modulus [-]
STRESS_OVER_STRENGTH_MAX = 10.0  #: automaton stress over a stress / Drucker-Prager strength [-]

KINDS = ("step strain", "contact overlap", "stress")


class RangeWarning(UserWarning):
    """A run left the range the automata's laws are valid for (one per kind and run)."""


def measures(solver) -> dict[str, tuple[float, float]]:
    """The three measures of a solver's current state (its local rows: owned and ghosts of a
    distributed region): kind -> (value, limit ratio value / limit) [-]; ``stress`` in Pa.
    """
    s, m = solver.state, solver.model
    cap = m.capacity
    used = np.flatnonzero(s.st != P.FREE)
    rows = used // cap
    nbr = s.nbr[used]
    out: dict[str, tuple[float, float]] = {}
    if used.size:
        dv = s.v[nbr] - s.v[rows]
        rel = np.sqrt((dv * dv).sum(axis=1)) * solver.dt / s.r0[used]
        step = float(rel.max())
        cont = s.st[used] == P.CONTACT
        over = 0.0
        if cont.any():
            i, j = rows[cont], nbr[cont]
            d = s.x[j] - s.x[i]
            gap = np.sqrt((d * d).sum(axis=1)) - (m.rad[i] + m.rad[j])
            over = float(max(0.0, (-gap / np.minimum(m.rad[i], m.rad[j])).max()))
    else:
        step = over = 0.0
    out["step strain"] = (step, step / STEP_STRAIN_MAX)
    mat = m.mat[m.mid]
    limit = STRESS_OVER_E_MAX * mat[:, P.E]
    crit = mat[:, P.CRIT]
    strength = np.where(crit == P.CRIT_STRESS, mat[:, P.CRIT_A],
                        np.where(crit == P.CRIT_DRUCKER_PRAGER, mat[:, P.CRIT_B], np.inf))
    limit = np.minimum(limit, STRESS_OVER_STRENGTH_MAX * strength)
    stress = np.maximum(s.sig_eq, np.abs(s.sig_m))
    if stress.size:
        k = int(np.argmax(stress / limit))
        out["stress"] = (float(stress[k]), float(stress[k] / limit[k]))
    else:
        out["stress"] = (0.0, 0.0)
    out["contact overlap"] = (over, over / OVERLAP_MAX)
    return out


def _message(kind: str, value: float, ratio: float, t: float) -> str:
    where = f"at t = {t:.4g} s"
    if kind == "step strain":
        return (f"the automata move too far per step {where}: a pair strain increment of "
                f"{value:.3g} per step ({ratio:.3g} x the {STEP_STRAIN_MAX:g} the incremental "
                "laws are valid for: contact onset, friction and fracture are resolved per "
                "step); the impact is too fast for the step: use a smaller mca.safety or a "
                "slower impact")
    if kind == "contact overlap":
        return (f"contacts overlap by {value:.3g} of the automaton radius {where} "
                f"({ratio:.3g} x the {OVERLAP_MAX:g} the small-strain contact law is valid "
                "for): the bodies pass into each other")
    return (f"automaton stress up to {value:.4g} Pa {where} ({ratio:.3g} x the limit of the "
            f"laws: {STRESS_OVER_E_MAX:g} E, or {STRESS_OVER_STRENGTH_MAX:g} x a stress "
            "strength): far beyond the small-strain elastic law and the material's strength")


class RangeWatch:
    """One warning per kind and run when a record point finds a measure above its limit.

    ``check(solver, comm)`` (collective when ``comm`` is given: every rank calls it at the same
    record point) returns the new messages and issues each as a :class:`RangeWarning`;
    ``messages`` lists every message so far (for the run's summary).
    """

    def __init__(self, messages: list[str] | None = None):
        self.messages: list[str] = list(messages or [])
        self.warned: set[str] = {k for k in KINDS for msg in self.messages
                                 if msg.startswith(_message(k, 0, 0, 0)[:18])}

    def check(self, solver, comm=None) -> list[str]:
        import warnings

        got = measures(solver)
        names = list(KINDS)
        vals = np.array([[got[k][1] for k in names], [got[k][0] for k in names]])
        if comm is not None and comm.size > 1:
            from mpi4py import MPI

            # elementwise over the ranks (the object allreduce would compare whole arrays)
            comm.Allreduce(MPI.IN_PLACE, vals, op=MPI.MAX)
            ratios, values = vals[0], vals[1]
        else:
            ratios, values = vals[0], vals[1]
        new = []
        for k, name in enumerate(names):
            if ratios[k] > 1.0 and name not in self.warned:
                self.warned.add(name)
                msg = _message(name, float(values[k]), float(ratios[k]), solver.state.t)
                self.messages.append(msg)
                new.append(msg)
                warnings.warn(msg, RangeWarning, stacklevel=3)
        return new
