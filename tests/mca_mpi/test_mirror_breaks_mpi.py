"""A pair with one breakable side across a rank boundary breaks on both sides, as serially.

Run with ``mpiexec -n 2`` (or ``-n 3``) ``python -m pytest -m mpi tests/mca_mpi``. Each side of a
pair decides its break from its own row and material, so a breakable automaton bonded to an
unbreakable one marks only its own side; the serial solver then marks the mirror side too
(:func:`mca_fem.mca.topology.mirror_breaks`). Here the breakable band ends exactly at a rank
boundary, so every such pair is a cross-rank pair and the mirror mark must come through the
"marks" exchange (:meth:`mca_fem.mca.parallel.ParallelMCASolver._mirror_marks`). Reference: the
serial run on every rank; the distributed solver is exact by construction, so the pairs and the
positions must be equal (np.array_equal). Before the exchange applied the mirror's mark, the
unbreakable sides stayed linked (issue #15: on 3 ranks mode mca's disc impact parted from
serial by 7e-2 of the displacement).
"""

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.parallel import ParallelMCASolver
from mca_fem.mca.response import Fracture
from mca_fem.mca.solver import MCASolver

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD
R = 0.25e-3
L, H = 6e-3, 3e-3
XC = 0.5 * L  # the breakable band [XC - R, XC + R); the ranks part at XC + R


def _bar():
    """A 6 x 3 mm hex bar (r = 0.25 mm): elastic glass, a band one automaton wide across it
    brittle (critical strain 4e-4)."""
    pk = fill_region("hex", R, box([0.0, 0.0], [L, H]), [0.0, 0.0], [L, H])
    elastic = Material(E=70e9, nu=0.22, rho=2500.0)
    brittle = elastic.with_(strength=Fracture("strain", eps_crit=4e-4))
    x = pk.points[:, 0]
    mid = ((x >= XC - R) & (x < XC + R)).astype(np.int32)
    return build_model(pk, [elastic, brittle], mid=mid, c_moment=0.25)


def _owner(model) -> np.ndarray:
    """Rank 0 left of XC + R (the band included); the rest split by height over ranks 1.."""
    x, y = model.x0[:, 0], model.x0[:, 1]
    if COMM.size == 1:
        return np.zeros(model.n, np.int32)
    right = 1 + np.minimum((y / H * (COMM.size - 1)).astype(np.int32), COMM.size - 2)
    return np.where(x < XC + R, 0, right).astype(np.int32)


def _pull(solver, model):
    x = model.x0[:, 0]
    ramp = lambda t: min(t / 2e-6, 1.0)  # noqa: E731
    solver.add_bc(x < 1.5 * R, "velocity", [-2.0, 0.0], ramp, name="left")
    solver.add_bc(x > L - 1.5 * R, "velocity", [2.0, 0.0], ramp, name="right")


def _pairs(ser) -> np.ndarray:
    rows = np.repeat(np.arange(ser.model.n), ser.model.capacity)
    k = np.flatnonzero(ser.state.nbr >= 0)
    out = np.stack([rows[k], ser.state.nbr[k], ser.state.st[k]], axis=1).astype(np.int64)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def test_one_sided_breaks_across_ranks_as_serial():
    """The band breaks off (both sides of every broken pair unlinked, as serially), the pairs
    and positions equal the serial run bit for bit, and on several ranks some of those
    breaks were decided by one side only on another rank (asymmetric switches > 0: the case
    is exercised)."""
    model = _bar()
    ser = MCASolver(model, safety=0.8)
    _pull(ser, model)
    par = ParallelMCASolver(_bar(), dt=ser.dt, owner=_owner(model))
    _pull(par, par.global_model)
    for _ in range(12):
        assert ser.step(25) == par.step(25)
    pairs_s, pairs_p = _pairs(ser), par.global_pairs()
    x_par = par.gather("x")
    unlinked = pairs_s[pairs_s[:, 2] == P.CONTACT]
    one_sided = COMM.allreduce(par.asymmetric_switches)
    if COMM.rank == 0:
        print(f"\nbar on {COMM.size} ranks: {unlinked.shape[0]} unlinked sides, "
              f"{one_sided} one-sided decisions across ranks, "
              f"max position difference {np.abs(x_par - ser.state.x).max():.1e} m")
    # serially every unlinked side has an unlinked mirror (the pair broke on both sides)
    sides = {(int(i), int(j)) for i, j, _ in unlinked}
    assert unlinked.shape[0] >= 10 and all((j, i) in sides for i, j in sides)
    assert np.array_equal(pairs_s, pairs_p)
    assert np.array_equal(x_par, ser.state.x)
    if COMM.size > 1:
        assert one_sided > 0
