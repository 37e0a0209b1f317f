"""Shared set-up of the coupled strip for the coupling tests."""

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np

from mca_fem.coupling import CoupledSolver
from mca_fem.coupling.scenes import StripLayout, strip_fe_mesh, strip_mca_model
from mca_fem.fem import ElasticModel, ExplicitSolver
from mca_fem.materials import STEEL
from mca_fem.mca.solver import MCASolver


def coupled_strip(layout: StripLayout, material=STEEL, fe_bcs=(), balance=True, **kw):
    """(CoupledSolver, layout) of the conforming strip, plane strain."""
    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(layout), material, plane="strain"),
                        fe_bcs)
    mca = MCASolver(strip_mca_model(layout, material))
    return CoupledSolver.create(fe, mca, layout.zone(), inline_axis=0 if balance else None, **kw)


def set_affine(cs: CoupledSolver, grad: np.ndarray) -> None:
    """u = grad x on every FE dof and automaton (rotations: the symmetric grad has none)."""
    fe, mca = cs.fe, cs.mca
    X = fe.model.V.tabulate_dof_coordinates()[:, :2]
    fe.state.u.x.array[:] = (X @ grad.T).ravel()
    m = mca.model
    mca.state.x[:] = m.x0 + m.x0 @ grad.T
    mca._forces()
