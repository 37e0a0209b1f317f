"""A zone that grows during a coupled run under ``mpiexec -n 2`` and ``-n 3`` (issue 14): the
same run as serially.

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/scenes_mpi`` (and ``-n 3``); the serial
reference runs on rank 0 alone (the scene machinery on COMM_SELF) into its own folder.
References: the serial run of the same scene (every growth decision, every broken pair, the
positions and the FE field), and the uninterrupted run on the same ranks for a restart.

* a glass plate breakable everywhere, hit by a steel disc at 30 m/s: the cone crack grows the
  zone three times (two of them refine the mesh first): the same events (the same cells at the
  same FE step), the same broken pairs, positions within 1e-8 of the largest displacement
  (measured 0.0 on 2 and 3 ranks with the zone filled again at each event; 2.4e-13 on 2 ranks,
  velocities 1.4e-10 m/s, since an event extends the automata model (the old automata in
  their order, the new sites behind them): the carried state is the serial one bit for bit,
  the ranks' pair sums run in another order);
* the same plate elastic, the disc aimed outside the first zone: the zone grows towards it
  before contact; positions within 1e-8 of the displacement (measured 0.0), FE displacement
  within 1e-8 of its largest value, the energy book's conversion line within 1e-10 of the
  input;
* that elastic run cut after its growth and restarted: bit for bit the uninterrupted run on
  the same ranks.

* a growth that must fail (the zone would take the whole body) stops the run on every rank
  with the serial run's message and a checkpoint (``test_growth_fail_launch.py`` launches the
  same under mpiexec with a timeout, from the serial suite: no rank hangs).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import run
from mca_fem.restart import restart
from mca_fem.scene import glass, plate_impact

from scene_mpi_helpers import serial_on_root

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD
TOL = 1e-8


def growth_scene(eps_crit: float | None, end_time: float, dx: float = 0.0, margin: float = 2.0):
    """A 36 x 15 mm glass plate (one material everywhere, ``eps_crit`` None: elastic), first
    zone 6 x 3 mm under the impact point, r = 0.25 mm, a steel disc (R = 0.75 mm) at 30 m/s
    moved by ``dx`` [m] along x and 70 um down (it touches at about 0.3 us instead of 3 us);
    the zone grows (``mca.grow_margin`` = ``margin`` diameters), checked every 8 automaton
    steps."""
    sc = plate_impact(W=0.036, H=0.015, zone_w=0.006, zone_h=0.003, layer=1e-3,
                      radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=30.0, frames=1,
                      end_time=end_time, energy_every=8)
    mat = glass(eps_crit)
    p = sc.projectiles[0]
    sc = replace(sc, materials={n: mat for n in sc.materials},
                 projectiles=(replace(p, center=(p.center[0] + dx, p.center[1] - 7e-5)),))
    return replace(sc, mca=replace(sc.mca, grow=True, grow_margin=margin))


def _fe_field(cs) -> tuple[np.ndarray, np.ndarray]:
    """(node coordinates, displacement) of the FE region sorted by coordinates, whole on every
    rank (collective)."""
    V, dim = cs.fe.model.V, cs.fe.model.dim
    n_own = V.dofmap.index_map.size_local
    xy = V.tabulate_dof_coordinates()[:n_own, :dim]
    u = cs.fe.state.u.x.array.reshape(-1, dim)[:n_own]
    parts = cs.fe.model.mesh.comm.allgather((xy, u))
    xy = np.concatenate([p[0] for p in parts])
    u = np.concatenate([p[1] for p in parts])
    order = np.lexsort(np.round(xy / np.abs(xy).max(), 9).T[::-1])
    return xy[order], u[order]


def _broken(view) -> np.ndarray:
    """The pairs (i < j, global ids) of the initial bonds no longer linked, sorted (K, 2)."""
    from mca_fem.mca import params as P

    s, model = view.state, view.model
    rows = np.repeat(np.arange(model.n), model.capacity)
    linked = s.st == P.LINKED
    keep = np.unique(np.minimum(rows[linked], s.nbr[linked]).astype(np.int64) * model.n
                     + np.maximum(rows[linked], s.nbr[linked]))
    b = np.sort(model.bonds, axis=1).astype(np.int64)
    gone = b[~np.isin(b[:, 0] * model.n + b[:, 1], keep)]
    return gone[np.lexsort((gone[:, 1], gone[:, 0]))]


def _run(scene, out, **kw) -> dict:
    """Run ``scene`` coupled into ``out``; what is compared (collective)."""
    records = []

    def on_record(cs):  # the FE step and automata count of every record, growth included
        records.append((cs.coupler.step_count, cs.conversions, cs.mca.whole_model.n))

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(scene, "coupled", out, progress=False, on_record=on_record, **kw)
    wall = time.perf_counter() - t0
    cs = res.solver
    view = cs.mca.snapshot(("x", "v", "om", "st", "nbr"))
    return {"status": res.status, "summary": res.summary, "records": records,
            "cells": [e.cells for e in cs.growth_log], "x": view.state.x,
            "x0": np.asarray(view.model.x0), "v": view.state.v, "om": view.state.om,
            "broken": _broken(view), "fe": _fe_field(cs), "wall": wall,
            "book": cs.conversion_energy}


def _compare(scene, shared_dir, monkeypatch, tag: str):
    """(distributed facts, serial facts on rank 0 / None elsewhere)."""
    par = _run(scene, shared_dir / f"par-{tag}")
    ser = serial_on_root(lambda: _run(scene, shared_dir / f"ser-{tag}"), monkeypatch)
    return par, ser


def _same_events(par, ser) -> None:
    assert par["records"] == ser["records"]
    assert len(par["cells"]) == len(ser["cells"])
    for a, b in zip(par["cells"], ser["cells"]):
        assert np.array_equal(a, b)


def test_growing_fracture_run_matches_serial(shared_dir, monkeypatch):
    """The cone crack grows the zone: the same events, broken pairs and positions as serially."""
    scene = growth_scene(1e-3, 2.5e-6)
    par, ser = _compare(scene, shared_dir, monkeypatch, "crack")
    assert par["status"] == "completed"
    if COMM.rank != 0:
        return
    zone = par["summary"]["zone"]
    disp = float(np.abs(ser["x"] - ser["x0"]).max())
    dx = float(np.abs(par["x"] - ser["x"]).max()) / disp
    dv = float(np.abs(par["v"] - ser["v"]).max())
    xs, us = ser["fe"]
    xp, up = par["fe"]
    du = float(np.abs(up - us).max() / np.abs(us).max())
    print(f"\nfracture with growth on {COMM.size} ranks ({par['wall']:.1f} s, serial "
          f"{ser['wall']:.1f} s): zone {zone}; broken pairs {len(par['broken'])} / "
          f"{len(ser['broken'])}; positions {dx:.2e} of the displacement {disp:.3e} m, "
          f"velocities {dv:.2e} m/s, FE u {du:.2e}")
    assert zone["conversions"] >= 2 and zone["refinements"] >= 1  # the case is exercised
    assert zone == {**ser["summary"]["zone"], "growth_wall_s": zone["growth_wall_s"],
                    "conversion_energy_max": zone["conversion_energy_max"]}
    _same_events(par, ser)
    assert len(ser["broken"]) > 100
    assert np.array_equal(par["broken"], ser["broken"])
    assert dx < TOL
    assert np.allclose(xp, xs, rtol=0, atol=1e-12 * np.abs(xs).max()) and du < TOL


def test_elastic_growth_matches_serial(shared_dir, monkeypatch):
    """The disc aimed 3 mm beside the middle of the first zone: the zone grows towards it
    before contact; the same events, positions, FE field and conversion line as serially."""
    scene = growth_scene(None, 3e-6, dx=0.003, margin=3.0)
    par, ser = _compare(scene, shared_dir, monkeypatch, "elastic")
    assert par["status"] == "completed"
    if COMM.rank != 0:
        return
    disp = float(np.abs(ser["x"] - ser["x0"]).max())
    dx = float(np.abs(par["x"] - ser["x"]).max()) / disp
    (xs, us), (xp, up) = ser["fe"], par["fe"]
    du = float(np.abs(up - us).max() / np.abs(us).max())
    scale = abs(ser["summary"]["energies_J_per_m"]["initial"])
    dbook = abs(par["book"] - ser["book"]) / scale
    print(f"\nelastic growth on {COMM.size} ranks ({par['wall']:.1f} s): zone "
          f"{par['summary']['zone']}; positions {dx:.2e} of {disp:.3e} m, FE u {du:.2e}, "
          f"conversion line {dbook:.2e} of the input")
    assert par["summary"]["zone"]["conversions"] >= 1
    assert not len(ser["broken"])
    _same_events(par, ser)
    assert dx < TOL and du < TOL
    assert np.allclose(xp, xs, rtol=0, atol=1e-12 * np.abs(xs).max())
    assert dbook < 1e-10


def test_grown_run_restarts_bit_for_bit(shared_dir):
    """The elastic growing run cut after its growth and restarted on the same ranks (the grown
    mesh replayed and distributed again, mca_fem.growth_restart) ends where the uninterrupted
    run ends, bit for bit."""
    scene = growth_scene(None, 2.5e-6, dx=0.003, margin=3.0)
    ref = _run(scene, shared_dir / "restart-ref")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first = run(scene, "coupled", shared_dir / "restart-cut", progress=False,
                    stop_after_steps=30)
        assert first.status == "interrupted" and first.summary["zone"]["conversions"] >= 1
        done = restart(shared_dir / "restart-cut", progress=False)
    assert done.status == "completed"
    view = done.solver.mca.snapshot(("x", "v", "om"))
    xs, u = _fe_field(done.solver)
    diff = {"x": float(np.abs(view.state.x - ref["x"]).max()),
            "v": float(np.abs(view.state.v - ref["v"]).max()),
            "om": float(np.abs(view.state.om - ref["om"]).max()),
            "u": float(np.abs(u - ref["fe"][1]).max())}
    if COMM.rank == 0:
        print(f"\nrestart after growth on {COMM.size} ranks: {diff}")
    assert all(d == 0.0 for d in diff.values()), diff
    assert done.summary["zone"]["conversions"] == ref["summary"]["zone"]["conversions"]


def test_a_growth_that_cannot_proceed_stops_every_rank_alike(shared_dir, monkeypatch):
    """The zone would take the whole body (a margin of 100 diameters): every rank stops with
    status "stopped" and the serial run's message, and leaves a checkpoint."""
    scene = growth_scene(1e-3, 1e-6, margin=100.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        par = run(scene, "coupled", shared_dir / "par-fail", progress=False)
    messages = COMM.allgather((par.status, par.summary.get("message")))
    ser = serial_on_root(lambda: run(scene, "coupled", shared_dir / "ser-fail",
                                     progress=False).summary, monkeypatch)
    if COMM.rank == 0:
        print(f"\nfailing growth on {COMM.size} ranks: {messages[0]}")
        assert ser["status"] == "stopped"
        assert messages == [("stopped", ser["message"])] * COMM.size
        assert "the zone would take the whole body" in ser["message"]
        assert (shared_dir / "par-fail" / "checkpoint").is_dir()


def test_a_driven_face_stops_every_rank_alike_and_restarts(shared_dir, monkeypatch):
    """The zone would reach the velocity-driven face 'right' (tests/coupling/
    test_growth_supports.py's plate: its first zone 4 mm from it, a contact margin of 14
    diameters): every rank stops at the first check with the serial run's message naming
    'right', recorded there with a checkpoint; the restart on the same ranks stops every rank
    again one FE step later with the same message."""
    from mca_fem.scene import Support

    sc = plate_impact(W=0.024, H=0.012, zone_w=0.006, zone_h=0.004, layer=1e-3,
                      radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, frames=1,
                      end_time=1e-6, grow=True)
    disc = sc.projectiles[0]
    scene = replace(sc, geometry=replace(sc.geometry, args={**sc.geometry.args,
                                                            "zone": [0.014, 0.008, 0.020,
                                                                     0.012]}),
                    projectiles=[replace(disc, center=[0.017, disc.center[1]])],
                    supports=[Support("bottom"),
                              Support("right", "velocity", velocity=[0.0, 0.0])],
                    mca=replace(sc.mca, grow_margin=14.0))
    out = shared_dir / "par-driven"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        par = run(scene, "coupled", out, progress=False)
        messages = COMM.allgather((par.status, par.summary.get("message")))
        again = restart(out, progress=False)
    again_msgs = COMM.allgather((again.status, again.summary.get("message")))
    ser = serial_on_root(lambda: run(scene, "coupled", shared_dir / "ser-driven",
                                     progress=False).summary, monkeypatch)
    if COMM.rank == 0:
        print(f"\ndriven face on {COMM.size} ranks: {messages[0]}; restart: {again_msgs[0]}")
        assert ser["status"] == "stopped" and "the support on 'right'" in ser["message"]
        assert messages == [("stopped", ser["message"])] * COMM.size
        t0, t1 = par.summary["end_time_s"], again.summary["end_time_s"]
        assert t1 - t0 == pytest.approx(again.solver.coupler.dt, rel=1e-9)
        msg = ser["message"].replace(f"t = {t0:.6g} s", f"t = {t1:.6g} s")
        assert again_msgs == [("stopped", msg)] * COMM.size
