"""Fast checks of what the examples rest on: the disc builder's groups and shape, the
closed forms and set-up functions of the examples, and their case files (no example is run;
CI runs them with ``--ci``)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import dolfinx_solver  # noqa: F401  (before dolfinx)
from mca_fem import meshes
from mca_fem.case import load_case
from mca_fem.fem.geometry import load
from mca_fem.mca import geometry_fill as gf
from mca_fem.scene import MeshBuilder

CASES = Path(__file__).parents[2] / "examples" / "cases"


def _area(geo) -> float:
    x = geo.mesh.geometry.x[:, :2]
    cells = geo.mesh.geometry.dofmaps[0]
    (ax, ay), (bx, by), (cx, cy) = (x[cells[:, k]].T for k in range(3))
    return float(0.5 * np.abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax)).sum())


def _facet_points(geo, name: str) -> np.ndarray:
    xf, _ = gf.facet_coordinates(geo, name)
    return xf.reshape(-1, 2)


def test_disc_groups_and_shape():
    """Full disc: groups 'domain' and 'rim' only; nodes at the four extreme points (exact to
    1e-15 m); area between the inscribed polygon of its boundary edges (edge <= 1.5 h) and
    pi R^2."""
    D, h = 0.02, 1e-3
    geo = load(meshes.disc(D, h))
    assert set(geo.groups) == {"domain", "rim"}
    x = geo.mesh.geometry.x[:, :2]
    for axis in (0, 1):
        assert x[:, axis].max() == pytest.approx(D / 2, abs=1e-15)
        assert x[:, axis].min() == pytest.approx(-D / 2, abs=1e-15)
    rim = _facet_points(geo, "rim")
    assert np.allclose(np.linalg.norm(rim, axis=1), D / 2, rtol=1e-12)
    n_min = 2 * math.pi * (D / 2) / (1.5 * h)
    assert 0.5 * n_min * (D / 2) ** 2 * math.sin(2 * math.pi / n_min) < _area(geo) < math.pi * (
        D / 2) ** 2


def test_flattened_disc_groups():
    """Flats: 'top' and 'bottom' lie on y = +-sqrt(R^2 - (w/2)^2) and are w long (1e-12); the
    'rim' arcs lie on the circle; the x extremes stay at +-R."""
    D, w = 0.02, 4e-3
    geo = load(meshes.disc(D, 1e-3, flat=w, center=(0.001, -0.002)))
    assert set(geo.groups) == {"domain", "rim", "top", "bottom"}
    yf = math.sqrt((D / 2) ** 2 - (w / 2) ** 2)
    for name, sign in (("top", 1), ("bottom", -1)):
        xf, _ = gf.facet_coordinates(geo, name)
        assert np.allclose(xf[:, :, 1], -0.002 + sign * yf, atol=1e-15)
        length = np.linalg.norm(xf[:, 1] - xf[:, 0], axis=1).sum()
        assert length == pytest.approx(w, rel=1e-12)
    rim = _facet_points(geo, "rim") - [0.001, -0.002]
    assert np.allclose(np.linalg.norm(rim, axis=1), D / 2, rtol=1e-12)
    assert geo.mesh.geometry.x[:, 0].max() == pytest.approx(0.001 + D / 2, abs=1e-15)
    MeshBuilder("disc", {"D": D, "h": 1e-3, "flat": w})  # a scene builder by name


@pytest.mark.parametrize("kw, message", [
    ({"D": -1.0, "h": 1e-3}, "D must be a number > 0"),
    ({"D": 0.02, "h": 0.01}, "too coarse"),
    ({"D": 0.02, "h": 1e-3, "flat": 0.02}, "flat"),
    ({"D": 0.02, "h": 1e-3, "flat": -1e-3}, "flat"),
])
def test_disc_bad_input(kw, message):
    with pytest.raises(ValueError, match=message):
        meshes.disc(**kw)


def test_brazilian_flats_lie_on_lattice_rows():
    """The example's flattened disc: rows of automata on both flats, the lattice symmetric about
    the loaded diameter x = 0, the loading angle at least 8 degrees."""
    import brazilian_disc as bd

    r = 2e-4
    geo_d = bd.flattened_disc(r, 50)
    assert math.degrees(geo_d["alpha"]) >= 8.0
    geo = load(meshes.disc(geo_d["D"], geo_d["D"] / 20, flat=geo_d["flat"]))
    pk, _ = gf.fill_groups(geo, ["domain"], r, "hex")
    y = pk.points[:, 1]
    assert y.max() == pytest.approx(geo_d["y_flat"], abs=1e-12)
    assert y.min() == pytest.approx(-geo_d["y_flat"], abs=1e-12)
    key = np.round(pk.points / r, 6)
    mirrored = key * [-1, 1]
    assert {tuple(p) for p in key} == {tuple(p) for p in mirrored}


def test_brazilian_closed_forms():
    """Hondros' factor -> 1 for a line load; the Drucker-Prager ratio formula against the
    criterion evaluated on the two stress states directly (invariants by numpy)."""
    import brazilian_disc as bd

    assert bd.hondros_factor(1e-6) == pytest.approx(1.0, abs=1e-10)
    assert bd.hondros_factor(math.radians(10)) == pytest.approx(0.959631, abs=1e-6)

    def onset(direction, a):  # load factor at which (a+1)/2 seq + 3(a-1)/2 sm = a (sigma_t = 1)
        s = np.asarray(direction, float)
        sm = s.mean()
        seq = math.sqrt(1.5 * ((s - sm) ** 2).sum())
        return a / (0.5 * (a + 1) * seq + 1.5 * (a - 1) * sm)

    for a, nu in ((6.0, 0.2), (10.0, 0.25), (3.0, 0.3)):
        direct = onset([1, -3, -2 * nu], a) / onset([1, 0, nu], a)
        assert bd.drucker_prager_ratio(a, nu) == pytest.approx(direct, rel=1e-12)


def test_cyclic_closed_form_and_history():
    """The 1D model driven through +-e_a cycles has the closed-form width (1e-9 relative), and
    the grip history peaks at exactly +-u_a and ends at rest at zero displacement."""
    import cyclic_titanium as ct

    mat = ct.TITANIUM
    ey = ct.yield_strain(mat)
    e_a = 2 * ey
    up, down = np.linspace(0, e_a, 2001), np.linspace(e_a, -e_a, 4001)
    path = np.r_[up, down[1:], -down[1:], down[1:]]
    q = ct.closed_form_q(mat, path)
    last = slice(up.size + 2 * (down.size - 1), None)
    zeros = ct.zero_crossings(path[last], q[last])
    assert zeros.size == 1
    k = up.size + down.size - 1  # the rising branch of the second half cycle
    rising = ct.zero_crossings(path[k - 1: k + down.size], q[k - 1: k + down.size])
    width = abs(zeros[0] - rising[0])
    assert width == pytest.approx(ct.closed_form_width(mat, 2 * e_a), rel=1e-9)

    table, ramp, end = ct.strain_cycles(e_a, 5e-3, 2.0, 3)
    ts, ss = np.array(table).T
    t = np.sort(np.r_[np.linspace(0, end, 200001), ts])
    s = np.interp(t, ts, ss)
    u = 2.0 * np.r_[0, np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(t))]
    u_a = e_a * 5e-3
    assert u.max() == pytest.approx(u_a, rel=1e-6) and u.min() == pytest.approx(-u_a, rel=1e-6)
    assert abs(u[-1]) < 1e-9 * u_a and ss[-1] == 0.0
    with pytest.raises(ValueError, match="reversal"):
        ct.strain_cycles(e_a, 5e-3, 2.0, 3, reversal=0.7)


@pytest.mark.parametrize("case", ["cyclic_titanium.toml", "brazilian_disc.toml"])
def test_case_files_fit_their_geometry(case):
    """The case files parse and pass the scene's checks against their meshes."""
    scene = load_case(CASES / case)
    scene.check(load(scene.geometry))


def test_kalthoff_crack_figures_on_a_straight_crack():
    """A crack of pairs laid along 65 degrees from the notch tip at 1500 m/s (each pair two
    automata 2 r apart across the line, its midpoint on it): the figures give its direction
    (1e-9), start (the first pair at 1 r, from the notch) and speed (1e-9 relative)."""
    import kalthoff_winkler as kw

    r, a, speed = 5e-4, math.radians(65.0), 1500.0
    dist = np.arange(1, 50) * r
    line = np.asarray(kw.TIP) + dist[:, None] * [math.cos(a), math.sin(a)]
    normal = r * np.array([-math.sin(a), math.cos(a)])
    x0 = np.concatenate([line - normal, line + normal])
    model = type("Model", (), {"x0": x0, "bonds": np.column_stack([np.arange(49),
                                                                  np.arange(49) + 49])})()
    t_break = 30e-6 + dist / speed
    t_break[-5:] = np.nan  # still linked
    figs = kw.crack_figures(model, t_break, r)
    assert figs["broken_pairs"] == 44 and figs["first_pairs"] == 1 and figs["from_notch"]
    assert figs["first_min_distance_over_r"] == pytest.approx(1.0, rel=1e-12)
    assert figs["angle_deg"] == pytest.approx(65.0, abs=1e-9)
    assert figs["crack_speed_m_per_s"] == pytest.approx(speed, rel=1e-9)


@pytest.mark.parametrize("rows", [18, 22])
def test_three_point_bending_beam_on_the_lattice(rows):
    """The example's beam: depth 76.2 mm and notch depth H/4 (1e-12 m); the top and bottom
    rows on the faces; every row below the notch end loses an automaton at the slot and no
    bond crosses it; the rows next to the end lie half a row spacing from it; each roller
    touches its automaton ((R + r)(1 + 1e-9) apart, straight above / below); the notch offset
    within r / (S/2) of gamma S/2."""
    import three_point_bending as tpb

    scene, g = tpb.beam_scene(rows, 0.82)
    r, row = g["radius"], math.sqrt(3.0) * g["radius"]
    assert g["H"] == pytest.approx(tpb.DEPTH, abs=1e-12)
    assert g["depth"] == pytest.approx(tpb.DEPTH / 4, abs=1e-12)
    assert abs(g["offset_ratio"] - 0.82) <= r / g["half_span"] + 1e-12
    geo = load(scene.geometry)
    scene.check(geo)
    pk, _ = gf.fill_groups(geo, ["domain"], r, "hex",
                           origin=geo.mesh.geometry.x[:, :2].min(axis=0))
    x = pk.points
    assert x[:, 1].min() == pytest.approx(0.0, abs=1e-12)
    assert x[:, 1].max() == pytest.approx(g["H"], abs=1e-12)
    assert np.abs(np.abs(x[:, 1] - g["depth"]) - row / 2).min() == pytest.approx(0.0, abs=1e-12)
    below = x[:, 1] < g["depth"]
    for y in np.unique(np.round(x[below, 1], 9)):  # each cut row has a gap > 2r at the slot
        xs = np.sort(x[np.isclose(x[:, 1], y), 0])
        assert np.diff(xs).max() > 2.5 * r
    b = pk.bonds()
    left = x[:, 0] < g["x_notch"]
    crossing = (left[b[:, 0]] != left[b[:, 1]]) & (np.minimum(x[b[:, 0], 1], x[b[:, 1], 1])
                                                  < g["depth"])
    assert not crossing.any()
    for ball in scene.impactors:
        d = np.linalg.norm(x - np.asarray(ball.center), axis=1)
        k = int(np.argmin(d))
        assert d[k] == pytest.approx((ball.radius + r) * (1 + 1e-9), rel=1e-12)
        assert x[k, 0] == pytest.approx(ball.center[0], abs=1e-12)


def test_three_point_bending_sites_and_case_file():
    """initiation_site: the notch end within 4 r, mid-span within S/20 of the load line in the
    lower third, else elsewhere; the case file is the --ci beam at gamma = 0.82, float for
    float, and reads back through dump_case."""
    import three_point_bending as tpb

    from mca_fem.case import dump_case, parse_case

    scene, g = tpb.beam_scene(tpb.ROWS_CI, 0.82)
    r = g["radius"]
    assert tpb.initiation_site([g["x_notch"] + 3.9 * r, g["depth"]], g) == "notch"
    assert tpb.initiation_site([g["x_load"] + 0.09 * g["half_span"], 0.0], g) == "mid-span"
    assert tpb.initiation_site([g["x_load"], g["H"] / 2], g) == "elsewhere"
    case = load_case(CASES / "three_point_bending.toml")
    assert case == scene
    assert parse_case(dump_case(scene)) == scene


@pytest.mark.parametrize("kw, message", [
    ({"notch_depth": 0.08}, "notch_depth = 0.08 must be less than the depth"),
    ({"notch_x": 0.001}, "notch_x = 0.001 must lie in"),
    ({"bottom_points": [0.1]}, "the bottom ones off the notch"),
    ({"top_points": [0.3]}, "must lie inside (0, 0.228)"),
    ({"notch_width": 0.0}, "notch_width must be a number > 0"),
])
def test_notched_beam_bad_input(kw, message):
    args = {"L": 0.228, "H": 0.0762, "h": 4e-3, "notch_x": 0.1, "notch_depth": 0.019,
            "notch_width": 6e-3, **kw}
    with pytest.raises(ValueError, match=re.escape(message)):
        meshes.notched_beam(**args)
