"""The crack trigger's distances kept between checks (zone_growth._crack_distances): the same
tips as the exact distance of every damaged automaton to the layer's inner edge
(coupling.zones.distance_to_facets) at every check."""

import numpy as np
import pytest

from mca_fem.coupling.zones import distance_to_facets
from mca_fem.zone_growth import _crack_distances


class _Scene:
    """The parts of a coupled scene the distances read: the body's automata count and the
    zone's inner edge (F, dim, dim) [m]."""

    def __init__(self, n_body: int, inner: np.ndarray):
        self.n_body = n_body
        self.zone = type("Zone", (), {"inner": inner})()


def _ring(dim: int, rng) -> np.ndarray:
    """An inner edge of segments (2D) or triangles (3D) around the unit square's middle."""
    if dim == 2:
        t = np.linspace(0.0, 2.0 * np.pi, 41)
        p = 0.5 + 0.3 * np.stack([np.cos(t), np.sin(t)], axis=1)
        return np.stack([p[:-1], p[1:]], axis=1)
    return 0.5 + 0.3 * rng.standard_normal((60, 3, 3)) / 3.0


@pytest.mark.parametrize("dim", [2, 3])
def test_kept_distances_give_the_exact_tips(dim):
    """2,000 automata drifting by up to 0.03 per check (the limit 0.05), damage spreading
    (automata join the damaged set at every check), 200 checks: every check's tips equal the
    exact ones (same automata, same order), the distances returned below the limit are the
    exact ones bit for bit, the others at least the limit; and a check measures only part of
    the damaged automata again (median share 0.22 in 2D, 0.10 in 3D; asserted < 0.8)."""
    rng = np.random.default_rng(3 + dim)
    n, limit = 2000, 0.05
    cs = _Scene(n, _ring(dim, rng))
    x = rng.random((n, dim))
    damaged = np.zeros(n, bool)
    measured = []
    calls = []
    import mca_fem.coupling.zones as zones

    exact_fn = zones.distance_to_facets

    def counting(points, facets):
        calls.append(points.shape[0])
        return exact_fn(points, facets)

    zones.distance_to_facets = counting
    try:
        for _ in range(200):
            x += rng.uniform(-1.0, 1.0, x.shape) * rng.choice([0.0, 0.001, 0.03], size=(n, 1))
            damaged |= rng.random(n) < 0.01
            which = np.flatnonzero(damaged)
            calls.clear()
            got = _crack_distances(cs, which, x[which], limit)
            measured.append(sum(calls) / max(which.size, 1))
            exact = distance_to_facets(x[which], cs.zone.inner)
            assert np.array_equal(which[got < limit], which[exact < limit])
            assert np.array_equal(got[exact < limit], exact[exact < limit])
            assert np.all(got[exact >= limit] >= limit)
    finally:
        zones.distance_to_facets = exact_fn
    print(f"{dim}D: median share of the damaged automata measured again {np.median(measured[20:]):.3f}")
    assert np.median(measured[20:]) < 0.8
    # a new scene starts afresh (nothing kept from another scene's edge)
    other = _Scene(n, cs.zone.inner * 0.5)
    which = np.flatnonzero(damaged)
    got = _crack_distances(other, which, x[which], limit)
    exact = distance_to_facets(x[which], other.zone.inner)
    assert np.array_equal(got[exact < limit], exact[exact < limit])
