"""The nearest-facet distance through a bounding-volume tree (fem/facet_kernels.nearest_distance,
used by coupling/zones.distance_to_facets) against the brute-force minimum of facet_distance over
every facet, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.coupling.zones import distance_to_facets
from mca_fem.fem.facet_kernels import nearest_distance
from mca_fem.fem.point_location import facet_distance


def _brute(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    nf = facets.shape[0]
    return facet_distance(np.repeat(points, nf, axis=0),
                          np.tile(facets, (len(points), 1, 1))).reshape(len(points), nf).min(1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("nf", [1, 3, 5, 400])
def test_tree_distance_equals_the_brute_force_minimum(dim, nf):
    """Facets of mixed sizes (a quarter 3x larger), points near, inside and far (6x the
    facets' extent), and points on facets' vertices (distance 0)."""
    rng = np.random.default_rng(20 + dim + nf)
    facets = rng.random((nf, 1, dim)) + 0.05 * rng.standard_normal((nf, dim, dim))
    facets[: nf // 4] *= 3.0
    points = np.concatenate([rng.random((300, dim)) * 1.5, rng.random((20, dim)) * 9.0 - 3.0,
                             facets[: min(nf, 5), 0]])
    d = nearest_distance(points, facets)
    assert np.array_equal(d, _brute(points, facets))
    assert np.array_equal(distance_to_facets(points, facets), d)
    assert np.all(d[-min(nf, 5):] == 0.0)


def test_tree_distance_on_a_closed_surface_and_degenerate_sets():
    """The 12 triangles of a unit cube's faces: the distance of inner points is their distance
    to the nearest face (closed form); a set of identical facets; no facet (inf)."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    tris = np.array([[corners[q[0]], corners[q[1]], corners[q[2]]] for q in quads]
                    + [[corners[q[0]], corners[q[2]], corners[q[3]]] for q in quads])
    p = np.random.default_rng(3).random((500, 3))
    want = np.minimum(p, 1.0 - p).min(axis=1)
    np.testing.assert_allclose(nearest_distance(p, tris), want, rtol=1e-14, atol=1e-15)
    same = np.repeat(tris[:1], 7, axis=0)
    assert np.array_equal(nearest_distance(p, same), _brute(p, same))
    assert np.all(np.isinf(nearest_distance(p, np.zeros((0, 3, 3)))))
