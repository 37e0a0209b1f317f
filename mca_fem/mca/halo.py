"""Neighbour-only halo exchange of a distributed MCA region (mpi4py, buffers reused).

Local layout of one rank: owned automata ``0 .. n_own-1`` then ghost automata, the ghosts of
each neighbour rank in one contiguous block (sorted by global id). A :class:`HaloPlan` holds, per
neighbour rank q:

* ``send_auto[q]`` local owned automata that q holds as ghosts (sorted by global id);
* ``ghost_block[q] = (g0, g1)`` the local rows of q's automata ghosted here;
* ``send_slot[q]`` local owned slots whose neighbour is owned by q, ``recv_slot[q]`` the local
  ghost slots that receive them (the mirror sides of this rank's cross-rank pairs), both in the
  order (global id of the row, slot position).

Both sides derive these lists from the same global data, so no sizes are exchanged. A stage sends
several fields in one message per neighbour: float64 buffers allocated once per stage and layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

_TAG = 4242


@dataclass
class HaloPlan:
    """Who sends what to whom in one step (valid until the next re-layout)."""

    comm: MPI.Comm
    nbrs: list[int]
    send_auto: dict[int, np.ndarray]
    ghost_block: dict[int, tuple[int, int]]
    send_slot: dict[int, np.ndarray]
    recv_slot: dict[int, np.ndarray]
    _bufs: dict = field(default_factory=dict)

    def exchange(self, auto: list[np.ndarray], slot: list[np.ndarray], key: str) -> None:
        """Copy owned values of the ``auto`` (per automaton) and ``slot`` (per slot) arrays into
        the ghost rows / ghost slots of the neighbours, in place. ``key`` names the stage (its
        buffers are reused while the array shapes stay the same)."""
        if not self.nbrs:
            return
        a2 = [a.reshape(a.shape[0], -1) for a in auto]
        s2 = [a.reshape(a.shape[0], -1) for a in slot]
        wa = sum(a.shape[1] for a in a2)
        ws = sum(a.shape[1] for a in s2)
        sbuf, rbuf = self._buffers(key, wa, ws, a2 + s2)
        reqs = [self.comm.Irecv(rbuf[q], source=q, tag=_TAG) for q in self.nbrs]
        for q in self.nbrs:
            off = _pack(sbuf[q], 0, a2, self.send_auto[q])
            _pack(sbuf[q], off, s2, self.send_slot[q])
            reqs.append(self.comm.Isend(sbuf[q], dest=q, tag=_TAG))
        MPI.Request.Waitall(reqs)
        for q in self.nbrs:
            g0, g1 = self.ghost_block[q]
            off = 0
            for a in a2:
                w = a.shape[1]
                a[g0:g1] = rbuf[q][off: off + (g1 - g0) * w].reshape(g1 - g0, w)
                off += (g1 - g0) * w
            idx = self.recv_slot[q]
            for a in s2:
                w = a.shape[1]
                a[idx] = rbuf[q][off: off + idx.size * w].reshape(idx.size, w)
                off += idx.size * w

    def exchange_marks(self, st: np.ndarray, out: np.ndarray, count: int = 0) -> int:
        """Send the states (int8) of the owned cross-rank slots; ``out`` (local slots) receives
        the neighbours' states of the mirror sides at the ghost slots. ``count`` (this rank's
        number of marks) travels in the same messages; returns the sum of the neighbours'
        counts (0 without neighbours)."""
        if not self.nbrs:
            return 0
        sbuf, rbuf = self._bufs.setdefault(("marks", st.shape), (
            {q: np.empty(self.send_slot[q].size + 8, np.int8) for q in self.nbrs},
            {q: np.empty(self.recv_slot[q].size + 8, np.int8) for q in self.nbrs}))
        reqs = [self.comm.Irecv(rbuf[q], source=q, tag=_TAG + 1) for q in self.nbrs]
        for q in self.nbrs:
            n = self.send_slot[q].size
            np.take(st, self.send_slot[q], out=sbuf[q][:n])
            sbuf[q][n:].view(np.int64)[0] = count
            reqs.append(self.comm.Isend(sbuf[q], dest=q, tag=_TAG + 1))
        MPI.Request.Waitall(reqs)
        theirs = 0
        for q in self.nbrs:
            n = self.recv_slot[q].size
            out[self.recv_slot[q]] = rbuf[q][:n]
            theirs += int(rbuf[q][n:].view(np.int64)[0])
        return theirs

    def _buffers(self, key, wa, ws, arrays):
        shape_key = (key, tuple(a.shape for a in arrays))
        if shape_key not in self._bufs:
            sb, rb = {}, {}
            for q in self.nbrs:
                g0, g1 = self.ghost_block[q]
                sb[q] = np.empty(self.send_auto[q].size * wa + self.send_slot[q].size * ws)
                rb[q] = np.empty((g1 - g0) * wa + self.recv_slot[q].size * ws)
            self._bufs = {k: v for k, v in self._bufs.items() if k[0] != key}
            self._bufs[shape_key] = (sb, rb)
        return self._bufs[shape_key]


def _pack(buf: np.ndarray, off: int, arrays: list[np.ndarray], idx: np.ndarray) -> int:
    for a in arrays:
        w = a.shape[1]
        np.take(a, idx, axis=0, out=buf[off: off + idx.size * w].reshape(idx.size, w))
        off += idx.size * w
    return off
