"""A serial run of a scene on rank 0 (the scene machinery on COMM_SELF), for the scene tests
under mpiexec to compare with (their shared folder fixture is in conftest.py)."""

from __future__ import annotations

from mpi4py import MPI

import mca_fem.io.ranks as ranks

COMM = MPI.COMM_WORLD


def serial_on_root(fn, monkeypatch):
    """``fn()`` on rank 0 with the scene machinery on COMM_SELF (a serial run); None elsewhere."""
    out = None
    if COMM.rank == 0:
        with monkeypatch.context() as m:
            m.setattr(ranks, "world", lambda: MPI.COMM_SELF)
            out = fn()
    COMM.Barrier()
    return out
