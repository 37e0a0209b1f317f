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
  beyond that limit is not measured again (a distance is 1-Lipschitz: the same answer), and
  (serial) a newly damaged automaton is first bounded from the known distances of its slots'
  neighbours (a crack's new break is next to its old ones; :func:`.watch_kernels.
  crack_candidates`): on the main job 89 exact measures in a run instead of 518. The linked
  count and the damaged automata are kept per row and brought up to date from the slots that
  changed since the last look (serial; :func:`.watch_kernels.update_rows`), and up to
  :attr:`GrowthWatch.BRUTE_POINTS` points are measured against every facet (no facet tree
  built for them, the same minimum);
* **contact ahead**: the projectile automata and their look-ahead points (the travel in
  :func:`mca_fem.zone_growth.contact_reach`: ``lookahead`` automaton steps, the same for
  any k) within ``margin`` diameters plus the layer's cell size of a continuum cell
  centre (the full check's k-d tree of those centres, built once per coupled scene). The
  nearest centre's distance from the projectiles' centroid, measured at an exact look, less
  the centroid's move since, bounds it from below: while that bound exceeds the projectiles'
  extent, their look-ahead travel and the radius, no point can be within the radius (the
  exact look's first test, whose answer is then False) and the k-d tree is not queried.

The full check also runs every :data:`FULL_CHECK_EVERY` automaton steps (counted from step 0
of the automata, so the same in a restarted run and with element groups of any k), for the
continuum's own strain, except while that trigger provably cannot fire
(:meth:`GrowthWatch.quiet_until`): in a body that started at rest, loaded only by its
projectiles (no loads, fixed supports, no rigid impactors), a strain at the trigger's level
reaches the continuum no sooner than the P-wave of the fastest material (c_P) covers the
distance between the disturbed region and the layer's inner edge. A lower bound L of that
distance is kept from check to check: L ← min(L − c_P Δt, D), D the distance of the projectile
automata and the damaged automata (where new waves start) to the layer; the checks are skipped
until the time L / c_P has elapsed, the first after it on the grid of the fixed cadence. Once
the bound is used up (and after any growth event or restart) the fixed cadence runs on. A check
is skipped too while the continuum is exactly at rest (u = 0: no strain, in any scene). The
checks that are made are those of the fixed cadence and the skipped ones cannot find a cell,
so the results are the fixed cadence's bit for bit (tests/coupling/test_growth_watch.py:
the brute-force check at every skipped one; docs/benchmarks.md, issue 14's cadence).
Under MPI the pre-check reads the gathered whole arrays, as the full check does, and rank 0's
answer is every rank's.
"""

from __future__ import annotations

import numpy as np

from mca_fem.runner import watch_kernels as wk

__all__ = ["FULL_CHECK_EVERY", "GrowthWatch"]

#: automaton steps between two full checks of the fixed cadence (the continuum strain trigger;
#: skipped where it cannot fire); the zone's margin ahead of a crack covers the run of a crack
#: in this interval (:func:`mca_fem.zone_growth.crack_margin`). 10: on the demo's quick plate
#: 11 growth events (20: 7, one FE step: 25 and twice the wall time), the sphere on the glass
#: block of tests/coupling/test_zone_growth_3d.py completes (20: its zone reaches the block's
#: far side).
FULL_CHECK_EVERY = 10


class GrowthWatch:
    """The pre-check of one run's growth (``settings``: its
    :class:`~mca_fem.zone_growth.GrowthSettings`) and the full checks' cadence."""

    def __init__(self, settings) -> None:
        self.settings = settings
        self._cs = None
        self._tree = None
        self._linked = -1
        self._dist = self._xref = self._known = None
        # (serial) (the automata model, its bonds per automaton at the start (M,), the slot
        # states at the last look (N cap,), linked slots per row (N,), damage flags (M,),
        # the linked total)
        self._rows = None
        self._probe = None  # (centroid (dim,) [m], its nearest continuum centre [m])
        self._cand = None  # (facets, (K, F) every facet's index per row): brute-force rows
        self._last = None  # the automaton step of the last look
        self._reach = None  # (time [s], L [m]): the disturbed region's distance bound
        self._quiet = -np.inf  # the strain trigger cannot fire before this time [s]
        self.fired = 0  # full checks the pre-check asked for (not counting the cadence's)
        self.skipped = 0  # checks of the fixed cadence skipped by the bound

    @staticmethod
    def interval(cs) -> float:
        """The time between two full checks of the fixed cadence [s] (also the crack
        margin's time, :func:`mca_fem.zone_growth.crack_margin`)."""
        return FULL_CHECK_EVERY * cs.coupler.dt_fine

    @staticmethod
    def bound_applies(scene) -> bool:
        """Whether the quiet bound holds for ``scene``: no loads, fixed supports, no rigid
        impactors (only the projectiles disturb a body at rest)."""
        fixed = all(s.kind == "fixed" and s.velocity is None and s.history is None
                    and s.omega is None for s in scene.supports)
        return fixed and not scene.loads and not scene.impactors

    def quiet_until(self, cs, scene, first: bool) -> float:
        """The time [s] before which the continuum strain trigger cannot fire (-inf: no
        bound), from the bound L kept since the first look (``first``: this is it; the body
        and the continuum must then be at rest but for the projectiles). Collective under MPI
        (every rank the same answer)."""
        t = float(cs.mca.state.t)
        if first:
            self._reach = None
            if self.bound_applies(scene) and self._at_rest(cs):
                self._reach = (0.0, np.inf)
        if self._reach is None or cs.zone.inner.shape[0] == 0:
            self._reach = None
            return -np.inf
        from mca_fem.coupling.zones import distance_to_facets

        speed = max(m.c_p for m in scene.materials.values())
        mca, comm = cs.mca, cs.fe.model.mesh.comm
        xp = mca.state.x[cs.n_body:] if comm.size == 1 else mca.gather("x")[cs.n_body:]
        src = np.concatenate([xp, self._damaged(cs)[1]])
        t0, left = self._reach
        left -= speed * (t - t0)
        if src.shape[0]:  # a source's waves start where it is (and where it was: c_P > v)
            gap = float(distance_to_facets(src, cs.zone.inner).min())
            left = min(left, gap - (2.0 * speed * t if first else 0.0))
        if comm.size > 1:
            left = float(comm.bcast(left, root=0))
        if not left > 0.0:
            self._reach = None  # used up: the fixed cadence from now on
            return -np.inf
        self._reach = (t, left)
        return t + left / speed

    @staticmethod
    def _continuum_at_rest(cs) -> bool:
        """u = 0 in the whole continuum: no strain, so no criterion can pass (exact, for any
        scene; collective under MPI)."""
        rest = not cs.fe.state.u.x.array.any()
        comm = cs.fe.model.mesh.comm
        if comm.size > 1:
            from mpi4py import MPI

            rest = bool(comm.allreduce(int(rest), op=MPI.MIN))
        return rest

    def _at_rest(self, cs) -> bool:
        """The continuum (u = v = 0) and the body's automata (v = 0) at rest: the projectiles
        are the only motion (collective under MPI)."""
        fe, mca, comm = cs.fe, cs.mca, cs.fe.model.mesh.comm
        rest = not (fe.state.u.x.array.any() or fe.state.v.x.array.any())
        v = mca.state.v[:cs.n_body] if comm.size == 1 else mca.gather("v")[:cs.n_body]
        rest = rest and not v.any()
        if comm.size > 1:
            from mpi4py import MPI

            rest = bool(comm.allreduce(int(rest), op=MPI.MIN))
        return rest

    def _prepare(self, cs, scene) -> None:
        """The continuum cell centres' k-d tree of a (new) coupled scene (the full check's)."""
        from mca_fem.zone_growth import continuum_tree

        if self._cs is not None:  # a growth event: a new layer, the bound is not carried
            self._reach, self._quiet = None, -np.inf
        self._cs, self._linked = cs, -1
        self._dist = self._xref = self._known = None  # the last exact crack distances
        self._probe = self._cand = None
        tree = continuum_tree(cs, scene)
        self._tree = tree if tree.n else None

    def due(self, cs, scene) -> bool:
        """Whether the full check should run now, after an FE step (collective under MPI)."""
        step = int(cs.mca.state.step)  # automaton steps, the whole run's
        last, self._last = self._last, step
        t = float(cs.mca.state.t)
        if cs is not self._cs:
            self._prepare(cs, scene)
        if last is None:  # the first look of a run or a restart: the FE step before
            last = step - int(cs.coupler.k)
            if step == int(cs.coupler.k):  # a new run's first look (a restart has no bound)
                self._quiet = self.quiet_until(cs, scene, first=True)
        grid = step // FULL_CHECK_EVERY != last // FULL_CHECK_EVERY  # the fixed cadence's
        if grid:
            if t >= self._quiet and self._reach is not None:
                self._quiet = self.quiet_until(cs, scene, first=False)
            if not (t < self._quiet or self._continuum_at_rest(cs)):
                return True
            self.skipped += 1  # the crack look below runs without a new break too
        if self._tree is None:
            return False
        fire = self._crack(cs, scene, force=grid) or self._contact(cs, scene)
        comm = cs.fe.model.mesh.comm
        if comm.size > 1:
            fire = bool(comm.bcast(fire, root=0))
        self.fired += int(fire)
        return fire

    def _crack(self, cs, scene, force: bool = False) -> bool:
        """The crack trigger (module docstring); ``force``: look also without a new break
        (a skipped check of the fixed cadence: a damaged automaton may have drifted)."""
        if cs.zone.inner.shape[0] == 0:
            return False
        serial = cs.fe.model.mesh.comm.size == 1
        linked = self._update(cs) if serial else cs.mca.linked_sides()
        if linked == self._linked and not force:
            return False
        self._linked = linked
        limit = self.settings.crack_distance * 2.0 * scene.mca.radius
        # a distance is 1-Lipschitz in the point: an automaton whose last exact distance (or a
        # lower bound of it), less its move since, is at or beyond the limit (with a rounding
        # allowance) cannot be within it now; only the others are measured again (the same
        # answer as measuring all). Serial: a newly damaged automaton is first bounded from
        # its known neighbours (a crack's new break is next to its old ones)
        allow = limit * (1.0 + 1e-9)
        if serial:
            x = cs.mca.state.x
            self._distances_for(cs.n_body, x.shape[1])
            st = cs.mca.state
            sel = wk.crack_candidates(self._rows[4], x, self._xref, self._dist, self._known,
                                      allow, st.nbr, int(cs.mca.model.capacity))
            if sel.size == 0:
                return False
            pts = x[sel]
        else:
            idx, x = self._damaged(cs)
            if idx.size == 0:
                return False
            self._distances_for(cs.n_body, x.shape[1])
            moved = np.sqrt(((x - self._xref[idx]) ** 2).sum(axis=1))
            need = ~self._known[idx] | (self._dist[idx] - moved < allow)
            if not need.any():
                return False
            sel, pts = idx[need], x[need]
        dist = self._facet_distance(pts, cs.zone.inner)
        self._dist[sel], self._xref[sel], self._known[sel] = dist, pts, True
        return bool((dist < limit).any())

    def _distances_for(self, n: int, dim: int) -> None:
        """The kept distances (n,) [m] (exact where measured, else a lower bound from the
        neighbours), the points (n, dim) [m] they hold for and which are known."""
        if self._dist is None:
            self._dist = np.full(n, np.inf)
            self._xref = np.zeros((n, dim))
            self._known = np.zeros(n, bool)

    #: points up to which a look measures every facet (no facet tree): the tree's set-up
    #: (~0.1 ms for 400 facets) costs more than 32 points against all of them
    BRUTE_POINTS = 32

    def _facet_distance(self, pts: np.ndarray, facets: np.ndarray) -> np.ndarray:
        """Distance (P,) [m] of points (P, dim) to the nearest facet (F, dim, dim): the
        minimum over all facets, bit for bit :func:`~mca_fem.coupling.zones.distance_to_facets`
        (the same per-facet distance; the tree only skips facets farther than the best)."""
        from mca_fem.coupling.zones import distance_to_facets

        if pts.shape[0] > self.BRUTE_POINTS or facets.shape[0] == 0:
            return distance_to_facets(pts, facets)
        from mca_fem.fem.facet_kernels import nearest_of_candidates

        if self._cand is None or self._cand[0] is not facets:
            every = np.arange(facets.shape[0], dtype=np.int64)
            self._cand = (facets, np.ascontiguousarray(np.broadcast_to(
                every, (self.BRUTE_POINTS, every.size))),
                np.ascontiguousarray(facets, dtype=np.float64))
        return nearest_of_candidates(np.ascontiguousarray(pts, dtype=np.float64),
                                     self._cand[2], self._cand[1][:pts.shape[0]])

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
        idx = self._scan(cs)[1]
        return idx, mca.state.x[idx]

    def damaged(self, cs) -> np.ndarray | None:
        """(serial) The indices (D,) of the body's damaged automata now (``damage() > 0``:
        fewer linked sides than bonds at the start; the kept per-row flags brought up to
        date, :meth:`_update`); None under MPI."""
        if cs.fe.model.mesh.comm.size > 1:
            return None
        return self._scan(cs)[1]

    def _scan(self, cs) -> tuple[int, np.ndarray]:
        """(serial) The linked pair sides of the whole region (``linked_sides()``) and the
        indices (D,) of the body's damaged automata (:meth:`_update`)."""
        total = self._update(cs)
        return total, np.flatnonzero(self._rows[4])

    def _update(self, cs) -> int:
        """(serial) Bring the kept per-row linked counts and damage flags of the body's
        automata up to the slot states now (only the slots changed since the last look are
        visited; all of them for a new model); returns the linked sides of the whole region
        (``linked_sides()``)."""
        from mca_fem.mca import params as P

        model, st = cs.mca.model, cs.mca.state.st
        rows = self._rows
        if rows is None or rows[0] is not model or rows[2].shape != st.shape:
            n, cap = int(model.n), int(model.capacity)
            initial = (np.bincount(model.bonds.ravel(), minlength=n)[:cs.n_body]
                       .astype(np.int64))
            counts = wk.linked_rows(st, cap, n, int(P.LINKED))
            flags = (initial > 0) & (counts[:cs.n_body] < initial)
            self._rows = rows = [model, initial, st.copy(), counts, flags, int(counts.sum())]
        else:
            rows[5] += wk.update_rows(st, rows[2], int(model.capacity), rows[3], rows[1],
                                      rows[4], int(P.LINKED))
        return rows[5]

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
        # the bound of the last exact look: the nearest centre from the centroid now is at
        # least its distance then less the centroid's move (1-Lipschitz); beyond the
        # projectiles' extent, travel and r (with a rounding allowance) the first test below
        # would find no centre
        c, ext, vmax = wk.projectile_spread(xp, vp)
        if self._probe is not None:
            c0, d0 = self._probe
            low = d0 - float(np.sqrt(((c - c0) ** 2).sum()))
            if low > (r + ext + reach * vmax) * (1.0 + 1e-9) + 1e-9 * d0:
                return False
        # first one query around the projectiles' centroid: no continuum cell centre within
        # their extent, their look-ahead travel and r of it -> none within r of any of them
        centre = xp.mean(axis=0)
        extent = float(np.sqrt(((xp - centre) ** 2).sum(axis=1).max()))
        travel = reach * float(np.sqrt((vp * vp).sum(axis=1).max()))
        self._probe = (centre, float(self._tree.query(centre, k=1)[0]))
        if not np.isfinite(self._tree.query(centre, k=1,
                                            distance_upper_bound=r + extent + travel)[0]):
            return False
        dist, _ = self._tree.query(np.concatenate([xp, xp + reach * vp]), k=1,
                                   distance_upper_bound=r)
        return bool(np.isfinite(dist).any())
