"""The coupled step's merged synchronisations under ``mpiexec -n 2`` (and ``-n 3``), issue 17.

The distributed constraint gathers both closing right-hand sides in one ``Allgatherv`` and
updates the FE velocity's and acceleration's ghosts in one scatter
(:mod:`mca_fem.coupling.distributed`); the automata's marks exchange carries the ranks' mark
counts, so a step without marks needs no ``Allreduce`` when every rank neighbours all others
(:mod:`mca_fem.mca.parallel`). References: the separate operations they replace (the same
numbers exactly) and the serial row order.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def test_pair_scatter_equals_two_forward_scatters():
    """Ghosts of two P1 vector fields after one :class:`PairScatter` equal those after one
    ``scatter_forward`` each (exact), owned entries untouched."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import dolfinx.fem as dfem
    import dolfinx.mesh as dmesh

    from mca_fem.coupling.distributed import PairScatter

    mesh = dmesh.create_unit_square(COMM, 12, 7)
    V = dfem.functionspace(mesh, ("Lagrange", 1, (2,)))
    imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    if COMM.size > 1:
        assert imap.num_ghosts > 0
    rng = np.random.default_rng(17 + COMM.rank)
    f = [dfem.Function(V) for _ in range(4)]
    n = imap.size_local * bs
    for a, b in ((f[0], f[2]), (f[1], f[3])):
        a.x.array[:n] = b.x.array[:n] = rng.standard_normal(n)
        a.x.array[n:] = b.x.array[n:] = np.nan  # stale ghosts
    owned = [g.x.array[:n].copy() for g in f]
    PairScatter(V)(f[0].x.array, f[1].x.array)
    f[2].x.scatter_forward()
    f[3].x.scatter_forward()
    for got, ref, own in ((f[0], f[2], owned[0]), (f[1], f[3], owned[1])):
        assert np.array_equal(got.x.array, ref.x.array)
        assert np.array_equal(got.x.array[:n], own)
        assert np.isfinite(got.x.array).all()


def test_row_gather_of_two_columns_equals_two_gathers():
    """One ``Allgatherv`` of (own rows, 2) gives both columns in row order, the same numbers as
    a gather of each column (rows owned round-robin: not in rank order)."""
    from mca_fem.coupling.distributed import RowGather

    n_rows = 37
    own = np.arange(COMM.rank, n_rows, COMM.size)[::-1]  # descending: a permutation
    gather = RowGather(COMM, own, n_rows)
    vals = np.column_stack([np.sin(own + 0.5), np.cos(3.0 * own)])
    both = gather(vals)
    assert both.shape == (n_rows, 2)
    assert np.array_equal(both[:, 0], gather(vals[:, 0]))
    assert np.array_equal(both[:, 1], gather(vals[:, 1].copy()))
    rows = np.arange(n_rows)
    assert np.array_equal(both, np.column_stack([np.sin(rows + 0.5), np.cos(3.0 * rows)]))


def test_marks_without_allreduce_on_a_quiet_step():
    """A distributed breakable lattice at rest: no mark, so with every rank a neighbour of all
    others a step makes no ``Allreduce`` (counted on the solver's communicator); its marks count
    is the serial one (0). On 3 ranks of a strip the neighbours are not all ranks: the
    ``Allreduce`` stays and the count is still 0."""
    from mca_fem.bench.lattice import bench_model
    from mca_fem.mca.parallel import ParallelMCASolver

    model = bench_model(2, 14)
    calls = {"Allreduce": 0}

    class Counting:
        def __init__(self, comm):
            self._comm = comm

        def Allreduce(self, *args, **kw):  # noqa: N802  (the mpi4py name)
            calls["Allreduce"] += 1
            return self._comm.Allreduce(*args, **kw)

        def __getattr__(self, name):
            return getattr(self._comm, name)

    solver = ParallelMCASolver(model, COMM, safety=0.5, contacts=False)
    assert solver._switching
    solver.comm = solver._plan.comm = Counting(COMM)
    marked = solver._sync("marks", 0)
    assert marked == 0
    every = all(COMM.allgather(len(solver._plan.nbrs) == COMM.size - 1))
    assert solver._nbrs_all == every
    assert calls["Allreduce"] == (0 if every else 1)
    if COMM.size == 2:
        assert every  # two ranks of one lattice neighbour each other
