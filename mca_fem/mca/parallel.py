"""An MCA region distributed over MPI ranks (``mca`` mode): geometric ownership, ghost automata,
halo exchange between the kernel passes, migration and deterministic sums.

Layout (per rank, local indices): owned automata ``0 .. n_own-1`` sorted by global id, then the
ghost automata (every automaton of another rank that is a pair neighbour of an owned one), in
blocks per owner rank. Every row keeps the serial slot layout: the slots of an automaton sit at the
same positions as in a serial run, ``nbr`` points to local indices and ``mir`` to the mirror slot
in the (owned or ghost) neighbour row. Ghost slots are stored as FREE, so the unchanged kernels
(:mod:`kernels2d`, :mod:`kernels3d`) run over all local rows: ghosts cost a loop over empty slots
and their results are discarded (overwritten by the next exchange, never summed). Each owned
automaton sums over its own slots in slot order with the same inputs as in a serial run, so the
trajectory is the serial one **bit for bit**, whatever the partition.

A step exchanges, with neighbour ranks only (:class:`mca_fem.mca.halo.HaloPlan`):

* "positions" (before the forces): x, v, rotation, previous rotation, omega of the ghosts;
* "sides" (before the pair forces, and again after breaks): ebar, sig_m, sig_eq of the ghosts and
  epl, tau, mom of the mirror sides of cross-rank pairs;
* "marks" (after the pair forces, fracture/healing models only): the switching marks of the
  cross-rank slots (both sides decide on identical data; disagreements are counted in
  ``asymmetric_switches``) and the global number of marks (one ``Allreduce`` of an integer).

At every contact search the layout is rebuilt (:meth:`ParallelMCASolver._relayout`): automata
that left their rank's box (grown by a margin) migrate with their pair state, new contact pairs are
found against a geometric halo and put into the lowest free slot in global pair order (as the
serial search does), and the ghosts and the exchange plan are rebuilt.

Energies and other sums are taken over the owned automata gathered in global-id order, so they
equal the serial values bit for bit (the per-rank accumulators of boundary and clipped work are
summed over ranks: partition-dependent round-off only).

Set-up needs the full :class:`MCAModel` on every rank (it is cheap to build and deterministic);
the state is then distributed.
"""

from __future__ import annotations

import os
from dataclasses import fields, replace
from pathlib import Path

import numba
import numpy as np
from mpi4py import MPI

from mca_fem.mca import params as P
from mca_fem.mca import solver as _solver
from mca_fem.mca.halo import HaloPlan
from mca_fem.mca.model import MCAModel
from mca_fem.mca.partition import in_box, part_of, rcb
from mca_fem.mca.rows import Rows, allgather_rows, route
from mca_fem.mca.solver import DEFAULT_SAFETY, MCASolver, UnstableRunError
from mca_fem.mca.rank_files import rank_part
from mca_fem.mca.state import MCAState, initial_state, load_state, save_state
from mca_fem.mca.topology import find_new_contacts

_PER_RANK = ("e_boundary", "w_clip")  # per-process accumulators, summed over ranks
_TOPOLOGY = ("nbr", "mir", "count")  # rebuilt from global ids at every re-layout
_SWITCHING = (P.BREAKING, P.HEALING)
#: the state fields a :meth:`ParallelMCASolver.snapshot` gathers by default
SNAPSHOT_FIELDS = ("x", "v", "om", "f", "trq", "sig_m", "sig_eq", "st", "nbr")


def threads_per_rank(comm: MPI.Comm) -> int:
    """Numba threads per rank so that ranks x threads <= the cores of a node (>= 1)."""
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    ranks_here = node.Get_size()
    node.Free()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, int(cores or 1) // ranks_here)


def field_kinds(model: MCAModel, state: MCAState) -> tuple[list[str], list[str]]:
    """Names of the per-automaton and per-slot arrays of a state (from their first dimension)."""
    n, ns = model.n, model.n * model.capacity
    auto, slot = [], []
    for name, a in state.arrays().items():
        if name in _PER_RANK or name in _TOPOLOGY:
            continue
        if a.shape[0] == n:
            auto.append(name)
        elif a.shape[0] == ns:
            slot.append(name)
        else:
            raise ValueError(f"state array {name!r} of shape {a.shape} is neither per automaton "
                             f"({n},...) nor per slot ({ns},...): the distributed layout cannot "
                             f"place it")
    return auto, slot


class ParallelMCASolver(MCASolver):
    """:class:`MCASolver` of one MCA region distributed over the ranks of ``comm``.

    Args:
        model: the whole region, the same on every rank.
        comm: the communicator (default COMM_WORLD).
        threads: Numba threads per rank; default :func:`threads_per_rank` (cores / ranks on the
            node). Numba's pool is only ever lowered (``NUMBA_NUM_THREADS`` caps it).
        margin: an automaton migrates when it leaves its rank's box by more than this [m]
            (default one radius).
        owner: optional ownership (N,) int of the automata instead of the RCB partition (no
            migration then).
        state: the whole region's starting state (global order, the same on every rank;
            default the unstressed one), e.g. with initial velocities set.
        dt_crit: the critical step [s] the region reports (:attr:`dt_crit`) and checks ``dt``
            against; default the linearised limit of ``model`` (an eigen-solve on rank 0),
            e.g. a coupled run passes the unweighted limit it reports serially.
        Other arguments as :class:`MCASolver` (``dt``, ``safety``, ``allow_unsafe``,
        ``contacts``, ``contact_skin``, ``checkpoint_dir``).

    Boundary conditions take global automaton indices or masks (N,), as in serial. Results:
    :meth:`gather` gives any per-automaton field in global order on every rank.
    """

    def __init__(self, model: MCAModel, comm: MPI.Comm | None = None, dt: float | None = None,
                 safety: float = DEFAULT_SAFETY, allow_unsafe: bool = False,
                 contacts: bool | None = None, contact_skin: float | None = None,
                 checkpoint_dir: str | Path | None = None, threads: int | None = None,
                 margin: float | None = None, owner: np.ndarray | None = None,
                 state: MCAState | None = None, dt_crit: float | None = None):
        self.comm = MPI.COMM_WORLD if comm is None else comm
        self.rank, self.size = self.comm.Get_rank(), self.comm.Get_size()
        self.global_model = model
        self._check_same_model(model)
        nt = threads_per_rank(self.comm) if threads is None else int(threads)
        numba.set_num_threads(max(1, min(nt, numba.config.NUMBA_NUM_THREADS)))
        self._owner0, self._boxes = self._partition(model, owner)
        self._margin = float(model.rad.max()) if margin is None else float(margin)
        self._cap = model.capacity
        self._dt_fixed, self._dt_crit_g = self._global_dt(dt, safety, allow_unsafe, dt_crit)
        self._bc_of_g = np.full(model.n, -1, np.int32)
        self._switching = bool(np.any(model.mat[:, P.CRIT] != P.CRIT_NONE)
                               or np.any(model.mat[:, P.HEAL_P] > 0))
        self.asymmetric_switches = 0
        g_state = initial_state(model) if state is None else state
        self._auto_names, self._slot_names = field_kinds(model, g_state)
        rows = self._initial_rows(g_state, np.flatnonzero(self._owner0 == self.rank))
        self._install(rows, self._directory(rows), None, first=True, t=0.0, step=0,
                      acc={k: getattr(g_state, k) for k in _PER_RANK})
        skin = 0.5 * float(model.rad.max()) if contact_skin is None else contact_skin
        super().__init__(self.model, dt=self._dt_fixed, safety=safety, allow_unsafe=allow_unsafe,
                         contacts=contacts, contact_skin=skin, state=self.state,
                         checkpoint_dir=checkpoint_dir)

    # ------------------------------------------------------------------ set-up

    def _check_same_model(self, model: MCAModel) -> None:
        n = np.array([model.n, -model.n], np.int64)
        ext = np.empty(2, np.int64)
        self.comm.Allreduce(n, ext, op=MPI.MAX)
        if ext[0] != -ext[1]:
            raise ValueError(f"the ranks hold different models (N from {-ext[1]} to {ext[0]}): "
                             f"build the same model on every rank")

    def _partition(self, model: MCAModel, owner):
        if owner is None:
            return rcb(model.x0, self.size)
        own = np.asarray(owner).astype(np.int32).ravel()
        if own.shape != (model.n,) or own.min() < 0 or own.max() >= self.size:
            raise ValueError(f"owner must give a rank in [0, {self.size - 1}] for each of the "
                             f"{model.n} automata")
        empty = np.setdiff1d(np.arange(self.size), own)
        if empty.size:
            raise ValueError(f"the partition leaves rank(s) {empty.tolist()} without automata")
        return own, None

    def _global_dt(self, dt, safety, allow_unsafe, dt_crit=None) -> tuple[float, float]:
        """The step and stable step of the whole model, from rank 0 (the same error on every
        rank); ``dt_crit`` given: that limit, no eigen-solve."""
        result = None
        if self.rank == 0:
            model, memo = self.global_model, [None if dt_crit is None else float(dt_crit)]

            def crit() -> float:
                if memo[0] is None:
                    memo[0] = _solver.model_critical_time_step(model)
                return memo[0]

            try:
                if not (0 < safety <= 1):
                    raise ValueError(f"safety must lie in (0, 1], got {safety!r}")
                result = (_solver.checked_time_step(model, dt, safety, allow_unsafe, crit),
                          crit(), None)
            except ValueError as err:
                result = (None, None, str(err))
        dt_ok, crit_g, err = self.comm.bcast(result, root=0)
        if err is not None:
            raise ValueError(err)
        return dt_ok, crit_g

    def _checked_dt(self, dt, safety) -> float:
        self._dt_crit = self._dt_crit_g
        return self._dt_fixed

    @property
    def dt_crit(self) -> float:
        """The stable step [s] of the whole model (computed on rank 0 at set-up)."""
        return self._dt_crit_g

    def _initial_rows(self, g: MCAState, own: np.ndarray) -> Rows:
        cap = self._cap
        sl = (own[:, None] * cap + np.arange(cap)).ravel()
        auto = {k: getattr(g, k)[own] for k in self._auto_names}
        auto["_fbc"] = np.zeros((own.size, self.global_model.dim))
        return Rows(own.astype(np.int64), auto, {k: getattr(g, k)[sl] for k in self._slot_names},
                    g.nbr[sl].astype(np.int64), cap)

    # ------------------------------------------------------------------ layout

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
        for k in _PER_RANK:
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

    # ------------------------------------------------------------------ contacts

    def _search_contacts(self) -> None:
        self._relayout(search=True)
        s = self.state
        v2 = (s.v[: self.n_own] ** 2).sum(axis=1)
        vmax = np.array([float(np.sqrt(v2.max())) if v2.size else 0.0])
        self.comm.Allreduce(MPI.IN_PLACE, vmax, op=MPI.MAX)
        steps = self.skin / (2.0 * max(float(vmax[0]), 1e-300) * self.dt)
        self._next_search = s.step + max(1, min(int(steps), _solver.MAX_SEARCH_INTERVAL))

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
        _solver._init_new_slots(s.x, self.model.rad, s.nbr, np.stack([k, k], axis=1), s.st, s.r0,
                                s.epl, s.tau, s.mom, s.nprev, s.wp)
        self._has_contacts = True

    def _any(self, flag: bool) -> bool:
        buf = np.array([1 if flag else 0], np.int64)
        self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.MAX)
        return bool(buf[0])

    # ------------------------------------------------------------------ the step's hooks

    def _sync(self, stage: str, count: int = 0) -> int:
        s = self.state
        if stage == "positions":
            self._plan.exchange([s.x, s.v, s.rot, s.rot_prev, s.om], [], "positions")
        elif stage == "sides":
            self._plan.exchange([s.ebar, s.sig_m, s.sig_eq], [s.epl, s.tau, s.mom], "sides")
        elif stage == "marks":
            if not self._switching:
                return count
            self._check_marks()
            buf = np.array([count], np.int64)
            self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.SUM)
            return int(buf[0])
        return count

    def _check_marks(self) -> None:
        s, out = self.state, self._mark_buf
        self._plan.exchange_marks(s.st, out)
        for q in self._plan.nbrs:
            m = self._plan.recv_slot[q]
            theirs = np.isin(out[m], _SWITCHING)
            mine = np.isin(s.st[s.mir[m]], _SWITCHING)
            self.asymmetric_switches += int(np.count_nonzero(theirs != mine))

    def check_stability(self, growth: float = 0.5) -> None:
        """As :meth:`MCASolver.check_stability`, decided the same on every rank (collective)."""
        s, n = self.state, self.n_own
        if self._any(not (np.isfinite(s.x[:n]).all() and np.isfinite(s.v[:n]).all())):
            path = self.save(self.checkpoint_dir / f"unstable-step{s.step}.npz")
            raise UnstableRunError(f"MCA run unstable at step {s.step} (t = {s.t:.6g} s): "
                                   f"non-finite positions or velocities on some rank; state "
                                   f"saved to {path}", path)
        super().check_stability(growth)

    def _sum(self, a: np.ndarray) -> float:
        return float(self.gather(a).sum())

    def _total(self, value: float) -> float:
        buf = np.array([value])
        self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.SUM)
        return float(buf[0])

    # ------------------------------------------------------------------ public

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
        view = MCASolver.__new__(MCASolver)
        view.model = replace(self.global_model, capacity=cap)
        view.state = view_state
        view.dt, view._dt_crit = self.dt, self.dt_crit
        return view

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

    def add_bc(self, automata: np.ndarray, kind: str, value=None, history=None,
               name: str | None = None) -> int:
        """As :meth:`MCASolver.add_bc`, with global indices (M,) or a global mask (N,)."""
        probe = MCASolver.__new__(MCASolver)  # the serial checks, on the global indices
        probe.model, probe._groups, probe._bc_of = self.global_model, self._groups, self._bc_of_g
        group = MCASolver.add_bc(probe, automata, kind, value, history, name)
        self._bc_of_g = probe._bc_of
        self._remap_bcs()
        return group

    def set_weights(self, wi, wm, wp) -> None:
        """Not for a distributed region: put the weights into the whole model and the state
        before distributing (``ParallelMCASolver(model, state=...)``)."""
        raise NotImplementedError("ParallelMCASolver.set_weights: build the whole model with "
                                  "its weights and pass the state with wp instead")

    def damage(self) -> np.ndarray:
        """Fraction of each automaton's initial bonds no longer linked (N,), global order."""
        s, n, cap = self.state, self.n_own, self._cap
        linked = (s.st[: n * cap] == P.LINKED).reshape(n, cap).sum(axis=1).astype(np.float64)
        linked = self.gather(np.concatenate([linked, np.zeros(self.model.n - n)]))
        initial = np.bincount(self.global_model.bonds.ravel(), minlength=self.global_model.n)
        return np.where(initial > 0, 1.0 - linked / np.maximum(initial, 1), 0.0)

    def fragments(self) -> np.ndarray:
        """Fragment id (N,) in global order: components of the linked pairs, largest first."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.global_model.n
        pr = self.global_pairs()
        pr = pr[pr[:, 2] == P.LINKED]
        g = coo_matrix((np.ones(pr.shape[0]), (pr[:, 0], pr[:, 1])), shape=(n, n))
        _, labels = connected_components(g, directed=False)
        sizes = np.bincount(labels)
        order = np.argsort(-sizes, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        return rank[labels]

    # ------------------------------------------------------------------ checkpoints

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
                      acc={k: getattr(state, k) for k in _PER_RANK})
        self.dt, self.e0 = float(meta["dt"]), float(meta["e0"])
        self._next_search = int(meta["next_search"])
        self._has_contacts = bool(meta["has_contacts"])
