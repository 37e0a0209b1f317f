"""``mca.zone = "auto"`` in 3D (mca_fem.zone_auto): a steel sphere on a glass plate written
without any zone group (the box, its bottom support, the sphere; the quick plate of ``mca-fem
bench adaptive``, mca_fem/bench/adaptive_large3d.py) run coupled with the automatic first
zone and growth against the all-MCA run of the same plate on the same FCC lattice, and the
plate's sizes against issue 16.

References: the all-MCA run (broken pairs, the sphere's velocity at the end, the pairs it
breaks in the first quarter of the run); the FCC lattice's count (fill_region) for the size.
"""

import warnings

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem.bench.adaptive_large3d import FULL, QUICK, plate3d_scene


def test_full_3d_plate_is_the_issue_size_and_bad_sizes_are_refused():
    """The full plate holds >= 100,000 FCC automata (issue 16; counted by filling the box
    with the lattice the runs use)."""
    from mca_fem.mca.packing import fill_region

    L, T, r = FULL
    pk = fill_region("fcc", r, lambda x: np.ones(len(x), bool), [0.0, 0.0, 0.0], [L, T, L])
    assert len(np.asarray(pk.points)) >= 100_000
    sc = plate3d_scene(*QUICK)
    assert sc.mca.zone == "auto" and list(sc.materials) == ["domain"]
    assert "zone" not in sc.geometry.args and sc.mca.packing == "fcc"
    with pytest.raises(ValueError, match="T must be a positive number"):
        plate3d_scene(0.02, -1.0, 2.5e-4)
    with pytest.raises(ValueError, match="must be at least 0.008 m wide"):
        plate3d_scene(0.005, 0.004, 2.5e-4)


@pytest.mark.parametrize("T, r", [(0.004, 2.5e-4), (0.006, 2.5e-4), (0.003, 3e-4)])
def test_sphere_starts_a_tenth_of_a_radius_clear_of_the_plate_automata(T, r):
    """The FCC lattice's layers lie sqrt(2) r apart along y from the mesh's lower corner: the
    plate's top row is at floor(T / (sqrt(2) r)) sqrt(2) r, the sphere's lowest site (its own
    lattice centred on it, sites within R) at the largest even multiple of sqrt(2) r that fits
    in R (an odd layer's sites need an x or z offset of sqrt(2) r too). The sphere's lowest
    automaton then starts 2.1 r above the top row: 0.1 r clear (closed form; 1e-12 m)."""
    s = np.sqrt(2.0) * r
    top = np.floor(T / s * (1 + 1e-12)) * s
    ball = plate3d_scene(0.02, T, r).projectiles[0]
    R = ball.radius
    j = max(j for j in range(int(R / s) + 1)
            if (j % 2 == 0 and j * s <= R) or (j % 2 == 1 and np.hypot(j, 1) * s <= R))
    assert ball.center[1] - j * s - top == pytest.approx(2.1 * r, abs=1e-12)


def test_first_zone_in_3d_is_the_sphere_path_margin_and_its_layer():
    """prepare() on the 14 x 3 x 14 mm plate (the example's --ci plate), where the coarse
    pre-analysis presses no node (no flagged cell): the zone is then the points within the
    contact margin of the sphere's path. Closed form of that distance for a ball moving
    along -y from its start c by at most its travel s: every cell centre within margin - 1e-9
    of the start's ball (|x - c| - R) is a zone cell, and none farther than margin + the
    travel from it; the layer's cells all lie within the layer width (plus a cell) of it,
    tetrahedra there about one diameter (mean edge within 0.6-1.6 d). Measured: margin 3.00
    mm, travel 0.30 mm; the nearest cell outside the zone 3.097 mm from the start's ball, zone
    cells reach 3.495 mm (cells all of whose vertices lie on zone cells join it), layer cells
    5.642 mm (bound 6.5 mm with two edges), layer edge 1.20 d; 12 s."""
    from mca_fem.fem.geometry import load
    from mca_fem.zone_auto import AUTO_LAYER, AUTO_ZONE, contact_margin, prepare
    from mca_fem.zone_auto_mesh import cell_volumes
    import dolfinx.mesh as dm

    scene = plate3d_scene(0.014, 0.003, 2.5e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto, fine, facts = prepare(scene, load(scene.geometry, MPI.COMM_SELF), None)
    d = 2.0 * scene.mca.radius
    ball = scene.projectiles[0]
    c, R = np.asarray(ball.center), ball.radius
    margin = contact_margin(scene) * d
    travel = abs(ball.velocity[1]) * scene.end_time
    assert facts["flagged_cells"] == 0, "the zone is not the path margin alone here"
    n = fine.mesh.topology.index_map(3).size_local
    mid = dm.compute_midpoints(fine.mesh, 3, np.arange(n, dtype=np.int32))
    dist = np.linalg.norm(mid - c, axis=1) - R  # to the start's ball
    zone = np.zeros(n, bool)
    zone[fine.entities(AUTO_ZONE)[1]] = True
    layer = np.zeros(n, bool)
    layer[fine.entities(AUTO_LAYER)[1]] = True
    edge = np.cbrt(6.0 * np.sqrt(2.0) * cell_volumes(fine)[:n])  # a regular tetrahedron's
    assert zone[dist <= margin - 1e-9].all()
    assert not zone[dist > margin + travel + edge].any()
    assert not layer[dist > margin + travel + scene.mca.auto_layer * d + 2 * edge].any()
    assert 0.6 < edge[layer].mean() / d < 1.6
    assert auto.mca.zone == AUTO_ZONE and auto.mca.grow
    print(f"\n3D path margin {margin * 1e3:.2f} mm, travel {travel * 1e3:.2f} mm: zone cells "
          f"reach {dist[zone].max() * 1e3:.3f} mm from the start's ball, the nearest other "
          f"cell {dist[~zone].min() * 1e3:.3f} mm; layer cells reach "
          f"{dist[layer].max() * 1e3:.3f} mm; layer edge {edge[layer].mean() / d:.2f} d")


def _broken_midpoints(solver) -> np.ndarray:
    """Midpoints (B, dim) [m] of the reference positions of the broken initial pairs."""
    from mca_fem.crack import bond_linked

    m = solver.model
    broken = np.asarray(m.bonds)[~bond_linked(m, solver.state)]
    x0 = np.asarray(m.x0)
    return 0.5 * (x0[broken[:, 0]] + x0[broken[:, 1]])


@pytest.mark.validation
def test_sphere_on_a_plate_without_zone_group_gives_the_all_mca_crack(tmp_path):
    """The quick 3D plate (20 x 4 x 20 mm glass, r = 0.25 mm FCC, a 1 mm steel sphere at
    60 m/s, 5 µs, both runs at safety 0.6) coupled with zone = "auto" and growth against
    all-MCA: broken pairs within the issue's 10 %, the sphere's velocity at the end (its
    rebound) within 2 % (the issue's 5 %), and the automatic first zone holds >= 95 % of the
    pairs all-MCA breaks in the first quarter, the first half and the whole of the run.
    Measured (2026-12-25): first zone 32.6 % of the plate with its layer; all-MCA breaks no
    pair by the quarter, 371 by the half and 803 by the end, all (100 %) in the first zone;
    coupled 6,274 automata (no conversion) against 19,549, 809 broken pairs against 803
    (+0.75 %), rebound 42.706 against 42.632 m/s (+0.17 %); docs/benchmarks.md "Large plate
    in 3D"."""
    import numba

    from mca_fem.coupling.cells import locate_cells
    from mca_fem.fem.geometry import load
    from mca_fem.runner.api import run
    from mca_fem.runner.automata_setup import build_mca
    from mca_fem.zone_auto import AUTO_ZONE, prepare

    numba.set_num_threads(1)
    scene = plate3d_scene(*QUICK)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, fine, facts = prepare(scene, load(scene.geometry, MPI.COMM_SELF), None)
        assert 0.0 < facts["zone_fraction_initial"] < 0.5
        solver, *_ = build_mca(scene, load(scene.geometry, MPI.COMM_SELF))
        zone_cells = fine.entities(AUTO_ZONE)[1]

        def held_by_zone(solver) -> tuple[int, float]:
            """(broken pairs of the plate, the share whose midpoint lies in the first zone)"""
            cell = locate_cells(fine.mesh, _broken_midpoints(solver))
            body = cell >= 0  # pairs of the plate (the sphere's lie outside the mesh)
            share = np.isin(cell[body], zone_cells).mean() if body.any() else float("nan")
            return int(body.sum()), float(share)

        held = {}
        for part in (0.25, 0.5):
            solver.step(int(np.ceil(part * scene.end_time / solver.dt)) - solver.state.step)
            held[part] = held_by_zone(solver)
        res = {mode: run(scene, mode, tmp_path / mode, progress=False)
               for mode in ("coupled", "mca")}
        held[1.0] = held_by_zone(res["mca"].solver)
    c, m = res["coupled"].summary, res["mca"].summary
    assert res["coupled"].status == res["mca"].status == "completed"
    vc = c["projectiles"]["ball"]["residual_velocity"][1]
    vm = m["projectiles"]["ball"]["residual_velocity"][1]
    z = c["zone"]
    print(f"\n3D auto zone: first zone {100 * facts['zone_fraction_initial']:.1f} % of the "
          f"plate, all-MCA broken pairs held by it (by the quarter, half, end: count, share) "
          f"{held}; coupled {z['automata_initial']} -> {z['automata_final']} automata "
          f"({z['conversions']} conversions), {c['broken_pairs']} broken pairs against "
          f"{m['broken_pairs']} ({c['broken_pairs'] / m['broken_pairs'] - 1:+.2%}), velocity "
          f"{vc:.3f} against {vm:.3f} m/s ({vc / vm - 1:+.2%})")
    # the issue asks for the first quarter; the sphere's first breaks come later (measured:
    # none by the quarter), so the half and the end are checked too, where there are some
    if held[0.25][0]:
        assert held[0.25][1] >= 0.95, held
    for part, least in ((0.5, 20), (1.0, 100)):
        n, share = held[part]
        assert n >= least and share >= 0.95, (part, n, share)
    assert m["broken_pairs"] > 100
    assert c["broken_pairs"] == pytest.approx(m["broken_pairs"], rel=0.10)
    assert abs(vm) > 5.0 and vc == pytest.approx(vm, rel=0.02)
    assert z["automata_final"] < 0.5 * m["automata"]
