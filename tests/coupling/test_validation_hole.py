"""Validation of the coupled mode against pure FEM elasticity: a plate with a hole pulled
slowly, the MCA zone the ring around the hole (the stress concentration), 20 % of the plate.

Reference: the same scene in ``fem`` mode (P1 on the same gmsh mesh, the zone meshed at one
automaton diameter). Issue #5's tolerances: FE-region displacement within 1 % (L2, on the FE
nodes of the coupled run, which are nodes of the same mesh) and the zone's mean stress σ_xx
within 2 %. The radial ramp of α cannot put its kinks on lattice rows: this is the
non-conforming, curved layer.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mca_fem import run
from mca_fem.scene import MCASettings, MeshBuilder, Output, Scene, Support, glass

W, D, RZ, LAYER, R_AUT = 0.03, 0.006, 0.0082, 0.002, 2e-4


def hole_scene() -> Scene:
    mat = glass(None)
    transit = W / mat.c_p
    geo = MeshBuilder("plate_with_hole", {"W": W, "H": W, "d": D, "h": 3e-3, "zone_radius": RZ,
                                          "layer": LAYER, "h_zone": 2 * R_AUT})
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=R_AUT, zone="mca_zone"), end_time=24 * transit,
                 supports=[Support("left"),
                           Support("right", "velocity", [0.5, 0.0], [[0, 0], [12 * transit, 1]])],
                 output=Output(frames=1, energy_every=50, progress=False), name="plate with hole")


def _node_areas(x: np.ndarray, tri: np.ndarray) -> np.ndarray:
    p = x[tri]
    a = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                     - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    out = np.zeros(x.shape[0])
    np.add.at(out, tri.ravel(), np.repeat(a / 3, 3))
    return out, a


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sc = hole_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = run(sc, "coupled", tmp_path_factory.mktemp("c") / "o", progress=False)
        f = run(sc, "fem", tmp_path_factory.mktemp("f") / "o", progress=False)
    return c, f


@pytest.mark.validation
def test_zone_is_a_fifth_of_the_plate():
    zone = math.pi * (RZ**2 - (D / 2) ** 2)
    assert zone / (W * W - math.pi * (D / 2) ** 2) >= 0.2


@pytest.mark.validation
def test_fe_region_displacement_matches_pure_fem(runs):
    c, f = runs
    assert c.status == f.status == "completed"
    cs = c.solver
    Vc, Vf = cs.fe.model.V, f.solver.model.V
    xc = Vc.tabulate_dof_coordinates()[:, :2]
    xf = Vf.tabulate_dof_coordinates()[:, :2]
    dist, idx = cKDTree(xf).query(xc)
    assert dist.max() < 1e-12  # the FE region's nodes are nodes of the pure-FEM mesh
    uc = cs.fe.state.u.x.array.reshape(-1, 2)
    uf = f.solver.state.u.x.array.reshape(-1, 2)[idx]
    w, _ = _node_areas(xc, Vc.dofmap.list)
    err = math.sqrt((w * ((uc - uf) ** 2).sum(axis=1)).sum() / (w * (uf**2).sum(axis=1)).sum())
    print(f"FE-region displacement: L2 difference {err:.3e} of the pure-FEM field")
    assert err <= 0.01


@pytest.mark.validation
def test_zone_mean_stress_matches_pure_fem(runs):
    from mca_fem.io.plots import cell_stress_2d

    c, f = runs
    cs = c.solver
    mca = cs.mca
    pure = ~cs.coupler.coupled.weights.overlap[: cs.n_body]
    s_mca = float(mca.state.sig[: cs.n_body][pure, 0].mean())
    # pure FEM: sigma_xx averaged over the zone's cells (P1: constant per cell)
    model = f.solver.model
    geo = model.geometry
    _, cells = geo.entities("mca_zone")
    V = model.V
    x = V.tabulate_dof_coordinates()[:, :2]
    tri = V.dofmap.list[cells]
    u = f.solver.state.u.x.array.reshape(-1, 2)
    sxx = cell_stress_2d(x, tri, u, model.material.E, model.material.nu)[0]
    _, area = _node_areas(x, tri)
    s_fem = float((sxx * area).sum() / area.sum())
    print(f"zone mean sigma_xx: coupled {s_mca:.5e} Pa, pure FEM {s_fem:.5e} Pa")
    assert s_mca == pytest.approx(s_fem, rel=0.02)
