"""The neighbour search's sorted output and its kept last search, and the growth remap's exact
site match, against independent references (a k-d tree)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem.mca import pair_search
from mca_fem.mca.pair_search import neighbour_pairs
from mca_fem.mca.remap import site_map

R = 1.5e-4


def _hex(nx=60, ny=40, r=R):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = np.stack([(i + 0.5 * (j % 2)) * 2 * r, j * np.sqrt(3) * r], -1).reshape(-1, 2)
    return x + np.array([0.0123, -0.0071])


def _fcc(n=9, r=R):
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    return (g[:, None, :] + basis[None]).reshape(-1, 3) * (2 * np.sqrt(2) * r) + 0.0071


def _fresh(points, cutoff):
    pair_search._LAST.clear()
    return neighbour_pairs(points, cutoff)


def _clouds():
    rng = np.random.default_rng(3)
    for lattice in (_hex(), _fcc()):
        yield lattice  # neighbours at 2r to round-off: on the cutoff of the overlap check
        yield lattice + rng.normal(0.0, 1e-3 * R, lattice.shape)
    yield rng.random((3000, 2)) * 60 * R
    yield rng.random((3000, 3)) * 25 * R


@pytest.mark.parametrize("cloud", list(range(6)))
def test_pairs_sorted_and_those_of_a_kd_tree(cloud):
    """Every pair within the cutoff, each once, sorted by (i, j) as the kernel now writes them
    (no sort of the whole list afterwards): the k-d tree's pairs, sorted, at 2r (the lattice
    neighbours lie on it to round-off), at the bond cutoff 2r (1 + 1e-3) and beyond."""
    pts = np.ascontiguousarray(list(_clouds())[cloud])
    for cutoff in (2 * R, 2 * R * 1.001, 3 * R):
        got = _fresh(pts, cutoff)
        ref = cKDTree(pts).query_pairs(cutoff, output_type="ndarray")
        ref = ref[np.lexsort((ref[:, 1], ref[:, 0]))]
        assert np.array_equal(got, ref)


@pytest.mark.parametrize("cloud", list(range(6)))
def test_kept_search_answers_as_a_new_one(cloud):
    """A second search of the same, unchanged array (the surface flags, then the bonds and the
    overlap check of a model's set-up) at the same or a smaller cutoff gives a new search's
    pairs exactly (the kernel's own distance test on the kept ones); a copy of them (the
    caller may change it)."""
    pts = np.ascontiguousarray(list(_clouds())[cloud])
    for big, small in ((2 * R * 1.001, 2 * R * 1.001), (2 * R * 1.001, 2 * R),
                       (3 * R, 2 * R * 0.9995)):
        ref = _fresh(pts, small)
        first = _fresh(pts, big)
        kept = neighbour_pairs(pts, small)
        assert pair_search._LAST[2] == big  # answered from the kept search
        assert np.array_equal(kept, ref)
        kept[:] = -1
        assert np.array_equal(neighbour_pairs(pts, big), first)


def test_kept_search_not_used_for_other_points():
    """A changed array, another array with the same values, or a larger cutoff are searched
    anew: a pair moved into reach is found."""
    pts = _hex(20, 10)
    base = _fresh(pts, 2 * R * 1.001)
    assert pair_search._LAST[0] is pts
    pts[0] = pts[1] + np.array([0.0, 1.5 * R])  # a point moved next to automaton 1 (changed)
    moved = neighbour_pairs(pts, 2 * R * 1.001)
    ref = cKDTree(pts).query_pairs(2 * R * 1.001, output_type="ndarray")
    assert moved.shape[0] == ref.shape[0] != base.shape[0]
    wider = neighbour_pairs(pts, 3 * R)
    assert wider.shape[0] == cKDTree(pts).query_pairs(3 * R, output_type="ndarray").shape[0]
    other = pts.copy()
    assert np.array_equal(neighbour_pairs(other, 3 * R), wider)
    assert pair_search._LAST[0] is other


@pytest.mark.parametrize("dim", [2, 3])
def test_site_map_exact_match_and_kd_tree(dim):
    """Old sites taken out of a lattice (shuffled) are found bit for bit: the index a k-d
    tree's nearest site gives. Sites off by a round-off (1e-9 r) are matched by the nearest
    site as before; a site the new region lacks is a ValueError naming it."""
    rng = np.random.default_rng(5)
    new = _hex(80, 50) if dim == 2 else _fcc(10)
    pick = rng.permutation(new.shape[0])[: new.shape[0] // 2]
    old = new[pick]
    assert np.array_equal(site_map(old, new, R), pick)
    assert np.array_equal(site_map(old, new, R), cKDTree(new).query(old)[1])
    nudged = old + 1e-9 * R
    assert np.array_equal(site_map(nudged, new, R), pick)
    with pytest.raises(ValueError, match="no site in the new"):
        site_map(np.concatenate([old, new[:1] + 0.5 * R]), new, R)


def test_model_set_up_keeps_no_search():
    """After a model's set-up the kept search is dropped (it held the points, their copy and
    the pairs: ~150 B per automaton in 3D above the stepping arrays), and the bonds are the
    k-d tree's nearest-neighbour pairs."""
    from mca_fem.materials import Material
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import fill_region

    pk = fill_region("fcc", R, lambda x: np.ones(len(x), bool), [0.0] * 3, [12 * R] * 3)
    model = build_model(pk, Material(E=2.1e11, nu=0.3, rho=7850.0))
    assert pair_search._LAST == []
    ref = np.array(sorted(cKDTree(pk.points).query_pairs(2 * R * (1 + 1e-3))))
    assert np.array_equal(np.asarray(model.bonds, np.int64), ref)
