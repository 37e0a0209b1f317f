"""Rigid-rotation supports and the continuum formulation from a case file (issue 18, items 3
and 5): ``kind = "rotation"`` drives the FE nodes (:class:`mca_fem.fem.bcs.Rotation`) and the
automata (v = ω × (x − c), spin ω) of a group; ``[fem] formulation = "corotational"`` selects
the finite-rotation continuum; ``spin = "free"`` leaves the automata of a support free to turn.

References: the exact rigid path c + Q(ω S(t))(X − c) with S(t) = ∫₀ᵗ s (the history's
integral, closed form for the ramp), an unstressed body (stress tolerance 1e-8 of E·1e-3, the
issue's), the small-strain stress of a 90° rotation 2(λ+μ)(1 − cos θ) (linear continuum), and
the bar's static stiffness E' A / (L − r) (docs/scenes.md).
"""

from __future__ import annotations

import math
from dataclasses import replace

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem import run
from mca_fem.case import CaseError, dump_case, parse_case
from mca_fem.fem.geometry import load
from mca_fem.mca.conditions import rotation_matrix
from mca_fem.runner.automata_setup import build_mca
from mca_fem.runner.fem_setup import build_fem
from mca_fem.scene import Scene, Support, bar_in_tension
from mca_fem.scene_parts import FEMSettings, history_integral

E, NU = 2e11, 0.3
TOL = 1e-8 * E * 1e-3
CENTRE = (0.004, 0.003)
RAMP = 2e-6  # [s] the rate rises linearly from 0 to omega over the ramp, then holds


def _case(formulation: str, end_time: float, omega: float) -> str:
    return f"""
end_time = {end_time!r}
[geometry]
builder = "rectangle"
args = {{ L = 0.012, H = 0.004, h = 0.001 }}
[materials.domain]
E = {E!r}
nu = {NU!r}
rho = 7800.0
[mca]
radius = 2.5e-4
packing = "hex"
[fem]
formulation = "{formulation}"
[[supports]]
boundary = "domain"
kind = "rotation"
centre = {list(CENTRE)!r}
omega = {omega!r}
history = [[0.0, 0.0], [{RAMP!r}, 1.0]]
[output]
frames = 1
energy_every = 50
progress = false
"""


def _omega(end_time: float) -> float:
    """The rate whose ramped path turns by 90° at end_time: ω (T − RAMP/2) = π/2."""
    return 0.5 * math.pi / (end_time - 0.5 * RAMP)


def _stepped(solver, end_time: float) -> float:
    steps = int(round(end_time / solver.dt))
    solver.step(steps)
    return steps * solver.dt


def test_ramp_integral_is_exact():
    """S(t) of the ramp table: t²/(2 T_r) on the ramp, t − T_r/2 after; a callable history
    integrates to the same within 1e-12."""
    table = ((0.0, 0.0), (RAMP, 1.0))
    S, Sf = history_integral(table), history_integral(lambda t: min(t / RAMP, 1.0))
    for t in (0.3 * RAMP, RAMP, 3.7 * RAMP):
        exact = t * t / (2 * RAMP) if t <= RAMP else t - 0.5 * RAMP
        assert abs(S(t) - exact) <= 1e-15 * RAMP
        assert abs(Sf(t) - exact) <= 1e-12 * RAMP


@pytest.mark.parametrize("formulation", ["corotational", "linear"])
def test_fem_plate_turned_by_90_degrees(formulation):
    """Mode fem, every node on the rotation (a cell-group support), ramped to 90°: the nodes are
    on the exact path; corotational: stress ≤ 1e-8 E·1e-3 (measured 9.5e-12); linear: the
    small-strain stress of the turn, ε = (cos θ − 1) I in the plane, σ = 2(λ+μ)(cos θ − 1) in
    the plane and 2λ(cos θ − 1) out of it (plane strain), von Mises 2μ(1 − cos θ), 775 E·1e-3
    (within 1e-12 relative: the P1 strain of a rigid turn is exact)."""
    end_time = 10e-6
    omega = _omega(end_time)
    scene = parse_case(_case(formulation, end_time, omega))
    assert scene.fem == FEMSettings(formulation)
    geo = load(scene.geometry)
    scene.check(geo)
    solver = build_fem(scene, geo)
    t = _stepped(solver, end_time)
    X = solver.model.V.tabulate_dof_coordinates()[:, :2]
    theta = omega * history_integral(scene.supports[0].history)(t)
    Q = rotation_matrix(np.array([omega]), theta / omega)
    exact = (X - CENTRE) @ Q.T + CENTRE - X
    path = np.abs(solver.state.u.x.array - exact.ravel()).max()
    print(f"{formulation}: {int(round(t / solver.dt))} steps to {math.degrees(theta):.4f} deg, "
          f"path error {path:.2e} m")
    assert abs(math.degrees(theta) - 90.0) < 0.5
    assert path <= 1e-15  # round-off of a 6 mm body (measured 5.7e-17 m)
    if formulation == "corotational":
        stress = np.abs(solver._corot.stress).max()
        print(f"  corotational stress {stress / (E * 1e-3):.2e} of E*1e-3")
        assert stress <= TOL
    else:
        vm = solver.model.von_mises(solver.state.u).x.array
        ref = 2 * E / (2 * (1 + NU)) * (1 - math.cos(theta))
        err = np.abs(vm / ref - 1).max()
        print(f"  linear von Mises {vm.max() / (E * 1e-3):.1f} of E*1e-3, closed form "
              f"{ref / (E * 1e-3):.1f}, relative error {err:.1e}")
        assert err <= 1e-12  # measured 1.2e-14


def test_fem_run_with_rotation_completes(tmp_path):
    """The whole mode-fem run from the case (outputs, energy book) with the corotational
    continuum: completed, the energy book closed (the turned body stores nothing, the
    kinetic energy is the support's work)."""
    end_time = 4e-6
    scene = parse_case(_case("corotational", end_time, _omega(end_time)))
    res = run(scene, mode="fem", out=tmp_path / "fem")
    print("fem run residual/input", res.summary["residual_over_input"])
    assert res.status == "completed"
    assert abs(res.summary["residual_over_input"]) < 1e-12  # measured 1.5e-17


def test_mca_plate_turned_by_90_degrees():
    """Mode mca, the same case: every automaton on the exact rigid path (positions within
    round-off), spin = ω at the end, orientation turned by θ, stress ≤ 1e-8 E·1e-3."""
    end_time = 10e-6
    omega = _omega(end_time)
    scene = parse_case(_case("linear", end_time, omega))
    geo = load(scene.geometry)
    scene.check(geo)
    solver, groups, _, _ = build_mca(scene, geo)
    assert groups["domain"].size == solver.model.n  # the cell group: every automaton
    t = _stepped(solver, end_time)
    theta = omega * history_integral(scene.supports[0].history)(t)
    x0 = solver.model.x0
    exact = (x0 - CENTRE) @ rotation_matrix(np.array([omega]), theta / omega).T + CENTRE
    path = np.abs(solver.state.x - exact).max()
    spin = np.abs(solver.state.om.ravel() - omega).max()
    turn = np.abs(solver.state.rot.ravel() - theta).max()
    s = solver.state
    stress = max(np.abs(s.sig).max(), np.abs(s.sig_eq).max(), np.abs(s.sig_m).max())
    print(f"mca: {solver.model.n} automata, {int(round(t / solver.dt))} steps, "
          f"{math.degrees(theta):.4f} deg: path {path:.2e} m, spin {spin:.1e} rad/s, "
          f"orientation {turn:.1e} rad, stress {stress / (E * 1e-3):.2e} of E*1e-3")
    assert abs(math.degrees(theta) - 90.0) < 0.5
    book = solver.energies()
    print(f"  energy residual {book['residual']:.2e} J/m, kinetic {book['kinetic']:.3e} J/m, "
          f"boundary work {book['boundary']:.3e} J/m")
    assert path <= 1e-15  # measured 9.3e-17 m
    assert spin <= 1e-12 * omega and turn <= 1e-13  # measured 0 and 8.7e-15 rad
    assert stress <= TOL  # measured 3.3e-11
    assert abs(book["residual"]) <= 1e-13 * book["kinetic"]  # measured 3.4e-15


BAD = [
    ('kind = "rotation"\nomega = 1.0', "centre"),
    ('kind = "rotation"\ncentre = [0.0, 0.0]', "omega"),
    ('kind = "rotation"\ncentre = [0.0, 0.0]\nomega = "fast"', "omega"),
    ('kind = "rotation"\ncentre = "middle"\nomega = 1.0', "centre"),
    ('kind = "rotation"\ncentre = [0.0, 0.0]\nomega = [1.0, 2.0]', "omega"),
    ('kind = "velocity"\nvelocity = [1.0, 0.0]\ncentre = [0.0, 0.0]', "centre"),
    ('kind = "fixed"\nspin = "loose"', "spin"),
]


@pytest.mark.parametrize("body, key", BAD)
def test_bad_rotation_input_names_the_key(body, key):
    text = f"""end_time = 1e-6
[geometry]
builder = "rectangle"
args = {{ L = 0.012, H = 0.004, h = 0.001 }}
[materials.domain]
E = 1e9
nu = 0.3
rho = 1000.0
[mca]
radius = 2.5e-4
[[supports]]
boundary = "left"
{body}
"""
    with pytest.raises(CaseError, match=key) as err:
        parse_case(text, "case.toml")
    print(err.value)
    assert "supports[0]" in str(err.value)


def test_bad_formulation_and_dimension():
    text = _case("finite", 1e-6, 1.0)
    with pytest.raises(CaseError, match=r"fem.*formulation"):
        parse_case(text, "case.toml")
    scene = parse_case(_case("linear", 1e-6, 1.0))
    bad = Scene(scene.geometry, scene.materials, scene.mca, 1e-6,
                [Support("domain", "rotation", centre=(0, 0), omega=(0.0, 0.0, 1.0))])
    with pytest.raises(ValueError, match="omega"):
        bad.check(load(bad.geometry))


def test_round_trip_of_the_new_keys():
    scene = parse_case(_case("corotational", 1e-6, 3.0))
    free = Scene(scene.geometry, scene.materials, scene.mca, 1e-6,
                 [scene.supports[0], Support("left", spin="free"),
                  Support("right", "velocity", [1.0, 0.0], spin="free"),
                  Support("top", "rotation", centre=[0.0, 0.0, 1.0], omega=[1.0, 2.0, 3.0],
                          spin="free", history=((0.0, 1.0), (1e-6, 2.0)))], fem=scene.fem)
    assert parse_case(dump_case(free)) == free
    assert parse_case(dump_case(scene)) == scene


def _stiffness_ratio(scene, res) -> float:
    """The bar's reaction slope over the second half against E' A / (L − r) (as
    tests/scenes/test_scene_physics.py)."""
    r, mat = scene.mca.radius, scene.materials["domain"]
    x0 = res.solver.model.x0
    rows = np.unique(np.round(x0[:, 1] / (math.sqrt(3) * r))).size
    d, f = res.loads["right_disp_x"], -res.loads["right_force_x"]
    late = d > 0.5 * d.max()
    slope = np.polyfit(d[late], f[late], 1)[0]
    e_plane = mat.E / (1 - mat.nu**2)
    return slope / (e_plane * rows * math.sqrt(3) * r / (scene.geometry.args["L"] - r))


def test_free_spin_bar_turns_its_end_automata_and_keeps_the_stiffness(tmp_path):
    """The docs' bar (held on 'left', pulled on 'right'): with spin = "free" the supported
    automata turn (the lateral contraction shears the end rows near the corners, their
    neighbours turn them), with "held" they stay at zero; the static stiffness still matches
    E' A / (L − r) within 3 % (the existing tolerance; measured 0.983 held)."""
    out = {}
    for spin in ("held", "free"):
        base = bar_in_tension(progress=False)
        sups = [replace(s, spin=spin) for s in base.supports]
        scene = replace(base, supports=sups)
        res = run(scene, out=tmp_path / spin)
        assert res.status == "completed"
        solver = res.solver
        bc = solver._bc_of >= 0
        om = np.abs(solver.state.om.ravel())
        out[spin] = (om[bc].max(), om[~bc].max(), _stiffness_ratio(scene, res),
                     res.summary["residual_over_input"])
        print(f"{spin}: supported spin max {out[spin][0]:.3e} rad/s, interior {out[spin][1]:.3e},"
              f" stiffness ratio {out[spin][2]:.4f}, energy residual/input {out[spin][3]:.1e}")
    held, free = out["held"], out["free"]
    assert held[0] == 0.0
    assert free[0] > 0.1 * free[1]  # the supported automata turn as much as their neighbours
    assert abs(held[2] - 1) < 0.03 and abs(free[2] - 1) < 0.03


def _quat_of(k: np.ndarray, angle: float) -> np.ndarray:
    return np.concatenate([[math.cos(0.5 * angle)], math.sin(0.5 * angle) * k])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b, (w, x, y, z); b may be (M, 4)."""
    w1, v1 = a[0], a[1:]
    w2, v2 = b[:, 0], b[:, 1:]
    return np.column_stack([w1 * w2 - v2 @ v1, w1 * v2 + w2[:, None] * v1 + np.cross(v1, v2)])


def test_mca_box_turned_in_one_step_and_in_many_3d():
    """3D (FCC box, the whole cell group on a rotation about an oblique axis): 90° in one
    step and in 400 steps at a constant rate; positions on the exact path, orientations
    q(θ k) ⊗ q0, spin ω, stress ≤ 1e-8 E·1e-3."""
    k = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    centre = [0.002, 0.001, 0.0015]
    text = _case("linear", 1e-6, 1.0).replace(
        'builder = "rectangle"\nargs = { L = 0.012, H = 0.004, h = 0.001 }',
        'builder = "box"\nargs = { Lx = 0.01, Ly = 0.004, Lz = 0.003, h = 0.002 }').replace(
        'packing = "hex"', 'packing = "fcc"').replace("radius = 2.5e-4", "radius = 5e-4")
    base = replace(parse_case(text), supports=[])
    geo = load(base.geometry)
    for steps in (1, 400):
        probe, *_ = build_mca(base, geo)
        dt = probe.dt
        omega = k * (0.5 * math.pi / (steps * dt))
        sup = Support("domain", "rotation", centre=centre, omega=tuple(omega))
        scene = replace(base, supports=[sup], end_time=steps * dt)
        solver, *_ = build_mca(scene, geo)
        q0 = solver.state.rot.copy()
        solver.step(steps)
        theta = 0.5 * math.pi
        x0 = solver.model.x0
        Q = rotation_matrix(omega, theta / np.linalg.norm(omega))
        path = np.abs(solver.state.x - ((x0 - centre) @ Q.T + centre)).max()
        q = _quat_mul(_quat_of(k, theta), q0)
        q_err = np.minimum(np.abs(solver.state.rot - q).max(axis=1),
                           np.abs(solver.state.rot + q).max(axis=1)).max()
        spin = np.abs(solver.state.om - omega).max()
        s = solver.state
        stress = max(np.abs(s.sig).max(), np.abs(s.sig_eq).max())
        print(f"3D {steps} step(s), {solver.model.n} automata: path {path:.2e} m, quaternion "
              f"{q_err:.1e}, spin {spin / np.linalg.norm(omega):.1e} (rel), stress "
              f"{stress / (E * 1e-3):.2e} of E*1e-3")
        assert path <= 1e-15  # measured 3.7e-18, 1.2e-16 m
        assert q_err <= 5e-14  # measured 1.1e-16 (1 step), 5.3e-15 (400)
        assert spin <= 1e-14 * np.linalg.norm(omega)
        assert stress <= TOL


def test_coupled_mode_refuses_a_cell_group_rotation():
    """Mode coupled's continuum takes boundary groups only: the automata side refuses a
    rotation of a cell group (optional = coupled) rather than drive the automata alone."""
    from mca_fem.runner.automata_setup import apply_supports

    scene = parse_case(_case("linear", 1e-6, 1.0))
    geo = load(scene.geometry)
    solver, *_ = build_mca(replace(scene, supports=[]), geo)
    with pytest.raises(ValueError, match="'domain'.*coupled"):
        apply_supports(solver, scene, geo, 1.0, np.zeros(solver.model.n, bool), optional=True)


def test_coupled_mode_takes_the_corotational_continuum(tmp_path):
    """Mode coupled with fem.formulation = "corotational" (the disc-impact scene, elastic, 20
    m/s): the continuum is the corotational one, and at these strains (≲ 1e-3) it is the linear
    element to O(|∇u|²): the disc's rebound agrees with the linear coupled run within 4e-7
    (measured 4.0e-8), and the energy book closes as the linear one (2e-3, the coupled
    tolerance of tests/scenes/test_coupled_mode.py; measured -1.89e-3 vs -1.83e-3)."""
    import warnings

    from mca_fem.scene import plate_impact

    out, kinds = {}, {}
    for form in ("linear", "corotational"):
        scene = replace(plate_impact(speed=20.0, eps_crit=1.0, frames=3), fem=FEMSettings(form))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run(scene, "coupled", tmp_path / form, progress=False,
                      on_record=lambda c, form=form: kinds.setdefault(
                          form, c.coupler.fe.internal_force))
        assert res.status == "completed"
        out[form] = (res.summary["projectiles"]["disc"]["residual_velocity"][1],
                     res.summary["residual_over_input"])
    print(f"coupled rebound linear {out['linear'][0]!r}, corotational "
          f"{out['corotational'][0]!r}; residuals {out['linear'][1]:.3e}, "
          f"{out['corotational'][1]:.3e}")
    assert kinds == {"linear": "matvec", "corotational": "corotational"}
    assert abs(out["corotational"][0] / out["linear"][0] - 1) <= 4e-7
    assert abs(out["corotational"][1]) <= 2e-3


def test_mca_edge_turned_drives_the_body():
    """A rotation on a boundary group ('left', about its midpoint, ramped): the edge automata
    stay on the exact rigid path while the body follows dynamically (its automata are free and
    stressed), and the energy book closes to O(Δt²): the constraint work (translation and
    spin) is the kinetic plus the elastic energy within 5e-4 (measured 5.0e-5 at 0.9 Δt_crit,
    as a velocity support of the same speed: 4.4e-5), and at least 8x closer at a quarter of
    the step (16x for O(dt^2); the end value oscillates with the step's phase at the end time:
    measured 10.6x with the lattice's stable step, 12.9x with the eigen-solve's; at half the
    step 2.3x and 4.6x, too close to the oscillation to test the order)."""
    end_time = 3e-6
    text = _case("linear", end_time, 2e4).replace('boundary = "domain"', 'boundary = "left"')
    text = text.replace(f"centre = {list(CENTRE)!r}", "centre = [0.0, 0.002]")
    scene = parse_case(text)
    geo = load(scene.geometry)
    scene.check(geo)
    solver, groups, _, _ = build_mca(scene, geo)
    edge = groups["left"]
    assert 0 < edge.size < solver.model.n // 4
    t = _stepped(solver, end_time)
    omega = scene.supports[0].omega
    theta = omega * history_integral(scene.supports[0].history)(t)
    x0 = solver.model.x0[edge]
    Q = rotation_matrix(np.array([omega]), theta / omega)
    path = np.abs(solver.state.x[edge] - ((x0 - [0.0, 0.002]) @ Q.T + [0.0, 0.002])).max()
    book = solver.energies()
    stored = book["kinetic"] + book["elastic"]
    print(f"edge of {edge.size} automata turned by {math.degrees(theta):.3f} deg: path "
          f"{path:.2e} m; boundary work {book['boundary']:.4e}, kinetic + elastic "
          f"{stored:.4e} J/m, residual {book['residual']:.2e}")
    assert path <= 1e-15  # measured 3.5e-18 m
    assert book["elastic"] > 0.1 * stored  # the body is strained, not turned rigidly
    rel = abs(book["residual"]) / book["boundary"]
    assert rel <= 5e-4
    quarter, *_ = build_mca(replace(scene, mca=replace(scene.mca, safety=0.225)), geo)
    _stepped(quarter, end_time)
    b2 = quarter.energies()
    print(f"  residual/work {rel:.2e} at 0.9, {abs(b2['residual']) / b2['boundary']:.2e} at 0.225")
    assert abs(b2["residual"]) / b2["boundary"] <= rel / 8
