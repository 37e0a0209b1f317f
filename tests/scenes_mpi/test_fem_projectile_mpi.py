"""Mode ``fem`` with a projectile under ``mpiexec -n 2`` (and ``-n 3``): the rigid disc in contact
with the distributed FE boundary gives the serial run (issue #16 item 2).

Each rank takes its owned boundary nodes (a ghost node is another rank's: counted once); the
force on the disc is summed over the ranks by one Allreduce per step, and every rank moves the
same disc. The serial reference runs on rank 0 alone (COMM_SELF). Compared: the disc's velocity
history (loads.csv) and final state, the energy book, and the momentum exchanged (rigid + FE,
while the bottom support has not reacted); equal to round-off of the partitioned sums (the
tolerance 1e-8 of the scale; measured: the disc velocity history within 5e-13 m/s of 40 m/s on
2 and 3 ranks).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import run
from mca_fem.scene import plate_impact

from scene_mpi_helpers import serial_on_root

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD
TOL = 1e-8


def _scene():
    """A 12 x 6.06 mm glass plate held on 'bottom', hit by a 0.75 mm steel disc at 40 m/s (the
    height 14 automaton rows, so that the rigid disc starts clear of the mesh: 0.21 mm above)."""
    H = 14 * math.sqrt(3.0) * 2.5e-4
    return plate_impact(W=0.012, H=H, zone_w=0.006, zone_h=0.003, layer=1e-3,
                        radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=40.0, end_time=9e-6,
                        frames=1, energy_every=5)


def _run(out):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the breakable zone run as elastic (warned)
        return run(_scene(), "fem", out, progress=False)


def _owned_momentum(res) -> np.ndarray:
    """FE momentum (2,) summed over the ranks' owned dofs plus the disc's (collective)."""
    s = res.solver
    comm = s.model.mesh.comm
    nown = s.model.V.dofmap.index_map.size_local
    m = s.mass.reshape(-1, 2)[:nown]
    v = s.state.v.x.array.reshape(-1, 2)[:nown]
    fe = comm.allreduce((m * v).sum(axis=0), op=MPI.SUM)
    return fe + s.contacts[0].momentum()


def test_fem_projectile_distributed_equals_serial(shared_dir, monkeypatch):
    par = _run(shared_dir / "par")
    assert par.status == "completed", par.summary["message"]
    p_par = _owned_momentum(par)
    ser = serial_on_root(lambda: _run(shared_dir / "ser"), monkeypatch)
    if COMM.rank != 0:
        return
    vs, vp = (r.loads["disc_vel_y"] for r in (ser, par))
    assert vs.size == vp.size > 10
    print(f"\n{COMM.size} ranks: disc velocity history differs by {np.abs(vs - vp).max():.3e} "
          f"m/s; residual {par.summary['residual_over_input']:.3e}")
    assert np.abs(vs - vp).max() < TOL * 40.0, np.abs(vs - vp).max()
    assert vs[-1] > -40.0 + 1.0  # the disc was slowed by the plate
    for key in ("residual_velocity",):
        a = np.array(ser.summary["projectiles"]["disc"][key])
        b = np.array(par.summary["projectiles"]["disc"][key])
        assert np.abs(a - b).max() < TOL * 40.0, (a, b)
    ea, eb = ser.summary["energies_J_per_m"], par.summary["energies_J_per_m"]
    for k in ("kinetic", "elastic", "contact", "initial"):
        assert abs(ea[k] - eb[k]) < TOL * ea["initial"], (k, ea[k], eb[k])
    assert abs(par.summary["residual_over_input"]) < 1e-3  # measured -3.3e-4
    p_ser = _owned_momentum(ser)
    assert np.abs(p_par - p_ser).max() < TOL * abs(p_ser[1]), (p_par, p_ser)
