"""Measurements of the element-group stepping (:mod:`mca_fem.coupling.graded`) in a coupled
scene: the elastic plate of :func:`mca_fem.scene.plate_impact` built in coupled mode, a smooth
velocity bump launched in the far field (tests, docs, :mod:`mca_fem.bench.coupling`; moved out of
the library, which must not import the application layer)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_fem.coupling.graded import COARSE_SAFETY, DEFAULT_RATIO

@dataclass
class GradedRun:
    """One run of :func:`pulse_run`: the element-group split, the steps, the energy book's
    largest and final deviation from E0 (of E0), status ``"stable"``/``"unstable"`` (|E − E0|
    > E0 or non-finite), and the FE displacement at the end (local array) [m]."""

    h_over_d: float
    k: int
    dt: float
    dt_fine: float
    fine_fraction: float
    k_auto: int
    fe_steps: int
    drift: float
    final: float
    status: str
    u: np.ndarray


def pulse_scene(h_over_d: float, tmp, *, radius: float = 2.5e-4, plate: dict | None = None):
    """The elastic plate of :func:`mca_fem.scene.plate_impact` (its disc at rest, far away in
    time), layer FE size ``h_over_d`` × d, far field 3 mm, built in coupled mode (plain step).
    ``plate``: other ``plate_impact`` geometry arguments (W, H, h, zone_w, zone_h, layer)."""
    import warnings

    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.scene import plate_impact

    sc = plate_impact(speed=1e-9, eps_crit=1.0, radius=radius, h_zone=h_over_d * 2 * radius,
                      **(plate or {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_coupled(sc, load(sc.geometry), tmp)


def launch_pulse(cs, centre=(0.010, 0.022), width: float = 3e-3) -> None:
    """A Gaussian x-velocity bump [1 m/s peak] in the FE region at ``centre`` [m] heading for
    the zone; re-initialises the coupler (the velocities projected onto the constraint)."""
    X = cs.fe.model.V.tabulate_dof_coordinates()[:, :2]
    bump = np.exp(-((X[:, 0] - centre[0]) ** 2 + (X[:, 1] - centre[1]) ** 2) / width**2)
    v = np.zeros_like(X)
    v[:, 0] = bump
    cs.fe.state.v.x.array[:] = v.ravel()
    cs.coupler.initialise()


def pulse_run(h_over_d: float, k: int | None, tmp, *, ratio: float | None = DEFAULT_RATIO,
              safety: float = 0.9, coarse_safety: float = COARSE_SAFETY,
              end_time: float = 12e-6, check: int = 5) -> GradedRun:
    """:func:`launch_pulse` in :func:`pulse_scene`, stepped to ``end_time`` [s] with element
    groups (``ratio``; None: the plain step with every cell fine) and ``k`` substeps (None:
    from the limits), the energy book checked every ``check`` FE steps."""
    cs = pulse_scene(h_over_d, tmp)
    cp = cs.coupler
    k_auto, fraction = cp.k, 1.0
    if ratio is not None:
        ok = cp.use_element_groups(ratio, safety=safety, coarse_safety=coarse_safety)
        k_auto = cp.k
        if ok and k is not None:
            cp.use_element_groups(ratio, safety=safety, k=k, coarse_safety=coarse_safety)
        fraction = cp.groups.n_fine_global / cp.groups.n_cells_global if ok else 1.0
    launch_pulse(cs)
    e0 = cp.energies()["total"]
    worst, status = 0.0, "stable"
    while cp.fe.state.t < end_time * (1 - 1e-9):
        cp.step(check)
        err = cp.energies()["total"] / e0 - 1.0
        if not math.isfinite(err) or abs(err) > 1.0:
            status = "unstable"
            break
        worst = max(worst, abs(err))
    return GradedRun(h_over_d, cp.k, cp.dt, cp.dt_fine, fraction, k_auto, cp.step_count, worst,
                     err, status, cs.fe.state.u.x.array.copy())
