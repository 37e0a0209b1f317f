"""A distributed MCA region gives the serial answer.

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/mca_mpi`` (``-n 3`` on a 2-core machine is
oversubscribed: correctness only). Every rank also runs the serial :class:`MCASolver` on the same
model (COMM_SELF, no communication) as the reference; run serially, the tests check that the
one-rank distributed solver reproduces it. The distributed solver is exact by construction (each
automaton sums over its own slots in the serial slot order with the same inputs), so the measured
differences are 0, and positions and velocities are checked for exact equality
(np.array_equal). Only the energy sums, reduced over the ranks in another order than the serial
sum, are compared to 1e-12 relative (round-off of the reduction).
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))

from mpi_scenes import (  # noqa: E402
    elastic_block, elastic_setup, notched_plate_model, plate_setup, projectile_velocity,
    set_velocity, two_blocks_model,
)

from mca_fem.mca import params as P  # noqa: E402
from mca_fem.mca.parallel import ParallelMCASolver, threads_per_rank  # noqa: E402
from mca_fem.mca.partition import rcb  # noqa: E402
from mca_fem.mca.solver import MCASolver  # noqa: E402

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def _rel(x_par, ser, x0):
    return float(np.abs(x_par - ser.state.x).max() / np.abs(ser.state.x - x0).max())


def _serial_pairs(ser):
    """(Q, 3) rows (i, j, state) of the occupied slots of a serial run, sorted."""
    rows = np.repeat(np.arange(ser.model.n), ser.model.capacity)
    k = np.flatnonzero(ser.state.nbr >= 0)
    out = np.stack([rows[k], ser.state.nbr[k], ser.state.st[k]], axis=1).astype(np.int64)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


@pytest.mark.parametrize("dim", [2, 3])
def test_elastic_dynamic_run_same_as_serial(dim):
    """Fixed face, oscillating end force, smooth initial velocity; 200 steps. Positions and
    velocities equal the serial ones bit for bit (measured 0.0 on 1, 2 and 3 ranks); the
    partition is balanced to <= 10 %."""
    model = elastic_block(dim)
    ser = MCASolver(model, safety=0.8)
    set_velocity(ser, elastic_setup(ser, model))
    ser.step(200)
    par = ParallelMCASolver(elastic_block(dim), dt=ser.dt)
    set_velocity(par, elastic_setup(par, par.global_model), par.gid, par.n_own)
    counts = par.counts()
    par.step(200)
    err = _rel(par.gather("x"), ser, model.x0)
    imbalance = counts.max() / counts.mean() - 1.0
    if COMM.rank == 0:
        print(f"{dim}D N={model.n} on {COMM.size} ranks: automata per rank {counts.tolist()}, "
              f"imbalance {imbalance:.1%}, displacement error {err:.2e}")
    assert counts.sum() == model.n and imbalance <= 0.10
    assert np.array_equal(par.gather("x"), ser.state.x)
    assert np.array_equal(par.gather("v"), ser.state.v)
    book_s, book_p = ser.energies(), par.energies()
    if COMM.rank == 0:
        print("energy sums, parallel - serial: " + ", ".join(
            f"{k} {(book_p[k] - book_s[k]) / abs(book_s[k]):.1e}" for k in ("kinetic", "elastic")))
    assert abs(book_p["kinetic"] - book_s["kinetic"]) <= 1e-12 * abs(book_s["kinetic"])
    assert abs(book_p["elastic"] - book_s["elastic"]) <= 1e-12 * abs(book_s["elastic"])


def test_fracture_run_same_broken_pairs_and_fragments():
    """Notched brittle plate pulled apart, 400 steps (first break at step ~80, ~100 pairs broken,
    several fragments): the same broken pairs (both sides) and fragment sizes, the same
    positions bit for bit before the first break and after it (measured 0.0), both sides of
    every cross-rank pair switch in the same step."""
    model = notched_plate_model()
    ser = MCASolver(model, safety=0.8)
    plate_setup(ser, model)
    par = ParallelMCASolver(notched_plate_model(), dt=ser.dt)
    plate_setup(par, par.global_model)
    err_before, broke, same_before = 0.0, False, True
    for _ in range(20):
        nb_s, nb_p = ser.step(20), par.step(20)
        assert nb_s == nb_p
        if not broke and nb_s == 0:
            err_before = max(err_before, _rel(par.gather("x"), ser, model.x0))
            same_before = same_before and np.array_equal(par.gather("x"), ser.state.x)
        broke = broke or nb_s > 0
    assert broke, "the plate should break"
    err_after = _rel(par.gather("x"), ser, model.x0)
    frag_s, frag_p = np.bincount(ser.fragments()), np.bincount(par.fragments())
    pairs_s, pairs_p = _serial_pairs(ser), par.global_pairs()
    if COMM.rank == 0:
        print(f"fracture on {COMM.size} ranks: {int((pairs_s[:, 2] == P.CONTACT).sum())} unlinked "
              f"sides, fragments {frag_s[:4].tolist()}, error before {err_before:.1e}, after "
              f"{err_after:.1e}, asymmetric switches {par.asymmetric_switches}")
    assert np.array_equal(pairs_s, pairs_p)
    assert np.array_equal(frag_s, frag_p) and frag_s.size >= 2
    assert same_before and np.array_equal(par.gather("x"), ser.state.x)
    assert COMM.allreduce(par.asymmetric_switches) == 0


def test_fragments_crossing_ranks_conserve_automata_mass_and_pairs():
    """A block flies through the rank boundary into another block (contacts, friction; 600
    steps): automata and mass are conserved exactly, every pair is held by both sides with one
    state (none lost or duplicated), the pair set and positions equal the serial run, and on
    several ranks automata did migrate."""
    model = two_blocks_model()
    ser = MCASolver(model, safety=0.8, contacts=True)
    ser.state.v[:] = projectile_velocity(model)
    par = ParallelMCASolver(two_blocks_model(), dt=ser.dt, contacts=True)
    par.state.v[: par.n_own] = projectile_velocity(model)[par.gid[: par.n_own]]
    start = par.counts().copy()
    for _ in range(6):
        ser.step(100)
        par.step(100)
        counts = par.counts()
        assert counts.sum() == model.n
        gids = COMM.allgather(par.gid[: par.n_own].tolist())
        assert sorted(sum(gids, [])) == list(range(model.n))
        mass = par.gather(par.model.mass).sum()
        assert mass == model.mass.sum()
        pairs = par.global_pairs()
        key = {(int(i), int(j)): int(s) for i, j, s in pairs}
        assert len(key) == pairs.shape[0], "a pair side is duplicated"
        assert all(key.get((j, i)) == s for (i, j), s in key.items()), "a pair lost a side"
    err = _rel(par.gather("x"), ser, model.x0)
    contacts = int((ser.state.st == P.CONTACT).sum())
    if COMM.rank == 0:
        print(f"crossing on {COMM.size} ranks: automata per rank {start.tolist()} -> "
              f"{counts.tolist()}, contact sides {contacts}, error {err:.1e}")
    assert contacts > 0
    assert np.array_equal(_serial_pairs(ser), par.global_pairs())
    assert np.array_equal(par.gather("x"), ser.state.x)
    if COMM.size > 1:
        assert not np.array_equal(start, counts), "the projectile should change owners"


def test_checkpoint_restarts_identically():
    """Save after 150 steps of the fracture run, continue 150; a new solver restored from the
    files makes the same 150 steps bit for bit (same rank count)."""
    import shutil
    import tempfile
    folder = Path(COMM.bcast(tempfile.mkdtemp(prefix="mca-mpi-") if COMM.rank == 0 else None))
    model = notched_plate_model()
    a = ParallelMCASolver(model, dt=3.5e-8)
    plate_setup(a, model)
    a.step(150)
    a.save(folder / "plate")
    a.step(150)
    b = ParallelMCASolver(notched_plate_model(), dt=3.5e-8)
    plate_setup(b, b.global_model)
    b.restore(folder / "plate")
    b.step(150)
    assert np.array_equal(a.gather("x"), b.gather("x"))
    assert np.array_equal(a.global_pairs(), b.global_pairs())
    assert a.energies() == b.energies()
    COMM.Barrier()
    if COMM.rank == 0:
        shutil.rmtree(folder)


def test_bad_input_clear_messages():
    """More ranks than automata, an empty partition, and a wrong rank count at restart: a
    ValueError on every rank, no hang."""
    with pytest.raises(ValueError, match="at least one automaton"):
        rcb(np.zeros((1, 2)), 2)
    model = elastic_block(2)
    with pytest.raises(ValueError, match="without automata|rank in"):
        ParallelMCASolver(model, dt=1e-8, owner=np.full(model.n, COMM.size))
    if COMM.size > 1:
        from mca_fem.mca.packing import fill_region, box
        from mca_fem.mca.model import build_model
        from mpi_scenes import STEEL
        pk = fill_region("hex", 1e-3, box([-0.1e-3, -0.1e-3], [0.1e-3, 0.1e-3]),
                         [-0.1e-3, -0.1e-3], [0.1e-3, 0.1e-3])
        tiny = build_model(pk, STEEL)
        assert tiny.n < COMM.size
        with pytest.raises(ValueError, match="at least one automaton"):
            ParallelMCASolver(tiny, dt=1e-9)


def test_threads_per_rank_fit_the_cores():
    """ranks x threads <= cores (one thread per rank when oversubscribed)."""
    import os
    import numba
    t = threads_per_rank(COMM)
    node = COMM.Split_type(MPI.COMM_TYPE_SHARED)
    cores = len(os.sched_getaffinity(0))
    assert t >= 1 and (t * node.Get_size() <= cores or t == 1)
    node.Free()
    ParallelMCASolver(elastic_block(2), dt=1e-8)
    assert numba.get_num_threads() <= t
