"""The stable time step of an MCA model (the linearised law's eigen-solve) and the check of a
requested step against it."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from mca_fem.mca.model import MCAModel

DEFAULT_SAFETY = 0.9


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
                      dt_crit: Callable[[], float], bound_first: bool = True) -> float:
    """The step [s] a solver of ``model`` runs at: ``safety * dt_crit()`` when ``dt`` is None,
    else ``dt`` checked (finite, > 0, and <= dt_crit() unless ``allow_unsafe``; with
    ``bound_first`` a step below the cheap Gershgorin bound needs no eigen-solve, so
    ``dt_crit`` is called only when needed; without it, for a ``dt_crit`` already known,
    ``dt_crit`` is asked at once). Raises ValueError with the ratio to the limit."""
    if dt is None:
        return safety * dt_crit()
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
    if bound_first and dt <= model_safe_time_step(model):  # below a bound: no eigen-solve
        return float(dt)
    crit = dt_crit()
    if dt > crit and not allow_unsafe:
        raise ValueError(
            f"dt = {dt:.6g} s exceeds the stable limit dt_crit = {crit:.6g} s of this "
            f"model (ratio {dt / crit:.3f}); use dt <= dt_crit or allow_unsafe=True")
    return float(dt)
