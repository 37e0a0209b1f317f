"""The growth watch's and the coupled records' cheaper passes (:mod:`mca_fem.runner.watch_kernels`)
give the answers of the whole-region expressions they replace, at every look:

* the per-row linked counts and damage flags kept from look to look (only the changed slots
  visited) against a full recount, for slot arrays whose size is and is not a multiple of 8;
* the contact pre-check with its centroid bound against the brute-force test (a projectile
  point or its look-ahead point within the radius of a continuum cell centre), while a disc
  flies at the continuum and the answer turns from False to True, the k-d tree queried only
  at the looks the bound cannot decide;
* the layer's broken-bond count kept per coupled scene against
  :func:`mca_fem.coupled_run.layer_cracks`;
* the coupled stepper's finite-state check after each step: a non-finite FE displacement
  (the part of ``finite_state`` that ``check_state`` does not already look at) stops the run.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem.mca import params as P
from mca_fem.runner import watch_kernels as wk
from mca_fem.runner.growth_watch import GrowthWatch
from mca_fem.runner.records import LayerCracks


def _serial():
    return SimpleNamespace(model=SimpleNamespace(mesh=SimpleNamespace(
        comm=SimpleNamespace(size=1))))


@pytest.mark.parametrize("n, cap", [(501, 6), (400, 8), (3, 5)])
def test_kept_rows_match_a_full_recount(n, cap):
    rng = np.random.default_rng(n)
    m = n - n // 10
    st = rng.choice(np.array([P.FREE, P.LINKED, P.CONTACT], np.int8), n * cap,
                    p=[0.1, 0.8, 0.1])
    initial = rng.integers(0, cap + 1, m).astype(np.int64)
    counts = wk.linked_rows(st, cap, n, P.LINKED)
    flags = (initial > 0) & (counts[:m] < initial)
    prev, total = st.copy(), int(counts.sum())
    for look in range(200):
        k = int(rng.integers(0, 6))  # a few slots change (none at some looks), some twice
        idx = rng.integers(0, n * cap, k)
        st[idx] = rng.choice(np.array([P.FREE, P.LINKED, P.CONTACT], np.int8), k)
        if look % 50 == 0:
            st[-1] = P.LINKED if st[-1] != P.LINKED else P.CONTACT  # the last (tail) slot
        total += wk.update_rows(st, prev, cap, counts, initial, flags, P.LINKED)
        ref = (st.reshape(n, cap) == P.LINKED).sum(axis=1)
        np.testing.assert_array_equal(counts, ref)
        np.testing.assert_array_equal(flags, (initial > 0) & (ref[:m] < initial))
        np.testing.assert_array_equal(prev, st)
        assert total == int(np.count_nonzero(st == P.LINKED))


class _CountingTree:
    """A k-d tree that counts its queries for the nearest centre without a bound (one at each
    exact look of the contact pre-check)."""

    def __init__(self, points: np.ndarray):
        self.tree, self.n, self.exact = cKDTree(points), points.shape[0], 0

    def query(self, *args, **kwargs):
        self.exact += int("distance_upper_bound" not in kwargs)
        return self.tree.query(*args, **kwargs)


def test_contact_precheck_matches_brute_force():
    rng = np.random.default_rng(3)
    radius = 1e-4
    # continuum cell centres: a grid on y < 0 (the body below a flying disc)
    gx, gy = np.meshgrid(np.arange(-0.01, 0.01, 5e-4), np.arange(-0.005, 0.0, 5e-4))
    centres = np.column_stack([gx.ravel(), gy.ravel()])
    tree = _CountingTree(centres)
    # a disc of 80 automata 2.5 mm above, flying down at 50 m/s, jittering sideways
    ang = rng.uniform(0, 2 * np.pi, 80)
    rad = 1e-3 * np.sqrt(rng.uniform(0, 1, 80))
    x = np.column_stack([rad * np.cos(ang), 2.5e-3 + rad * np.sin(ang)])
    v = np.tile([0.0, -50.0], (80, 1))
    dt = 2e-8
    cs = SimpleNamespace(mca=SimpleNamespace(state=SimpleNamespace(x=x, v=v)), n_body=0,
                         fe=_serial(), layer_h=5e-4,
                         coupler=SimpleNamespace(dt_fine=dt, dt=dt, k=1))
    settings = SimpleNamespace(margin=2.0, lookahead=20)
    scene = SimpleNamespace(mca=SimpleNamespace(radius=radius))
    watch = GrowthWatch(settings)
    watch._tree = tree
    reach = max(settings.lookahead * dt, 2.0 * dt)
    r = settings.margin * 2.0 * radius + cs.layer_h
    answers, near = [], 0
    for look in range(3000):
        x += dt * v + rng.normal(0.0, 2e-8, x.shape)
        v[:, 0] += rng.normal(0.0, 0.5, 80)
        pts = np.concatenate([x, x + reach * v])
        want = bool((cKDTree(pts).query(centres, k=1)[0] < r).any())
        got = watch._contact(cs, scene)
        assert got == want, f"look {look}"
        answers.append(got)
        # the looks a bound cannot decide: a centre within the disc's extent, travel and r
        # (and 1 % more) of its centroid
        c = x.mean(axis=0)
        spread = (np.sqrt(((x - c) ** 2).sum(axis=1)).max()
                  + reach * np.sqrt((v * v).sum(axis=1)).max() + r)
        near += int(tree.tree.query(c, k=1)[0] <= 1.01 * spread)
        if look > 100 and all(answers[-50:]):
            break
    assert not answers[0] and answers[-1]  # both answers were met
    # the tree was asked only at the first look and where the bound could not decide
    assert 0 < near < 0.6 * len(answers)
    assert tree.exact <= near + 1, (tree.exact, near, len(answers))


def _lattice_cs(n_side: int, cap: int, rng):
    """A fake coupled scene: a square lattice of automata, bonds to the 4 neighbours (i < j),
    the slot arrays of them, an overlap band of columns."""
    n = n_side * n_side
    ij = np.arange(n).reshape(n_side, n_side)
    bonds = np.concatenate([np.column_stack([ij[:, :-1].ravel(), ij[:, 1:].ravel()]),
                            np.column_stack([ij[:-1].ravel(), ij[1:].ravel()])])
    nbr = np.full(n * cap, -1, np.int64)
    st = np.zeros(n * cap, np.int8)
    fill = np.zeros(n, np.int64)
    for a, b in bonds:
        for p, q in ((a, b), (b, a)):
            nbr[p * cap + fill[p]], st[p * cap + fill[p]] = q, P.LINKED
            fill[p] += 1
    overlap = np.zeros(n, bool)
    overlap[ij[:, n_side // 2:n_side // 2 + 3].ravel()] = True
    model = SimpleNamespace(n=n, capacity=cap, bonds=bonds.astype(np.int32))
    state = SimpleNamespace(st=st, nbr=nbr)
    mca = SimpleNamespace(model=model, state=state,
                          snapshot=lambda names: SimpleNamespace(model=model, state=state))
    coupler = SimpleNamespace(coupled=SimpleNamespace(weights=SimpleNamespace(overlap=overlap)))
    return SimpleNamespace(mca=mca, coupler=coupler, fe=_serial())


def test_layer_crack_count_matches_layer_cracks():
    from mca_fem.coupled_run import layer_cracks

    rng = np.random.default_rng(11)
    cs = _lattice_cs(30, 6, rng)
    st = cs.mca.state.st
    count = LayerCracks()
    seen = set()
    for look in range(60):
        linked = np.flatnonzero(st == P.LINKED)
        # break a few slots on one side only (the other side keeps LINKED: a half-broken
        # pair counts as linked where its linked side is an overlap automaton's) and free some
        st[rng.choice(linked, 8, replace=False)] = P.CONTACT
        st[rng.choice(linked, 2, replace=False)] = P.FREE
        got, want = count(cs), layer_cracks(cs)
        assert got == want, f"look {look}"
        seen.add(got)
    assert len(seen) > 10 and max(seen) > 0


def test_non_finite_fe_displacement_stops_the_coupled_run(tmp_path, monkeypatch):
    """A 2D plate (plate_impact, ~1 s): the FE displacement of one dof set to NaN at the run's
    last FE step (the automata and the FE velocity finite, so ``check_state`` passes it and
    no later step would turn it into a non-finite velocity): the run stops there as unstable."""
    from mca_fem import run
    from mca_fem.coupling.multirate import MultiRateSolver
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.02, H=0.01, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=4e-3, R=0.75e-3, speed=10.0, end_time=2e-5, frames=1)
    sc = dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, grow=False))
    one_step = MultiRateSolver._one_step
    poisoned = {}

    def poison(self):
        one_step(self)
        if self.mca.state.t >= sc.end_time - 0.5 * self.dt and not poisoned:
            self.fe.state.u.x.array[0] = np.nan
            poisoned["step"] = self.step_count

    monkeypatch.setattr(MultiRateSolver, "_one_step", poison)
    res = run(sc, "coupled", tmp_path / "nan", progress=False)
    assert poisoned["step"] > 5
    assert res.status == "unstable", res.summary["message"]
    assert "non-finite positions or velocities" in res.summary["message"]
    assert f"FE step {poisoned['step']} " in res.summary["message"]
    assert Path(res.summary["checkpoint"]).exists()
