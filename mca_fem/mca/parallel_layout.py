"""The layout of a distributed MCA region (:class:`mca_fem.mca.parallel.ParallelMCASolver`):
owned rows sorted by global id, ghost rows in blocks per owner rank, local slots and mirrors,
the halo exchange plan, migration of automata that left their rank's box, and the re-layout at
each contact search (module docstring of :mod:`mca_fem.mca.parallel`)."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
from mpi4py import MPI

from mca_fem.mca import params as P
from mca_fem.mca.halo import HaloPlan
from mca_fem.mca.model import MCAModel
from mca_fem.mca.partition import in_box, part_of
from mca_fem.mca.rows import Rows, allgather_rows, route
from mca_fem.mca.state import MCAState


#: state arrays that are per-process accumulators, summed over ranks
PER_RANK = ("e_boundary", "w_clip")


#: state arrays of the pair topology, rebuilt from global ids at every re-layout
TOPOLOGY = ("nbr", "mir", "count")


class DistributedLayout:
    """Layout of :class:`mca_fem.mca.parallel.ParallelMCASolver` (a mixin)."""

    def _owned_rows(self) -> Rows:
        s, n, cap = self.state, self.n_own, self._cap
        auto = {k: getattr(s, k)[:n].copy() for k in self._auto_names}
        auto["_fbc"] = self._fbc[:n].copy()
        nbr = s.nbr[: n * cap]
        nbr_g = np.where(nbr >= 0, self.gid[np.maximum(nbr, 0)], -1)
        return Rows(self.gid[:n].copy(), auto,
                    {k: getattr(s, k)[: n * cap].copy() for k in self._slot_names}, nbr_g, cap)

    def _directory(self, rows: Rows) -> np.ndarray:
        """Owner rank (N,) of every automaton (collective); checks that each is owned once."""
        n = self.global_model.n
        counts = np.array(self.comm.allgather(rows.n), np.int64)
        gids = allgather_rows(self.comm, rows.gid)
        if counts.sum() != n or np.unique(gids).size != n:
            raise RuntimeError(f"distributed MCA region lost or duplicated automata: "
                               f"{int(counts.sum())} owned, {np.unique(gids).size} distinct, "
                               f"N = {n}")
        owner = np.empty(n, np.int32)
        owner[gids] = np.repeat(np.arange(self.size), counts)
        self._gather_gid, self._gather_counts = gids, counts
        return owner

    def _migrate(self, rows: Rows) -> Rows:
        if self._boxes is None or self.size == 1:
            return rows
        x = rows.auto["x"]
        dest = np.full(rows.n, self.rank, np.int32)
        away = ~in_box(x, self._boxes[self.rank], self._margin)
        dest[away] = part_of(x[away], self._boxes)
        got, _ = route(self.comm, rows, [np.flatnonzero(dest == q) for q in range(self.size)])
        return got.sorted()

    def _ghost_rows(self, rows: Rows, owner: np.ndarray) -> tuple[Rows, np.ndarray]:
        nb = rows.nbr_g.reshape(rows.n, rows.cap)
        own_nb = np.where(nb >= 0, owner[np.maximum(nb, 0)], -1)
        dest = [np.flatnonzero((own_nb == q).any(axis=1)) if q != self.rank
                else np.zeros(0, np.int64) for q in range(self.size)]
        return route(self.comm, rows, dest)

    def _install(self, rows: Rows, owner: np.ndarray, new_slots, first: bool = False,
                 t: float | None = None, step: int | None = None, acc=None) -> None:
        """Make the local arrays, the local model and the exchange plan from the owned rows."""
        ghosts, source = self._ghost_rows(rows, owner)
        cap, N = self._cap, self.global_model.n
        n_own = rows.n
        gid = np.concatenate([rows.gid, ghosts.gid])
        nbr_g = np.concatenate([rows.nbr_g, ghosts.nbr_g])
        nloc = gid.size
        order = np.argsort(gid)
        pos = np.searchsorted(gid[order], np.maximum(nbr_g, 0))
        pos = np.minimum(pos, nloc - 1)
        here = (nbr_g >= 0) & (gid[order][pos] == np.maximum(nbr_g, 0))
        nbr = np.where(here, order[pos], -1).astype(np.int32)
        if np.any((rows.nbr_g >= 0) & ~here[: n_own * cap]):
            raise RuntimeError("an owned pair has no ghost for its neighbour")
        mir = self._mirrors(gid, nbr_g, here, N)
        st = np.concatenate([rows.slot["st"], np.zeros_like(ghosts.slot["st"])])
        arrays = {k: np.concatenate([rows.slot[k], ghosts.slot[k]]) for k in self._slot_names}
        arrays["st"] = st
        for k in self._auto_names:
            arrays[k] = np.concatenate([rows.auto[k], ghosts.auto[k]])
        arrays.update(nbr=nbr, mir=mir,
                      count=(nbr_g.reshape(nloc, cap) >= 0).sum(axis=1).astype(np.int32))
        old = None if first else self.state
        for k in PER_RANK:
            arrays[k] = acc[k] if acc is not None else getattr(old, k)
        if old is None:
            self.state = MCAState(t=t, step=step, **arrays)
        else:  # the same object: MCASolver.step holds it across a re-layout
            for k, v in arrays.items():
                setattr(old, k, v)
            old.t = old.t if t is None else t
            old.step = old.step if step is None else step
        self.gid, self.n_own, self._owner = gid, n_own, owner
        self.model = self._local_model(gid)
        self._plan = self._make_plan(gid, nbr_g, source, owner, n_own)
        # every rank's neighbours are all the other ranks (decided together): the marks'
        # exchange then carries the global "any mark" (ParallelMCASolver._sync)
        self._nbrs_all = bool(self.comm.allreduce(len(self._plan.nbrs) == self.size - 1,
                                                  op=MPI.LAND))
        self._mark_buf = np.zeros(nloc * cap, np.int8)
        fbc = np.concatenate([rows.auto["_fbc"], ghosts.auto["_fbc"]])
        if not first:
            self._attach(fbc)
        if new_slots is not None and new_slots.size:
            self._init_contacts(new_slots)

    @staticmethod
    def _mirrors(gid, nbr_g, here, N) -> np.ndarray:
        cap = nbr_g.size // max(gid.size, 1)
        row_g = np.repeat(gid, cap)
        keys = np.where(here, row_g * N + np.maximum(nbr_g, 0), -1)
        sorter = np.argsort(keys)
        want = np.maximum(nbr_g, 0) * N + row_g
        pos = np.minimum(np.searchsorted(keys[sorter], want), keys.size - 1)
        found = here & (keys[sorter][pos] == want)
        return np.where(found, sorter[pos], -1).astype(np.int32)

    def _make_plan(self, gid, nbr_g, source, owner, n_own) -> HaloPlan:
        cap = self._cap
        nbrs = sorted(set(np.unique(source).tolist()) - {self.rank})
        own_of_nbr = np.where(nbr_g >= 0, owner[np.maximum(nbr_g, 0)], -1)
        slot_row = np.repeat(np.arange(gid.size), cap)
        send_auto, block, send_slot, recv_slot = {}, {}, {}, {}
        owned_slots = slot_row < n_own
        for q in nbrs:
            g = n_own + np.flatnonzero(source == q)
            block[q] = (int(g[0]), int(g[-1]) + 1)
            rows_q = np.flatnonzero((own_of_nbr[: n_own * cap] == q).reshape(n_own, cap)
                                    .any(axis=1))
            send_auto[q] = rows_q.astype(np.int64)
            send_slot[q] = np.flatnonzero(owned_slots & (own_of_nbr == q)).astype(np.int64)
            in_block = (slot_row >= block[q][0]) & (slot_row < block[q][1])
            recv_slot[q] = np.flatnonzero(in_block & (own_of_nbr == self.rank)).astype(np.int64)
        return HaloPlan(self.comm, nbrs, send_auto, block, send_slot, recv_slot)

    def _local_model(self, gid: np.ndarray) -> MCAModel:
        g = self.global_model
        pk = g.packing
        lp = replace(pk, points=np.array(pk.points[gid]), surface=np.array(pk.surface[gid]))
        kw = {}
        for f in fields(g):
            v = getattr(g, f.name)
            if f.name not in ("packing", "bonds", "mat") and isinstance(v, np.ndarray) \
                    and v.shape[:1] == (g.n,):
                kw[f.name] = np.ascontiguousarray(v[gid])
        return replace(g, packing=lp, bonds=np.empty((0, 2), np.int64), capacity=self._cap, **kw)

    def _attach(self, fbc: np.ndarray) -> None:
        """Per-automaton solver arrays for a new layout (boundary groups, wall forces)."""
        n, dim = self.model.n, self.model.dim
        self._fbc = fbc
        self._fwall = np.zeros((n, dim))
        self._twall = np.zeros(n) if dim == 2 else np.zeros((n, 3))
        self._remap_bcs()
        self.refresh_weights()
        self._has_contacts = self._has_contacts or bool(np.any(self.state.st == P.CONTACT))

    def _remap_bcs(self) -> None:
        own = np.arange(self.gid.size) < self.n_own
        self._bc_of = np.where(own, self._bc_of_g[self.gid], -1).astype(np.int32)
        self._bc_idx = np.flatnonzero(self._bc_of >= 0)
        self._bc_grp = self._bc_of[self._bc_idx].astype(np.int64)
        kinds = np.array([g.kind in (P.BC_FIXED, P.BC_VELOCITY) for g in self._groups] or [False])
        self._constrained = (self._bc_of >= 0) & kinds[np.maximum(self._bc_of, 0)]

    def _relayout(self, search: bool) -> None:
        rows = self._migrate(self._owned_rows())
        owner = self._directory(rows)
        new_slots = None
        if search:
            rows, new_slots = self._insert_contacts(rows, owner)
        self._install(rows, owner, new_slots)
