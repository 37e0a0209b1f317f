"""energy.csv: the logged energy book reads back to full float64 precision; atomic rewrites."""

from __future__ import annotations

import os

import numpy as np
import pytest

from mca_fem.io.atomic import TMP_MARK
from mca_fem.io.energy import EnergyLog, read_energy_csv
from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver


def test_csv_round_trip_is_exact(tmp_path):
    solver = MCASolver(block("hex", (8, 8), 0.5e-3, Material(E=1e9, nu=0.3, rho=1000.0)))
    rng = np.random.default_rng(3)
    solver.state.v[:] = 0.1 * rng.standard_normal(solver.state.v.shape)
    log = EnergyLog(tmp_path / "energy.csv")
    logged = []
    for _ in range(5):
        solver.step(7)
        logged.append(log.record(solver))
    path = log.write()
    back = read_energy_csv(path)
    assert list(back) == ["step", "time", *solver.energies()]
    assert back["step"].dtype == np.int64
    np.testing.assert_array_equal(back["step"], [7, 14, 21, 28, 35])
    for name in back:
        np.testing.assert_array_equal(back[name], [row[name] for row in logged], err_msg=name)
    # awkward floats survive too (repr is the shortest exact form)
    log.append(36, 0.1 + 0.2, {k: v * (1 + 2**-52) + 1e-300 for k, v in logged[-1].items()
                               if k not in ("step", "time")})
    back = read_energy_csv(log.write())
    np.testing.assert_array_equal(back["time"][-1], 0.1 + 0.2)
    np.testing.assert_array_equal(back["kinetic"][-1], log.column("kinetic")[-1])


def test_rows_must_match_the_columns():
    log = EnergyLog()
    log.append(0, 0.0, {"kinetic": 1.0, "elastic": 2.0})
    with pytest.raises(ValueError, match="differ from the log's columns"):
        log.append(1, 1.0, {"kinetic": 1.0})
    with pytest.raises(ValueError, match="step must be an integer"):
        log.append(-1, 1.0, {"kinetic": 1.0, "elastic": 2.0})
    with pytest.raises(ValueError, match="non-finite"):
        log.append(2, 1.0, {"kinetic": float("nan"), "elastic": 2.0})
    with pytest.raises(ValueError, match="path must be given"):
        log.write()
    with pytest.raises(ValueError, match="empty"):
        EnergyLog("x.csv").write()


def test_failed_rewrite_keeps_the_previous_file(tmp_path, monkeypatch):
    log = EnergyLog(tmp_path / "energy.csv")
    log.append(0, 0.0, {"kinetic": 1.0})
    before = log.write().read_bytes()
    log.append(1, 1e-9, {"kinetic": 2.0})

    def failing_fsync(fd):
        raise OSError("I/O error (simulated)")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="simulated"):
        log.write()
    assert (tmp_path / "energy.csv").read_bytes() == before
    assert not any(TMP_MARK in p.name for p in tmp_path.iterdir())
