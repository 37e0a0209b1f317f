"""A distributed 2D region with the fitted surface mean strain gives the serial answer.

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/mca_mpi``. The weights of a star are
computed by its owner and travel to the ghost rows with the other per-slot side state
(``ParallelMCASolver._sync``, "sides"), so the pair forces of cross-rank pairs read the same
weights as in a serial run: positions and velocities equal the serial ones bit for bit.
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))

from mpi_scenes import elastic_block, elastic_setup, set_velocity  # noqa: E402

from mca_fem.mca.parallel import ParallelMCASolver  # noqa: E402
from mca_fem.mca.solver import MCASolver  # noqa: E402

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


@pytest.mark.parametrize("mode", ["plain", "fitted"])
def test_fitted_surface_strain_same_as_serial(mode):
    model = replace(elastic_block(2), surface_strain=mode)
    ser = MCASolver(model, safety=0.8)
    set_velocity(ser, elastic_setup(ser, model))
    ser.step(200)
    par = ParallelMCASolver(replace(elastic_block(2), surface_strain=mode), dt=ser.dt)
    set_velocity(par, elastic_setup(par, par.global_model), par.gid, par.n_own)
    par.step(200)
    x = par.gather("x")
    if COMM.rank == 0:
        print(f"{mode}: {COMM.size} ranks, max |x - x_serial| {np.abs(x - ser.state.x).max():.1e}")
    assert np.array_equal(x, ser.state.x)
    assert np.array_equal(par.gather("v"), ser.state.v)
