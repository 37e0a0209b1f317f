"""A yielding notched plate on several ranks: the plastic shear strain travels in the halo.

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/mca_mpi``. The total strain measure of the
strain criterion (the default) reads the plastic shear strain ``gpl`` of both sides of a pair; a
cross-rank pair's mirror side lives on the other rank and arrives with the halo (parallel.py,
stage "sides"). Reference: the serial run on every rank; the distributed solver is exact by
construction, so the broken pairs, the positions and the plastic strains must be equal
(np.array_equal).
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))

from mpi_scenes import NOTCH, PLATE_H, PLATE_W, RP, plate_setup  # noqa: E402

from mca_fem.materials import Material  # noqa: E402
from mca_fem.mca import params as P  # noqa: E402
from mca_fem.mca.model import build_model  # noqa: E402
from mca_fem.mca.packing import box, difference, fill_region  # noqa: E402
from mca_fem.mca.parallel import ParallelMCASolver  # noqa: E402
from mca_fem.mca.response import Fracture  # noqa: E402
from mca_fem.mca.solver import MCASolver  # noqa: E402

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def ductile_plate():
    """The notched plate of mpi_scenes with a yielding material (yield strain 2e-4)."""
    notch = box([-1.0, -0.6 * RP], [NOTCH, 0.6 * RP])
    region = difference(box([0, -PLATE_H / 2], [PLATE_W, PLATE_H / 2]), notch)
    pk = fill_region("hex", RP, region, [0, -PLATE_H / 2], [PLATE_W, PLATE_H / 2])
    mat = Material(E=70e9, nu=0.3, rho=2700.0, yield_stress=14e6, hardening=0.7e9,
                   strength=Fracture("strain", eps_crit=2e-3))
    return build_model(pk, mat, c_moment=0.25)


def test_yielding_plate_breaks_as_serial():
    model = ductile_plate()
    ser = MCASolver(model, safety=0.8)
    plate_setup(ser, model, velocity=4.0)
    par = ParallelMCASolver(ductile_plate(), dt=ser.dt)
    plate_setup(par, par.global_model, velocity=4.0)
    for _ in range(20):
        assert ser.step(25) == par.step(25)
    n_broken = int((ser.state.st == P.CONTACT).sum())
    if COMM.rank == 0:
        print(f"yielding plate on {COMM.size} ranks: {n_broken} unlinked sides, max |gpl| "
              f"{np.abs(ser.state.gpl).max():.2e}, max eps_p {ser.state.eps_p.max():.2e}")
    assert n_broken > 0 and ser.state.eps_p.max() > 2e-4, "the plate should yield and break"
    rows = np.repeat(np.arange(ser.model.n), ser.model.capacity)
    k = np.flatnonzero(ser.state.nbr >= 0)
    pairs_s = np.stack([rows[k], ser.state.nbr[k], ser.state.st[k]], axis=1).astype(np.int64)
    pairs_s = pairs_s[np.lexsort((pairs_s[:, 1], pairs_s[:, 0]))]
    assert np.array_equal(pairs_s, par.global_pairs())
    assert np.array_equal(par.gather("x"), ser.state.x)
    assert np.array_equal(par.gather("eps_p"), ser.state.eps_p)
    assert COMM.allreduce(par.asymmetric_switches) == 0
