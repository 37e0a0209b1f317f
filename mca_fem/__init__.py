"""mca-fem: coupled finite-element + movable cellular automata (MCA) solver for impact and fracture.

The user's vocabulary, from one import::

    import mca_fem as mf

    scene = mf.load_case("examples/cases/bar_tension.toml")      # or mf.Scene(...)
    result = mf.run(scene, mode="coupled", out="results/bar")    # "mca", "fem" or "coupled"

    glass = mf.Material(E=70e9, nu=0.22, rho=2500.0,
                        strength=mf.Fracture("strain", eps_crit=1.2e-3))
    pk = mf.fill_region("hex", 2.5e-4, mf.box([0, 0], [0.02, 0.01]), [0, 0], [0.02, 0.01])
    solver = mf.MCASolver(mf.build_model(pk, glass))

Scenes and runs: :class:`Scene` (with :class:`Support`, :class:`Load`, :class:`FlatPunch`,
:class:`RigidBall`, :class:`Projectile`, :class:`MCASettings`, :class:`Output`,
:class:`Notch`), :func:`run`, :func:`load_case` (``mca_fem.restart.restart`` continues a stopped run). Materials:
:class:`Material`, :class:`Fracture` (the strength criteria "strain", "stress",
"drucker_prager"). Automata: :func:`fill_region`, :func:`box`, :func:`difference`,
:func:`build_model`, :class:`MCASolver`. Continuum: :class:`ExplicitSolver`. Coupling:
:class:`CoupledSolver` (common step), :class:`MultiRateSolver` (the continuum at its own step).
gmsh scene builders: ``rectangle``, ``plate_with_hole``, ``strip_with_hole``, ``cantilever``,
``disc``, ``notched_beam``, ``kalthoff_winkler_half`` (and the 3D ``box``, the size fields) of
:mod:`mca_fem.meshes`, the first seven also as attributes of this package (``mf.box`` is the
packing region).

Sub-packages:
    mca_fem.mca       the discrete region (automata, pair law, Numba kernels)
    mca_fem.fem       the continuum region (dolfinx explicit elastodynamics, static elasticity)
    mca_fem.coupling  the handshake layer between them (source folder ``coupling/``)
    mca_fem.meshes    gmsh builders of the standard scenes (source folder ``meshes/``)
    mca_fem.runner    the application layer of a run (wiring, loop, records, outputs)

The solvers, the packing and the mesh builders are imported when first used (the Numba
kernels, dolfinx and gmsh load then), so ``import mca_fem`` stays light.
"""

from __future__ import annotations

from importlib import import_module

from mca_fem.case import load_case
from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.runner.api import run
from mca_fem.scene import (FlatPunch, Load, MCASettings, Notch, Output, Projectile, RigidBall,
                           Scene, Support)

__version__ = "0.1.0"

#: name -> module of the names loaded on first use
_LAZY = {
    "fill_region": "mca_fem.mca.packing", "box": "mca_fem.mca.packing",
    "difference": "mca_fem.mca.packing",
    "build_model": "mca_fem.mca.model",
    "MCASolver": "mca_fem.mca.solver",
    "ExplicitSolver": "mca_fem.fem",
    "CoupledSolver": "mca_fem.coupling.stepper",
    "MultiRateSolver": "mca_fem.coupling.multirate",
    **{name: "mca_fem.meshes" for name in (
        "rectangle", "plate_with_hole", "strip_with_hole", "cantilever", "disc",
        "notched_beam", "kalthoff_winkler_half")},
}

__all__ = ["Scene", "Support", "Load", "FlatPunch", "RigidBall", "Projectile", "MCASettings",
           "Output", "Notch", "run", "load_case", "Material", "Fracture", *_LAZY]


def __getattr__(name: str):
    """The names of :data:`_LAZY`, imported on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mca_fem' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
