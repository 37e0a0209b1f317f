"""Shared set-ups of the continuum-region tests (small meshes: the default run stays fast)."""

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np

from mca_fem.materials import Material

STEEL = Material(E=190e9, nu=0.3, rho=8000.0, name="steel")


def rel(a, b) -> float:
    """|a - b| / |b|."""
    return float(abs(a - b) / abs(b))


def centroid_time(t: np.ndarray, s: np.ndarray) -> float:
    """Arrival time as the centroid ∫ t s² dt / ∫ s² dt of a pulse signal s(t)."""
    w = s**2
    return float(np.sum(t * w) / np.sum(w))


def hann(T: float):
    """Pulse history sin²(π t / T) for 0 <= t <= T, else 0 (dimensionless)."""
    import math

    return lambda t: math.sin(math.pi * t / T) ** 2 if 0.0 <= t <= T else 0.0


def wave_bar(dim: int, L: float, h: float, wavelength: float, right: str = "free",
             n_across: int = 2, comm=None):
    """A P-wave bar: rollers on the lateral sides, a Hann velocity pulse (amplitude 1 m/s,
    duration wavelength / c_p) imposed on 'left'; 'right' free or absorbing.

    Returns (solver, pulse duration T [s]).
    """
    from mpi4py import MPI

    from mca_fem import meshes
    from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, load

    comm = MPI.COMM_WORLD if comm is None else comm
    W = n_across * h
    builder = (meshes.rectangle(L, W, h, structured=True) if dim == 2
               else meshes.box(L, W, W, h, structured=True))
    geo = load(builder, comm)
    model = ElasticModel.create(geo, STEEL, plane="strain")
    T = wavelength / STEEL.c_p
    spec = [bcs.Fixed("bottom", (1,)), bcs.Fixed("top", (1,)),
            bcs.Velocity("left", [1.0], hann(T), components=(0,))]
    if dim == 3:
        spec += [bcs.Fixed("back", (2,)), bcs.Fixed("front", (2,))]
    if right == "absorbing":
        spec.append(bcs.Absorbing("right"))
    return ExplicitSolver(model, spec), T
