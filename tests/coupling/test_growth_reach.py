"""How far one growth event reaches ahead of a crack (:mod:`mca_fem.zone_reach`) and its
setting ``mca.grow_crack_ahead``.

References: the geometry of a straight crack (its direction is the line's, exactly, at its
front; nothing inside it or in a round damage cloud), the closed-form capsule of cells within
a radius of a segment, the halving of the reach against the body-share cap, and the setting's
round trip through a case file.
"""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem.zone_reach import crack_directions, ray_points, reach_ahead


def _crack(theta: float, length: float = 10.0, step: float = 0.5, width: float = 0.4):
    """Two rows of damaged sites (K, 2) along the direction theta from the origin."""
    e = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-e[1], e[0]])
    s = np.arange(0.0, length + 1e-9, step)
    return np.concatenate([s[:, None] * e, s[:, None] * e + width * n]), e, n


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.1])
def test_a_straight_crack_runs_along_its_line(theta):
    """At the front of a two-row crack 10 units long (radius 3), midway between its rows, the
    direction is the line's (measured 1e-16 off); at its back the opposite one; in its middle
    none; a damaged disc advances outward at its rim only."""
    sites, e, n = _crack(theta)
    front = 10.0 * e + 0.2 * n
    back = 0.2 * n
    middle = 5.0 * e
    d = crack_directions(sites, np.array([front, back, middle]), 3.0)
    print(f"theta {theta}: front {d[0]}, back {d[1]}")
    assert d[0] == pytest.approx(e, abs=1e-9)
    assert d[1] == pytest.approx(-e, abs=1e-9)
    assert not d[2].any()
    # a damaged disc (radius 5, sites 0.5 apart; radius 2): nothing at its inner sites (the
    # lattice is point-symmetric about each: offset 0), outward at its rim (exact on the axes
    # by symmetry, within 20 deg of the radius anywhere: measured 5.5 deg)
    g = np.arange(-5.0, 5.01, 0.5)
    x, y = np.meshgrid(g, g)
    disc = np.column_stack([x.ravel(), y.ravel()])[(x * x + y * y).ravel() <= 25.0]
    rho = np.linalg.norm(disc, axis=1)
    d = crack_directions(disc, disc, 2.0)
    assert not d[rho <= 2.9].any()
    axis = np.flatnonzero(np.isclose(rho, 5.0) & (np.abs(disc).min(axis=1) == 0.0))
    assert axis.size == 4 and np.allclose(d[axis], disc[axis] / 5.0, atol=1e-12)
    rim = rho >= 4.6
    assert np.linalg.norm(d[rim], axis=1) == pytest.approx(1.0, abs=1e-12)
    cos = (d[rim] * disc[rim]).sum(axis=1) / rho[rim]
    print(f"rim: largest angle to the radius {np.degrees(np.arccos(cos.min())):.2f} deg")
    assert cos.min() >= math.cos(math.radians(20.0))


def test_a_planar_crack_front_in_3d():
    """A disc-shaped crack (the plane z = 0, radius 5, sites 0.5 apart in two layers): at a
    point of its front on the diagonal the direction is radial in the plane (1e-9: exact by the
    disc's symmetry about the diagonal), the plane's normal component 0 (1e-12)."""
    g = np.arange(-5.0, 5.01, 0.5)
    x, y = np.meshgrid(g, g)
    keep = x**2 + y**2 <= 25.0
    layer = np.column_stack([x[keep], y[keep], np.zeros(keep.sum())])
    sites = np.concatenate([layer, layer + [0.0, 0.0, 0.4]])
    tip = np.array([[5.0 / math.sqrt(2), 5.0 / math.sqrt(2), 0.2]])
    d = crack_directions(sites, tip, 3.0)[0]
    print("3D front direction:", d)
    assert abs(d[2]) < 1e-12
    assert d[:2] == pytest.approx([1 / math.sqrt(2), 1 / math.sqrt(2)], abs=1e-9)


def test_ray_points_spacing():
    tips = np.array([[0.0, 0.0], [1.0, 1.0]])
    dirs = np.array([[1.0, 0.0], [0.0, 0.0]])
    pts = ray_points(tips, dirs, 10.0, 3.0)
    assert pts.shape == (4, 2)  # ceil(10 / 3) points of the one ray, the tip not among them
    assert np.allclose(pts[:, 1], 0.0) and pts[-1, 0] == pytest.approx(10.0)
    assert np.diff(pts[:, 0]).max() <= 3.0
    assert ray_points(tips, dirs, 0.0, 1.0).shape == (0, 2)


def _near(points, tree, radius):
    pairs = tree.sparse_distance_matrix(cKDTree(points), radius, output_type="ndarray")
    return np.unique(pairs["i"]).astype(np.int64)


def _grid(n: int = 100):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    centres = np.column_stack([i.ravel() + 0.5, j.ravel() + 0.5])
    return centres, cKDTree(centres), np.ones(centres.shape[0])


def test_the_reach_is_a_capsule_and_the_cap_halves_it():
    """Unit cells of a 100 x 100 grid, a tip at (20, 50) running along +x, radius 5, reach 40:
    the cells added are those within 5 of the segment (a capsule: every cell within 5 - 1.25
    (the samples' scalloping at R/2 spacing) of it in, none beyond 5), their area within 4 %
    of 2 R L + π R² less the tip's own disc; a cap below that area halves the reach until the
    added area fits (and the doubled reach would not)."""
    centres, tree, measure = _grid()
    continuum = np.ones(measure.size, bool)
    tip = np.array([[20.0, 50.0]])
    R, L = 5.0, 40.0
    near = _near(tip, tree, R)
    cells, used = reach_ahead(_near, tree, measure, continuum, near, tip,
                              np.array([[1.0, 0.0]]), L, R, cap=1e9)
    assert used == L and set(near) <= set(cells)
    rel = centres - tip
    t = np.clip(rel[:, 0], 0.0, L)
    dist = np.hypot(rel[:, 0] - t, rel[:, 1])
    inside = set(np.flatnonzero(dist <= R - 1.25))
    assert inside <= set(cells)
    assert dist[cells].max() <= R
    added = measure[np.setdiff1d(cells, near)].sum()
    closed = 2 * R * L + math.pi * R**2 - measure[near].sum()
    print(f"capsule: added {added:.0f} cells against {closed:.1f}")
    assert added == pytest.approx(closed, rel=0.04)  # measured 0.4 %
    cap = 0.3 * added
    cells_c, used_c = reach_ahead(_near, tree, measure, continuum, near, tip,
                                  np.array([[1.0, 0.0]]), L, R, cap=cap)
    extra = measure[np.setdiff1d(cells_c, near)].sum()
    print(f"cap {cap:.0f}: reach {used_c}, added {extra:.0f}")
    assert used_c in (L / 2, L / 4, L / 8) and extra <= cap
    longer, _ = reach_ahead(_near, tree, measure, continuum, near, tip, np.array([[1.0, 0.0]]),
                            2 * used_c, R, cap=1e9)
    assert measure[np.setdiff1d(longer, near)].sum() > cap
    # layer cells (not continuum) do not count against the cap; no direction: no reach
    _, used_l = reach_ahead(_near, tree, measure, np.zeros(measure.size, bool), near, tip,
                            np.array([[1.0, 0.0]]), L, R, cap=0.0)
    assert used_l == L
    same, none = reach_ahead(_near, tree, measure, continuum, near, tip,
                             np.zeros((1, 2)), L, R, cap=1e9)
    assert none == 0.0 and np.array_equal(same, near)


def test_the_setting_in_python_and_in_a_case_file(tmp_path):
    """mca.grow_crack_ahead: default 50 automaton steps in MCASettings and GrowthSettings,
    read from a case file and written back, 0 allowed (discs only), a negative or non-number
    value refused naming it."""
    from dataclasses import replace

    from mca_fem.case import dump_case, parse_case
    from mca_fem.scene import MCASettings, plate_impact
    from mca_fem.zone_growth import GrowthSettings

    assert MCASettings(radius=1e-4).grow_crack_ahead == 50.0
    assert GrowthSettings().crack_ahead == 50.0
    sc = plate_impact(grow=True)
    sc = replace(sc, mca=replace(sc.mca, grow_crack_ahead=40.0))
    text = dump_case(sc)
    assert "grow_crack_ahead = 40.0" in text
    back = parse_case(text)
    assert back.mca.grow_crack_ahead == 40.0
    assert GrowthSettings.of(back.mca).crack_ahead == 40.0
    assert GrowthSettings(crack_ahead=0.0).crack_ahead == 0.0
    for bad in (-1.0, float("nan"), "many"):
        with pytest.raises(ValueError, match="mca.grow_crack_ahead"):
            MCASettings(radius=1e-4, grow_crack_ahead=bad)
        with pytest.raises(ValueError, match="mca.grow_crack_ahead"):
            GrowthSettings(crack_ahead=bad)
    with pytest.raises(ValueError, match="grow_crack_ahead"):
        parse_case(text.replace("grow_crack_ahead = 40.0", 'grow_crack_ahead = "far"'))


def test_a_crack_event_takes_the_fronts_that_would_trigger_soon():
    """Three two-row cracks running up towards an inner edge (the line y = 20; distance
    20 - y): A's front 1 below it (within the trigger distance 2), B's front 2 + 1.5 below
    (within 2 + soon, soon = 3), C's 2 + 4 below (beyond). The event takes every damaged site
    of A within the trigger distance, B's front (its last sites) but not the sites along B's
    flank farther than the radius behind it, and nothing of C; without A nothing at all."""
    from mca_fem.zone_reach import crack_tips

    limit, soon, radius = 2.0, 3.0, 3.0
    up = math.pi / 2

    def crack(x, top):
        sites, _, _ = _crack(up, length=10.0)
        return sites + np.array([x, top - 10.0])

    a, b, c = crack(0.0, 19.0), crack(30.0, 20.0 - 3.5), crack(60.0, 20.0 - 6.0)
    sites = np.concatenate([a, b, c])
    dist = 20.0 - sites[:, 1]
    tips = crack_tips(sites, dist, limit, soon, radius)
    got = {tuple(p) for p in np.round(tips, 9)}
    in_a = {tuple(p) for p in np.round(a[20.0 - a[:, 1] < limit], 9)}
    assert in_a and in_a <= got
    b_front = {tuple(p) for p in np.round(b[b[:, 1] >= b[:, 1].max() - 1e-9], 9)}
    assert b_front <= got  # its two end sites
    taken_b = np.array([p for p in got if p[0] > 25.0 and p[0] < 35.0])
    assert taken_b[:, 1].min() >= b[:, 1].max() - radius  # none far behind B's front
    assert not [p for p in got if p[0] > 55.0]  # C is beyond limit + soon
    # without a trigger, no event: B alone is not taken
    rest = np.concatenate([b, c])
    assert crack_tips(rest, 20.0 - rest[:, 1], limit, soon, radius).shape == (0, 2)
    # soon = 0: the trigger's sites only
    only = crack_tips(sites, dist, limit, 0.0, radius)
    assert {tuple(p) for p in np.round(only, 9)} == in_a
