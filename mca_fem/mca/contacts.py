"""Contact search of an MCA region: new contact pairs within the skin put into free slots (the
slots grown when a row is full), and their initial pair state."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit

from mca_fem.mca import params as P
from mca_fem.mca import topology

MAX_SEARCH_INTERVAL = 100  # steps: a body at rest now may be fast before the next contact search


@njit(cache=True)
def init_contact_slots(x, rad, nbr, slots, st, r0, epl, tau, mom, nprev, wp):
    """Per-slot state of newly inserted contact pairs (Numba): for each side k of ``slots``
    (Q, 2) int64 the contact state, r0 = r_i + r_j [m], no plastic strain, shear or moment,
    weight 1 (when ``wp`` is held) and the pair direction ``nprev`` from the positions x (N, dim) [m]."""
    dim = x.shape[1]
    for q in range(slots.shape[0]):
        for side in range(2):
            k = slots[q, side]
            i = k // (st.shape[0] // x.shape[0])
            j = nbr[k]
            st[k] = P.CONTACT
            r0[k] = rad[i] + rad[j]
            if epl.shape[0]:  # held only when a material yields (mca.state)
                epl[k] = 0.0
            if wp.shape[0]:  # held only with coupling weights (mca.state)
                wp[k] = 1.0
            dist = 0.0
            for d in range(dim):
                dist += (x[j, d] - x[i, d]) ** 2
            dist = math.sqrt(dist)
            for d in range(dim):
                nprev[k, d] = (x[j, d] - x[i, d]) / dist
            if tau.ndim == 1:
                tau[k] = 0.0
                mom[k] = 0.0
            else:
                for d in range(3):
                    tau[k, d] = 0.0
                    mom[k, d] = 0.0


class ContactSearch:
    """Contact search of :class:`mca_fem.mca.solver.MCASolver` (a mixin)."""

    def _search_contacts(self) -> None:
        s, m = self.state, self.model
        cap = m.capacity
        # the incremental rotations are dead here (the next drift or side pass writes them all):
        # freed during the search, whose work arrays would otherwise add to the peak memory
        self.__dict__.get("_work", {}).pop("dq", None)
        new, overflow = topology.find_new_contacts(s.x, m.rad, s.nbr, s.mir, s.count, cap,
                                                   self.skin)
        while overflow or (new.shape[0] and self._needs_room(new)):  # grow until all fit
            self._grow_slots(self.model.capacity + max(2, self.model.capacity // 4))
            new, overflow = topology.find_new_contacts(s.x, m.rad, s.nbr, s.mir, s.count,
                                                       self.model.capacity, self.skin)
        if new.shape[0]:
            slots = np.empty((new.shape[0], 2), np.int64)
            topology.insert_pairs(s.nbr, s.mir, s.count, self.model.capacity, new, slots)
            if (slots < 0).any():
                raise RuntimeError("contact insertion left pairs without a slot (capacity bug)")
            init_contact_slots(s.x, m.rad, s.nbr, slots, s.st, s.r0, s.epl, s.tau, s.mom, s.nprev,
                            s.wp)
            if s.heal.shape[0]:  # held only when a material heals (state.holds_healing)
                s.heal[slots.ravel()] = 0.0
            self._has_contacts = True
        vmax = float(np.sqrt((s.v**2).sum(axis=1).max())) if m.n else 0.0
        steps = self.skin / (2.0 * max(vmax, 1e-300) * self.dt)
        self._next_search = s.step + max(1, min(int(steps), MAX_SEARCH_INTERVAL))

    def _needs_room(self, new: np.ndarray) -> bool:
        add = np.bincount(new.ravel(), minlength=self.model.n)
        return bool(np.any(self.state.count + add > self.model.capacity))

    def _grow_slots(self, new_cap: int) -> None:
        s = self.state
        nbr, mir, perm = topology.resize_slots(s.nbr, s.mir, s.count, self.model.capacity, new_cap)
        used = perm >= 0
        for name in ("st", "r0", "epl", "gpl", "tau", "mom", "nprev", "wp", "heal"):
            old = getattr(s, name)
            if old.shape[0] == 0:  # an optional slot array not held (state.ensure_slot_state)
                continue
            order = "F" if old.flags.f_contiguous else "C"  # the slot vectors' layout (mca.state)
            arr = np.zeros((perm.shape[0],) + old.shape[1:], old.dtype, order=order)
            arr[used] = old[perm[used]]
            setattr(s, name, arr)
        s.nbr, s.mir = nbr, mir
        self.model = replace(self.model, capacity=new_cap)  # the caller's model is not changed
