"""The corotational continuum and the rotation support give the same run on 1 and 2 ranks.
Run with ``mpiexec -n 2 python -m pytest -m mpi tests/fem``; serially the test checks
COMM_SELF against COMM_WORLD of size 1."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, load

from fem_helpers import STEEL
from test_fem_mpi import _by_input_node

pytestmark = pytest.mark.mpi


def _run(comm, dim):
    builder = meshes.rectangle(1.0, 0.4, 0.05) if dim == 2 else meshes.box(0.6, 0.2, 0.2, 0.08)
    model = ElasticModel.create(load(builder, comm), STEEL)
    dt = 2e-6 if dim == 2 else 3e-6
    omega = 0.5 * math.pi / (300 * dt)  # the left face turns by 90° in 300 steps
    w = omega if dim == 2 else [0.0, 0.0, omega]
    s = ExplicitSolver(model, [bcs.Rotation("left", [0.0] * dim, w)], dt=dt,
                       internal_force="corotational")
    s.run(300)
    return model, s


@pytest.mark.parametrize("dim", [2, 3])
def test_corotational_same_on_1_and_2_ranks(dim):
    """300 steps, the left face driven through a quarter turn: nodal displacements agree to
    1e-10 relative, the strain energy to 1e-10."""
    serial_model, serial = _run(MPI.COMM_SELF, dim)
    par_model, par = _run(MPI.COMM_WORLD, dim)
    ref = _by_input_node(serial_model, serial.state.u.x.array)
    mine = _by_input_node(par_model, par.state.u.x.array)
    scale = max(np.abs(v).max() for v in ref.values())
    err = max(np.abs(v - ref[k]).max() for k, v in mine.items()) / scale
    err = MPI.COMM_WORLD.allreduce(err, op=MPI.MAX)
    assert err < 1e-10, err
    w_ref, w_par = serial._corot.strain_energy(), par._corot.strain_energy()
    assert abs(w_par - w_ref) <= 1e-10 * abs(w_ref)
