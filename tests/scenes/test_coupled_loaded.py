"""Coupled scenes under a surface load, 2D and 3D: the energy book closes and the response is
that of pure FEM.

Scene: a glass plate (2D, 8 x 8 mm) or block (3D, 8 x 8 x 4 mm) held on 'bottom', a pressure of
1 MPa on 'top' ramped over 4 µs and held, 8 µs in all (the load front crosses the body about
six times); an MCA zone of 3 x 3 mm (3D: 3 x 3 x 2 mm) in the middle with a 1 mm layer, r = 0.25
mm (hex / FCC), FE size 0.5 mm in zone and layer, 1 mm far away.

References and tolerances:

* energy: the residual of the coupled book, with the FE's load work taken at the measure's
  time t_n (``ExplicitSolver.half_step_external_work``), ≤ 1e-6 of the work put in. Measured:
  2D 4e-8, 3D 4e-8. Before that correction the FE's staggered account (work up to t_{n−½})
  against the coupled measure at t_n left a residual oscillating at ±1 % of the load work.
* response: the mean displacement of the loaded face against the same scene in mode ``fem``
  (same mesh), within 1 %. Measured: 3D 0.31 % (0.25 % at r = 0.167 mm).
"""

from __future__ import annotations

import pytest

from mca_fem import run
from mca_fem.scene import Load, MCASettings, MeshBuilder, Output, Scene, Support, glass

R = 2.5e-4
RAMP = [[0.0, 0.0], [4e-6, 1.0], [20e-6, 1.0]]


def _scene(dim: int) -> Scene:
    if dim == 2:
        geo = MeshBuilder("rectangle", {"L": 0.008, "H": 0.008, "h": 0.001,
                                        "zone": [0.0025, 0.0025, 0.0055, 0.0055],
                                        "layer": 0.001, "h_zone": 2 * R})
        packing = "hex"
    else:
        geo = MeshBuilder("box", {"Lx": 0.008, "Ly": 0.008, "Lz": 0.004, "h": 0.001,
                                  "zone": [0.0025, 0.0025, 0.001, 0.0055, 0.0055, 0.003],
                                  "layer": 0.001, "h_zone": 2 * R})
        packing = "fcc"
    mat = glass(None)
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=R, zone="mca_zone", packing=packing), end_time=8e-6,
                 supports=[Support("bottom")], loads=[Load("top", "pressure", 1e6, RAMP)],
                 output=Output(frames=1, energy_every=20, progress=False))


def _top_mean_uy(fe) -> float:
    X = fe.model.V.tabulate_dof_coordinates()
    u = fe.state.u.x.array.reshape(X.shape[0], -1)
    top = X[:, 1] > 0.008 - 1e-9
    return float(u[top, 1].mean())


@pytest.mark.parametrize("dim", [2, 3])
def test_loaded_coupled_scene_closes_its_book(dim, tmp_path):
    res = run(_scene(dim), "coupled", tmp_path / "coupled", progress=False)
    book = res.summary["energies_J_per_m" if dim == 2 else "energies_J"]
    assert res.status == "completed" and book["external"] > 0
    print(f"\n{dim}D coupled, loaded: residual / input {res.summary['residual_over_input']:.2e}, "
          f"largest over the run {res.summary['max_residual_over_input']:.2e}")
    assert res.summary["max_residual_over_input"] <= 1e-6


def test_loaded_coupled_3d_matches_fem(tmp_path):
    scene = _scene(3)
    coupled = run(scene, "coupled", tmp_path / "coupled", progress=False)
    fem = run(scene, "fem", tmp_path / "fem", progress=False)
    uc, uf = _top_mean_uy(coupled.solver.fe), _top_mean_uy(fem.solver)
    print(f"\n3D loaded face mean u_y: coupled {uc:.4e} m, fem {uf:.4e} m, "
          f"{100 * abs(uc / uf - 1):.2f} %")
    assert uf < 0 and abs(uc / uf - 1) <= 0.01
