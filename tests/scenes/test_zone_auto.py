"""``mca.zone = "auto"`` (mca_fem.zone_auto): the pre-analysis' peak indicator against the
strain criterion's closed form, the first zone's distance against its geometry, the zone of
the small plate-impact scene against the all-MCA run's early breaks, a scene without any zone
group run coupled, and the bad inputs."""

from dataclasses import replace
import warnings

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem.case import CaseError, dump_case, parse_case
from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support, glass, plate_impact

EPS_CRIT = 1e-3


def _plate(end_time: float = 20e-6, **mca) -> Scene:
    """The quick plate of bench adaptive (60 x 30 mm glass breakable everywhere, r = 0.25 mm,
    a 2 mm steel disc at 20 m/s), written without any zone group: one cell group, a support,
    the projectile."""
    base = plate_impact(speed=20.0, frames=1, uniform=True, end_time=end_time)
    return replace(base, geometry=MeshBuilder("rectangle", {"L": 0.06, "H": 0.03, "h": 3e-3}),
                   materials={"domain": glass(EPS_CRIT)},
                   mca=MCASettings(radius=base.mca.radius, zone="auto", **mca))


def _load(scene):
    from mca_fem.fem.geometry import load

    return load(scene.geometry, MPI.COMM_SELF)


# --------------------------------------------------------------------------- the indicator


def _uniaxial(dim: int, eps: float, nu: float) -> np.ndarray:
    """In-plane uniaxial stress under plane strain (2D): the state whose axial pair reaches the
    equivalent strain eps (the criterion's calibration)."""
    g = np.zeros((dim, dim))
    g[0, 0] = eps
    g[1, 1] = -nu / (1 - nu) * eps
    return g


def test_peak_indicator_is_the_highest_level_below_the_uniaxial_ratio_and_keeps_its_peak():
    """A uniform uniaxial-stress strain eps on a P1 continuum: the indicator is the highest
    level at or below eps / eps_crit (closed form of the calibrated criterion; the probe is
    exact to 3 %: levels are put 5 % away from the ratios), and a smaller strain later leaves
    the peak."""
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.zone_auto import PeakIndicator

    scene = Scene(MeshBuilder("rectangle", {"L": 0.02, "H": 0.01, "h": 2.5e-3}),
                  {"domain": glass(EPS_CRIT)}, MCASettings(radius=2.5e-4), 1e-6)
    geo = _load(scene)
    fe = ExplicitSolver(ElasticModel.create(geo, scene.materials["domain"]))
    levels = np.array([0.5, 0.8, 1.0, 2.0])
    judge = PeakIndicator(scene, geo, fe, levels)
    x = fe.model.V.tabulate_dof_coordinates()[:, :2]
    cells = judge.peak.size
    for ratio, expected in ((0.8 * 0.95, 0.5), (0.8 * 1.05, 0.8), (0.3, 0.8), (2.1, 2.0)):
        g = _uniaxial(2, ratio * EPS_CRIT, scene.materials["domain"].nu)
        fe.set_initial(u0=(x @ g.T).ravel())
        judge.check()
        assert np.all(judge.peak == expected), (ratio, np.unique(judge.peak))
    assert judge.checks == 4 and judge.probes >= cells


def test_first_zone_distance_of_a_ball_path_and_of_flagged_cells():
    """The signed distance to the first zone: a ball's path (one position) |x - c| - R -
    margin outside the body of the ball; a point in a flagged cell -margin."""
    from mca_fem.zone_auto import FirstZone

    scene = Scene(MeshBuilder("rectangle", {"L": 0.02, "H": 0.01, "h": 2.5e-3}),
                  {"domain": glass(EPS_CRIT)}, MCASettings(radius=2.5e-4), 1e-6)
    geo = _load(scene)
    ncell = geo.mesh.topology.index_map(2).size_local
    c, R, m_c = np.array([0.01, 0.012]), 1e-3, 2e-3
    pts = np.array([[0.01, 0.009], [0.002, 0.001], [0.015, 0.005]])
    ball = FirstZone(geo, np.zeros(ncell, bool), [("ball", c[None, :], R)], 1e-3, m_c)
    expect = np.linalg.norm(pts - c, axis=1) - R - m_c
    assert np.allclose(ball.distance(pts), expect, rtol=0, atol=1e-15)
    flagged = np.ones(ncell, bool)  # every cell: inside the region everywhere
    region = FirstZone(geo, flagged, [], 1e-3, m_c)
    assert np.allclose(region.distance(pts), -1e-3, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- the plate


def _broken_midpoints(solver) -> np.ndarray:
    """Midpoints (B, dim) [m] of the reference positions of the broken initial pairs."""
    from mca_fem.crack import bond_linked

    m = solver.model
    broken = np.asarray(m.bonds)[~bond_linked(m, solver.state)]
    x0 = np.asarray(m.x0)
    return 0.5 * (x0[broken[:, 0]] + x0[broken[:, 1]])


def test_automatic_zone_holds_the_early_breaks_of_the_all_mca_run(tmp_path):
    """The small plate-impact scene: the automatic first zone holds >= 95 % of the pairs the
    all-MCA run breaks in the first quarter (and the half) of the run (measured 100 % of 24 and
    98.6 % of 1,000), is a small part of the plate (measured 21 % with its layer), and its layer
    is meshed at h ≈ d (measured 1.0) and at least 2 d wide."""
    from mca_fem.coupling.cells import locate_cells
    from mca_fem.coupling.zones import GroupZone
    from mca_fem.runner.automata_setup import build_mca
    from mca_fem.zone_auto import AUTO_LAYER, AUTO_ZONE, prepare
    from mca_fem.zone_auto_mesh import cell_volumes

    scene = _plate()
    auto, fine, facts = prepare(scene, _load(scene), tmp_path)
    d = 2.0 * scene.mca.radius
    assert auto.mca.zone == AUTO_ZONE and auto.mca.layer == AUTO_LAYER and auto.mca.grow
    assert 0.05 < facts["zone_fraction_initial"] < 0.4
    zone = GroupZone.create(fine, AUTO_ZONE, AUTO_LAYER)
    assert zone.width_min >= 2.0 * d
    _, layer_cells = fine.entities(AUTO_LAYER)
    h = np.sqrt(4.0 / np.sqrt(3.0) * cell_volumes(fine)[layer_cells])  # equilateral side
    assert 0.7 < h.mean() / d < 1.4
    assert (tmp_path / "zone_auto.png").is_file() and (tmp_path / "zone_auto.vtu").is_file()

    solver, *_ = build_mca(scene, _load(scene))
    zone_cells = fine.entities(AUTO_ZONE)[1]
    for part, least in ((0.25, 20), (0.5, 500)):
        solver.step(int(np.ceil(part * scene.end_time / solver.dt)) - solver.state.step)
        mid = _broken_midpoints(solver)
        assert mid.shape[0] >= least
        held = np.isin(locate_cells(fine.mesh, mid), zone_cells).mean()
        assert held >= 0.95, (part, held, mid.shape[0])


def test_a_scene_without_zone_group_runs_coupled_with_the_automatic_zone(tmp_path):
    """Body, support and projectile only, mode coupled with zone = "auto", 8 µs: completes,
    the disc meets the automata (it slows down), the outputs are written (the picture, the VTU
    with the indicator and zone fields, the summary's zone_auto block with the cost
    fraction)."""
    import json

    import meshio

    from mca_fem.runner.api import run

    scene = _plate(end_time=8e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(scene, "coupled", tmp_path / "run", progress=False)
    assert res.status == "completed"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    z = s["zone_auto"]
    assert z["zone_cells"] > 0 and z["pre_analysis"]["steps"] > 0
    assert z["fraction_of_run"] == pytest.approx(z["wall_s"] / z["coupled_wall_s"])
    assert s["zone"]["automata_initial"] > 500
    v = s["projectiles"]["disc"]["residual_velocity"][1]
    assert -19.0 < v  # slowed by the plate's automata, not passed through
    mesh = meshio.read(tmp_path / "run" / "zone_auto.vtu")
    code = mesh.cell_data["zone"][0]
    assert set(np.unique(code)) == {0.0, 1.0, 2.0}
    assert mesh.cell_data["indicator"][0].max() >= scene.mca.auto_threshold
    assert "auto" in (tmp_path / "run" / "scene.toml").read_text()


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kw,match", [
    ({"zone": 5}, "mca.zone must be the name of a cell group"),
    ({"zone": ""}, "mca.zone must be the name of a cell group"),
    ({"zone": "auto", "auto_threshold": 0.0}, "mca.auto_threshold must be > 0"),
    ({"zone": "auto", "auto_threshold": 20.0}, r"mca.auto_threshold must lie in \(0, 10\]"),
    ({"zone": "auto", "auto_h_over_d": 6.0}, r"mca.auto_h_over_d must lie in \[0.5, 4\]"),
    ({"zone": "auto", "auto_layer": 2.5}, "mca.auto_layer must be at least 2 "),
    ({"zone": "auto", "auto_margin": -1.0}, "mca.auto_margin must be > 0"),
    ({"zone": "auto", "auto_coarse": 0.5}, "mca.auto_coarse must be at least 1"),
])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        MCASettings(radius=2.5e-4, **kw)


def test_case_file_round_trip_and_bad_zone_types():
    scene = _plate(auto_threshold=0.8, auto_margin=5.0, auto_layer=5.0, auto_h_over_d=1.5,
                   auto_coarse=6.0)
    assert parse_case(dump_case(scene)) == scene
    text = dump_case(scene)
    with pytest.raises(CaseError, match=r"\[mca\].zone must be a string, got 3"):
        parse_case(text.replace('zone = "auto"', "zone = 3"))
    with pytest.raises(CaseError, match=r"\[mca\].auto_threshold must be a number"):
        parse_case(text.replace("auto_threshold = 0.8", 'auto_threshold = "high"'))


def test_a_zone_name_the_mesh_lacks_names_auto(tmp_path):
    from mca_fem.runner.api import run

    scene = replace(_plate(end_time=1e-6), mca=MCASettings(radius=2.5e-4, zone="automatic"))
    with pytest.raises(ValueError, match=r"cell group 'automatic' not found .*\"auto\""):
        run(scene, "coupled", tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()


def test_a_mesh_file_or_a_scene_with_nothing_to_break_is_refused(tmp_path):
    from mca_fem.zone_auto import prepare

    scene = _plate(end_time=1e-6)
    geo = _load(scene)
    with pytest.raises(ValueError, match=r"holds a mesh only: give the scene its \.geo"):
        prepare(replace(scene, geometry=str(tmp_path / "plate.msh")), geo)
    quiet = replace(scene, projectiles=(), supports=(Support("bottom"),))
    with pytest.raises(ValueError, match="found no cell over mca.auto_threshold = 1 .* no "
                                         "impactor or projectile"):
        prepare(quiet, geo)


@pytest.mark.validation
def test_the_automatic_zone_gives_the_all_mca_crack(tmp_path):
    """The quick plate without a zone group, coupled with zone = "auto" (and growth) to 20 µs,
    against the same plate all-MCA: crack surface (broken pairs) and the disc's rebound
    velocity within the issue's 10 % (measured -4.1 % and +2.2 %), the damaged sites shared
    (measured 0.81 of the all-MCA run's; at least 0.6)."""
    from mca_fem.bench.adaptive import damage_overlap
    from mca_fem.runner.api import run

    scene = _plate()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto = run(scene, "coupled", tmp_path / "auto", progress=False)
        ref = run(scene, "mca", tmp_path / "mca", progress=False)
    assert auto.status == ref.status == "completed"
    sa, sm = auto.summary, ref.summary
    assert sa["crack_surface"] == pytest.approx(sm["crack_surface"], rel=0.10)
    va = sa["projectiles"]["disc"]["residual_velocity"][1]
    vm = sm["projectiles"]["disc"]["residual_velocity"][1]
    assert va == pytest.approx(vm, rel=0.10)
    cs, mca = auto.solver, ref.solver
    n_body = int(cs.n_body)
    body_m = mca.model.n - (cs.mca.model.n - n_body)  # the disc's automata come last
    overlap = damage_overlap(np.asarray(mca.model.x0)[:body_m], mca.damage()[:body_m] > 0,
                             np.asarray(cs.mca.model.x0)[:n_body],
                             cs.mca.damage()[:n_body] > 0, scene.mca.radius)
    assert overlap > 0.6


def test_bench_adaptive_writes_the_main_plate_without_its_zone():
    from mca_fem.bench.adaptive import auto_scene
    from mca_fem.demo import impact_scene

    base = impact_scene(quick=True)
    scene = auto_scene(base)
    assert scene.mca.zone == "auto" and list(scene.materials) == ["domain"]
    assert scene.geometry.name == "rectangle" and "zone" not in scene.geometry.args
    assert scene.geometry.args["L"] == base.geometry.args["L"]
    assert scene.projectiles == base.projectiles and scene.supports == base.supports


def test_the_pre_analysis_mesh_resolves_the_projectile():
    from mca_fem.zone_auto import pre_analysis_size

    scene = _plate()  # d = 0.5 mm, the disc R = 2 mm
    assert pre_analysis_size(scene) == pytest.approx(3e-3)  # 1.5 R < 8 d = 4 mm
    assert pre_analysis_size(replace(scene, projectiles=())) == pytest.approx(4e-3)


def test_the_example_case_is_the_plate_of_these_tests():
    from pathlib import Path

    from mca_fem.case import load_case

    path = Path(__file__).resolve().parents[2] / "examples" / "cases" / "plate_impact_auto.toml"
    scene = load_case(path)
    ref = _plate()
    assert scene.mca == ref.mca and scene.geometry == ref.geometry
    assert scene.materials == ref.materials and scene.projectiles == ref.projectiles


def test_a_geo_file_that_meshes_itself_is_meshed_again_around_the_zone(tmp_path):
    """The plate as a .geo ending in 'Mesh 2;' (its own uniform mesh): the pre-analysis runs on
    it, gmsh meshes the geometry again with the zone's size field, and the first zone is the
    builder scene's (the same OCC rectangle and sizes; within 2 % of its area)."""
    from mca_fem.zone_auto import AUTO_ZONE, prepare

    geo_file = tmp_path / "plate.geo"
    geo_file.write_text('SetFactory("OpenCASCADE");\nRectangle(1) = {0, 0, 0, 0.06, 0.03};\n'
                        'Physical Surface("domain") = {1};\nPhysical Curve("bottom") = {1};\n'
                        "MeshSize{ PointsOf{ Surface{1}; } } = 0.003;\nMesh 2;\n")
    scene = replace(_plate(end_time=10e-6), geometry=str(geo_file))
    own = _load(scene)
    _, fine, facts = prepare(scene, own, None)
    cells = lambda g: g.mesh.topology.index_map(2).size_local  # noqa: E731
    assert cells(fine) > 3 * cells(own)
    assert fine.num_entities_global(AUTO_ZONE) == facts["zone_cells"] > 0
    _, ref = prepare(_plate(end_time=10e-6), _load(_plate()), None)[1:]
    assert facts["zone_fraction_initial"] == pytest.approx(ref["zone_fraction_initial"], rel=0.02)


@pytest.mark.validation
def test_a_stopped_automatic_zone_run_restarts_bit_for_bit(tmp_path):
    """The restart builds the run again from scene.toml (zone = "auto"): the pre-analysis and
    the mesh made again are the same, so the continued run ends where the uninterrupted one
    does (tolerance 0; measured 622 broken pairs both, positions equal)."""
    from mca_fem.restart import restart
    from mca_fem.runner.api import run

    scene = _plate(end_time=8e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = run(scene, "coupled", tmp_path / "full", progress=False)
        cut = run(scene, "coupled", tmp_path / "cut", progress=False, stop_after_steps=40)
        assert cut.status == "interrupted"
        done = restart(tmp_path / "cut")
    assert full.status == done.status == "completed"
    assert done.summary["broken_pairs"] == full.summary["broken_pairs"]
    assert np.array_equal(done.solver.mca.state.x, full.solver.mca.state.x)
    assert np.array_equal(done.solver.fe.state.u.x.array, full.solver.fe.state.u.x.array)
