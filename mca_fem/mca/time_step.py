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


def lattice_step(model: MCAModel) -> float | None:
    """The step [s] of the model's lattice (:func:`mca_fem.mca.lattice_limit.lattice_time_step`,
    a Bloch analysis of one cell, no safety factor), or None where it does not stand for the
    model: coupling weights other than 1 on the masses, radii or rotational inertias other than
    the packing's, an automaton with more than N_c pairs, or a material with ν > 0.45."""
    from mca_fem.mca.lattice_limit import lattice_time_step

    pk = model.packing
    w = model.wi if getattr(model, "wm", None) is None else model.wm
    if w is not None and not np.all(w == 1.0):
        return None
    if not np.all(model.rad == pk.radius):
        return None
    factor = 0.5 if model.dim == 2 else 0.4
    if not np.allclose(model.inertia, factor * model.mass * pk.radius**2, rtol=1e-12, atol=0):
        return None
    if model.bonds.size and np.bincount(model.bonds.ravel(), minlength=model.n).max() > pk.n_c:
        return None
    used = [model.materials[k] for k in np.unique(model.mid)]
    return lattice_time_step(pk.kind, used, model.c_moment, pk.radius)


def model_critical_time_step(model: MCAModel, method: str = "auto") -> float:
    """Stable step [s] of the model's linearised law (translations and rotations together, the
    coupling weights on the masses), no safety factor.

    ``method``: ``"lattice"`` the lattice's own limit (:func:`lattice_step`; ValueError where
    it does not apply), ``"eigen"`` the body's eigen-solve, ``"auto"`` (default) the lattice's
    limit where it applies, else the eigen-solve. The lattice's limit lies at 1.0008–1.2 × the
    body's λ_max on the bodies measured (free faces, holes; Δt 0.04–9 % below the eigen-solve's;
    tests/mca/test_lattice_limit.py) and costs < 0.2 s once per material. A body of several
    materials is the exception: it can be unstable at the lattice's step of its fastest
    material (glass/steel: stable at 0.99–0.995 of it; open, docs/theory-mca.md "Several
    materials"), so keep its safety at or below the default 0.9.

    The eigen-solve: power iteration refined by Lanczos. Large models use the matrix-free
    operator (memory O(pairs) instead of O(nnz K)) and a Lanczos tolerance of 1e-4 on
    lambda_max; the Ritz value is a lower bound of lambda_max, so the step is reduced by that
    tolerance to stay on the safe side."""
    from mca_fem.mca.stable_step import critical_time_step

    if method not in ("auto", "lattice", "eigen"):
        raise ValueError(f"method must be 'auto', 'lattice' or 'eigen', got {method!r}")
    if method != "eigen":
        dt = lattice_step(model)
        if dt is not None:
            return dt
        if method == "lattice":
            raise ValueError("the lattice's limit does not apply to this model (weights, radii, "
                             "inertias, more than N_c pairs, or nu > 0.45): use method='eigen'")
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
