"""Automata as a point-cloud time series that ParaView opens: one VTU per output, one PVD.

Each output time is an unstructured grid of ``VTK_VERTEX`` cells (one per automaton), its
arrays raw binary (:func:`write_vtu`); ``<stem>.pvd`` lists the files with their times (open
the ``.pvd`` in ParaView, then e.g. the *Point Gaussian* representation with ``radius`` as the
scale array). 2D points get z = 0 and 2D vectors a zero z-component, so every vector field is
(N, 3).

Point data (N rows, SI units):

============================  =========  ======================================================
name                          shape      meaning
============================  =========  ======================================================
``velocity``                  (N, 3)     v [m/s]
``displacement``              (N, 3)     x - x0 [m]
``angular_velocity``          (N, 3)     omega [rad/s] (2D: z-component only)
``sigma_m``                   (N,)       mean stress [Pa]
``sigma_eq``                  (N,)       von Mises equivalent stress [Pa]
``stress``                    (N, 6)     stress tensor [Pa], ParaView's symmetric-tensor order
                                         xx, yy, zz, xy, yz, xz (2D plane strain: zz the
                                         out-of-plane stress, yz = xz = 0)

The stress of an automaton with missing neighbours is the tensor fitted to the tractions of the
sides it has (docs/theory-mca.md, "Surface automata"): in 2D the kernels' own stress; in 3D the
kernels keep the plain sum over the cell volume, and ``stress``, ``sigma_m`` and ``sigma_eq`` are
the fit of :func:`mca_fem.mca.surface3d.surface_stress_3d` evaluated here (complete stars: the
kernels' stress bit for bit).
``damage``                    (N,)       fraction of the initial bonds no longer linked [-]
``fragment``                  (N,) int   fragment id, 0 = the largest (linked components)
``radius``                    (N,)       automaton radius [m]
``material``                  (N,) int   material id
============================  =========  ======================================================

Every file is written atomically (:mod:`mca_fem.io.atomic`): a reader never sees half a file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mca_fem.io.atomic import atomic_path, atomic_write_text

__all__ = ["pad3", "stress_tensor6", "automata_fields", "write_vtu", "read_vtu", "AutomataSeries",
           "read_pvd"]


def pad3(a: np.ndarray) -> np.ndarray:
    """(N,), (N, 1), (N, 2) or (N, 3) -> (N, 3) float64; a scalar per row is the z-component
    (2D rotation rates), two components get z = 0."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] not in (1, 2, 3):
        raise ValueError(f"array must have shape (N,), (N, 1), (N, 2) or (N, 3), got {a.shape}")
    out = np.zeros((a.shape[0], 3))
    if a.shape[1] == 1:
        out[:, 2] = a[:, 0]
    else:
        out[:, : a.shape[1]] = a
    return out


def stress_tensor6(sig: np.ndarray) -> np.ndarray:
    """The kernels' stress (N, 4) (2D: xx, yy, xy, zz) or (N, 6) (3D: xx, yy, zz, yz, xz, xy)
    [Pa] as (N, 6) float64 in ParaView's symmetric-tensor order xx, yy, zz, xy, yz, xz."""
    sig = np.asarray(sig, dtype=np.float64)
    if sig.ndim != 2 or sig.shape[1] not in (4, 6):
        raise ValueError(f"sig must have shape (N, 4) (2D) or (N, 6) (3D), got {sig.shape}")
    out = np.zeros((sig.shape[0], 6))
    if sig.shape[1] == 4:
        out[:, [0, 1, 2, 3]] = sig[:, [0, 1, 3, 2]]
    else:
        out[:] = sig[:, [0, 1, 2, 5, 3, 4]]
    return out


def automata_fields(solver) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Current points (N, 3) [m] and the point data of an :class:`MCASolver` (table above)."""
    s, m = solver.state, solver.model
    if m.dim == 3:  # the surface fit (module docstring); the kernels' stress for full stars
        from mca_fem.mca.surface3d import invariants, surface_stress_3d

        sig = surface_stress_3d(solver)
        sig_m, sig_eq = invariants(sig)
    else:
        sig, sig_m, sig_eq = s.sig, s.sig_m, s.sig_eq
    data = {
        "velocity": pad3(s.v),
        "displacement": pad3(s.x - m.x0),
        "angular_velocity": pad3(s.om),
        "sigma_m": np.array(sig_m, dtype=np.float64),
        "sigma_eq": np.array(sig_eq, dtype=np.float64),
        "stress": stress_tensor6(sig),
        "damage": np.asarray(solver.damage(), dtype=np.float64),
        "fragment": np.asarray(solver.fragments(), dtype=np.int32),
        "radius": np.array(m.rad, dtype=np.float64),
        "material": np.asarray(m.mid, dtype=np.int32),
    }
    return pad3(s.x), data


#: VTK XML type names of the array dtypes :func:`write_vtu` writes
_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
              np.dtype(np.uint8): "UInt8", np.dtype(np.int8): "Int8"}


def _little(name: str, arr) -> np.ndarray:
    """``arr`` as a C-contiguous little-endian array of a type :data:`_VTK_TYPES` names
    (booleans as UInt8); a clear error for any other type."""
    a = np.asarray(arr)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    if a.dtype.newbyteorder("=") not in _VTK_TYPES:
        raise ValueError(f"point_data[{name!r}] must be float32/64, int8/32/64, uint8 or bool, "
                         f"got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))


def write_vtu(path: str | Path, points: np.ndarray, point_data: dict[str, np.ndarray]) -> Path:
    """Write a point cloud (one VTK_VERTEX per point) to ``path`` (.vtu), atomically.

    VTK XML ``UnstructuredGrid`` (version 1.0, UInt64 headers) with every array in one
    ``AppendedData`` section of raw little-endian bytes, uncompressed: no base64 and no zlib
    (meshio's zlib took 1.4 s of the main job's 27 frames; the files are 1.6-1.8 x the size;
    meshio without compression writes base64, 6 x slower than this and 1.4 x larger).
    ParaView / VTK and meshio read it (tests/io/test_io_automata.py reads it back bit for bit).

    Args:
        path: target file; its folder must exist.
        points: (N, 2) or (N, 3) [m]; 2D gets z = 0.
        point_data: name -> array with N rows ((N,) or (N, k)).
    """
    pts = _little("points", pad3(points))
    n = pts.shape[0]
    arrays = [("Points", pts)]
    for name, arr in point_data.items():
        if np.shape(arr)[:1] != (n,):
            raise ValueError(f"point_data[{name!r}] must have {n} rows (one per point), "
                             f"got shape {np.shape(arr)}")
        if not name or any(c in name for c in '<>&"'):
            raise ValueError(f"point_data names must be non-empty, without <>&\" (XML), "
                             f"got {name!r}")
        arrays.append((name, _little(name, arr)))
    cells = [("connectivity", np.arange(n, dtype="<i8")),
             ("offsets", np.arange(1, n + 1, dtype="<i8")),
             ("types", np.ones(n, dtype=np.uint8))]  # VTK_VERTEX = 1
    offset = 0

    def tag(name: str, a: np.ndarray, named: bool = True) -> str:
        nonlocal offset
        comps = "" if a.ndim == 1 else f' NumberOfComponents="{int(np.prod(a.shape[1:]))}"'
        text = (f'<DataArray type="{_VTK_TYPES[a.dtype.newbyteorder("=")]}"'
                + (f' Name="{name}"' if named else "")
                + f'{comps} format="appended" offset="{offset}"/>')
        offset += 8 + a.nbytes
        return text

    head = ['<?xml version="1.0"?>',
            '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
            'header_type="UInt64">', "<UnstructuredGrid>",
            f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">',
            "<Points>", tag("Points", pts, named=False), "</Points>", "<Cells>",
            *(tag(k, a) for k, a in cells), "</Cells>", "<PointData>",
            *(tag(k, a) for k, a in arrays[1:]), "</PointData>", "</Piece>",
            "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"]
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write("\n".join(head).encode("ascii"))
        for _, a in [arrays[0], *cells, *arrays[1:]]:  # in the order of their offsets
            fh.write(np.array(a.nbytes, dtype="<u8").tobytes())  # the header: UInt64, little-endian
            fh.write(memoryview(a).cast("B"))
        fh.write(b"\n</AppendedData>\n</VTKFile>\n")
    return Path(path)


def read_vtu(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points (N, 3) and point data of a VTU written by :func:`write_vtu` (via meshio)."""
    import meshio

    mesh = meshio.read(path)
    return mesh.points, dict(mesh.point_data)


class AutomataSeries:
    """A time series ``<stem>_00000.vtu, <stem>_00001.vtu, ...`` plus ``<stem>.pvd``.

    Args:
        folder: output folder (created if missing).
        stem: file-name stem (letters, digits, ``_-``).
        root: whether it writes files (False on the MPI ranks that do not write).

    A new series starts empty: the PVD is rewritten (atomically) after every
    :meth:`write`, listing the files written so far by this object.
    """

    def __init__(self, folder: str | Path, stem: str = "automata", root: bool = True):
        if not stem or not all(c.isalnum() or c in "_-" for c in stem):
            raise ValueError(f"stem must be a non-empty name of letters, digits, '_' or '-', "
                             f"got {stem!r}")
        self.folder = Path(folder)
        self.root = root  # False: count the outputs, write nothing (another MPI rank writes)
        if root:
            self.folder.mkdir(parents=True, exist_ok=True)
        self.stem = stem
        self.entries: list[tuple[float, str]] = []

    @property
    def pvd_path(self) -> Path:
        """The collection file ``<folder>/<stem>.pvd``."""
        return self.folder / f"{self.stem}.pvd"

    def write(self, solver, t: float | None = None) -> Path:
        """Write the solver's automata at time ``t`` [s] (default: the state's time)."""
        t = float(solver.state.t if t is None else t)
        points, data = automata_fields(solver)
        return self.write_arrays(points, data, t)

    def write_arrays(self, points: np.ndarray, data: dict[str, np.ndarray], t: float) -> Path:
        """Write one output of given arrays (see :func:`write_vtu`) at time ``t`` [s]."""
        if not np.isfinite(t):
            raise ValueError(f"t must be a finite time [s], got {t!r}")
        if self.entries and t < self.entries[-1][0]:
            raise ValueError(f"t = {t!r} s is before the last output time {self.entries[-1][0]!r}")
        name = f"{self.stem}_{len(self.entries):05d}.vtu"
        path = self.folder / name
        if self.root:
            write_vtu(path, points, data)
        self.entries.append((t, name))
        if self.root:
            self._write_pvd()
        return path

    def _write_pvd(self) -> None:
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.entries:
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="0", file=name)
        ET.indent(root)
        atomic_write_text(self.pvd_path, '<?xml version="1.0"?>\n'
                          + ET.tostring(root, encoding="unicode") + "\n")


def read_pvd(path: str | Path) -> list[tuple[float, Path]]:
    """(time [s], file path) of every data set listed in a ``.pvd`` collection."""
    path = Path(path)
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), path.parent / d.get("file"))
            for d in root.iter("DataSet")]
