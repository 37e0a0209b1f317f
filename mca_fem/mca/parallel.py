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
  cross-rank slots; a linked side whose mirror side on the other rank is BREAKING is marked
  too, as the serial :func:`~mca_fem.mca.topology.mirror_breaks` does within a rank (each side
  decides from its own row, so the two sides of a pair can decide differently; those are
  counted in ``asymmetric_switches``), and the global number of marks (one ``Allreduce``).

At every contact search the layout is rebuilt (:meth:`ParallelMCASolver._relayout`,
:mod:`.parallel_layout`; the search: :mod:`.parallel_contacts`): automata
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
from pathlib import Path
from typing import TYPE_CHECKING

import numba
import numpy as np
from mpi4py import MPI

from mca_fem.mca import params as P
from mca_fem.mca import threads as thread_policy
from mca_fem.mca.conditions import new_group
from mca_fem.mca.model import MCAModel
from mca_fem.mca.parallel_contacts import DistributedContacts
from mca_fem.mca.parallel_layout import PER_RANK, TOPOLOGY, DistributedLayout
from mca_fem.mca.parallel_results import SNAPSHOT_FIELDS, DistributedResults
from mca_fem.mca.partition import rcb
from mca_fem.mca.rows import Rows
from mca_fem.mca.solver import DEFAULT_SAFETY, MCASolver, UnstableRunError
from mca_fem.mca.state import MCAState, full_slot_state, initial_state
from mca_fem.mca.time_step import checked_time_step, model_critical_time_step

if TYPE_CHECKING:
    from numpy.typing import ArrayLike
    
    from mca_fem.mca.conditions import History

__all__ = ["SNAPSHOT_FIELDS", "ParallelMCASolver", "field_kinds", "threads_per_rank"]

_SWITCHING = (P.BREAKING, P.HEALING)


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
        if name in PER_RANK or name in TOPOLOGY:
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


class ParallelMCASolver(DistributedLayout, DistributedContacts, DistributedResults, MCASolver):
    """:class:`MCASolver` of one MCA region distributed over the ranks of ``comm``.

    Args:
        model: the whole region, the same on every rank.
        comm: the communicator (default COMM_WORLD).
        threads: Numba threads per rank; default :func:`mca_fem.mca.threads.choose` with at
            most :func:`threads_per_rank` (cores / ranks on the node), the free cores and one
            thread per ``MIN_AUTOMATA_PER_THREAD`` automata of the rank. Numba's pool is only
            ever lowered (``NUMBA_NUM_THREADS`` caps it).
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
        nt = (thread_policy.choose(None, model.n // self.size, cores=threads_per_rank(self.comm))
              if threads is None else int(threads))
        numba.set_num_threads(max(1, min(nt, numba.config.NUMBA_NUM_THREADS)))
        self._owner0, self._boxes = self._partition(model, owner)
        self._margin = float(model.rad.max()) if margin is None else float(margin)
        self._cap = model.capacity
        self._dt_fixed, self._dt_crit_g = self._global_dt(dt, safety, allow_unsafe, dt_crit)
        self._bc_of_g = np.full(model.n, -1, np.int32)
        self._switching = bool(np.any(model.mat[:, P.CRIT] != P.CRIT_NONE)
                               or np.any(model.mat[:, P.HEAL_P] > 0))
        self.asymmetric_switches = 0
        # a distributed region holds every optional slot array (serial ones may be empty)
        g_state = full_slot_state(initial_state(model) if state is None else state)
        self._auto_names, self._slot_names = field_kinds(model, g_state)
        rows = self._initial_rows(g_state, np.flatnonzero(self._owner0 == self.rank))
        self._install(rows, self._directory(rows), None, first=True, t=0.0, step=0,
                      acc={k: getattr(g_state, k) for k in PER_RANK})
        skin = 0.5 * float(model.rad.max()) if contact_skin is None else contact_skin
        super().__init__(self.model, dt=self._dt_fixed, safety=safety, allow_unsafe=allow_unsafe,
                         contacts=contacts, contact_skin=skin, state=self.state,
                         checkpoint_dir=checkpoint_dir)

    def _set_threads(self) -> None:
        """No governor: the constructor set the count per rank (the ranks step together)."""
        self._governor = None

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
                    memo[0] = model_critical_time_step(model)
                return memo[0]

            try:
                if not (0 < safety <= 1):
                    raise ValueError(f"safety must lie in (0, 1], got {safety!r}")
                result = (checked_time_step(model, dt, safety, allow_unsafe, crit),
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

    # ------------------------------------------------------------------ contacts


    # ------------------------------------------------------------------ the step's hooks

    def _sync(self, stage: str, count: int = 0) -> int:
        s = self.state
        if stage == "positions":
            self._plan.exchange([s.x, s.v, s.rot, s.rot_prev, s.om], [], "positions")
        elif stage == "sides":
            weights = [self.mean_weights] if self.mean_weights.size else []  # 2D "fitted" ē
            self._plan.exchange([s.ebar, s.sig_m, s.sig_eq], [s.epl, s.gpl, s.tau, s.mom, *weights],
                                "sides")
        elif stage == "marks":
            if not self._switching:
                return count
            before = count
            theirs, added = self._mirror_marks(count)
            count += added
            if self._nbrs_all and before + theirs == 0:
                # every other rank is a neighbour and none marked a side before the exchange:
                # no side is marked anywhere (a mirror mark needs a mark on the other side),
                # known on every rank alike without the Allreduce
                return 0
            buf = np.array([count], np.int64)
            self.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.SUM)
            return int(buf[0])
        return count

    def _mirror_marks(self, count: int = 0) -> tuple[int, int]:
        """The serial :func:`~mca_fem.mca.topology.mirror_breaks` across ranks: the other
        rank's decisions on the mirror sides of this rank's cross-rank pairs (received into the
        ghost slots), and a linked owned side whose mirror side is BREAKING marked BREAKING
        too. ``count``: this rank's marks before, sent along. Returns (the neighbours' marks
        before the exchange, the number of sides marked here). The decisions made by one side
        only (which the serial run makes symmetric the same way) are counted in
        ``asymmetric_switches``."""
        s, out = self.state, self._mark_buf
        before = self._plan.exchange_marks(s.st, out, count)
        added = 0
        for q in self._plan.nbrs:
            m = self._plan.recv_slot[q]
            k = s.mir[m]  # the owned sides (their mirrors are the ghost slots m)
            m, k = m[k >= 0], k[k >= 0]
            theirs = np.isin(out[m], _SWITCHING)
            mine = np.isin(s.st[k], _SWITCHING)
            self.asymmetric_switches += int(np.count_nonzero(theirs != mine))
            flip = k[(out[m] == P.BREAKING) & (s.st[k] == P.LINKED)]
            s.st[flip] = P.BREAKING
            added += int(flip.size)
        return before, added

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


    def add_bc(self, automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
               history: History | None = None, name: str | None = None) -> int:
        """As :meth:`MCASolver.add_bc`, with global indices (M,) or a global mask (N,)."""
        g = self.global_model  # the serial checks, on the global indices
        idx, group = new_group(g.n, g.dim, self._bc_of_g, self._groups, automata, kind, value,
                               history, name)
        gid = len(self._groups)
        self._groups.append(group)
        self._bc_of_g[idx] = gid
        self._remap_bcs()
        return gid

    def set_weights(self, wi: np.ndarray, wm: np.ndarray | None, wp: np.ndarray) -> None:
        """Not for a distributed region: put the weights into the whole model and the state
        before distributing (``ParallelMCASolver(model, state=...)``)."""
        raise NotImplementedError("ParallelMCASolver.set_weights: build the whole model with "
                                  "its weights and pass the state with wp instead")


    # ------------------------------------------------------------------ checkpoints


