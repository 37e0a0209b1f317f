"""Results of an MCA region (damage, fragments, linked pairs, the whole-region view) and its
checkpoint (bit-exact save and restore)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from mca_fem.mca import params as P
from mca_fem.mca.model import MCAModel
from mca_fem.mca.state import load_state, save_state


def fragment_ids(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Fragment id (n,) int of n automata linked by the pairs (a[k], b[k]): the connected
    components, numbered from the largest (ties in the order of their first automaton)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(a.shape[0]), (a, b)), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    order = np.argsort(-np.bincount(labels), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[labels]


class Results:
    """Results and checkpoints of :class:`mca_fem.mca.solver.MCASolver` (a mixin)."""

    @classmethod
    def results_view(cls, model: MCAModel, state: object, dt: float, dt_crit: float) -> "Results":
        """A read-only solver-shaped view for results and records: ``model`` (the whole
        model), ``state`` (any object with the state arrays it is asked for), ``dt`` and
        ``dt_crit`` [s]. Its results methods (:meth:`damage`, :meth:`fragments`, ...) work;
        stepping it is meaningless (no boundary tables, kernels or forces)."""
        return cls._as_view(cls.__new__(cls), model, state, dt, dt_crit)

    def _as_view(self, model: MCAModel, state: object, dt: float, dt_crit: float) -> "Results":
        """Fill a bare instance as the view of :meth:`results_view` (returns it)."""
        self.model, self.state, self.dt, self._dt_crit = model, state, float(dt), dt_crit
        return self

    @property
    def whole_model(self) -> MCAModel:
        """The model of the whole region in global automaton order (a distributed region holds
        only its local rows in ``model``)."""
        return self.model

    def snapshot(self, names: tuple[str, ...] | None = None) -> "Results":
        """A solver-shaped view of the whole region for results and records (``model``: the
        whole model, ``state``: the named state arrays in global order). Serial: the solver
        itself; a distributed region gathers (:meth:`ParallelMCASolver.snapshot`)."""
        return self

    def linked_sides(self) -> int:
        """Pair sides in the linked state over the whole region (each linked pair counts 2)."""
        return int(np.count_nonzero(self.state.st == P.LINKED))

    def damage(self) -> np.ndarray:
        """Fraction of each automaton's initial bonds that are no longer linked (N,)."""
        s = self.state
        rows = np.repeat(np.arange(self.model.n), self.model.capacity)
        linked = np.bincount(rows, weights=(s.st == P.LINKED), minlength=self.model.n)
        initial = np.bincount(self.model.bonds.ravel(), minlength=self.model.n)
        return np.where(initial > 0, 1.0 - linked / np.maximum(initial, 1), 0.0)

    def fragments(self) -> np.ndarray:
        """Fragment id (N,) int: connected components of the linked pairs (largest first)."""
        s, n = self.state, self.model.n
        rows = np.repeat(np.arange(n), self.model.capacity)
        keep = s.st == P.LINKED
        return fragment_ids(n, rows[keep], s.nbr[keep])

    def save(self, path: str | Path) -> Path:
        """Checkpoint the state (bit-exact) with the run settings needed to restart."""
        meta = {"dt": self.dt, "e0": self.e0, "capacity": self.model.capacity,
                "next_search": self._next_search, "dim": self.model.dim, "n": self.model.n,
                "has_contacts": self._has_contacts}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return save_state(self.state, path, meta)

    def restore(self, path: str | Path) -> None:
        """Continue from a checkpoint written by :meth:`save` for the same model."""
        state, meta = load_state(path)
        if meta.get("n") != self.model.n or meta.get("dim") != self.model.dim:
            raise ValueError(f"checkpoint {path} is for n={meta.get('n')}, dim={meta.get('dim')}, "
                             f"not this model (n={self.model.n}, dim={self.model.dim})")
        self.state = state
        if int(meta["capacity"]) != self.model.capacity:
            self.model = replace(self.model, capacity=int(meta["capacity"]))
        self.dt = float(meta["dt"])
        # None: saved before its first step (a scene rebuilt by growth at the last record)
        self.e0 = None if meta["e0"] is None else float(meta["e0"])
        self._next_search = int(meta["next_search"])
        # a checkpoint without the flag (older files): derived from the pair states
        flag = meta.get("has_contacts")
        self._has_contacts = (bool(np.any(state.st == P.CONTACT)) if flag is None
                              else bool(flag))
