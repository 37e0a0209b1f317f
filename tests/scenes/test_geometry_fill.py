"""Automata from gmsh physical groups: fill, boundary selection, load quadrature, materials."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dolfinx_solver  # noqa: F401  (before dolfinx)
from mca_fem import meshes
from mca_fem.fem.geometry import load
from mca_fem.mca import geometry_fill as gf


@pytest.fixture(scope="module")
def strip():
    """Full strip 40 x 20 mm with a central hole of diameter 8 mm."""
    return load(meshes.strip_with_hole(0.02, 0.04, 0.008, 2e-3, 5e-4, quarter=False))


def test_fill_follows_the_curved_hole(strip):
    """No centre inside the hole (the mesh polygon lies inside the circle, so within h_hole^2/
    (4 d) of it); the 'hole' automata lie within one radius of the circle; the area per
    automaton times N lies between the meshed area and that area grown by r along the boundary
    (the cells of the automata centred on the straight edges stick out by up to r)."""
    r = 2.5e-4
    pk, group = gf.fill_groups(strip, ["domain"], r, "hex")
    rho = np.linalg.norm(pk.points, axis=1)
    sag = 5e-4**2 / (8 * 0.004)
    assert rho.min() >= 0.004 - sag - 1e-12
    hole = gf.boundary_automata(strip, "hole", pk.points, r)
    assert np.all(np.abs(rho[hole] - 0.004) <= r * (1 + 1e-6) + sag)
    assert hole.size > 0.5 * math.pi * 0.008 / (2 * r)
    area = 0.04 * 0.02 - math.pi * 0.004**2
    perimeter = 2 * (0.04 + 0.02) + math.pi * 0.008  # sites on the boundary: cells half out
    assert area < pk.n * pk.cell_volume < area + perimeter * r
    assert np.all(group == 0)


def test_pressure_samples_and_normals(strip):
    """Quadrature on the hole: weights sum to the polygon's perimeter (≈ pi d), normals point
    out of the body (towards the hole centre); on 'top' they are +y and sum to the width."""
    p, w, n = gf.boundary_samples(strip, "hole", 1e-4)
    assert w.sum() == pytest.approx(math.pi * 0.008, rel=1e-3)
    assert np.all(np.einsum("kd,kd->k", n, p) < 0)
    p, w, n = gf.boundary_samples(strip, "top", 1e-4)
    assert w.sum() == pytest.approx(0.04, rel=1e-12) and np.allclose(n, [0, 1])


def test_materials_by_cell_group():
    """A rectangle with an MCA zone and a handshake layer: each automaton gets its cell's group."""
    geo = load(meshes.rectangle(0.02, 0.01, 2e-3, zone=(0.008, 0.003, 0.012, 0.007),
                                layer=1e-3))
    names = ["domain", "handshake", "mca_zone"]
    pk, group = gf.fill_groups(geo, names, 2e-4, "hex")
    x = pk.points
    inner = np.all((x > [0.008 + 1e-6, 0.003 + 1e-6]) & (x < [0.012 - 1e-6, 0.007 - 1e-6]), 1)
    outer = ~np.all((x > [0.007 - 1e-6, 0.002 - 1e-6]) & (x < [0.013 + 1e-6, 0.008 + 1e-6]), 1)
    assert np.all(group[inner] == 2) and np.all(group[outer] == 0)
    assert set(np.unique(group)) == {0, 1, 2}


def test_3d_box_faces():
    """3D: FCC in a box; the automata of 'left' are the x-min layer(s) within one radius; the
    face quadrature sums to the face area, normal -x."""
    geo = load(meshes.box(0.02, 0.01, 0.01, 5e-3))
    r = 1e-3
    pk, _ = gf.fill_groups(geo, ["domain"], r, "fcc")
    left = gf.boundary_automata(geo, "left", pk.points, r)
    assert np.all(pk.points[left, 0] <= r * (1 + 1e-6))
    assert left.size == np.sum(pk.points[:, 0] <= r * (1 + 1e-6))
    p, w, n = gf.boundary_samples(geo, "left", 5e-4)
    assert w.sum() == pytest.approx(1e-4, rel=1e-12) and np.allclose(n, [-1, 0, 0])


def test_msh_file_scene(tmp_path):
    """A scene whose geometry is a .msh path runs like the builder it came from."""
    import gmsh

    from mca_fem import run
    from mca_fem.scene import bar_in_tension
    from dataclasses import replace

    scene = bar_in_tension(radius=5e-4, transits=2, ramp_transits=1, progress=False)
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        scene.geometry(gmsh.model)
        gmsh.model.occ.synchronize()
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "bar.msh"))
    finally:
        gmsh.finalize()
    a = run(replace(scene, geometry=str(tmp_path / "bar.msh")), out=tmp_path / "a")
    b = run(scene, out=tmp_path / "b")
    assert a.summary["automata"] == b.summary["automata"]
    assert a.loads["right_force_x"][-1] == pytest.approx(b.loads["right_force_x"][-1],
                                                         rel=1e-9)


def test_run_gives_each_automaton_its_group_material(tmp_path):
    """mca mode with three cell groups: the zone's automata are steel, the others glass."""
    from dataclasses import replace

    from mca_fem.materials import STEEL
    from mca_fem import run
    from mca_fem.scene import MeshBuilder, bar_in_tension

    geo = MeshBuilder("rectangle", {"L": 0.024, "H": 0.004, "h": 2e-3,
                                    "zone": (0.01, 0.0, 0.014, 0.004), "layer": 1e-3})
    scene = replace(bar_in_tension(radius=5e-4, transits=1, progress=False), geometry=geo,
                    materials={"domain": glass_(), "handshake": glass_(), "mca_zone": STEEL})
    res = run(scene, out=tmp_path / "m")
    m = res.solver.model
    rho = np.array([mt.rho for mt in m.materials])[m.mid]
    x = m.x0[:, 0]
    assert np.all(rho[(x > 0.0101) & (x < 0.0139)] == STEEL.rho)
    assert np.all(rho[(x < 0.0089) | (x > 0.0151)] == 2500.0)


def glass_():
    from mca_fem.scene import glass

    return glass()
