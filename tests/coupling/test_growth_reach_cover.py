"""What one growth event must cover (:mod:`mca_fem.zone_reach`), on constructed cases: a crack
front given (2D: a straight crack; 3D: a planar crack's circular front), the region its run
reaches before the next event, and a projectile moving through a field of cells.

References: the geometry of the run (the capsule of a segment, the band swept by a circular
front in its plane), the travel of a projectile between two events (the hysteresis of
:func:`~mca_fem.zone_reach.contact_growth_radius`), and the share of the body a crack front
through the thickness reaches in 2D and in 3D (one length for one share).
"""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem.zone_reach import (contact_cells, contact_growth_radius, crack_directions,
                                reach_ahead)


def _near(points, tree, radius):
    pairs = tree.sparse_distance_matrix(cKDTree(points), radius, output_type="ndarray")
    return np.unique(pairs["i"]).astype(np.int64)


def _grid(*n):
    axes = np.meshgrid(*[np.arange(k) + 0.5 for k in n], indexing="ij")
    centres = np.column_stack([a.ravel() for a in axes])
    return centres, cKDTree(centres)


def _segment_distance(x, a, b):
    ab = b - a
    t = np.clip(((x - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(x - a - t[:, None] * ab, axis=1)


def test_a_running_crack_is_covered_until_the_next_event_2d():
    """A straight crack (two rows of damaged sites 0.5 apart) whose tip at (30, 40) runs
    along 30 deg; the event (disc R = 4 around the tip, ray L = 20 along the direction the
    damage gives): every cell within R - 1 (a cell's diagonal at the samples' R/2 spacing) of
    the tip's path over the run L is converted, so the crack's next L of run stays in automata
    whichever way it bends within R of its line; nothing beyond R of the rays (the path tilted
    by the tips' directions, within 12 deg of the line)."""
    centres, tree = _grid(100, 80)
    e = np.array([math.cos(math.pi / 6), math.sin(math.pi / 6)])
    nrm = np.array([-e[1], e[0]])
    tip = np.array([30.0, 40.0])
    s = np.arange(-10.0, 0.01, 0.5)
    damaged = np.concatenate([tip + s[:, None] * e, tip + s[:, None] * e + 0.4 * nrm])
    tips = damaged[np.linalg.norm(damaged - tip, axis=1) < 1.0]
    R, L = 4.0, 20.0
    dirs = crack_directions(damaged, tips, R)
    front = np.linalg.norm(dirs, axis=1) > 0
    assert front.any()
    dev = float(np.arccos(np.clip(dirs[front] @ e, -1.0, 1.0)).max())
    assert dev < math.radians(12.0)  # the two rows' offset tilts the tips' directions a little
    near = _near(tips, tree, R)
    cells, used = reach_ahead(_near, tree, np.ones(len(centres)), np.ones(len(centres), bool),
                              near, tips, dirs, L, R, cap=1e9)
    assert used == L
    dist = _segment_distance(centres, tip, tip + L * e)
    must = np.flatnonzero(dist <= R - 1.0)
    missing = np.setdiff1d(must, cells)
    print(f"2D: {cells.size} cells, {must.size} required, {missing.size} missing, "
          f"farthest {dist[cells].max():.2f} of R + tip spread")
    assert missing.size == 0
    spread = float(np.linalg.norm(tips - tip, axis=1).max())
    assert dist[cells].max() <= R + spread + L * math.sin(dev) + 1e-9


def test_a_planar_crack_front_is_covered_until_the_next_event_3d():
    """A disc-shaped crack in the plane z = 12 (radius 12 about (20, 20), sites 0.5 apart in
    two layers) whose front runs radially in its plane: tips are the sites within 1 of the
    front on the quarter x, y > 20; with R = 3, L = 6 the event converts every cell of the
    band the quarter front sweeps in its run (radius 12 ... 12 + L in the plane, |z - 12| <= R
    - 1.3, the quarter's angles shrunk by the tips' spacing) and nothing farther than R from
    the swept surface but for the rays' tilt out of the plane (L |dz|)."""
    centres, tree = _grid(40, 40, 24)
    c = np.array([20.0, 20.0, 12.0])
    g = np.arange(-12.0, 12.01, 0.5)
    x, y = np.meshgrid(g, g)
    keep = x**2 + y**2 <= 144.0
    layer = np.column_stack([x[keep], y[keep], np.zeros(keep.sum())]) + c
    damaged = np.concatenate([layer, layer + [0.0, 0.0, 0.4]])
    rel = damaged - c
    rho = np.hypot(rel[:, 0], rel[:, 1])
    tips = damaged[(rho > 11.0) & (rel[:, 0] > 0) & (rel[:, 1] > 0)]
    R, L = 3.0, 6.0
    dirs = crack_directions(damaged, tips, R)
    front = np.linalg.norm(dirs, axis=1) > 0
    assert front.mean() > 0.5
    # in the crack's plane but for the tip's own offset from the two layers' mid-plane (0.2)
    # over its offset from the damage's centroid (>= FRONT R = 0.75): |dz| <= 0.27
    assert np.abs(dirs[front, 2]).max() <= 0.2 / 0.75
    near = _near(tips, tree, R)
    cells, used = reach_ahead(_near, tree, np.ones(len(centres)), np.ones(len(centres), bool),
                              near, tips, dirs, L, R, cap=1e9)
    assert used == L
    q = centres - c
    r_in = np.hypot(q[:, 0], q[:, 1])
    ang = np.arctan2(q[:, 1], q[:, 0])
    band = ((r_in >= 12.0) & (r_in <= 12.0 + L) & (np.abs(q[:, 2]) <= R - 1.3)
            & (ang > 0.15) & (ang < math.pi / 2 - 0.15))
    missing = np.setdiff1d(np.flatnonzero(band), cells)
    # distance of the cells from the swept surface (the plane's annulus 11 ... 12 + L)
    d_plane = np.hypot(np.clip(r_in - (12.0 + L), 0.0, None) + np.clip(11.0 - r_in, 0.0, None),
                       q[:, 2])
    print(f"3D: {cells.size} cells, band {band.sum()}, missing {missing.size}, farthest "
          f"{d_plane[cells].max():.2f} from the swept surface")
    assert band.sum() > 400 and missing.size == 0
    tilt = float(np.abs(dirs[front, 2]).max())
    assert d_plane[cells].max() <= R + 0.4 + L * tilt + 1e-9  # 0.4: the upper layer


@pytest.mark.parametrize("dim", [2, 3])
def test_a_projectile_event_lasts_until_it_has_run_the_hysteresis(dim):
    """A cloud of projectile points (a disc / ball of radius 3) moving at v = 1 through unit
    cells, checked every dt = 0.1 (look-ahead 0.2) over a travel of 40: with the growth radius
    of contact_growth_radius the trigger radius (4) stays clear of continuum cells after every
    event (every contact with automata), and the events are at most travel / (2 v T + cell) + 1
    (each lasts until the points have run the hysteresis); with no hysteresis (grow = trigger)
    there is an event at nearly every check that crosses a cell centre."""
    n = (60, 24) if dim == 2 else (60, 16, 16)
    centres, tree = _grid(*n)
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(400, dim))
    pts *= 3.0 * rng.random(400)[:, None] ** (1 / dim) / np.linalg.norm(pts, axis=1)[:, None]
    start = np.array([8.0] + [0.5 * k for k in n[1:]])
    v = np.zeros(dim)
    v[0] = 1.0
    dt, look, cell, r_t = 0.1, 0.2, 1.0, 4.0
    r_g = contact_growth_radius(r_t, 1.0, look, cell)
    assert r_g == pytest.approx(r_t + 2 * look + cell)
    travel = 40.0

    def run(grow):
        taken = np.zeros(len(centres), bool)
        events, clear = 0, True
        for k in range(int(round(travel / dt)) + 1):
            x = start + pts + k * dt * v
            ahead = np.concatenate([x, x + look * v])
            rest = np.flatnonzero(~taken)
            sub = cKDTree(centres[rest])
            hit = contact_cells(_near, sub, ahead, r_t, grow)
            if hit.size:
                events += 1
                taken[rest[hit]] = True
            left = np.flatnonzero(~taken)
            clear &= _near(ahead, cKDTree(centres[left]), r_t).size == 0
        return events, clear

    events, clear = run(r_g)
    bare, _ = run(r_t)
    bound = travel / (r_g - r_t) + 1
    print(f"{dim}D: {events} events with the hysteresis (bound {bound:.1f}), {bare} without")
    assert clear
    assert 1 <= events <= bound
    assert bare > 3 * events


def test_contact_rule_refuses_bad_input():
    with pytest.raises(ValueError, match="speed"):
        contact_growth_radius(1.0, -1.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="cell"):
        contact_growth_radius(1.0, 1.0, 0.1, float("nan"))
    c, t = _grid(4, 4)
    with pytest.raises(ValueError, match="grow must be >= trigger"):
        contact_cells(_near, t, c[:1], 2.0, 1.0)


def test_a_through_crack_reaches_the_same_length_in_2d_and_3d():
    """The share cap in both dimensions (BODY_SHARE_MAX of the body's measure: area in 2D,
    volume in 3D): a crack through the whole thickness of a plate (3D: the 2D plate extruded 6
    cells deep, tips along the front at every depth) gets the same reach as the 2D crack
    under one share, since its band's volume is the 2D band's area times the depth; halved
    to the same length for a share that binds."""
    R, L = 4.0, 32.0
    c2, t2 = _grid(80, 40)
    c3, t3 = _grid(80, 40, 6)
    tip2 = np.array([[20.0, 20.0]])
    tip3 = np.column_stack([np.full(6, 20.0), np.full(6, 20.0), np.arange(6) + 0.5])
    d2, d3 = np.array([[1.0, 0.0]]), np.tile([1.0, 0.0, 0.0], (6, 1))
    used = {}
    for share in (1.0, 0.06, 0.03):
        out = []
        for c, t, tips, dirs in ((c2, t2, tip2, d2), (c3, t3, tip3, d3)):
            m = np.ones(len(c))
            near = _near(tips, t, R)
            _, u = reach_ahead(_near, t, m, np.ones(len(c), bool), near, tips, dirs, L, R,
                               cap=share * m.sum())
            out.append(u)
        used[share] = out
    print("reach used (2D, 3D) per share:", used)
    assert used[1.0] == [L, L]
    assert used[0.06][0] == used[0.06][1] < L
    assert used[0.03][0] == used[0.03][1] < used[0.06][0]
