"""Measurements of the multi-rate coupled stepping (:mod:`mca_fem.coupling.multirate`): the
energy/stability runs of a smooth pulse in the conforming strip and the P-packet transmission at
k substeps (tests and docs; moved out of the library)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_fem.coupling.multirate import MultiRateSolver

@dataclass
class EnergyRun:
    """One energy/stability run of :func:`energy_run`: book drift of E0 (largest |E − E0|/E0
    at the check points, and at the end), momentum change (of |p0|), the largest constraint
    residual during the drifts (of the peak velocity), status ``"stable"`` or ``"unstable"``
    (|E − E0| > E0 or non-finite: the step it happened at is ``steps``)."""

    k: int
    returns: str
    dt: float
    dt_fine: float
    steps: int
    drift: float
    final: float
    momentum: float
    mismatch: float
    mca_share: float
    status: str
    seconds: float


def pulse_strip(layout, k: int, *, dt: float | None = None, returns: str = "substep",
                material=None) -> MultiRateSolver:
    """The conforming strip of :mod:`.scenes` (plane strain) with the smooth P-like velocity
    pulse of the common-step energy test (Gaussian in x centred at column 4, width 4 columns,
    a 0.3 transverse part), as a :class:`MultiRateSolver` with k substeps."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.materials import STEEL
    from mca_fem.mca.solver import MCASolver

    from mca_fem.coupling.scenes import strip_fe_mesh, strip_mca_model

    material = STEEL if material is None else material
    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(layout), material, plane="strain"))
    mca = MCASolver(strip_mca_model(layout, material))
    s = MultiRateSolver.create(fe, mca, layout.zone(), k=k, dt=dt, inline_axis=0,
                               returns=returns)
    X = fe.model.V.tabulate_dof_coordinates()[:, :2]
    bump = np.exp(-(((X[:, 0] - layout.x(4)) / (4 * layout.dx)) ** 2))
    v = np.zeros_like(X)
    v[:, 0] = bump
    v[:, 1] = 0.3 * bump * np.sin(X[:, 1] / layout.height * np.pi)
    fe.state.v.x.array[:] = v.ravel()
    s.initialise()
    return s


def energy_run(layout, k: int, steps: int, *, dt: float | None = None,
               returns: str = "substep", check: int = 50) -> EnergyRun:
    """Run :func:`pulse_strip` for ``steps`` FE steps, checking the energy book every
    ``check`` steps."""
    import time

    t0 = time.perf_counter()
    s = pulse_strip(layout, k, dt=dt, returns=returns)
    e0, p0 = s.e0, s.momentum()
    vmax = float(np.abs(s.fe.state.v.x.array).max())
    worst, done, status = 0.0, 0, "stable"
    while done < steps:
        n = min(check, steps - done)
        s.step(n)
        done += n
        e = s.energies()["total"]
        err = abs(e - e0) / e0
        if not math.isfinite(err) or err > 1.0:
            status = "unstable"
            break
        worst = max(worst, err)
    book = s.energies()
    dp = float(np.abs(s.momentum() - p0).max() / max(np.abs(p0).max(), 1e-300))
    return EnergyRun(k, returns, s.dt, s.dt_fine, done, worst, (book["total"] - e0) / e0, dp,
                     s.mismatch_drift / vmax, (book["mca_kinetic"] + book["mca_elastic"]) / e0,
                     status, time.perf_counter() - t0)


def measure_pwave_multirate(lam_d: float, k: int, *, dt: float | None = None,
                            returns: str = "substep", radius: float = 5e-4, rows: int = 8,
                            layer: int = 4, mca: int = 6, cycles: float = 2.0,
                            strain: float = 1e-6, material=None):
    """:func:`mca_fem.bench.waves.measure_pwave` with the coupled run multi-rate (FE at
    ``dt``, default the common step of the strip, automata at dt / k); the all-FE reference
    advances with the FE step. Returns a :class:`mca_fem.bench.waves.Transmission`."""
    from mca_fem.materials import STEEL

    from mca_fem.bench import waves

    def couple(fe, mcas, lay):
        step = 0.9 * min(fe.dt_crit, mcas.dt_crit) if dt is None else dt
        return MultiRateSolver.create(fe, mcas, lay.zone(), k=k, dt=step, inline_axis=0,
                                      returns=returns)

    return waves.measure_pwave(lam_d, radius=radius, rows=rows, layer=layer, mca=mca,
                               cycles=cycles, strain=strain, material=material or STEEL,
                               couple=couple)
