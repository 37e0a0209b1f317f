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
    import builtins

    pts = np.random.default_rng(0).random((50, 2))
    good = A.write_vtu(tmp_path / "a.vtu", pts, {"radius": np.ones(50)})
    before = good.read_bytes()

    class HalfFile:  # the header and the first array written, then the disk is full
        def __init__(self, *args, **kw):
            self.fh, self.writes = builtins.open(*args, **kw), 0

        def write(self, data):
            self.writes += 1
            if self.writes > 3:
                raise OSError("disk full (simulated)")
            return self.fh.write(data)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    monkeypatch.setattr(A, "open", HalfFile, raising=False)
    with pytest.raises(OSError, match="simulated"):
        A.write_vtu(tmp_path / "a.vtu", pts, {"radius": 2 * np.ones(50)})
    with pytest.raises(OSError, match="simulated"):
        A.write_vtu(tmp_path / "b.vtu", pts, {"radius": np.ones(50)})
    assert good.read_bytes() == before  # the previous complete file is kept
    assert not (tmp_path / "b.vtu").exists()
    assert _no_temporaries(tmp_path)


def test_vtu_is_vtk_xml_with_raw_appended_data(tmp_path):
    """The file is VTK XML (version 1.0, UInt64 headers): its text before and after the raw
    block parses as XML, every DataArray's offset is the running sum of the blocks (an 8-byte
    size, then the bytes), the sizes recorded are N x components x item size, and meshio reads
    a 3D cloud with int32 / uint8 / bool arrays back bit for bit."""
    import xml.etree.ElementTree as ET

    rng = np.random.default_rng(1)
    n = 37
    pts = rng.random((n, 3))
    data = {"v": rng.random((n, 3)), "id": np.arange(n, dtype=np.int32),
            "flag": rng.random(n) > 0.5, "t6": rng.random((n, 6)), "k": np.ones(n, np.uint8)}
    path = A.write_vtu(tmp_path / "c.vtu", pts, data)
    raw = path.read_bytes()
    start = raw.index(b'<AppendedData encoding="raw">') + len(b'<AppendedData encoding="raw">')
    stop = raw.rindex(b"</AppendedData>")
    root = ET.fromstring(raw[:start] + raw[stop:])
    assert root.get("type") == "UnstructuredGrid" and root.get("header_type") == "UInt64"
    piece = root.find("UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == str(n) and piece.get("NumberOfCells") == str(n)
    block = raw[start:stop]
    assert block[:2] == b"\n_" and block[-1:] == b"\n"
    block = block[2:-1]
    size = {"Float64": 8, "Int64": 8, "Int32": 4, "UInt8": 1}
    arrays = root.findall(".//DataArray")
    assert len(arrays) == 1 + 3 + len(data)  # points, the three cell arrays, the point data
    at = 0
    for da in sorted(arrays, key=lambda e: int(e.get("offset"))):
        assert int(da.get("offset")) == at
        nbytes = int(np.frombuffer(block[at:at + 8], "<u8")[0])
        assert nbytes == n * int(da.get("NumberOfComponents", "1")) * size[da.get("type")]
        at += 8 + nbytes
    assert at == len(block)
    back_pts, back = A.read_vtu(path)
    np.testing.assert_array_equal(back_pts, pts)
    for name, arr in data.items():
        want = arr.astype(np.uint8) if arr.dtype == bool else arr
        np.testing.assert_array_equal(back[name], want, err_msg=name)
        assert back[name].dtype == want.dtype, name
    with pytest.raises(ValueError, match=r"point_data\['c'\] must be float32/64"):
        A.write_vtu(tmp_path / "d.vtu", pts, {"c": np.ones(n, np.complex128)})


def test_bad_input_names_the_parameter(tmp_path):
    pts = np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"point_data\['radius'\] must have 4 rows"):
        A.write_vtu(tmp_path / "a.vtu", pts, {"radius": np.ones(3)})
    with pytest.raises(ValueError, match="stem"):
        A.AutomataSeries(tmp_path, "bad name")
    with pytest.raises(ValueError, match="folder"):
        A.write_vtu(tmp_path / "missing" / "a.vtu", pts, {})
