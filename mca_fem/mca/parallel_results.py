"""Results and checkpoints of a distributed MCA region: fields gathered in global order, the
whole-region view, damage and fragments, and one checkpoint file per rank."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from mca_fem.mca import params as P
from mca_fem.mca.model import MCAModel
from mca_fem.mca.parallel_layout import PER_RANK
from mca_fem.mca.rank_files import rank_part
from mca_fem.mca.results import fragment_ids
from mca_fem.mca.rows import Rows, allgather_rows
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.state import load_state, save_state


#: the state fields a :meth:`ParallelMCASolver.snapshot` gathers by default
SNAPSHOT_FIELDS = ("x", "v", "om", "f", "trq", "sig", "sig_m", "sig_eq", "st", "nbr")


class DistributedResults:
    """Results and checkpoints of :class:`mca_fem.mca.parallel.ParallelMCASolver` (a mixin)."""

    def gather(self, a: np.ndarray | str) -> np.ndarray:
        """A per-automaton array (local rows, or a state field name) in global order (N, ...)
        on every rank (collective)."""
        arr = getattr(self.state, a) if isinstance(a, str) else a
        own = np.ascontiguousarray(arr[: self.n_own], dtype=np.float64)
        w = int(np.prod(own.shape[1:], dtype=np.int64))
        counts = self._gather_counts * w
        buf = np.empty((int(counts.sum()),))
        self.comm.Allgatherv([own.ravel(), MPI.DOUBLE],
                             [buf, (counts, np.concatenate([[0], np.cumsum(counts)[:-1]])),
                              MPI.DOUBLE])
        out = np.empty((self.global_model.n,) + own.shape[1:])
        out[self._gather_gid] = buf.reshape((-1,) + own.shape[1:])
        return out

    def counts(self) -> np.ndarray:
        """Owned automata per rank (size,)."""
        return np.asarray(self._gather_counts)

    def global_pairs(self) -> np.ndarray:
        """(Q, 3) int64 rows (gid_i, gid_j, state) of every occupied owned slot, all ranks, sorted
        (each pair appears once per side)."""
        s, n, cap = self.state, self.n_own, self._cap
        k = np.flatnonzero(s.nbr[: n * cap] >= 0)
        mine = np.stack([self.gid[k // cap], self.gid[s.nbr[k]], s.st[k].astype(np.int64)], 1)
        allp = allgather_rows(self.comm, np.ascontiguousarray(mine, np.int64))
        return allp[np.lexsort((allp[:, 1], allp[:, 0]))]

    @property
    def whole_model(self) -> MCAModel:
        return self.global_model

    def snapshot(self, names: tuple[str, ...] | None = None) -> MCASolver:
        """A serial-shaped :class:`MCASolver` view of the whole region (collective): ``model``
        the whole model (with the current slot capacity), ``state`` the named fields (default
        :data:`SNAPSHOT_FIELDS`) gathered in global order, slot fields in the serial slot
        layout with global neighbour indices. Read-only: stepping it is meaningless. Its
        :meth:`~MCASolver.damage` and :meth:`~MCASolver.fragments` work from the gathered
        ``st``/``nbr``."""
        from types import SimpleNamespace

        names = SNAPSHOT_FIELDS if names is None else tuple(names)
        s, n, cap = self.state, self.n_own, self._cap
        view_state = SimpleNamespace(t=s.t, step=s.step)
        for name in names:
            if name == "nbr":
                nb = s.nbr[: n * cap]
                local = np.where(nb >= 0, self.gid[np.maximum(nb, 0)], -1).reshape(n, cap)
                view_state.nbr = self._gather_slots(local).astype(np.int32)
            elif name == "st":
                view_state.st = self._gather_slots(s.st[: n * cap].reshape(n, cap)).astype(np.int8)
            else:
                setattr(view_state, name, self.gather(name))
        return MCASolver.results_view(replace(self.global_model, capacity=cap), view_state,
                                      self.dt, self.dt_crit)

    def _gather_slots(self, owned: np.ndarray) -> np.ndarray:
        """Owned slot rows (n_own, cap) -> (N·cap,) in global order."""
        pad = np.zeros((self.model.n, owned.shape[1]))
        pad[: owned.shape[0]] = owned
        return self.gather(pad).ravel()

    def wall_forces(self) -> np.ndarray:
        return self.gather(self._fwall)

    def linked_sides(self) -> int:
        n, cap = self.n_own, self._cap
        buf = np.array([np.count_nonzero(self.state.st[: n * cap] == P.LINKED)], np.int64)
        self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.SUM)
        return int(buf[0])

    def ball_force(self, k: int) -> np.ndarray:
        """Force of the automata on ball k (dim,) [N; N/m in 2D], summed over the owned
        automata of every rank (collective)."""
        f = np.ascontiguousarray(-self._fball[: self.n_own, k].sum(axis=0))
        self.comm.Allreduce(MPI.IN_PLACE, f, op=MPI.SUM)
        return f

    def damage(self) -> np.ndarray:
        """Fraction of each automaton's initial bonds no longer linked (N,), global order."""
        s, n, cap = self.state, self.n_own, self._cap
        linked = (s.st[: n * cap] == P.LINKED).reshape(n, cap).sum(axis=1).astype(np.float64)
        linked = self.gather(np.concatenate([linked, np.zeros(self.model.n - n)]))
        initial = np.bincount(self.global_model.bonds.ravel(), minlength=self.global_model.n)
        return np.where(initial > 0, 1.0 - linked / np.maximum(initial, 1), 0.0)

    def fragments(self) -> np.ndarray:
        """Fragment id (N,) in global order: components of the linked pairs, largest first."""
        pr = self.global_pairs()
        pr = pr[pr[:, 2] == P.LINKED]
        return fragment_ids(self.global_model.n, pr[:, 0], pr[:, 1])

    def _rank_path(self, path: str | Path) -> Path:
        return rank_part(path, self.rank, self.size)

    def save(self, path: str | Path) -> Path:
        """Checkpoint (collective): one file per rank, ``<path>.rank<r>-of-<size>.npz``;
        restart with :meth:`restore` on the same number of ranks (bit-exact)."""
        meta = {"dt": self.dt, "e0": self.e0, "capacity": self._cap,
                "next_search": self._next_search, "dim": self.model.dim,
                "n": self.global_model.n, "n_own": self.n_own, "size": self.size,
                "rank": self.rank, "has_contacts": self._has_contacts,
                "gid": self.gid.tolist(), "fbc": self._fbc[: self.n_own].tolist()}
        out = self._rank_path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        save_state(self.state, out, meta)
        self.comm.Barrier()
        return out

    def restore(self, path: str | Path) -> None:
        """Continue from :meth:`save` files of the same model and rank count (collective)."""
        p = self._rank_path(path)
        err = None
        try:
            state, meta = load_state(p)
            if meta.get("size") != self.size or meta.get("n") != self.global_model.n:
                err = (f"checkpoint {p} is for {meta.get('size')} ranks and N={meta.get('n')}, "
                       f"not {self.size} ranks and N={self.global_model.n}")
        except ValueError as e:
            err = str(e)
        errs = [e for e in self.comm.allgather(err) if e]
        if errs:
            raise ValueError(errs[0])
        n, cap = int(meta["n_own"]), int(meta["capacity"])
        self._cap = cap
        gid = np.asarray(meta["gid"], np.int64)  # all local rows, owned first
        auto = {k: getattr(state, k)[:n] for k in self._auto_names}
        auto["_fbc"] = np.asarray(meta["fbc"], np.float64).reshape(n, self.global_model.dim)
        nbr = state.nbr[: n * cap]
        rows = Rows(gid[:n], auto, {k: getattr(state, k)[: n * cap] for k in self._slot_names},
                    np.where(nbr >= 0, gid[np.maximum(nbr, 0)], -1), cap)
        self._install(rows, self._directory(rows), None, t=state.t, step=state.step,
                      acc={k: getattr(state, k) for k in PER_RANK})
        self.dt, self.e0 = float(meta["dt"]), float(meta["e0"])
        self._next_search = int(meta["next_search"])
        self._has_contacts = bool(meta["has_contacts"])
