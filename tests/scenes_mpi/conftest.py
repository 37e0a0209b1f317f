"""Fixtures of the scene tests under mpiexec."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from mpi4py import MPI


@pytest.fixture
def shared_dir():
    """One temporary folder, the same path on every rank."""
    comm = MPI.COMM_WORLD
    path = tempfile.mkdtemp(prefix="mca-fem-mpi-") if comm.rank == 0 else None
    yield Path(comm.bcast(path, root=0))
