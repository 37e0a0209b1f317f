"""Which MPI rank writes: results of a distributed run are the same on every rank, and rank 0 of
the communicator writes the shared files (summary, CSV, pictures, point clouds); checkpoints are
one file per rank. :func:`on_root` runs a set-up step (a folder check, a file written once) on
rank 0 and gives every rank its result or its error, so that no rank waits for one that failed.
"""

from __future__ import annotations

from typing import Any, Callable

from mca_fem.mca.rank_files import rank_part  # noqa: F401  (re-exported: the engine names its files)


def world():
    """MPI.COMM_WORLD (imported late: mpi4py initialises MPI)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD


def is_root(comm=None) -> bool:
    """True on rank 0 of ``comm`` (default COMM_WORLD), and in a serial run."""
    return (comm or world()).rank == 0


def on_root(fn: Callable[..., Any], *args, comm=None, **kwargs) -> Any:
    """``fn(*args, **kwargs)`` on rank 0 only; every rank returns its result or raises its
    exception (the same type and message)."""
    comm = comm or world()
    if comm.size == 1:
        return fn(*args, **kwargs)
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn(*args, **kwargs)
        except Exception as err:  # re-raised on every rank below
            error = err
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise error
    return result


def say(*args, **kwargs) -> None:
    """``print`` on rank 0 only (the command-line messages of an MPI run appear once)."""
    if is_root():
        print(*args, **kwargs)
