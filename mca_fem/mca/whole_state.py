"""The whole state of a distributed automata region in the serial layout, on every rank.

A growing zone under MPI (:mod:`mca_fem.zone_growth`) carries the old automata into the new
region with the serial :func:`mca_fem.mca.remap.carry_state`; it needs the old region's model
and state as a serial run holds them: every per-automaton array in global order, every slot
array in rows of the slot capacity (row i at slots i·cap … i·cap + cap − 1) with global
neighbour indices and the mirror slots of the serial layout, the per-rank accumulators summed.
:func:`whole_state` gathers them (``Allgatherv`` of each field; collective).
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import TYPE_CHECKING

import numpy as np
from mpi4py import MPI

from mca_fem.mca.parallel import field_kinds
from mca_fem.mca.parallel_layout import PER_RANK
from mca_fem.mca.state import MCAState

if TYPE_CHECKING:
    from mca_fem.mca.model import MCAModel
    from mca_fem.mca.parallel import ParallelMCASolver

__all__ = ["whole_state", "mirror_slots"]


def mirror_slots(nbr: np.ndarray, n: int, cap: int) -> np.ndarray:
    """The mirror slot (S,) int32 of every slot of a serial layout ``nbr`` (S = n·cap, −1
    free): the slot of row j that holds i for the slot of row i that holds j; −1 where the
    pair has no side in row j (or the slot is free)."""
    rows = np.repeat(np.arange(n, dtype=np.int64), cap)
    occ = np.flatnonzero(nbr >= 0)
    key = rows[occ] * n + nbr[occ]
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    want = nbr[occ].astype(np.int64) * n + rows[occ]
    pos = np.minimum(np.searchsorted(key_sorted, want), max(key_sorted.size - 1, 0))
    mir = np.full(nbr.shape[0], -1, np.int32)
    if occ.size:
        hit = key_sorted[pos] == want
        mir[occ[hit]] = occ[order[pos[hit]]]
    return mir


def whole_state(solver: ParallelMCASolver) -> tuple[MCAModel, MCAState]:
    """(whole model with the current slot capacity, whole state) of the distributed region
    ``solver`` in the serial layout (module docstring), the same on every rank (collective)."""
    s, n_own = solver.state, solver.n_own
    cap = solver.model.capacity
    model = replace(solver.whole_model, capacity=cap)
    n = model.n
    auto, slot = field_kinds(solver.model, s)
    out = {}
    for name in auto:
        a = getattr(s, name)
        if a[:1].size == 0 and a.ndim > 1:  # no entries per automaton (no walls)
            out[name] = np.zeros((n,) + a.shape[1:], a.dtype)
            continue
        out[name] = solver.gather(a[:n_own]).astype(a.dtype, copy=False)
    for name in slot:
        a = getattr(s, name)
        if a[:1].size == 0 and a.ndim > 1:
            out[name] = np.zeros((n * cap,) + a.shape[1:], a.dtype)
            continue
        own = a[: n_own * cap].reshape((n_own, -1))
        out[name] = (solver.gather(own).reshape((n * cap,) + a.shape[1:])
                     .astype(a.dtype, copy=False))
    nb = s.nbr[: n_own * cap]
    gid = np.where(nb >= 0, solver.gid[np.maximum(nb, 0)], -1).reshape(n_own, cap)
    nbr = solver.gather(gid).reshape(-1).astype(s.nbr.dtype)
    out["nbr"] = nbr
    out["mir"] = mirror_slots(nbr, n, cap).astype(s.mir.dtype, copy=False)
    out["count"] = (nbr.reshape(n, cap) >= 0).sum(axis=1).astype(s.count.dtype)
    for name in PER_RANK:
        a = np.ascontiguousarray(getattr(s, name), np.float64).copy()
        solver.comm.Allreduce(MPI.IN_PLACE, a, op=MPI.SUM)
        out[name] = a.astype(getattr(s, name).dtype, copy=False)
    names = {f.name for f in fields(MCAState)} - {"t", "step"}
    missing = names - set(out)
    if missing:
        raise RuntimeError(f"whole_state: state fields {sorted(missing)} were not gathered")
    return model, MCAState(t=s.t, step=s.step, **out)
