"""Checkpoint/restart (bit for bit) and field output (VTX, XDMF)."""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, load
from mca_fem.fem.output import FieldWriter, load_checkpoint, save_checkpoint

from fem_helpers import STEEL, hann


def shared_dir(tmp_path) -> Path:
    """rank 0's tmp_path on every rank (checkpoints and outputs are collective)."""
    return Path(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


def _solver(comm=MPI.COMM_WORLD):
    geo = load(meshes.rectangle(1.0, 0.5, 0.05), comm)
    model = ElasticModel.create(geo, STEEL)
    spec = [bcs.Fixed("left"), bcs.Velocity("right", [0.0, 1.0], hann(5e-5)),
            bcs.Absorbing("top"), bcs.Traction("bottom", [0.0, 1e6], hann(1e-4))]
    s = ExplicitSolver(model, spec, rayleigh=(10.0, 1e-9))
    x = model.V.tabulate_dof_coordinates()
    s.set_initial(v0=np.repeat(np.sin(40 * x[:, 0]) * np.cos(17 * x[:, 1]), 2))
    return s


def checkpoint_roundtrip(tmp_path) -> None:
    """Run 2N steps straight vs N steps, checkpoint, a fresh solver restored, N steps:
    u, v, a and the energy accounts are identical bit for bit (same ranks)."""
    path = shared_dir(tmp_path) / "ckpt"
    ref = _solver()
    ref.run(200)
    first = _solver()
    first.run(100)
    save_checkpoint(first, path)
    second = _solver()
    load_checkpoint(second, path)
    second.run(100)
    for name in ("u", "v", "a"):
        a = getattr(ref.state, name).x.array
        b = getattr(second.state, name).x.array
        assert np.array_equal(a, b), name
    assert ref.energies == second.energies and ref.state.t == second.state.t


def test_checkpoint_restart_bit_for_bit(tmp_path):
    """See :func:`checkpoint_roundtrip` (reference: the uninterrupted run, tolerance 0)."""
    checkpoint_roundtrip(tmp_path)


def test_checkpoint_mismatch_is_refused(tmp_path):
    """A checkpoint loaded into a different mesh: ValueError naming the file."""
    path = shared_dir(tmp_path) / "ckpt"
    s = _solver()
    save_checkpoint(s, path)
    other = ExplicitSolver(ElasticModel.create(load(meshes.rectangle(1.0, 0.5, 0.1)), STEEL),
                           [bcs.Fixed("left")], dt=s.dt)
    import pytest

    with pytest.raises(ValueError, match="different mesh"):
        load_checkpoint(other, path)


def test_field_output_series(tmp_path):
    """VTX and XDMF time series: 3 writes give 3 time steps (XDMF grid count) and the ADIOS2
    folders exist (ParaView reads both formats)."""
    out = shared_dir(tmp_path)
    s = _solver()
    with FieldWriter(s, out / "vtx" / "fields", kind="vtx") as w:
        for _ in range(3):
            s.run(5)
            w.write()
    assert (out / "vtx" / "fields.bp").is_dir() and (out / "vtx" / "fields_stress.bp").is_dir()
    with FieldWriter(s, out / "xdmf" / "fields", kind="xdmf") as w:
        for _ in range(3):
            s.run(5)
            w.write()
    MPI.COMM_WORLD.barrier()
    root = ET.parse(out / "xdmf" / "fields.xdmf").getroot()
    series = [g for g in root.iter("Grid") if g.get("GridType") == "Collection"]
    names = {g.get("Name"): len(list(g.iter("Time"))) for g in series}
    assert names.get("u") == 3 and names.get("v") == 3 and names.get("von_mises") == 3, names
