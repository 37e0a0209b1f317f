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


def put_at_rest_in_uniform_strain(cs, grad: np.ndarray) -> None:
    """A built coupled scene (:class:`mca_fem.coupled_run.CoupledScene`, 2D or 3D) in
    u = grad x, v = 0 on both regions (the automata adopt the same gradient: strain, rotation,
    pair state), its constraint initialised for that state."""
    from mca_fem.mca.conversion import adopt_affine_state

    dim = grad.shape[0]
    fe, mca = cs.fe, cs.mca
    x = fe.model.V.tabulate_dof_coordinates()[:, :dim]
    fe.state.u.x.array[:] = (x @ grad.T).ravel()
    fe.state.v.x.array[:] = 0.0
    with fe.previous_velocity.localForm() as pv:
        pv.array[:] = 0.0
    m = mca.model
    adopt_affine_state(mca, np.arange(m.n), m.x0 @ grad.T, 0.0, grad, 0.0)
    cs.coupler.initialise()
