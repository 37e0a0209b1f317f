"""Decisions every MPI rank takes alike: global bounds and minima of rank-local data, and errors
raised on every rank together.

A check whose inputs are rank-local (the mesh nodes a rank holds, the facets of a group on it)
is made on the reduced, global value, so that every rank takes the same branch and raises the
same message; :func:`agree` is the safety net around a step whose errors might still differ:
an error on any rank is raised on all, the lowest failing rank's type and message. A serial
run (or ``COMM_SELF``) makes no call into MPI.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["agree", "bounds", "global_max", "global_min", "raise_together"]


def bounds(comm, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (dim,) of the points x (N, dim) of every rank (collective; a rank may hold
    none)."""
    from mpi4py import MPI

    x = np.asarray(x, float)
    dim = x.shape[1]
    lo = x.min(axis=0) if x.size else np.full(dim, np.inf)
    hi = x.max(axis=0) if x.size else np.full(dim, -np.inf)
    if comm.size == 1:
        return lo, hi
    lo, hi = np.ascontiguousarray(lo), np.ascontiguousarray(hi)
    comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
    comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
    return lo, hi


def global_min(comm, values: np.ndarray | float) -> float:
    """The smallest of ``values`` over every rank (+inf where none; collective)."""
    from mpi4py import MPI

    v = float(np.min(values, initial=np.inf))
    return v if comm.size == 1 else float(comm.allreduce(v, op=MPI.MIN))


def global_max(comm, values: np.ndarray | float) -> float:
    """The largest of ``values`` over every rank (−inf where none; collective)."""
    from mpi4py import MPI

    v = float(np.max(values, initial=-np.inf))
    return v if comm.size == 1 else float(comm.allreduce(v, op=MPI.MAX))


def _portable(err: BaseException) -> BaseException | None:
    """``err`` if it survives pickling with its message, else None."""
    try:
        back = pickle.loads(pickle.dumps(err))
    except Exception:  # an exception class that does not pickle
        return None
    return back if str(back) == str(err) else None


def raise_together(comm, error: Exception | None) -> None:
    """Collective: raise on every rank the error of the lowest rank whose ``error`` is not
    None (its type and message; a ``RuntimeError`` with the message if it does not pickle);
    return when no rank has one. A rank raises its own exception object (traceback kept) when
    it is the lowest failing one."""
    if comm.size == 1:
        if error is not None:
            raise error
        return
    mine = None if error is None else (type(error).__name__, str(error), _portable(error))
    reports = comm.allgather(mine)
    first = next((r for r, rep in enumerate(reports) if rep is not None), None)
    if first is None:
        return
    if first == comm.rank:
        raise error
    name, message, exc = reports[first]
    if exc is None:
        exc = RuntimeError(f"{name}: {message}")
    raise exc from None


def agree(comm, fn: Callable[..., Any], *args, **kwargs) -> Any:
    """``fn(*args, **kwargs)`` on every rank; an ``Exception`` on any rank is raised on all
    (:func:`raise_together`). ``fn`` must not leave a collective to some ranks only when it
    raises (its checks before any collective are the same on every rank)."""
    result, error = None, None
    try:
        result = fn(*args, **kwargs)
    except Exception as err:  # raised on every rank below
        error = err
    raise_together(comm, error)
    return result
