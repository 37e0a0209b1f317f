"""Point-cloud output: VTU files read back by meshio equal the written arrays bit for bit, the PVD
lists them with their times, and a failed write leaves no partial file."""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.io import automata as A
from mca_fem.io.atomic import TMP_MARK
from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

GLASS = Material(E=70e9, nu=0.22, rho=2500.0, strength=Fracture("strain", eps_crit=1e-3))


@pytest.fixture(scope="module")
def stretched_solver():
    """A small hex block pulled apart fast enough that some pairs break (damage > 0)."""
    solver = MCASolver(block("hex", (12, 12), 0.2e-3, GLASS))
    y = solver.model.x0[:, 1]
    solver.state.v[:, 1] = 20.0 * y / np.abs(y).max()  # m/s: strain rate ~ 1e4 /s
    solver.state.om[:] = np.linspace(-1e3, 1e3, solver.model.n)  # rad/s: a non-trivial field
    solver.step(60)
    return solver


def _no_temporaries(folder) -> bool:
    return not any(TMP_MARK in p.name for p in folder.iterdir())


def test_vtu_round_trip_is_exact(tmp_path, stretched_solver):
    points, data = A.automata_fields(stretched_solver)
    s, m = stretched_solver.state, stretched_solver.model
    assert data["damage"].max() > 0, "the fixture should have broken some pairs"
    path = A.write_vtu(tmp_path / "a.vtu", points, data)
    pts, back = A.read_vtu(path)
    np.testing.assert_array_equal(pts, points)
    assert pts.shape == (m.n, 3) and np.all(pts[:, 2] == 0.0)  # 2D: z = 0
    np.testing.assert_array_equal(pts[:, :2], s.x)
    for name, arr in data.items():
        np.testing.assert_array_equal(back[name], arr, err_msg=name)
        assert back[name].dtype == arr.dtype, name
    np.testing.assert_array_equal(back["velocity"][:, :2], s.v)
    np.testing.assert_array_equal(back["displacement"][:, :2], s.x - m.x0)
    np.testing.assert_array_equal(back["angular_velocity"][:, 2], s.om)
    np.testing.assert_array_equal(back["damage"], stretched_solver.damage())
    np.testing.assert_array_equal(back["fragment"], stretched_solver.fragments())
    np.testing.assert_array_equal(back["radius"], m.rad)
    assert _no_temporaries(tmp_path)


def test_series_pvd_lists_files_and_times(tmp_path, stretched_solver):
    series = A.AutomataSeries(tmp_path / "out", "automata")
    times = [0.0, 1.25e-7, 2.5000000000000004e-7]
    for t in times:
        series.write(stretched_solver, t)
    listed = A.read_pvd(series.pvd_path)
    assert [t for t, _ in listed] == times  # repr: exact
    assert [p.name for _, p in listed] == [f"automata_{k:05d}.vtu" for k in range(3)]
    for _, p in listed:
        pts, _ = A.read_vtu(p)
        assert pts.shape == (stretched_solver.model.n, 3)
    with pytest.raises(ValueError, match="before the last output"):
        series.write(stretched_solver, 1e-7)


def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    import meshio

    pts = np.random.default_rng(0).random((50, 2))
    good = A.write_vtu(tmp_path / "a.vtu", pts, {"radius": np.ones(50)})
    before = good.read_bytes()

    def broken_write(filename, *args, **kw):
        with open(filename, "wb") as fh:
            fh.write(b"<VTKFile half written")
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(meshio, "write", broken_write)
    with pytest.raises(OSError, match="simulated"):
        A.write_vtu(tmp_path / "a.vtu", pts, {"radius": 2 * np.ones(50)})
    with pytest.raises(OSError, match="simulated"):
        A.write_vtu(tmp_path / "b.vtu", pts, {"radius": np.ones(50)})
    assert good.read_bytes() == before  # the previous complete file is kept
    assert not (tmp_path / "b.vtu").exists()
    assert _no_temporaries(tmp_path)


def test_bad_input_names_the_parameter(tmp_path):
    pts = np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"point_data\['radius'\] must have 4 rows"):
        A.write_vtu(tmp_path / "a.vtu", pts, {"radius": np.ones(3)})
    with pytest.raises(ValueError, match="stem"):
        A.AutomataSeries(tmp_path, "bad name")
    with pytest.raises(ValueError, match="folder"):
        A.write_vtu(tmp_path / "missing" / "a.vtu", pts, {})
