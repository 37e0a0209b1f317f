"""Coupled scenes with element groups (``mca.fine_ratio``): the far field at its own step.

Scene: a 30 x 15 mm glass plate graded from h = d at a 6 x 3 mm zone (1 mm layer) to 4 mm, hit
by a 0.75 mm steel disc at 10 m/s (elastic), 16 µs: the contact, then waves through the layer.

References and tolerances:
* the plain multi-rate step of the same scene (every FE cell at the smallest cell's step, k = 1
  here): disc velocity within 1 % of the impact speed, automata displacements within 2 % of the
  largest (the two schemes differ by O(Δ²));
* the energy book closes within 2e-2 of the input: the plain run's contact book (measured
  −6.1e-3 at this step) plus the bounded O(Δ²) error of the multi-rate book at Δ = 2δ
  (docs/coupling.md; measured −1.24e-2 in all);
* a restart from a mid-run checkpoint continues bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mca_fem.restart import restart
from mca_fem import run
from mca_fem.scene import plate_impact


def graded_scene(fine_ratio: float | None):
    sc = plate_impact(W=0.03, H=0.015, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=4e-3, R=0.75e-3, speed=10.0, end_time=16e-6, frames=2)
    return dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, fine_ratio=fine_ratio))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("groups")
    return (run(graded_scene(None), "coupled", tmp / "plain", progress=False),
            run(graded_scene(2.0), "coupled", tmp / "groups", progress=False), tmp)


def _disc_velocity(res) -> np.ndarray:
    s = res.solver
    return s.projectiles.mean_velocity("disc", s.mca.state.v, s.mca.model.mass)


def test_groups_step_the_far_field_at_its_own_step(runs):
    plain, groups, _ = runs
    g = groups.summary["fine_group"]
    print(f"\nplain k = {plain.summary['subcycles']}, groups k = {groups.summary['subcycles']}, "
          f"fine cells {g['fine_cells']} of {g['cells']}; book residual plain "
          f"{plain.summary['residual_over_input']:+.2e}, groups "
          f"{groups.summary['residual_over_input']:+.2e}")
    assert plain.summary["fine_group"] is None
    assert groups.summary["subcycles"] >= 2 * plain.summary["subcycles"]
    assert g["fine_cells"] < g["cells"]
    assert groups.summary["dt_fe_s"] == pytest.approx(
        groups.summary["subcycles"] * groups.summary["dt_mca_s"], rel=1e-12)
    assert groups.summary["energies_J_per_m"]["elastic"] > 0.0  # the disc has hit
    assert abs(groups.summary["residual_over_input"]) <= 2e-2


def test_groups_agree_with_the_plain_step(runs):
    plain, groups, _ = runs
    dv = np.abs(_disc_velocity(groups) - _disc_velocity(plain)).max()
    x0 = plain.solver.mca.model.x0
    u_p, u_g = plain.solver.mca.state.x - x0, groups.solver.mca.state.x - x0
    n = min(len(u_p), len(u_g))
    rel = np.abs(u_g[:n] - u_p[:n]).max() / np.abs(u_p[:n]).max()
    print(f"\ndisc velocity difference {dv:.3e} m/s; automata displacement difference {rel:.2e}")
    assert dv <= 0.01 * 10.0
    assert rel <= 2e-2


def test_groups_restart_bit_for_bit(runs):
    _, groups, tmp = runs
    part = run(graded_scene(2.0), "coupled", tmp / "part", progress=False,
               stop_after_steps=30)
    assert part.status == "interrupted"
    done = restart(tmp / "part", progress=False)
    assert done.status == "completed"
    assert np.abs(done.solver.mca.state.x - groups.solver.mca.state.x).max() == 0.0
    assert np.abs(done.solver.fe.state.u.x.array - groups.solver.fe.state.u.x.array).max() == 0.0


def _loaded_square(fine_ratio: float | None, supports=None):
    """A 24 mm glass square graded from d at a 3 mm zone (1 mm layer) to 3 mm, held on
    'bottom', a pressure of 1 MPa on 'top' ramped over 2 µs, 8 µs."""
    from mca_fem.scene import Load, MCASettings, MeshBuilder, Output, Scene, Support, glass

    r = 2.5e-4
    geo = MeshBuilder("rectangle", {"L": 0.024, "H": 0.024, "h": 0.003,
                                    "zone": [0.0105, 0.0105, 0.0135, 0.0135], "layer": 0.001,
                                    "h_zone": 2 * r})
    mat = glass(None)
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=r, zone="mca_zone", fine_ratio=fine_ratio), end_time=8e-6,
                 supports=supports or [Support("bottom")],
                 loads=[Load("top", "pressure", 1e6, [[0.0, 0.0], [2e-6, 1.0], [20e-6, 1.0]])],
                 output=Output(frames=1, energy_every=20, progress=False))


def test_groups_book_the_load_work(tmp_path):
    """A pressure on fine and coarse dofs: with element groups the coupler books the loads'
    work itself (Δ F_n · v_n per FE step: the FE solver sees only the coarse kicks; with its
    account the residual was −0.30 of the input on a 3D block). Reference: the energy book
    closes within 5e-3 of the load work (the plain step: 7.5e-10; measured with groups at
    k = 2: −1.8e-3, the bounded O(Δ²) error of the multi-rate book)."""
    res = run(_loaded_square(2.0), "coupled", tmp_path / "loaded", progress=False)
    assert res.summary["fine_group"] is not None and res.summary["subcycles"] >= 2
    assert abs(res.summary["residual_over_input"]) <= 5e-3


def test_groups_refuse_moving_supports(tmp_path):
    from mca_fem.scene import Support

    scene = _loaded_square(2.0, [Support("bottom"),
                                 Support("left", "velocity", [0.0, 0.1])])
    with pytest.raises(ValueError, match="prescribed velocity"):
        run(scene, "coupled", tmp_path / "moving", progress=False)


def test_groups_in_3d(tmp_path):
    """A loaded 3D block (16 x 16 x 8 mm glass graded from d at a 3 x 3 x 2 mm zone to 3 mm,
    FCC, 1 MPa on 'top' over 2 µs, 6 µs): element groups step the far field at 3x the
    automata. References: the plain step of the same scene, FE displacement within 2 % (L2;
    measured 0.6 %); the book closes within 5e-3 of the load work (measured −6.8e-4)."""
    from mca_fem.scene import Load, MCASettings, MeshBuilder, Output, Scene, Support, glass

    r = 2.5e-4
    geo = MeshBuilder("box", {"Lx": 0.016, "Ly": 0.016, "Lz": 0.008, "h": 0.003,
                              "zone": [0.0065, 0.0065, 0.003, 0.0095, 0.0095, 0.005],
                              "layer": 0.001, "h_zone": 2 * r})
    mat = glass(None)
    u = {}
    for ratio in (None, 2.0):
        scene = Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                      MCASettings(radius=r, zone="mca_zone", packing="fcc", fine_ratio=ratio),
                      end_time=6e-6, supports=[Support("bottom")],
                      loads=[Load("top", "pressure", 1e6, [[0.0, 0.0], [2e-6, 1.0],
                                                           [20e-6, 1.0]])],
                      output=Output(frames=1, energy_every=20, progress=False))
        res = run(scene, "coupled", tmp_path / str(ratio), progress=False)
        u[ratio] = res.solver.fe.state.u.x.array.copy()
    print(f"\n3D groups: k = {res.summary['subcycles']}, residual "
          f"{res.summary['residual_over_input']:+.2e}, FE displacement vs plain "
          f"{np.linalg.norm(u[2.0] - u[None]) / np.linalg.norm(u[None]):.2e}")
    assert res.summary["fine_group"] is not None and res.summary["subcycles"] >= 2
    assert abs(res.summary["residual_over_input"]) <= 5e-3
    assert np.linalg.norm(u[2.0] - u[None]) <= 0.02 * np.linalg.norm(u[None])


def test_groups_on_an_ungraded_mesh_warn(tmp_path):
    """Every cell within the ratio of the layer's height (a uniform 1 mm mesh, layer h = 2d):
    no far field to split off; the run warns, names the ratio and the layer, and steps as one
    group."""
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=1e-3, h_zone=1e-3, R=0.75e-3, speed=1.0, end_time=1e-6, frames=1)
    scene = dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, fine_ratio=4.0))
    with pytest.warns(UserWarning, match=r"mca.fine_ratio = 4: every FE cell .* 'handshake'"):
        res = run(scene, "coupled", tmp_path / "uniform", progress=False)
    assert res.summary["fine_group"] is None
