"""Coupled scenes whose supports and loads lie on some ranks only, under ``mpiexec -n 2`` and
``-n 3``: each run completes and gives the serial answer (issue #15).

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/scenes_mpi`` (and ``-n 3``). The serial
reference runs on rank 0 alone, the scene machinery pointed at COMM_SELF, into its own folder.
Before the fix the ranks parted: ``restrict`` kept a facet group on the ranks holding some of
its facets only (one rank assembled a traction, the other located dofs; one booked a support's
work, the other its energy), and ``Scene.check`` judged a projectile against the rank's own part
of the mesh (one rank refused it, the others waited). The scenes are small (≲ 10 s each on
2 cores); every test prints on how many ranks each group has FE facets, so that the case "a
group on one rank only" is seen to be exercised.

Elastic runs: automata positions and stresses and the FE displacement equal the serial ones to
1e-8 of their scale; fracture: the same broken pairs.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import run
from mca_fem.scene import (Load, MCASettings, MeshBuilder, Output, Projectile, Scene, Support,
                           glass, plate_impact, steel)

from scene_mpi_helpers import serial_on_root as _serial_on_root

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD
TOL = 1e-8


def _ranks_holding(cs, names) -> dict[str, int]:
    """Boundary group -> the number of ranks whose FE region has owned facets of it
    (collective)."""
    geo = cs.geo_fe
    owned = geo.mesh.topology.index_map(geo.dim - 1).size_local
    out = {}
    for name in names:
        if name not in geo.groups:
            out[name] = 0
            continue
        ents = geo.entities(name)[1]
        out[name] = COMM.allreduce(int(np.any(ents < owned)))
    return out


def _fe_displacement(cs) -> tuple[np.ndarray, np.ndarray] | None:
    """(node coordinates (n, dim), displacement (n, dim)) of the FE region, sorted by
    coordinates, gathered on rank 0 (None elsewhere; collective)."""
    V = cs.fe.model.V
    dim = cs.fe.model.dim
    n_own = V.dofmap.index_map.size_local
    xy = V.tabulate_dof_coordinates()[:n_own, :dim]
    u = cs.fe.state.u.x.array.reshape(-1, dim)[:n_own]
    parts = cs.fe.model.mesh.comm.gather((xy, u), root=0)
    if parts is None:
        return None
    xy = np.concatenate([p[0] for p in parts])
    u = np.concatenate([p[1] for p in parts])
    key = np.round(xy / max(np.abs(xy).max(), 1e-300), 9)
    order = np.lexsort(key.T[::-1])
    return xy[order], u[order]


def _facts(res) -> dict:
    """What is compared (collective; the arrays are whole on every rank)."""
    cs = res.solver
    view = cs.mca.snapshot(("x", "sig_eq", "sig_m", "st", "nbr"))
    return {"x": view.state.x, "x0": np.asarray(view.model.x0), "sig_eq": view.state.sig_eq,
            "sig_m": view.state.sig_m, "fe": _fe_displacement(cs),
            "broken": res.summary["broken_pairs"], "broken_bonds": _broken_bonds(view),
            "status": res.status}


def _broken_bonds(view) -> np.ndarray:
    """The initial bonds (i < j, global ids) no longer linked, sorted (K, 2)."""
    from mca_fem.mca import params as P

    s, model = view.state, view.model
    rows = np.repeat(np.arange(model.n), model.capacity)
    linked = s.st == P.LINKED
    a, c = rows[linked], s.nbr[linked]
    keep = np.unique(np.minimum(a, c).astype(np.int64) * model.n + np.maximum(a, c))
    b = np.sort(model.bonds, axis=1).astype(np.int64)
    keys = b[:, 0] * model.n + b[:, 1]
    gone = b[~np.isin(keys, keep)]
    return gone[np.lexsort((gone[:, 1], gone[:, 0]))]


def _rel(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    return float(np.abs(a - b).max() / scale)


def _compare(scene, shared_dir, monkeypatch, tag: str, groups) -> tuple[dict, dict | None]:
    """Run ``scene`` coupled on every rank and serially on rank 0; (distributed facts, serial
    facts or None), and on rank 0 the relative differences printed."""
    t0 = time.perf_counter()
    res = run(scene, "coupled", shared_dir / f"par{tag}", progress=False)
    wall = time.perf_counter() - t0
    held = _ranks_holding(res.solver, groups)
    par = _facts(res)
    assert par["status"] == "completed"
    ser = _serial_on_root(lambda: _facts(run(scene, "coupled", shared_dir / f"ser{tag}",
                                             progress=False)), monkeypatch)
    if COMM.rank == 0:
        disp = float(np.abs(ser["x"] - ser["x0"]).max())
        xs, us = ser["fe"]
        xp, up = par["fe"]
        assert np.allclose(xs, xp, rtol=0, atol=1e-12 * np.abs(xs).max())
        ser["diff"] = {
            "x": _rel(par["x"], ser["x"], disp),
            "sig_eq": _rel(par["sig_eq"], ser["sig_eq"], np.abs(ser["sig_eq"]).max()),
            "sig_m": _rel(par["sig_m"], ser["sig_m"], np.abs(ser["sig_m"]).max()),
            "u_fe": _rel(up, us, np.abs(us).max()),
        }
        print(f"\n{tag} on {COMM.size} ranks ({wall:.1f} s): groups on ranks {held}; "
              f"displacement scale {disp:.3e} m; broken {par['broken']} (serial "
              f"{ser['broken']}); relative differences "
              + ", ".join(f"{k} {v:.2e}" for k, v in ser["diff"].items()))
    return par, ser


def _assert_elastic(ser):
    if COMM.rank == 0:
        assert ser["broken"] == 0
        for key, value in ser["diff"].items():
            assert value <= TOL, (key, value)


# --------------------------------------------------------------------------- scenes


def _hole_scene(pull: str) -> Scene:
    """The user's plate with a hole, small: 12 x 8 mm, a 2 mm hole, the MCA ring to 1.8 mm
    radius and a 1 mm layer (102 automata); 'left' fixed, 'right' pulled by a velocity support
    (``pull`` "velocity") or a traction ("traction"), ramped over 2 µs; 3 µs."""
    mat = glass(None)
    geo = MeshBuilder("plate_with_hole", {"W": 0.012, "H": 0.008, "d": 0.002, "h": 1e-3,
                                          "zone_radius": 0.0018, "layer": 0.001,
                                          "h_zone": 5e-4})
    ramp = [[0.0, 0.0], [2e-6, 1.0]]
    supports, loads = [Support("left")], []
    if pull == "velocity":
        supports.append(Support("right", "velocity", [0.5, 0.0], ramp))
    else:
        loads.append(Load("right", "traction", [1e6, 0.0], ramp))
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=2.5e-4, zone="mca_zone"), end_time=3e-6, supports=supports,
                 loads=loads, output=Output(frames=1, energy_every=20, progress=False),
                 name=f"plate with a hole, {pull}")


@pytest.mark.parametrize("pull", ["velocity", "traction"])
def test_plate_with_hole_support_on_one_rank(pull, shared_dir, monkeypatch):
    """The hang of issue #15: 'left' and 'right' on different ranks. Measured (2 and 3
    ranks): positions within ~1e-12 of serial, stresses ~1e-12."""
    _, ser = _compare(_hole_scene(pull), shared_dir, monkeypatch, f"hole-{pull}",
                        ["left", "right"])
    _assert_elastic(ser)


def _impact_scene(speed: float, end_time: float, eps_crit: float) -> Scene:
    """The 12 x 6 mm plate of test_scene_mpi.py hit by a 0.75 mm steel disc, with 'left' fixed,
    'right' pulled at 0.2 m/s and a pressure on 'bottom' (155 automata)."""
    sc = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=1e-3, R=0.75e-3, speed=speed, end_time=end_time, eps_crit=eps_crit,
                      frames=1)
    ramp = [[0.0, 0.0], [2e-6, 1.0]]
    from dataclasses import replace

    return replace(sc, supports=(Support("left"), Support("right", "velocity", [0.2, 0.0], ramp)),
                   loads=(Load("bottom", "pressure", 2e6, ramp),))


def test_projectile_elastic_with_supports_and_load(shared_dir, monkeypatch):
    """A projectile at 3 m/s on an unbreakable plate, supports and a load on groups of some
    ranks only, 6 µs: the serial answer to 1e-8."""
    _, ser = _compare(_impact_scene(3.0, 6e-6, 1.0), shared_dir, monkeypatch, "impact",
                        ["left", "right", "bottom"])
    _assert_elastic(ser)


def test_projectile_fracture_same_broken_pairs(shared_dir, monkeypatch):
    """The disc at 40 m/s breaks the plate: after 1.5 µs the same 76 broken pairs as serially
    (measured on 2 and 3 ranks; the positions bit for bit on 2). Later one pair at its
    threshold breaks a step apart (the velocities differ by ~1e-12 through the FE sums in
    another order): on 2 ranks from 2.58 µs (1 of 186 pairs at 4 µs), on 3 from 2 µs (6 of 162
    at 3 µs); test_scene_mpi.py's fracture test allows 2 % for that."""
    par, ser = _compare(_impact_scene(40.0, 1.5e-6, 1e-3), shared_dir, monkeypatch, "fracture",
                        ["left", "right", "bottom"])
    if COMM.rank == 0:
        assert ser["broken"] > 50
        assert par["broken"] == ser["broken"]
        assert len(ser["broken_bonds"]) > 50
        assert np.array_equal(par["broken_bonds"], ser["broken_bonds"])


def _block_scene() -> Scene:
    """A 12 x 6 x 4 mm glass block (FCC automata in a 3 x 2 x 2 mm zone with a 1 mm layer,
    tetrahedra of 1 mm): 'left' fixed, 'right' pulled at 0.2 m/s, a traction on 'top', a steel
    ball (r = 0.6 mm) flying at the zone at 40 m/s, half a radius above it (contact from
    3.1 µs); 5 µs."""
    r = 2.5e-4
    geo = MeshBuilder("box", {"Lx": 0.012, "Ly": 0.006, "Lz": 0.004, "h": 0.0015,
                              "zone": [0.0045, 0.002, 0.002, 0.0075, 0.004, 0.004],
                              "layer": 0.001, "h_zone": 2 * r})
    mat = glass(None)
    ramp = [[0.0, 0.0], [2e-6, 1.0]]
    ball = Projectile([0.006, 0.003, 0.004 + 0.0006 + 0.5 * r], 0.0006, [0.0, 0.0, -40.0],
                      steel(), "ball")
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=r, zone="mca_zone", packing="fcc"), end_time=5e-6,
                 supports=[Support("left"), Support("right", "velocity", [0.2, 0.0, 0.0], ramp)],
                 loads=[Load("bottom", "traction", [0.0, 0.0, 1e6], ramp)], projectiles=[ball],
                 output=Output(frames=1, energy_every=20, progress=False), name="3D block")


def test_3d_block_supports_load_and_projectile(shared_dir, monkeypatch):
    """3D: supports on 'left'/'right' and a traction on 'bottom' (groups of some ranks only)
    and a projectile: the serial answer to 1e-8."""
    _, ser = _compare(_block_scene(), shared_dir, monkeypatch, "block",
                        ["left", "right", "bottom"])
    _assert_elastic(ser)


# --------------------------------------------------------------------------- refusals


def test_projectile_that_reaches_the_body_from_one_rank_only_is_accepted(shared_dir):
    """The main job's plate on 3 ranks was refused on one rank ("does not reach the body",
    judged on that rank's part of the mesh) while the others waited: the reach is judged on
    the whole mesh, so every rank accepts the scene (stopped after 10 steps)."""
    sc = _impact_scene(3.0, 6e-6, 1.0)
    res = run(sc, "coupled", shared_dir / "reach", progress=False, stop_after_steps=10)
    assert res.status == "interrupted"


def test_projectile_that_misses_is_refused_on_every_rank(shared_dir):
    """A disc flying away from the plate: every rank raises the same ValueError, within
    seconds, and no summary is written."""
    from dataclasses import replace

    sc = _impact_scene(3.0, 6e-6, 1.0)
    disc = sc.projectiles[0]
    away = replace(disc, center=[disc.center[0], disc.center[1] + 0.002], velocity=[0.0, 3.0])
    sc = replace(sc, projectiles=(away,))
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="does not reach the body") as info:
        run(sc, "coupled", shared_dir / "miss", progress=False)
    wall = time.perf_counter() - t0
    messages = COMM.allgather(str(info.value))
    assert len(set(messages)) == 1, messages
    assert COMM.allreduce(wall, op=MPI.MAX) < 30.0
    COMM.Barrier()
    if COMM.rank == 0:
        print(f"\nrefused on {COMM.size} ranks in {wall:.2f} s: {messages[0]}")
        assert not (shared_dir / "miss" / "summary.json").exists()


def test_a_check_failing_on_one_rank_is_raised_on_every_rank(shared_dir, monkeypatch):
    """A scene check that fails on the last rank only (a stand-in for any finding from
    rank-local data, injected into ``Scene.check``): every rank raises that rank's error with
    its message (``mca_fem.io.collective.agree``), none waits in the next collective."""
    from mca_fem.scene import Scene as SceneClass

    real = SceneClass._check_on

    def check_on_last(self, geo):
        real(self, geo)
        if COMM.rank == COMM.size - 1:
            raise ValueError(f"refused on rank {COMM.rank} only")

    monkeypatch.setattr(SceneClass, "_check_on", check_on_last)
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as info:
        run(_hole_scene("velocity"), "coupled", shared_dir / "one", progress=False)
    messages = COMM.allgather(str(info.value))
    assert messages == [f"refused on rank {COMM.size - 1} only"] * COMM.size
    assert COMM.allreduce(time.perf_counter() - t0, op=MPI.MAX) < 30.0
