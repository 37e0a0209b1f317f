"""The crack report (mca_fem/crack.py) on synthetic cracks cut into a hexagonal lattice, and the
notch in scenes and case files.

A synthetic crack is the set of bonds whose segment crosses a straight line; its pairs are
unlinked in an otherwise initial state (no run). The references are the line's own angle,
start and length.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mca_fem.case import CaseError, dump_case, parse_case
from mca_fem.crack import BreakTimes, bond_linked, crack_report, crack_summary
from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.state import initial_state
from mca_fem.scene import MCASettings, MeshBuilder, Notch, Scene, bar_in_tension

R = 1e-3  # automaton radius [m]
SIZE = 100 * R  # the lattice fills [0, SIZE]^2
TIP = np.array([20 * R, 50 * R])  # notch tip; the notch line points along +x


@pytest.fixture(scope="module")
def lattice():
    pk = fill_region("hex", R, box([0.0, 0.0], [SIZE, SIZE]), [0.0, 0.0], [SIZE, SIZE])
    return build_model(pk, Material(E=70e9, nu=0.22, rho=2500.0))


def _crossing(model, a, b) -> np.ndarray:
    """(P,) bool: the bonds whose segment crosses the segment a-b (2D, strict)."""
    x = model.x0
    p, q = x[model.bonds[:, 0]], x[model.bonds[:, 1]]

    def side(o, u, w):  # sign of the cross product (u - o) x (w - o), rows
        return np.sign((u[..., 0] - o[..., 0]) * (w[..., 1] - o[..., 1])
                       - (u[..., 1] - o[..., 1]) * (w[..., 0] - o[..., 0]))

    a, b = np.broadcast_to(a, p.shape), np.broadcast_to(b, p.shape)
    return (side(a, b, p) * side(a, b, q) < 0) & (side(p, q, a) * side(p, q, b) < 0)


def _solver_with_broken(model, broken: np.ndarray, open_by=None):
    """An initial state with the ``broken`` bonds unlinked (both slots set to CONTACT);
    ``open_by(x0) -> (N, 2)`` displaces the automata."""
    st = initial_state(model)
    n = model.n
    b = model.bonds[broken]
    rows = np.repeat(np.arange(n), model.capacity)
    keys = np.minimum(rows, st.nbr) * n + np.maximum(rows, st.nbr)
    hit = (st.nbr >= 0) & np.isin(keys, b[:, 0] * n + b[:, 1])
    st.st[hit] = P.CONTACT
    if open_by is not None:
        st.x = st.x + open_by(model.x0)
    return SimpleNamespace(model=model, state=st)


def _scene(notch: Notch | None) -> Scene:
    base = bar_in_tension()
    return Scene(base.geometry, base.materials, base.mca, base.end_time, base.supports,
                 notch=notch)


@pytest.mark.parametrize("angle", [30.0, -50.0, 65.0, 90.0])
def test_straight_crack_from_the_notch(lattice, angle):
    """A crack cut along a line 30 r long from the tip at ``angle`` to the notch line:
    reported from the notch, angle within 2 degrees of the line's (reference: the line; 2 deg
    is about the lattice zigzag, r/2, over 30 r), reach within 2 r of 30 r, length between
    the reach and 1.2 times it (the zigzag of the midpoints)."""
    a = math.radians(angle)
    end = TIP + 30 * R * np.array([math.cos(a), math.sin(a)])
    broken = _crossing(lattice, TIP, end)
    solver = _solver_with_broken(lattice, broken)
    assert np.array_equal(~bond_linked(lattice, solver.state), broken)
    rep = crack_summary(_scene(Notch("cut", TIP.tolist(), [1.0, 0.0])), solver)
    assert rep["notch"] == "cut" and rep["broken_pairs"] == int(broken.sum())
    assert rep["cracks"] == 1 and rep["initiation"] == "notch"
    main = rep["main"]
    assert main["from_notch"] and main["start_distance_from_tip_m"] <= 4 * R
    assert main["angle_deg"] == pytest.approx(angle, abs=2.0)
    assert main["reach_m"] == pytest.approx(30 * R, abs=2 * R)
    assert main["reach_m"] <= main["length_m"] <= 1.2 * main["reach_m"]
    assert rep["notch_crack"] == main


def test_angle_over_a_sweep_of_directions(lattice):
    """Cracks 30 r long from the tip at -90, -87.5, ..., 90 deg: every angle within 3 deg of
    its line, rms error below 1 deg (measured: 2.5 deg worst, within 3 deg of a lattice row,
    where the bonds cut along 30 r follow the row; rms 0.66 deg); one crack each."""
    errors = []
    for angle in np.arange(-90.0, 90.1, 2.5):
        a = math.radians(angle)
        end = TIP + 30 * R * np.array([math.cos(a), math.sin(a)])
        rep = crack_summary(_scene(Notch("n", TIP.tolist(), [1.0, 0.0])),
                            _solver_with_broken(lattice, _crossing(lattice, TIP, end)))
        assert rep["cracks"] == 1
        errors.append(rep["main"]["angle_deg"] - angle)
    errors = np.array(errors)
    assert np.abs(errors).max() <= 3.0 and np.sqrt((errors ** 2).mean()) <= 1.0


def test_angle_sign_follows_the_notch_direction(lattice):
    """The same crack (+30 deg from +x) seen from a notch pointing along +y is at -60 deg
    (clockwise from the notch), within 2 deg."""
    end = TIP + 30 * R * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    solver = _solver_with_broken(lattice, _crossing(lattice, TIP, end))
    rep = crack_summary(_scene(Notch("n", TIP.tolist(), [0.0, 2.0])), solver)
    assert rep["direction"] == [0.0, 1.0]
    assert rep["main"]["angle_deg"] == pytest.approx(-60.0, abs=2.0)


def test_crack_away_from_the_notch(lattice):
    """An edge crack from the bottom edge at x = 70.5 r (between lattice columns), 25 r long
    and vertical, opened like a hinge about its top (opening largest at the mouth).
    Reference: the cut. Untimed: not from the notch, start at the mouth (within 3 r of
    (70.5 r, 0)), angle to a +x notch 90 deg (within 2 deg), no notch crack. Timed (break
    times rising with height): the same start from the times."""
    mouth, top = np.array([70.5 * R, 0.0]), np.array([70.5 * R, 25 * R])
    broken = _crossing(lattice, mouth - [0, R], top)

    def hinge(x0):  # the right side turns by 1e-3 rad about the crack top
        right = (x0[:, 0] > 70.5 * R)[:, None]
        rel = x0 - top
        return right * 1e-3 * np.column_stack([-rel[:, 1], rel[:, 0]])

    solver = _solver_with_broken(lattice, broken, hinge)
    scene = _scene(Notch("notch", TIP.tolist(), [1.0, 0.0]))
    rep = crack_summary(scene, solver)
    assert rep["initiation"] == "elsewhere" and rep["notch_crack"] is None
    main = rep["main"]
    assert not main["from_notch"]
    assert np.linalg.norm(np.array(main["start_m"]) - mouth) <= 3 * R
    assert main["angle_deg"] == pytest.approx(90.0, abs=2.0)
    assert main["reach_m"] == pytest.approx(25 * R, abs=2 * R)

    mid_y = 0.5 * (lattice.x0[lattice.bonds[:, 0], 1] + lattice.x0[lattice.bonds[:, 1], 1])
    t_break = np.where(broken, 1e-6 + mid_y / 1000.0, np.nan)  # the crack runs up at 1 km/s
    timed = crack_summary(scene, _solver_with_broken(lattice, broken), t_break=t_break)
    assert timed["timed"] and timed["first_break_s"] == pytest.approx(t_break[broken].min())
    assert np.linalg.norm(np.array(timed["main"]["start_m"]) - mouth) <= 3 * R
    assert timed["main"]["t_start_s"] == timed["first_break_s"]


def test_two_cracks_main_and_notch(lattice):
    """A long crack away from the notch (40 r) and a short one from it (10 r): the main crack
    is the long one (initiation 'elsewhere'), the notch crack is reported beside it."""
    far = _crossing(lattice, np.array([70.5 * R, -R]), np.array([70.5 * R, 40 * R]))
    near = _crossing(lattice, TIP, TIP + [10 * R, 0.0])
    rep = crack_summary(_scene(Notch("n", TIP.tolist(), [1.0, 0.0])),
                        _solver_with_broken(lattice, far | near))
    assert rep["cracks"] == 2 and rep["crack_sizes"] == sorted(
        [int(far.sum()), int(near.sum())], reverse=True)
    assert rep["initiation"] == "elsewhere" and not rep["main"]["from_notch"]
    assert rep["notch_crack"]["from_notch"] and rep["notch_crack"]["pairs"] == int(near.sum())
    assert rep["notch_crack"]["angle_deg"] == pytest.approx(0.0, abs=2.0)


def test_no_crack_and_no_notch(lattice):
    """Nothing broken: initiation 'none'; no notch: no report (None)."""
    solver = _solver_with_broken(lattice, np.zeros(lattice.bonds.shape[0], bool))
    rep = crack_summary(_scene(Notch("n", TIP.tolist(), [1.0, 0.0])), solver)
    assert rep["broken_pairs"] == 0 and rep["initiation"] == "none" and rep["main"] is None
    assert crack_summary(_scene(None), solver) is None
    assert _scene(None).crack_summary(solver) is None


def test_break_times_time_each_bond_once(lattice):
    """BreakTimes stamps a bond at the first update that finds it unlinked."""
    cut = _crossing(lattice, TIP, TIP + [10 * R, 0.0])
    solver = _solver_with_broken(lattice, np.zeros_like(cut))
    times = BreakTimes(solver)
    times.update(solver)
    assert np.isnan(times.t_break).all()
    broken = _solver_with_broken(lattice, cut)
    broken.state.t = 2e-6
    times.update(broken)
    broken.state.t = 3e-6
    times.update(broken)
    assert np.all(times.t_break[cut] == 2e-6) and np.isnan(times.t_break[~cut]).all()


def test_crack_report_3d_angle_is_unsigned():
    """3D: broken pairs on a line at 40 deg (in the x-z plane) from a notch along +x: 40 deg
    within 0.5 deg (reference: the line; exact midpoints)."""
    s = np.arange(1, 31) * R
    d = np.array([math.cos(math.radians(40)), 0.0, math.sin(math.radians(40))])
    x0 = np.concatenate([s[:, None] * d - [0, R, 0], s[:, None] * d + [0, R, 0]])
    bonds = np.column_stack([np.arange(30), np.arange(30) + 30])
    rep = crack_report(x0, bonds, np.ones(30, bool), R, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    assert rep["main"]["angle_deg"] == pytest.approx(40.0, abs=0.5)
    assert rep["main"]["from_notch"]


# --------------------------------------------------------------------------- scene and TOML


CASE = """
end_time = 1e-5
[geometry]
builder = "rectangle"
args = { L = 0.02, H = 0.004, h = 0.001 }
[materials.domain]
E = 70e9
nu = 0.22
rho = 2500.0
[mca]
radius = 1e-4
[notch]
name = "saw cut"
tip = [0.01, 0.001]
direction = [0.0, 1.0]
"""


def test_notch_round_trip():
    """dump_case -> parse_case gives the same scene, notch included (float for float)."""
    scene = parse_case(CASE)
    assert scene.notch == Notch("saw cut", (0.01, 0.001), (0.0, 1.0))
    assert parse_case(dump_case(scene)) == scene
    odd = Scene(MeshBuilder("rectangle", {"L": 0.02, "H": 0.004, "h": 0.001}),
                scene.materials, MCASettings(radius=1e-4), 1e-5,
                notch=Notch("n", [0.1 / 3, 2e-3], [0.3, -0.7]))
    assert parse_case(dump_case(odd)) == odd
    assert "[notch]" not in dump_case(bar_in_tension())
    assert parse_case(CASE.replace('name = "saw cut"\n', "")).notch.name == "notch"


@pytest.mark.parametrize("edit, message", [
    (lambda s: s + "depth = 1\n", "unknown key 'depth' in [notch]; allowed: direction, name, tip"),
    (lambda s: s.replace("tip = [0.01, 0.001]\n", ""), "missing key 'tip' in [notch]"),
    (lambda s: s.replace("direction = [0.0, 1.0]\n", ""), "missing key 'direction' in [notch]"),
    (lambda s: s.replace("tip = [0.01, 0.001]", 'tip = "left"'), "[notch].tip must be a vector"),
    (lambda s: s.replace('name = "saw cut"', "name = 3"), "[notch].name must be a string"),
    (lambda s: s.replace("direction = [0.0, 1.0]", "direction = [0.0, 0.0]"),
     "[notch]: notch.direction must be non-zero"),
    (lambda s: s.replace("tip = [0.01, 0.001]", "tip = [0.01]"),
     "[notch]: notch.tip must be a finite vector of 2 or 3 numbers"),
    (lambda s: s.replace("direction = [0.0, 1.0]", "direction = [0.0, 1.0, 0.0]"),
     "notch.tip and notch.direction must have the same number of components"),
    (lambda s: "notch = 1\n" + s[: s.index("[notch]")], "the top level.notch must be a table"),
])
def test_notch_bad_input(edit, message):
    with pytest.raises(CaseError) as err:
        parse_case(edit(CASE))
    assert message in str(err.value)


def test_notch_checked_against_the_mesh():
    """The tip must lie within the mesh bounds and have the mesh's dimension; the message
    names notch.tip."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    from mca_fem.fem.geometry import load

    scene = parse_case(CASE)
    geo = load(scene.geometry)
    scene.check(geo)
    outside = parse_case(CASE.replace("tip = [0.01, 0.001]", "tip = [0.03, 0.001]"))
    with pytest.raises(ValueError, match=r"notch.tip \(0.03, 0.001\) of notch 'saw cut' lies "
                                         r"outside the mesh bounds"):
        outside.check(geo)
    three = parse_case(CASE.replace("tip = [0.01, 0.001]", "tip = [0.01, 0.001, 0.0]")
                       .replace("direction = [0.0, 1.0]", "direction = [0.0, 1.0, 0.0]"))
    with pytest.raises(ValueError, match="notch.tip .* has 3 components, the mesh is 2D"):
        three.check(geo)
    with pytest.raises(ValueError, match="notch must be a Notch record"):
        Scene(scene.geometry, scene.materials, scene.mca, 1e-5, notch=(0.01, 0.001))


# --------------------------------------------------------------------------- in summary.json


def test_summary_entry_in_mca_and_coupled_mode(tmp_path):
    """A run with a notch writes the report into summary.json (mca: a bar pulled apart with a
    notch named at its middle; coupled: a disc impact with the notch at the impact point): it
    counts the run's broken pairs (projectile pairs excluded) and places the crack where the
    loading puts it (mca: mode I across the bar from the notch); without a notch the entry is
    null."""
    import json
    import warnings
    from dataclasses import replace

    from mca_fem import run
    from mca_fem.scene import glass, plate_impact

    # a bar with a real edge notch (a slot 0.5 mm deep from the bottom edge at mid-length): the
    # crack must start at its tip. A uniform bar (the earlier form of this test) shatters at
    # places its waves pick, which move with any last-bit change of the step.
    H, depth = 0.002, 5e-4
    bar = bar_in_tension(L=0.012, H=H, radius=1e-4, speed=4.0, transits=12,
                         material=glass(1e-3), progress=False)
    slot = MeshBuilder("notched_beam", {"L": 0.012, "H": H, "h": 1e-3, "notch_x": 0.006,
                                        "notch_depth": depth, "notch_width": 3e-4})
    bar = replace(bar, geometry=slot, notch=Notch("mid", [0.006, depth], [0.0, 1.0]))
    res = run(bar, out=tmp_path / "mca")
    rep = json.loads((tmp_path / "mca" / "summary.json").read_text())["crack"]
    assert rep["notch"] == "mid" and rep["broken_pairs"] == res.summary["broken_pairs"] > 0
    # the bar came apart (two large fragments), so a crack crosses the ligament H - depth; pulled
    # along x, the one from the notch runs mode I across the bar: it reaches over 0.9 of the
    # ligament from the tip (measured 1.617 mm of 1.5 mm: it ends at the top face) along the
    # hexagonal lattice's cleavage line nearest to the notch direction y, the pair line at 60 deg
    # to x, i.e. 30 deg to the notch line (measured 30.0 deg at safety 0.9 with the lattice's and
    # the eigen-solve's step, and at 0.8 and 0.6, at pull speeds 1-4 m/s; 20.5 deg once)
    assert sorted(res.summary["fragment_sizes"])[-2] > 10
    tip = rep["notch_crack"]
    print(f"notch crack: reach {tip['reach_m'] * 1e3:.3f} mm, angle {tip['angle_deg']:.1f} deg, "
          f"length {tip['length_m'] * 1e3:.3f} mm")
    assert tip["from_notch"] and tip["reach_m"] > 0.9 * (H - depth)
    assert abs(tip["angle_deg"]) <= 32.0
    assert tip["length_m"] >= tip["reach_m"]

    sc = plate_impact(speed=20.0, zone_w=0.008, zone_h=0.004, frames=2, end_time=8e-6)
    sc = replace(sc, notch=Notch("impact", [0.03, 0.03], [0.0, -1.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(sc, "coupled", tmp_path / "coupled", progress=False)
    rep = res.summary["crack"]
    assert rep["broken_pairs"] == res.summary["broken_pairs"] > 0
    assert rep["initiation"] == "notch"  # the cone starts under the disc
    res = run(replace(bar, notch=None), out=tmp_path / "none", stop_after_steps=20)
    assert res.summary["crack"] is None
