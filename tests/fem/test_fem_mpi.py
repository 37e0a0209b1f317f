"""Serial and parallel runs agree. Run with ``mpiexec -n 2 python -m pytest -m mpi tests/fem``;
serially the same tests check self-consistency (COMM_SELF against COMM_WORLD of size 1)."""

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, load, solve_static

from fem_helpers import STEEL, hann
from test_fem_output import checkpoint_roundtrip

pytestmark = pytest.mark.mpi


def _by_input_node(model, arr) -> dict[int, np.ndarray]:
    """Owned P1 nodal values keyed by the mesh's input (gmsh) node index."""
    mesh, dim = model.mesh, model.dim
    node_of_dof = np.empty(model.V.dofmap.index_map.size_local
                           + model.V.dofmap.index_map.num_ghosts, dtype=np.int64)
    node_of_dof[model.V.dofmap.list.ravel()] = mesh.geometry.dofmaps[0].ravel()
    nown = model.V.dofmap.index_map.size_local
    ids = mesh.geometry.input_global_indices[node_of_dof[:nown]]
    vals = arr[: nown * dim].reshape(nown, dim)
    return dict(zip(ids.tolist(), vals))


def _dynamic(comm, dim):
    builder = meshes.rectangle(1.0, 0.4, 0.05) if dim == 2 else meshes.box(0.6, 0.2, 0.2, 0.08)
    model = ElasticModel.create(load(builder, comm), STEEL)
    spec = [bcs.Fixed("left"), bcs.Absorbing("right"),
            bcs.Velocity("bottom", [0.5], hann(4e-5), components=(1,)),
            bcs.Traction("top", [1e6] + [0.0] * (dim - 1), hann(6e-5))]
    s = ExplicitSolver(model, spec, dt=2e-6 if dim == 2 else 3e-6, rayleigh=(20.0, 0.0))
    x = model.V.tabulate_dof_coordinates()
    s.set_initial(v0=np.repeat(np.sin(31 * x[:, 0] + 7 * x[:, 1] + 3 * x[:, 2]), dim))
    s.run(300)
    return model, s


@pytest.mark.parametrize("dim", [2, 3])
def test_same_displacements_on_1_and_2_ranks(dim):
    """The same dynamic run (supports, dashpots, drive, traction, Rayleigh; 300 steps) on
    COMM_SELF and on COMM_WORLD: nodal displacements agree to 1e-10 relative (measured
    ~1e-15, round-off of the different summation order)."""
    serial_model, serial = _dynamic(MPI.COMM_SELF, dim)
    par_model, par = _dynamic(MPI.COMM_WORLD, dim)
    ref = _by_input_node(serial_model, serial.state.u.x.array)
    mine = _by_input_node(par_model, par.state.u.x.array)
    scale = max(np.abs(v).max() for v in ref.values())
    err = max(np.abs(v - ref[k]).max() for k, v in mine.items()) / scale
    err = MPI.COMM_WORLD.allreduce(err, op=MPI.MAX)
    assert err < 1e-10, err
    assert MPI.COMM_WORLD.allreduce(len(mine)) == len(ref)


def test_static_same_on_1_and_2_ranks():
    """Strip with a hole (CG+GAMG, rtol 1e-12) on COMM_SELF and COMM_WORLD: displacements agree
    to 1e-8 relative (solver tolerance)."""
    def solve(comm):
        geo = load(meshes.strip_with_hole(1.0, 4.0, 0.2, 0.2, 0.02), comm)
        model = ElasticModel.create(geo, STEEL, plane="stress")
        u = solve_static(model, [bcs.Fixed("symmetry_x", (0,)), bcs.Fixed("symmetry_y", (1,)),
                                 bcs.Traction("right", [1e6, 0.0])], rtol=1e-12)
        return model, u

    (ms, us), (mp, up) = solve(MPI.COMM_SELF), solve(MPI.COMM_WORLD)
    ref, mine = _by_input_node(ms, us.x.array), _by_input_node(mp, up.x.array)
    scale = max(np.abs(v).max() for v in ref.values())
    err = max(np.abs(v - ref[k]).max() for k, v in mine.items()) / scale
    assert MPI.COMM_WORLD.allreduce(err, op=MPI.MAX) < 1e-8


def test_checkpoint_restart_parallel(tmp_path):
    """Checkpoint → restart on the current rank count reproduces the uninterrupted run bit for
    bit (tolerance 0)."""
    checkpoint_roundtrip(tmp_path)
