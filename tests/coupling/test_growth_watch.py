"""The growth watch's crack pre-check (:mod:`mca_fem.runner.growth_watch`) measures again only
the damaged automata that may have come within the crack distance since their last exact
distance (a distance is 1-Lipschitz in the point), and bounds a newly damaged automaton from
its neighbours' known distances before measuring it. Its answer must be, at every look, that
of measuring every damaged automaton (the brute-force minimum over the facets), and its damage
test (per-row linked counts kept from look to look, only the changed slots visited, which also
give the linked sides) that of :meth:`MCAResults.damage` and ``linked_sides()``.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from mca_fem.mca import params as P
from mca_fem.runner.growth_watch import GrowthWatch

CAP = 6


def _square_facets(half: float) -> np.ndarray:
    """The four edges (4, 2, 2) [m] of the square [-half, half]^2."""
    c = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return np.stack([np.stack([c[i], c[(i + 1) % 4]]) for i in range(4)])


def _brute_distance(p: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Distance (N,) of points (N, 2) to segments (F, 2, 2), every pair evaluated."""
    a, b = facets[:, 0][None], facets[:, 1][None]
    ab = b - a
    t = np.clip(((p[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.sqrt(((p[:, None] - q) ** 2).sum(-1)).min(axis=1)


class _Results:
    """The slice of an MCA solver the watch reads, with MCAResults' damage rule."""

    def __init__(self, x, st, bonds, nbr):
        self.model = SimpleNamespace(n=x.shape[0], capacity=CAP, bonds=bonds)
        self.state = SimpleNamespace(x=x, st=st, nbr=nbr)

    def linked_sides(self) -> int:
        return int(np.count_nonzero(self.state.st == P.LINKED))

    def damage(self) -> np.ndarray:
        linked = (self.state.st.reshape(self.model.n, CAP) == P.LINKED).sum(axis=1)
        initial = np.bincount(self.model.bonds.ravel(), minlength=self.model.n)
        return np.where(initial > 0, 1.0 - linked / np.maximum(initial, 1), 0.0)


def test_crack_precheck_matches_brute_force():
    rng = np.random.default_rng(7)
    n, n_body, radius = 400, 380, 1e-4
    d = 2.0 * radius
    inner = _square_facets(5e-3)
    x = rng.uniform(-4.5e-3, 4.5e-3, (n, 2))
    st = np.full(n * CAP, P.LINKED, dtype=np.int8)
    bonds = np.repeat(np.arange(n), CAP).reshape(n, CAP)  # every automaton CAP bonds
    from scipy.spatial import cKDTree

    nbr = cKDTree(x).query(x, k=CAP + 1)[1][:, 1:].ravel()  # the CAP nearest as neighbours
    mca = _Results(x, st, bonds, nbr)
    comm = SimpleNamespace(size=1)
    cs = SimpleNamespace(mca=mca, n_body=n_body, zone=SimpleNamespace(inner=inner),
                         fe=SimpleNamespace(model=SimpleNamespace(mesh=SimpleNamespace(comm=comm))))
    settings = SimpleNamespace(crack_distance=3.0)
    scene = SimpleNamespace(mca=SimpleNamespace(radius=radius))
    watch = GrowthWatch(settings)
    watch._prepare = lambda cs, scene: None
    watch._cs = cs
    watch._dist = watch._xref = watch._known = None
    measure = watch._facet_distance
    points = []

    def counted(pts, facets):
        points.append(pts.shape[0])
        return measure(pts, facets)

    watch._facet_distance = counted
    limit = settings.crack_distance * d
    fired = measured = 0
    newly, ever = 0, np.zeros(n_body, bool)
    for look in range(300):
        # a pair breaks somewhere (so the watch looks), and the automata drift; some walk
        # outward, so that the answer changes from False to True during the run
        st[rng.choice(np.flatnonzero(st == P.LINKED), 2, replace=False)] = P.CONTACT
        x += rng.normal(0.0, 2e-6, x.shape) + 1.5e-6 * np.sign(x)
        damaged = np.flatnonzero(mca.damage()[:n_body] > 0)
        newly += int((~ever[damaged]).sum())
        ever[damaged] = True
        want = bool((_brute_distance(x[damaged], inner) < limit).any()) if damaged.size else False
        got = watch._crack(cs, scene)
        assert got == want, f"look {look}"
        total, idx = watch._scan(cs)  # the one-pass scan: linked_sides() and the damage set
        assert total == mca.linked_sides()
        np.testing.assert_array_equal(idx, damaged)
        fired += int(got)
        measured = max(measured, int(watch._known.sum()) if watch._known is not None else 0)
    assert 0 < fired < 300  # both answers were met
    # the damage test is MCAResults.damage's
    idx, pos = watch._damaged(cs)
    ref = np.flatnonzero(mca.damage()[:n_body] > 0)
    np.testing.assert_array_equal(idx, ref)
    np.testing.assert_array_equal(pos, x[ref])
    assert measured > 0
    assert sum(points) > 0


def test_crack_running_at_the_layer_is_bounded_by_its_old_breaks():
    """A straight crack on a square lattice (spacing d, 4 bonds an automaton) runs one pair a
    look towards the zone's edge: the answer is the brute force's at every look, False until
    the tip comes within the crack distance, and the new tips are bounded from the old ones
    (their neighbours): a few of the newly damaged automata are measured, not each of them."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(5)
    radius = 1e-4
    d = 2.0 * radius
    inner = _square_facets(5e-3)
    side = 48
    g = (np.arange(side) - (side - 1) / 2) * d  # the lattice to +-4.7 mm
    gx, gy = np.meshgrid(g, g, indexing="ij")
    x = np.column_stack([gx.ravel(), gy.ravel()])
    n = x.shape[0]
    ij = np.arange(n).reshape(side, side)
    pairs = np.concatenate([np.column_stack([ij[:-1].ravel(), ij[1:].ravel()]),
                            np.column_stack([ij[:, :-1].ravel(), ij[:, 1:].ravel()])])
    nbr = np.full(n * CAP, -1, np.int64)
    st = np.zeros(n * CAP, np.int8)
    fill = np.zeros(n, np.int64)
    for a, b in pairs:
        for p, q in ((a, b), (b, a)):
            nbr[p * CAP + fill[p]], st[p * CAP + fill[p]] = q, P.LINKED
            fill[p] += 1
    assert cKDTree(x).query_pairs(1.01 * d).__len__() == pairs.shape[0]
    mca = _Results(x, st, pairs, nbr)
    comm = SimpleNamespace(size=1)
    cs = SimpleNamespace(mca=mca, n_body=n, zone=SimpleNamespace(inner=inner),
                         fe=SimpleNamespace(model=SimpleNamespace(mesh=SimpleNamespace(comm=comm))))
    settings = SimpleNamespace(crack_distance=3.0)
    scene = SimpleNamespace(mca=SimpleNamespace(radius=radius))
    watch = GrowthWatch(settings)
    watch._cs = cs
    measure = watch._facet_distance
    points = []

    def counted(pts, facets):
        points.append(pts.shape[0])
        return measure(pts, facets)

    watch._facet_distance = counted
    limit = settings.crack_distance * d
    row = side // 2
    answers = []
    for col in range(side // 4, side):  # the pair across the crack line here breaks
        a, b = ij[col, row], ij[col, row + 1]
        for p, q in ((a, b), (b, a)):
            st[p * CAP + np.flatnonzero(nbr[p * CAP:(p + 1) * CAP] == q)] = P.CONTACT
        x += rng.normal(0.0, 1e-7, x.shape)
        damaged = np.flatnonzero(mca.damage() > 0)
        want = bool((_brute_distance(x[damaged], inner) < limit).any())
        got = watch._crack(cs, scene)
        assert got == want, f"column {col}"
        answers.append(got)
    assert not answers[side // 2] and answers[-1]  # both answers were met
    # 2 automata newly damaged a look (72); measured: those of the first look and those near
    # the edge, again at each look once within the limit (12 measured)
    assert 0 < sum(points) < 0.25 * 2 * len(answers), (sum(points), 2 * len(answers))
