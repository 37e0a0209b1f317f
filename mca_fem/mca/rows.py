"""Automaton records that move between MPI ranks: owned rows with their slots and pair state.

A :class:`Rows` is a set of automata in global terms: global ids ``gid (n,)`` sorted, the
per-automaton state fields ``auto[name] (n, ...)``, the per-slot fields ``slot[name] (n*cap, ...)``
(slots keep their position in the row, as in the serial layout) and the neighbour of every slot
as a global id ``nbr_g (n*cap,)`` (-1 = free). Routing packs them into one float64 matrix
(integers and int8 states are exact in float64) and sends it with ``Alltoallv`` — set-up and
re-layout only, never inside a step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI


@dataclass
class Rows:
    """Automata with their state, in global ids (see the module docstring)."""

    gid: np.ndarray
    auto: dict[str, np.ndarray]
    slot: dict[str, np.ndarray]
    nbr_g: np.ndarray
    cap: int

    @property
    def n(self) -> int:
        return int(self.gid.shape[0])

    def take(self, rows: np.ndarray) -> "Rows":
        """The records of some rows (indices into this set)."""
        sl = (rows[:, None] * self.cap + np.arange(self.cap)).ravel()
        return Rows(self.gid[rows], {k: v[rows] for k, v in self.auto.items()},
                    {k: v[sl] for k, v in self.slot.items()}, self.nbr_g[sl], self.cap)

    def sorted(self) -> "Rows":
        """The same records ordered by global id."""
        return self.take(np.argsort(self.gid, kind="stable"))

    def grown(self, cap: int) -> "Rows":
        """The same records with ``cap`` slots per row (slots keep their positions)."""
        def pad(a: np.ndarray, fill: int) -> np.ndarray:
            out = np.full((self.n, cap) + a.shape[1:], fill, a.dtype)
            out[:, : self.cap] = a.reshape((self.n, self.cap) + a.shape[1:])
            return out.reshape((self.n * cap,) + a.shape[1:])
        return Rows(self.gid, self.auto, {k: pad(v, 0) for k, v in self.slot.items()},
                    pad(self.nbr_g, -1), cap)


def _widths(rows: Rows) -> list[tuple[str, str, int]]:
    out = [("auto", k, int(np.prod(v.shape[1:], dtype=np.int64))) for k, v in rows.auto.items()]
    out += [("slot", k, rows.cap * int(np.prod(v.shape[1:], dtype=np.int64)))
            for k, v in rows.slot.items()]
    return out


def pack(rows: Rows) -> np.ndarray:
    """(n, W) float64: gid, nbr_g (cap), then every field flattened per row."""
    cols = [rows.gid[:, None].astype(np.float64), rows.nbr_g.reshape(rows.n, rows.cap)]
    for kind, k, w in _widths(rows):
        a = rows.auto[k] if kind == "auto" else rows.slot[k]
        cols.append(a.reshape(rows.n, w).astype(np.float64))
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


def unpack(mat: np.ndarray, like: Rows) -> Rows:
    """Inverse of :func:`pack`; field names, shapes and dtypes are taken from ``like``."""
    n, cap = mat.shape[0], like.cap
    gid = mat[:, 0].astype(np.int64)
    nbr_g = mat[:, 1: 1 + cap].astype(np.int64).ravel()
    off = 1 + cap
    auto, slot = {}, {}
    for kind, k, w in _widths(like):
        src = like.auto[k] if kind == "auto" else like.slot[k]
        block = mat[:, off: off + w].astype(src.dtype)
        if kind == "auto":
            auto[k] = block.reshape((n,) + src.shape[1:])
        else:
            slot[k] = block.reshape((n * cap,) + src.shape[1:])
        off += w
    return Rows(gid, auto, slot, nbr_g, cap)


def route(comm: MPI.Comm, rows: Rows, dest: list[np.ndarray]) -> tuple[Rows, np.ndarray]:
    """Send ``rows.take(dest[q])`` to every rank q (collective). Returns the rows received,
    blocks in source-rank order, and the source rank of each."""
    size = comm.Get_size()
    mat = pack(rows)
    width = mat.shape[1]
    send = np.concatenate([mat[d] for d in dest]) if rows.n else np.empty((0, width))
    scount = np.array([d.size for d in dest], np.int64)
    rcount = np.empty(size, np.int64)
    comm.Alltoall(scount, rcount)
    recv = np.empty((int(rcount.sum()), width))
    sdisp = np.concatenate([[0], np.cumsum(scount)[:-1]]) * width
    rdisp = np.concatenate([[0], np.cumsum(rcount)[:-1]]) * width
    comm.Alltoallv([np.ascontiguousarray(send), (scount * width, sdisp), MPI.DOUBLE],
                   [recv, (rcount * width, rdisp), MPI.DOUBLE])
    source = np.repeat(np.arange(size), rcount).astype(np.int32)
    return unpack(recv, rows), source


def allgather_rows(comm: MPI.Comm, values: np.ndarray) -> np.ndarray:
    """Concatenation over ranks (rank order) of a per-rank (n_r, ...) float64 or int64 array."""
    v = np.ascontiguousarray(values)
    w = int(np.prod(v.shape[1:], dtype=np.int64))
    counts = np.array(comm.allgather(v.shape[0]), np.int64) * w
    out = np.empty((int(counts.sum()) // max(w, 1),) + v.shape[1:], v.dtype)
    mpitype = MPI.DOUBLE if v.dtype == np.float64 else MPI.INT64_T
    comm.Allgatherv([v, mpitype], [out, (counts, np.concatenate([[0], np.cumsum(counts)[:-1]])),
                                   mpitype])
    return out
