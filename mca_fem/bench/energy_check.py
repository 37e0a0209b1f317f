"""Stepping a coupled solver with energy checks: the stability criterion shared by the strip map
(:mod:`mca_fem.bench.stability`) and its FE-size and layer-width axes
(:mod:`mca_fem.bench.stability_axes`).

A run is **unstable** when the energy book E (the solver's ``energies()["total"]``, in its own
energy unit: only ratios to E0 are used) is non-finite or |E − E0| > ``GROWTH`` · E0 at a check, or when a
step raises; else stable.
"""

from __future__ import annotations

import math

import numpy as np

GROWTH = 1.0  # unstable when |E - E0| > GROWTH * E0


def advance(s, steps: int, check: int) -> tuple[str, int, float, str]:
    """Step the coupled solver ``s`` (``step(n)``, ``energies()``, ``e0``) ``steps`` FE steps,
    checking the energy book every ``check`` FE steps.

    Returns (status "stable" | "unstable", FE steps done, residual, note): the residual is the
    largest |E − E0| / E0 over the checks (at the failing check for an unstable run; inf when E
    is non-finite or a step raised), the note says why a run is unstable ("" when stable).
    """
    e0, done, worst = float(s.e0), 0, 0.0
    with np.errstate(all="ignore"):
        while done < steps:
            n = min(check, steps - done)
            try:
                s.step(n)
                e = float(s.energies()["total"])
            except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as err:
                return "unstable", done + n, math.inf, f"{type(err).__name__}: {err}"[:120]
            done += n
            res = abs(e - e0) / e0
            if not math.isfinite(res):
                return "unstable", done, math.inf, "non-finite energy"
            worst = max(worst, res)
            if res > GROWTH:
                return "unstable", done, res, f"|E - E0| > {GROWTH:g} E0"
    return "stable", done, worst, ""


def displacements(s) -> np.ndarray:
    """The coupled solver ``s``'s displacements at the current time as one vector [m]: the FE
    dofs (``s.fe.state.u``, dim x nodes) then the automata displacements x − x0 (N x dim,
    row-major), copied."""
    m = s.mca
    return np.concatenate([s.fe.state.u.x.array.copy(),
                           (m.state.x - np.asarray(m.model.x0)).ravel()])
