"""When a coupled run checks its growth triggers: a cheap pre-check every FE step, the full
check (:func:`mca_fem.zone_growth.flag_cells`) only where it fires, and on a fixed cadence.

One full check costs about 3 FE steps on the main job's coupled scene with its geometry and
probe models kept per coupled scene (36–45 ms against a 12.7 ms step, 5 before; mostly the
continuum strain trigger, :func:`mca_fem.zone_strain.failing_cells`; docs/coupling.md, "The
growth check's cost"), too much for every step. The pre-check judges the two triggers that move
fast, with the full check's own criteria, in well under a step:

* **a crack approaching**: only when the body's linked pair count changed since the last look
  (a pair broke or healed), the damaged automata within ``crack_distance`` diameters of the
  layer's inner edge; an automaton whose last exact distance, less its move since, is still
  beyond that limit is not measured again (a distance is 1-Lipschitz: the same answer);
* **contact ahead**: the projectile automata and their look-ahead points (the travel in
  :func:`mca_fem.zone_growth.contact_reach`: ``lookahead`` automaton steps, the same for
  any k) within ``margin`` diameters plus the layer's cell size of a continuum cell
  centre (the full check's k-d tree of those centres, built once per coupled scene).

The full check also runs every :data:`FULL_CHECK_EVERY` automaton steps (counted from step 0 of
the automata, so the same in a restarted run and with element groups of any k), for the
continuum's own strain; the cadence never depends on the records (``output.energy_every``).
Under MPI the pre-check reads the gathered whole arrays, as the full check does, and rank 0's
answer is every rank's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FULL_CHECK_EVERY", "GrowthWatch"]

#: automaton steps between two unconditional full checks (the continuum strain trigger); the
#: zone's margin ahead of a crack covers the run of a crack in this interval
#: (:func:`mca_fem.zone_growth.crack_margin`). 10: on the demo's quick plate 11 growth events
#: (20: 7, one FE step: 25 and twice the wall time), the sphere on the glass block of
#: tests/coupling/test_zone_growth_3d.py completes (20: its zone reaches the block's far side).
FULL_CHECK_EVERY = 10


class GrowthWatch:
    """The pre-check of one run's growth (``settings``: its
    :class:`~mca_fem.zone_growth.GrowthSettings`)."""

    def __init__(self, settings) -> None:
        self.settings = settings
        self._cs = None
        self._tree = None
        self._linked = -1
        self._dist = self._xref = self._known = None
        self._bonds = None  # (the automata model, its bonds per automaton at the start)
        self._last = None  # the automaton step of the last look
        self.fired = 0  # full checks the pre-check asked for (not counting the cadence's)

    @staticmethod
    def interval(cs) -> float:
        """The time between two full checks of the continuum strain trigger [s]."""
        return FULL_CHECK_EVERY * cs.coupler.dt_fine

    def _prepare(self, cs, scene) -> None:
        """The continuum cell centres' k-d tree of a (new) coupled scene (the full check's)."""
        from mca_fem.zone_growth import continuum_tree

        self._cs, self._linked = cs, -1
        self._dist = self._xref = self._known = None  # the last exact crack distances
        tree = continuum_tree(cs, scene)
        self._tree = tree if tree.n else None

    def due(self, cs, scene) -> bool:
        """Whether the full check should run now, after an FE step (collective under MPI)."""
        step = int(cs.mca.state.step)  # automaton steps, the whole run's
        last, self._last = self._last, step
        if last is None:  # the first look of a run or a restart: the FE step before
            last = step - int(cs.coupler.k)
        if step // FULL_CHECK_EVERY != last // FULL_CHECK_EVERY:
            return True
        if cs is not self._cs:
            self._prepare(cs, scene)
        if self._tree is None:
            return False
        fire = self._crack(cs, scene) or self._contact(cs, scene)
        comm = cs.fe.model.mesh.comm
        if comm.size > 1:
            fire = bool(comm.bcast(fire, root=0))
        self.fired += int(fire)
        return fire

    def _crack(self, cs, scene) -> bool:
        from mca_fem.coupling.zones import distance_to_facets

        linked = cs.mca.linked_sides()
        if linked == self._linked or cs.zone.inner.shape[0] == 0:
            return False
        self._linked = linked
        idx, x = self._damaged(cs)
        if idx.size == 0:
            return False
        limit = self.settings.crack_distance * 2.0 * scene.mca.radius
        # a distance is 1-Lipschitz in the point: an automaton whose last exact distance,
        # less its move since, is at or beyond the limit (with a rounding allowance) cannot be
        # within it now; only the others are measured again (the same answer as measuring all)
        if self._dist is None:
            self._dist = np.full(cs.n_body, np.inf)
            self._xref = np.zeros((cs.n_body, x.shape[1]))
            self._known = np.zeros(cs.n_body, bool)
        moved = np.sqrt(((x - self._xref[idx]) ** 2).sum(axis=1))
        need = ~self._known[idx] | (self._dist[idx] - moved < limit * (1.0 + 1e-9))
        if not need.any():
            return False
        sel = idx[need]
        dist = distance_to_facets(x[need], cs.zone.inner)
        self._dist[sel], self._xref[sel], self._known[sel] = dist, x[need], True
        return bool((dist < limit).any())

    def _damaged(self, cs) -> tuple[np.ndarray, np.ndarray]:
        """The body's damaged automata (fewer linked sides than bonds at the start): their
        indices (D,) and positions (D, dim) [m], in global order (gathered under MPI)."""
        n = cs.n_body
        mca = cs.mca
        if cs.fe.model.mesh.comm.size > 1:
            from mca_fem.zone_growth import whole_automata

            x, _, damage = whole_automata(cs)
            idx = np.flatnonzero(damage[:n] > 0)
            return idx, x[idx]
        model, st = mca.model, mca.state.st
        if self._bonds is None or self._bonds[0] is not model:  # per model: its first bonds
            self._bonds = (model, np.bincount(model.bonds.ravel(), minlength=model.n)[:n])
        from mca_fem.mca import params as P

        linked = (st.reshape(model.n, model.capacity)[:n] == P.LINKED).sum(axis=1)
        initial = self._bonds[1]
        idx = np.flatnonzero((initial > 0) & (linked < initial))
        return idx, mca.state.x[idx]

    def _contact(self, cs, scene) -> bool:
        from mca_fem.zone_growth import contact_reach

        mca = cs.mca
        if cs.fe.model.mesh.comm.size == 1:
            xp, vp = mca.state.x[cs.n_body:], mca.state.v[cs.n_body:]
        else:
            xp, vp = mca.gather("x")[cs.n_body:], mca.gather("v")[cs.n_body:]
        if xp.shape[0] == 0:
            return False
        reach = contact_reach(cs, self.settings)
        r = self.settings.margin * 2.0 * scene.mca.radius + cs.layer_h
        # first one query around the projectiles' centroid: no continuum cell centre within
        # their extent, their look-ahead travel and r of it -> none within r of any of them
        centre = xp.mean(axis=0)
        extent = float(np.sqrt(((xp - centre) ** 2).sum(axis=1).max()))
        travel = reach * float(np.sqrt((vp * vp).sum(axis=1).max()))
        if not np.isfinite(self._tree.query(centre, k=1,
                                            distance_upper_bound=r + extent + travel)[0]):
            return False
        dist, _ = self._tree.query(np.concatenate([xp, xp + reach * vp]), k=1,
                                   distance_upper_bound=r)
        return bool(np.isfinite(dist).any())
