"""The stable time step of an MCA model (the linearised law's eigen-solve) and the check of a
requested step against it."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from mca_fem.mca.model import MCAModel

DEFAULT_SAFETY = 0.9


MATRIX_FREE_ABOVE = 20_000  # automata: above this the stable step uses the matrix-free operator

#: a body of several materials takes its eigen-solve's exact limit times (1 - BELOW_EXACT): the
#: exact limit is marginal for velocity Verlet (omega dt = 2: a double eigenvalue -1, the top
#: mode grows linearly) and near it the top mode's displacement is 1/sqrt(1 - (omega dt/2)^2)
#: times its velocity's (x 22 here), so small motion turns nonlinear. Measured over 3,000 steps
#: of small random motion at f x the dense eigen-solve's limit: a glass/steel FCC block grows
#: 0.5 % at f = 0.9999, 2 % at 0.99995, 46 % at 0.99999; at 0.999 it holds to 4e-5 (one glass
#: hex body: blown up at 1.0, 0.3 % at 0.999997). A body of one material keeps the lattice's
#: limit, which lies 4e-4 to 3e-2 below the body's own.
BELOW_EXACT = 1e-3


def _elastic_class(model: MCAModel) -> np.ndarray:
    """(N,) int: each automaton's class of elastic constants (G, λ, ρ): materials that differ
    only in strength, yield or friction share a class (the linearised law cannot tell them
    apart)."""
    from mca_fem.mca import params as P

    keys = model.mat[:, [P.G, P.LAM, P.RHO]]
    _, cls = np.unique(keys, axis=0, return_inverse=True)
    return np.asarray(cls).ravel()[model.mid]


def interface_bonds(model: MCAModel) -> int:
    """The number of the model's bonds that join automata of different elastic constants
    (G, λ, ρ): where there is none, the linearised law is block-diagonal by material."""
    if not model.bonds.size:
        return 0
    cls = _elastic_class(model)
    b = np.asarray(model.bonds)
    return int(np.count_nonzero(cls[b[:, 0]] != cls[b[:, 1]]))


def _linearised(model: MCAModel, matrix_free: bool = False):
    """Stiffness (assembled, or matrix-free) and weighted lumped mass of the linearised law.
    Elastically one material: that material's law (:mod:`mca_fem.mca.linear`). Several: each
    automaton's own constants, the pairs between two materials as the kernels join them, each
    automaton's own mass and inertia (:mod:`mca_fem.mca.linear_mixed`). The mass carries the
    mass weight (``model.wm``, else ``wi``)."""
    wm = model.wi if getattr(model, "wm", None) is None else model.wm
    w = np.concatenate([np.repeat(wm, model.dim), np.repeat(wm, model.n_rot)])
    if np.unique(_elastic_class(model)).size > 1:
        from mca_fem.mca import params as P
        from mca_fem.mca.linear_mixed import mixed_stiffness

        tab = model.mat[model.mid]
        kmat = mixed_stiffness(model.x0, model.bonds, model.packing, tab[:, P.G],
                               tab[:, P.LAM], model.c_moment, matrix_free=matrix_free)
        mass = np.concatenate([np.repeat(model.mass, model.dim),
                               np.repeat(model.inertia, model.n_rot)])
        return kmat, mass * w
    from mca_fem.mca.linear import linear_stiffness, lumped_mass, stiffness_operator

    mat = model.materials[int(model.mid[0])]
    build = stiffness_operator if matrix_free else linear_stiffness
    kmat = build(model.x0, model.bonds, model.packing, mat, model.c_moment)
    mass = lumped_mass(model.packing, mat)
    return kmat, mass * w


def lattice_step(model: MCAModel) -> float | None:
    """The step [s] of the model's lattice (:func:`mca_fem.mca.lattice_limit.lattice_time_step`,
    a Bloch analysis of one cell, no safety factor), or None where it does not stand for the
    model: coupling weights other than 1 on the masses, radii or rotational inertias other than
    the packing's, an automaton with more than N_c pairs, a material with ν > 0.45, or a bond
    between two materials of different elastic constants (:func:`interface_bonds`).

    Several materials and no such bond: the body's linearised law is block-diagonal by
    material, its spectrum the union of its one-material parts', each below its material's
    lattice limit, so the largest of these limits bounds it. A bond between two materials
    joins automata that keep their own mass with pair constants between the two materials'
    (:mod:`mca_fem.mca.linear_mixed`): the interface's modes can lie above every material's
    lattice limit (measured lambda_max of a bonded two-material block over the larger lattice
    limit, hex and FCC: glass/steel 1.0033, 1.0076; steel on a soft light material of the
    same wave speed 1.136, 1.260), and the body's own eigen-solve gives its limit
    (docs/theory-mca.md, "Several materials")."""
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
    if interface_bonds(model):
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
    tests/mca/test_lattice_limit.py) and costs < 0.2 s once per material. A body whose bonds
    join two materials takes the eigen-solve of its own law (each automaton's constants and
    mass, :mod:`mca_fem.mca.linear_mixed`) times 1 − :data:`BELOW_EXACT`: stable at it and
    unstable 1 % above it, where the largest lattice limit was unstable (glass/steel) or
    11 % too long (steel on a soft light material, FCC; docs/theory-mca.md "Several
    materials").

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
                             "inertias, more than N_c pairs, nu > 0.45, or bonds between two "
                             "materials): use method='eigen'")
    mixed = np.unique(_elastic_class(model)).size > 1
    below = 1.0 - BELOW_EXACT if mixed else 1.0  # x 1.0 is exact: one material as before
    if model.n > MATRIX_FREE_ABOVE:
        tol = 1e-4
        return (critical_time_step(*_linearised(model, matrix_free=True), tol=tol) * (1 - tol)
                * below)
    if mixed:  # its Ritz value's error (tol 1e-4) lies well inside BELOW_EXACT
        return critical_time_step(*_linearised(model), tol=1e-4) * below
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
