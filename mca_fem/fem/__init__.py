"""The continuum region: dolfinx explicit elastodynamics and static elasticity on gmsh meshes.

Typical use::

    import dolfinx_solver  # noqa: F401  (before dolfinx)
    from mca_fem import meshes
    from mca_fem.fem import load, ElasticModel, ExplicitSolver, bcs
    geo = load(meshes.rectangle(1.0, 0.5, 0.01))
    model = ElasticModel.create(geo, STEEL, plane="strain")
    solver = ExplicitSolver(model, [bcs.Fixed("left"), bcs.Absorbing("right")])
    solver.run(1000)

See docs/fem.md. Heavy imports (dolfinx, PETSc) happen when the submodules are used.
"""

import dolfinx_solver  # noqa: F401  (orders the MPI libraries; must precede dolfinx)

from . import bcs
from .explicit import SAFETY, ExplicitSolver, RunResult, State
from .geometry import Geometry, from_dolfinx, load
from .model import ElasticModel
from .probe import PointProbe
from .static import solve_static

__all__ = [
    "SAFETY", "ElasticModel", "ExplicitSolver", "Geometry", "PointProbe", "RunResult", "State",
    "bcs", "from_dolfinx", "load", "solve_static",
]
