"""The state of an automata region carried into a larger region on the same lattice (a growing
zone): every old automaton keeps its whole state, every old pair its slot state; the automata
the larger region adds start at the reference configuration, bonded to their lattice neighbours,
for the caller to put into the continuum's state (:mod:`mca_fem.mca.conversion`).

Old automata are found in the new region by their reference position (the lattice site, or a
projectile's own position): the new region's fill must hold every old site. Pairs between two
old automata that the old state no longer holds (broken and moved apart, their slots freed) are
not re-created; contact pairs the old state formed are kept. The slots are laid out anew
(:func:`mca_fem.mca.topology.build_slots`, rows sorted by neighbour), with the per-slot state
moved along with its pair side.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.mca import params as P
from mca_fem.mca.state import hold_pair_weights, initial_state

if TYPE_CHECKING:
    from mca_fem.mca.model import MCAModel
    from mca_fem.mca.state import MCAState

__all__ = ["CarriedRegion", "site_map", "carry_state", "row_fields", "SLOT_FIELDS", "GLOBAL_FIELDS"]

#: per-slot state moved with its pair side (``nbr``, ``mir`` and ``count`` are laid out anew)
SLOT_FIELDS = ("st", "r0", "epl", "gpl", "tau", "mom", "nprev", "wp", "heal")
#: scalar and global entries of the state carried as they are
GLOBAL_FIELDS = ("t", "step", "e_boundary", "w_clip")


@dataclass
class CarriedRegion:
    """An automata region's model and state carried from a smaller one.

    Attributes:
        model: the larger region's model (its slot capacity raised when the pairs need it).
        state: its state.
        index (N_old,) int64: the new index of each old automaton.
        new (N_new,) int64: the automata the larger region adds (reference configuration,
            at rest, linked to their lattice neighbours).
    """

    model: MCAModel
    state: MCAState
    index: np.ndarray
    new: np.ndarray


def _equal_rows(old_x0: np.ndarray, new_x0: np.ndarray) -> np.ndarray | None:
    """Index (N_old,) of each old position among the new ones where every old one is found
    bit for bit (the same lattice formula on the same origin gives the same floats), else
    None: the rows ranked by the bit patterns of their coordinates, one sort and one search
    instead of a k-d tree."""
    n_new = new_x0.shape[0]
    bits = np.ascontiguousarray(np.concatenate([new_x0, old_x0]), np.float64).view(np.int64)
    key = np.zeros(bits.shape[0], np.int64)
    for col in range(bits.shape[1]):  # the rows' key refined by the rank of each coordinate
        _, rank = np.unique(bits[:, col], return_inverse=True)
        m = int(rank.max()) + 1
        if (int(key.max()) + 1) > (2**62) // m:  # ranked again before it could overflow
            key = np.unique(key, return_inverse=True)[1].ravel().astype(np.int64)
        key = key * m + rank.ravel()
    k_new, k_old = key[:n_new], key[n_new:]
    order = np.argsort(k_new, kind="stable")
    pos = np.minimum(np.searchsorted(k_new[order], k_old), n_new - 1)
    idx = order[pos]
    return idx.astype(np.int64) if np.array_equal(k_new[idx], k_old) else None


def site_map(old_x0: np.ndarray, new_x0: np.ndarray, radius: float) -> np.ndarray:
    """Index (N_old,) int64 of each old reference position among the new ones (within 1e-6 of
    the radius [m]); ValueError when an old automaton has no site in the new region. Where
    every old position is found bit for bit among the new ones (a grown zone's fill on the
    same lattice) by a sort (:func:`_equal_rows`), else by the nearest new site."""
    from scipy.spatial import cKDTree

    old_x0, new_x0 = np.asarray(old_x0, np.float64), np.asarray(new_x0, np.float64)
    if old_x0.shape[0] and new_x0.shape[0] and old_x0.shape[1:] == new_x0.shape[1:]:
        exact = _equal_rows(old_x0, new_x0)
        if exact is not None and np.unique(exact).size == exact.size:
            return exact
    dist, idx = cKDTree(new_x0).query(old_x0, k=1)
    missing = np.flatnonzero(dist > 1e-6 * radius)
    if missing.size:
        raise ValueError(f"{missing.size} automata of the old region have no site in the new "
                         f"one (first at {old_x0[missing[0]].tolist()} m): the new region must "
                         "contain the old one, on the same lattice")
    if np.unique(idx).size != idx.size:
        raise ValueError("two old automata map to one site of the new region")
    return idx.astype(np.int64)


def row_fields(state: MCAState) -> list[str]:
    """The per-automaton arrays of ``state`` (first axis N)."""
    n = state.x.shape[0]
    skip = set(SLOT_FIELDS) | {"nbr", "mir", "count"} | set(GLOBAL_FIELDS)
    return [f.name for f in fields(state) if f.name not in skip
            and isinstance(getattr(state, f.name), np.ndarray)
            and getattr(state, f.name).shape[:1] == (n,)]


def carry_state(old_model: MCAModel, old: MCAState, new_model: MCAModel,
                index: np.ndarray | None = None) -> CarriedRegion:
    """The state of ``new_model`` that continues ``old`` (module docstring). ``index``
    (N_old,) int: the new index of each old automaton where the caller built ``new_model``
    around the old one (:func:`mca_fem.runner.automata_setup.extended_body_model`: no site
    matching); default: found by the sites (:func:`site_map`)."""
    if index is None:
        index = site_map(np.asarray(old_model.x0), np.asarray(new_model.x0),
                         float(old_model.rad.min()))
    else:
        index = np.asarray(index, np.int64)
        if index.shape != (old_model.n,) or np.unique(index).size != index.size or (
                index.size and (index.min() < 0 or index.max() >= new_model.n)):
            raise ValueError(f"index must hold {old_model.n} distinct automata of the new "
                             f"model (0 .. {new_model.n - 1}), got shape {index.shape}")
    n_old, n = old_model.n, new_model.n
    is_old = np.zeros(n, bool)
    is_old[index] = True
    # the pairs of the new state: the old slots' pairs (mapped), and the bonds of new automata
    cap_old = old_model.capacity
    rows_old = np.repeat(np.arange(n_old), cap_old)
    used = old.nbr >= 0
    a, b = index[rows_old[used]], index[old.nbr[used]]
    half = a < b
    old_pairs = np.stack([a[half], b[half]], axis=1)
    bonds = np.asarray(new_model.bonds, np.int64)
    fresh = bonds[~(is_old[bonds[:, 0]] & is_old[bonds[:, 1]])]
    pairs = np.concatenate([old_pairs, fresh]) if fresh.size else old_pairs
    need = int(np.bincount(pairs.ravel(), minlength=n).max()) if pairs.size else 0
    model = new_model if need <= new_model.capacity else replace(new_model, capacity=need + 2)
    cap = model.capacity
    ref = initial_state(replace(model, bonds=pairs))  # reference slot state of every pair
    state = ref
    # per automaton and global entries: the old automata's as they were
    for name in row_fields(old):
        value = getattr(old, name)
        if getattr(state, name).shape[0] != n:  # held by the old state only (mca.state: fclip)
            setattr(state, name, np.zeros((n,) + value.shape[1:], value.dtype))
        getattr(state, name)[index] = value
    for name in GLOBAL_FIELDS:
        value = getattr(old, name)
        setattr(state, name, value.copy() if isinstance(value, np.ndarray) else value)
    # per slot: each old pair side moves to the slot of the same side in the new layout
    nbr = state.nbr  # the layout initial_state made from the pairs (build_slots: sorted rows)
    rows_new = np.repeat(np.arange(n), cap)
    occ = nbr >= 0
    key_new = rows_new[occ] * n + nbr[occ]
    slot_new = np.flatnonzero(occ)
    order = np.argsort(key_new, kind="stable")
    key_sorted, slot_sorted = key_new[order], slot_new[order]
    key_old = a * n + b  # every old side, both directions
    pos = np.searchsorted(key_sorted, key_old)
    dest = slot_sorted[pos]
    src = np.flatnonzero(used)
    if old.wp.shape[0]:  # the old region's weights (mca.state: 3D holds wp only when weighted)
        hold_pair_weights(state)
    for name in SLOT_FIELDS:
        new_a, old_a = getattr(state, name), getattr(old, name)
        if new_a.shape[0] and old_a.shape[0]:  # optional slot arrays may be empty (mca.state)
            new_a[dest] = old_a[src]
    state.st[~occ] = P.FREE
    return CarriedRegion(model, state, index, np.flatnonzero(~is_old))
