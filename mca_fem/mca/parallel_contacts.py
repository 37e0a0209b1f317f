"""Contact search of a distributed MCA region: new pairs of the owned automata against a
geometric halo, put into the lowest free slot in global pair order (as the serial search)."""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from mca_fem.mca.contacts import MAX_SEARCH_INTERVAL, init_contact_slots
from mca_fem.mca.partition import in_box
from mca_fem.mca.rows import Rows, route
from mca_fem.mca.topology import find_new_contacts


class DistributedContacts:
    """Contact search of :class:`mca_fem.mca.parallel.ParallelMCASolver` (a mixin)."""

    def _search_contacts(self) -> None:
        self._relayout(search=True)
        s = self.state
        v2 = (s.v[: self.n_own] ** 2).sum(axis=1)
        vmax = np.array([float(np.sqrt(v2.max())) if v2.size else 0.0])
        self.comm.Allreduce(MPI.IN_PLACE, vmax, op=MPI.MAX)
        steps = self.skin / (2.0 * max(float(vmax[0]), 1e-300) * self.dt)
        self._next_search = s.step + max(1, min(int(steps), MAX_SEARCH_INTERVAL))

    def _halo_points(self, rows: Rows) -> tuple[np.ndarray, np.ndarray]:
        """Global ids and positions of the owned automata and of every other rank's automata
        near this rank's (bounding boxes grown by the contact cut-off), sorted by global id."""
        x = rows.auto["x"]
        dim = x.shape[1]
        box = np.stack([x.min(axis=0), x.max(axis=0)]) if rows.n else \
            np.stack([np.full(dim, np.inf), np.full(dim, -np.inf)])
        boxes = np.empty((self.size, 2, dim))
        self.comm.Allgather(np.ascontiguousarray(box), boxes)
        cut = 2.0 * float(self.global_model.rad.max()) + self.skin
        dest = [np.flatnonzero(in_box(x, boxes[q], cut)) if q != self.rank
                else np.zeros(0, np.int64) for q in range(self.size)]
        pts = Rows(rows.gid, {"x": x}, {}, np.zeros(0, np.int64), 0)
        got, _ = route(self.comm, pts, dest)
        gid = np.concatenate([rows.gid, got.gid])
        xs = np.concatenate([x, got.auto["x"]])
        order = np.argsort(gid)
        return gid[order], xs[order]

    def _insert_contacts(self, rows: Rows, owner: np.ndarray) -> tuple[Rows, np.ndarray]:
        """New contact pairs of the owned automata, in the serial order (lexicographic in global
        ids, lowest free slot of each row); returns the rows and the new (gid, position) slots."""
        gid, xs = self._halo_points(rows)
        n = gid.size
        pairs = np.empty((0, 2), np.int64)
        if n >= 2:
            free = np.full(n, -1, np.int32)
            pairs, _ = find_new_contacts(xs, self.global_model.rad[gid], free, free.copy(),
                                         np.zeros(n, np.int32), 1, self.skin)
        a, b = gid[pairs[:, 0]], gid[pairs[:, 1]]
        mine = (owner[a] == self.rank) | (owner[b] == self.rank)
        a, b = a[mine], b[mine]
        N = self.global_model.n
        row_g = np.repeat(rows.gid, rows.cap)
        used = rows.nbr_g >= 0
        known = np.minimum(row_g[used], rows.nbr_g[used]) * N + np.maximum(row_g[used],
                                                                           rows.nbr_g[used])
        new = ~np.isin(a * N + b, known)
        a, b = a[new], b[new]
        ends = np.concatenate([a[owner[a] == self.rank], b[owner[b] == self.rank]])
        add = np.bincount(np.searchsorted(rows.gid, ends), minlength=rows.n)
        count = used.reshape(rows.n, rows.cap).sum(axis=1)
        while self._any(bool(np.any(count + add > self._cap))):
            self._cap += max(2, self._cap // 4)
            rows = rows.grown(self._cap)
        return rows, self._fill_slots(rows, a, b, owner)

    def _fill_slots(self, rows: Rows, a, b, owner) -> np.ndarray:
        cap = rows.cap
        out = []
        for gi, gj in zip(a.tolist(), b.tolist()):
            for g, other in ((gi, gj), (gj, gi)):
                if owner[g] != self.rank:
                    continue
                r = int(np.searchsorted(rows.gid, g))
                row = rows.nbr_g[r * cap: (r + 1) * cap]
                p = int(np.flatnonzero(row < 0)[0])
                row[p] = other
                for v in rows.slot.values():
                    v[r * cap + p] = 0
                out.append((g, p))
        return np.array(out, np.int64).reshape(-1, 2)

    def _init_contacts(self, new_slots: np.ndarray) -> None:
        s, cap = self.state, self._cap
        loc = np.searchsorted(self.gid[: self.n_own], new_slots[:, 0])
        k = (loc * cap + new_slots[:, 1]).astype(np.int64)
        init_contact_slots(s.x, self.model.rad, s.nbr, np.stack([k, k], axis=1), s.st, s.r0,
                                s.epl, s.tau, s.mom, s.nprev, s.wp)
        self._has_contacts = True

    def _any(self, flag: bool) -> bool:
        buf = np.array([1 if flag else 0], np.int64)
        self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.MAX)
        return bool(buf[0])
