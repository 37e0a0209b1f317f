"""Pictures of 3D runs (issue 16 item 4): the section through the impact point and the view of
the damaged automata with the FE stress beside them (mca_fem.io.plots3d), written by the
runner's report for 3D coupled and mca runs.

References: the cross-section of a tetrahedralised box by a plane is the box's rectangle (area
exact); the von Mises stress of a uniaxial-stress P1 field is E eps (closed form); a 3D run's
folder holds section.png and damage.png with drawn content (not a blank canvas).
"""

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest


def _box_tets(n: int = 4, L=(0.004, 0.003, 0.002)):
    """A structured box [0, L] of (n^3 cubes x 6) tetrahedra: (points (P, 3) [m], tets)."""
    g = np.stack(np.meshgrid(*[np.linspace(0, li, n + 1) for li in L], indexing="ij"), -1)
    pts = g.reshape(-1, 3)
    idx = np.arange(pts.shape[0]).reshape(n + 1, n + 1, n + 1)
    c = np.stack([idx[:-1, :-1, :-1], idx[1:, :-1, :-1], idx[:-1, 1:, :-1], idx[1:, 1:, :-1],
                  idx[:-1, :-1, 1:], idx[1:, :-1, 1:], idx[:-1, 1:, 1:], idx[1:, 1:, 1:]],
                 -1).reshape(-1, 8)
    kuhn = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7],
                     [0, 4, 6, 7]])
    return pts, c[:, kuhn].reshape(-1, 4)


def _area(poly):
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y,
                               axis=-1))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_section_of_a_box_is_its_rectangle(axis):
    from mca_fem.io.plots3d import section_polygons

    L = (0.004, 0.003, 0.002)
    pts, tets = _box_tets(4, L)
    level = 0.37 * L[axis]  # off the nodes' planes
    cells, poly = section_polygons(pts, tets, axis, level)
    area = float(_area(poly).sum())
    exact = np.prod([L[k] for k in range(3) if k != axis])
    print(f"axis {axis}: {cells.size} cut cells, area {area / exact - 1:+.1e} of exact")
    assert cells.size > 0 and area == pytest.approx(exact, rel=1e-9)


def test_von_mises_of_uniaxial_stress():
    from mca_fem.io.plots3d import cell_von_mises_3d

    E, nu, eps = 70e9, 0.25, 1e-4
    pts, tets = _box_tets(2)
    u = pts * np.array([eps, -nu * eps, -nu * eps])  # uniaxial stress along x
    vm = cell_von_mises_3d(pts, tets, u, E, nu)
    assert np.allclose(vm, E * eps, rtol=1e-9)


def _drawn(path) -> float:
    """The fraction of the picture's pixels that are neither white nor the most common
    colour (axes, discs, polygons: a blank canvas gives ~0)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    flat = (img * 255).astype(np.uint8).reshape(-1, 3)
    _, inv, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
    white = np.all(flat == 255, axis=1)
    common = inv.ravel() == np.argmax(counts)
    return float(np.mean(~white & ~common))


def test_3d_runs_write_pictures(tmp_path):
    """A sphere on a small glass block, coupled (stopped after 150 FE steps) and mca (after
    150 steps): each folder holds section.png and damage.png with content drawn."""
    import mca_fem
    from mca_fem.scene import (MCASettings, MeshBuilder, Output, Projectile, Scene, Support,
                               glass, steel)

    r, L, H, R = 2.5e-4, 0.006, 0.003, 7.5e-4
    c = 0.5 * L
    geo = MeshBuilder("box", {"Lx": L, "Ly": H, "Lz": L, "h": 0.002,
                              "zone": [c - 1e-3, H - 1e-3, c - 1e-3, c + 1e-3, H, c + 1e-3],
                              "layer": 0.001, "h_zone": 2 * r})
    mat = glass(1e-3)
    ball = Projectile([c, H + R + 1.1 * r, c], R, [0.0, -60.0, 0.0], steel(), "ball")
    sc = Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
               MCASettings(radius=r, zone="mca_zone", packing="fcc", grow=False),
               end_time=6e-6,
               supports=[Support("bottom")], projectiles=[ball],
               output=Output(frames=1, energy_every=10, progress=False), name="sphere")
    for mode in ("coupled", "mca"):
        res = mca_fem.run(sc, mode, tmp_path / mode, progress=False, stop_after_steps=150)
        for name in ("section.png", "damage.png", "energy.png"):
            path = tmp_path / mode / name
            assert path.is_file() and path.stat().st_size > 20_000, (mode, name)
            share = _drawn(path)
            print(f"{mode} {name}: {path.stat().st_size} bytes, {share:.3f} drawn")
            assert share > 0.02, (mode, name)
        assert res.summary["dim"] == 3
