"""Scenes under ``mpiexec -n 2`` (and ``-n 3``): the distributed run gives the serial answer.

Run with ``mpiexec -n 2 python -m pytest -m mpi tests/scenes_mpi`` (CI stages ``mpi`` and
``mpi3``). The serial reference runs
on rank 0 alone (the scene machinery pointed at COMM_SELF), into its own folder. Mode ``mca``
distributes the automata with :class:`mca_fem.mca.parallel.ParallelMCASolver`, whose trajectory
is the serial one bit for bit: checked with exact equality of the positions, the same broken
pairs and fragment count after fracture. The coupled mode distributes the FE part too (its
assembly and solves sum in another order): 1e-8 relative there (issue #4).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mpi4py import MPI

from mca_fem.restart import restart
from mca_fem import run
from mca_fem.scene import plate_impact

from scene_mpi_helpers import serial_on_root as _serial_on_root

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def _scene():
    """A 12 x 6 mm glass plate hit by a 0.75 mm steel disc at 40 m/s (350 automata; it
    breaks ~190 bonds into ~47 fragments in 4 µs)."""
    return plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3,
                        radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=40.0, end_time=4e-6, frames=2)


def _positions(res) -> np.ndarray:
    return res.solver.snapshot(("x",)).state.x


def test_mca_scene_distributed_equals_serial(shared_dir, monkeypatch):
    """Bit for bit on 2 and 3 ranks. (On 3 ranks a pair whose sides decide differently — the
    serial run then unlinks both, :func:`mca_fem.mca.topology.mirror_breaks` — lay across
    ranks at step 62, and the other rank's side stayed linked: 7e-2 of the displacement after
    4 µs until the marks exchange applied the mirror's mark; issue #15.)"""
    res = run(_scene(), "mca", shared_dir / "par", progress=False)
    x_par = _positions(res)
    counts = res.solver.counts()
    print(f"\nper-rank automata: {counts.tolist()}")
    assert counts.sum() == res.summary["automata"] and counts.min() > 0
    ref = _serial_on_root(lambda: run(_scene(), "mca", shared_dir / "ser", progress=False),
                          monkeypatch)
    if COMM.rank == 0:
        x_ser = _positions(ref)
        x0 = ref.solver.model.x0
        rel = np.abs(x_par - x_ser).max() / np.abs(x_ser - x0).max()
        print(f"max position difference / max displacement: {rel:.3e}")
        assert np.array_equal(x_par, x_ser)
        assert res.summary["broken_pairs"] == ref.summary["broken_pairs"] > 50
        assert res.summary["fragments"] == ref.summary["fragments"]
        assert res.summary["ranks"] == COMM.size
        written = json.loads((shared_dir / "par" / "summary.json").read_text())
        assert written["broken_pairs"] == res.summary["broken_pairs"]
        assert (shared_dir / "par" / "damage.png").is_file()


def test_mca_scene_restart_on_two_ranks_is_bit_for_bit(shared_dir):
    whole = run(_scene(), "mca", shared_dir / "whole", progress=False)
    part = run(_scene(), "mca", shared_dir / "part", progress=False, stop_after_steps=30)
    assert part.status == "interrupted"
    done = restart(shared_dir / "part", progress=False)
    assert done.status == "completed"
    diff = np.abs(_positions(done) - _positions(whole)).max()
    assert diff == 0.0  # the same rank count: bit for bit
    assert done.summary["broken_pairs"] == whole.summary["broken_pairs"]


# --------------------------------------------------------------------------- coupled mode


def _coupled_scene(speed: float, end_time: float):
    """The plate of :func:`_scene` as a coupled scene: a 6 x 3 mm MCA zone with a 1 mm layer,
    P1 elements of 1 mm (155 automata, 237 FE nodes)."""
    return plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3,
                        radius=2.5e-4, h=1e-3, R=0.75e-3, speed=speed, end_time=end_time,
                        frames=2)


def _coupled_positions(res) -> np.ndarray:
    return res.solver.mca.snapshot(("x",)).state.x


def _book(res) -> dict:
    return res.summary["energies_J_per_m"]


def _coupled_against_serial(scene, shared_dir, monkeypatch, tag: str):
    """Run ``scene`` coupled on all ranks and serially on rank 0: (distributed result, serial
    result or None, on rank 0 the largest position difference / the largest displacement and
    that displacement [m], else None, None)."""
    res = run(scene, "coupled", shared_dir / f"par{tag}", progress=False)
    x_par = _coupled_positions(res)
    ref = _serial_on_root(lambda: run(scene, "coupled", shared_dir / f"ser{tag}",
                                      progress=False), monkeypatch)
    if COMM.rank != 0:
        return res, None, None, None
    x_ser = _coupled_positions(ref)
    scale = float(np.abs(x_ser - ref.solver.mca.model.x0).max())
    return res, ref, float(np.abs(x_par - x_ser).max()) / scale, scale


def test_coupled_scene_distributed_equals_serial(shared_dir, monkeypatch):
    """Elastic impact at 3 m/s for 12 µs (no bond breaks): the automata owned by the rank of
    their FE cell, the layer rows gathered; positions within 1e-8 of the displacement scale and
    the energy book within 1e-10 relative (measured: 0.0 for the positions: every automaton
    is tied to the same cell as serially, by a geometric rule, and the rows are the same)."""
    res, ref, rel, scale = _coupled_against_serial(_coupled_scene(3.0, 12e-6), shared_dir,
                                                   monkeypatch, "")
    counts = res.solver.mca.counts()
    print(f"\nper-rank automata (coupled, by FE cell): {counts.tolist()}")
    assert counts.min() > 0 and counts.sum() == res.summary["automata"]
    if COMM.rank == 0:
        print(f"coupled: max position difference / max displacement {rel:.3e} "
              f"(displacement {scale:.3e} m)")
        assert scale > 1e-6 and rel <= 1e-8
        assert ref.summary["broken_pairs"] == res.summary["broken_pairs"] == 0
        for key in ("kinetic", "elastic"):
            a, b = _book(res)[key], _book(ref)[key]
            assert abs(a - b) <= 1e-10 * abs(b), key
        assert res.summary["ranks"] == COMM.size
        assert (shared_dir / "par" / "damage.png").is_file()


def _serial_pairs(mca) -> np.ndarray:
    """(Q, 3) rows (i, j, state) of the occupied slots of a serial MCASolver, sorted."""
    cap = mca.model.capacity
    k = np.flatnonzero(mca.state.nbr >= 0)
    out = np.stack([k // cap, mca.state.nbr[k], mca.state.st[k]], axis=1).astype(np.int64)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


@pytest.mark.parametrize("layer_breakable", [False, True], ids=["zone", "layer-breaks"])
def test_coupled_fracture_equals_serial(shared_dir, monkeypatch, layer_breakable):
    """Fracture at 40 m/s for 6 µs (~460 unlinked sides, contacts with the disc and between
    fragments; ``layer-breaks``: the glass breakable everywhere and ``mca.layer_breakable``,
    so pairs of automata tied to the FE unlink too): the same pairs in the same states as
    serially (every slot, both sides), the positions within 1e-11 of the displacement scale
    (measured 4.7e-13–1.5e-12 on 2 and 3 ranks) and the energy book's residual within 1e-12
    of the input (measured 1.3e-14–8.8e-14).

    Not bit for bit: the FE region's rows of K on the partition boundary are summed in
    another order than serially (PETSc's distributed assembly and its on-/off-rank matrix
    blocks in the product), so the FE acceleration differs by ~1e-15 relative from the first
    step the wave crosses the boundary, and the automata tied to the FE follow. Before the
    marks exchange applied the mirror side's mark across ranks (issue #15) the pairs parted
    from serial at 3.6 µs on 2 ranks (360 against 359 unlinked sides; at 6 µs positions 6.5e-2
    of the displacement apart, the energy residual 1.4e-3 against 1.9e-2, though with the
    same count of broken pairs)."""
    import dataclasses

    scene = _coupled_scene(40.0, 6e-6)
    if layer_breakable:  # the demo's glass, breakable everywhere (uniform), the layer too
        sc = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3,
                          radius=2.5e-4, h=1e-3, R=0.75e-3, speed=40.0, end_time=6e-6,
                          frames=2, uniform=True)
        scene = dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, layer_breakable=True))
    res = run(scene, "coupled", shared_dir / "par", progress=False)
    pairs_par = res.solver.mca.global_pairs()
    x_par = _coupled_positions(res)
    ref = _serial_on_root(lambda: run(scene, "coupled", shared_dir / "ser", progress=False),
                          monkeypatch)
    verdict = None
    if COMM.rank == 0:
        pairs_ser = _serial_pairs(ref.solver.mca)
        x_ser = _coupled_positions(ref)
        scale = float(np.abs(x_ser - ref.solver.mca.model.x0).max())
        rel = float(np.abs(x_par - x_ser).max()) / scale
        unlinked = int(np.count_nonzero(pairs_ser[:, 2] != 1))
        kind = "layer breaks" if layer_breakable else "zone"
        print(f"\ncoupled fracture ({kind}) on {COMM.size} ranks: {unlinked} unlinked sides "
              f"serially, broken pairs {COMM.size} ranks {res.summary['broken_pairs']}, serial "
              f"{ref.summary['broken_pairs']}; position difference {rel:.2e} of the "
              f"displacement {scale:.2e} m")
        book = abs(res.summary["residual_over_input"] - ref.summary["residual_over_input"])
        print(f"energy book residual / input: {COMM.size} ranks "
              f"{res.summary['residual_over_input']:.6e}, serial "
              f"{ref.summary['residual_over_input']:.6e} (difference {book:.1e})")
        verdict = (pairs_ser.shape == pairs_par.shape and np.array_equal(pairs_ser, pairs_par),
                   rel, unlinked, res.summary["broken_pairs"] == ref.summary["broken_pairs"],
                   book)
    same_pairs, rel, unlinked, same_count, book = COMM.bcast(verdict, root=0)  # on all ranks
    assert res.status == "completed"
    assert unlinked > 100 and same_pairs and same_count
    assert rel <= 1e-11 and book <= 1e-12


def test_coupled_element_groups_distributed_equals_serial(shared_dir, monkeypatch):
    """Element groups (``mca.fine_ratio`` = 2: the far field at its own step, k = 2) on a
    30 x 15 mm plate graded to 4 mm, the disc at 10 m/s for 16 µs: positions within 1e-8 of
    the displacement scale, the same k and fine cells as serially (measured 5.3e-13 on 2
    ranks, 2.9e-13–4.8e-13 on 3). On 3 ranks a node of a fine cell was owned by a rank holding
    none of its fine cells, which then left it out of the fine group's kicks: 9e-4 until the
    fine dofs were marked across ranks
    (:meth:`mca_fem.coupling.MultiRateSolver._fine_setup`; issue #15)."""
    import dataclasses

    sc = plate_impact(W=0.03, H=0.015, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=4e-3, R=0.75e-3, speed=10.0, end_time=16e-6, frames=2)
    scene = dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, fine_ratio=2.0))
    res, ref, rel, scale = _coupled_against_serial(scene, shared_dir, monkeypatch, "g")
    if COMM.rank == 0:
        print(f"\nelement groups: k = {res.summary['subcycles']}, fine cells "
              f"{res.summary['fine_group']['fine_cells']}; position difference {rel:.3e}")
        assert res.summary["subcycles"] == ref.summary["subcycles"] >= 2
        assert res.summary["fine_group"]["fine_cells"] == ref.summary["fine_group"]["fine_cells"]
        assert scale > 1e-7 and rel <= 1e-8


def test_coupled_restart_on_two_ranks_is_bit_for_bit(shared_dir):
    scene = _coupled_scene(3.0, 12e-6)
    whole = run(scene, "coupled", shared_dir / "whole", progress=False)
    part = run(scene, "coupled", shared_dir / "part", progress=False, stop_after_steps=100)
    assert part.status == "interrupted"
    done = restart(shared_dir / "part", progress=False)
    assert done.status == "completed"
    assert np.abs(_coupled_positions(done) - _coupled_positions(whole)).max() == 0.0
    u_done, u_whole = done.solver.fe.state.u.x.array, whole.solver.fe.state.u.x.array
    assert np.abs(u_done - u_whole).max() == 0.0


def test_coupled_refuses_a_rank_without_zone_cells(shared_dir):
    """A 1 x 1 mm zone in the corner of a 100 x 10 mm strip meshed at 1 mm: the mesh partition
    leaves one rank without a cell of the zone or its layer, hence without automata. Refused
    on both ranks alike with the counts (no hang), before anything but scene.toml is kept."""
    from dataclasses import replace

    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support, glass

    geometry = MeshBuilder("rectangle", {"L": 0.1, "H": 0.01, "h": 0.001,
                                         "zone": [0.002, 0.002, 0.004, 0.004], "layer": 0.001,
                                         "h_zone": 0.001})
    mat = glass(None)
    scene = Scene(geometry, {"mca_zone": mat, "handshake": mat, "domain": mat},
                  MCASettings(radius=2.5e-4, zone="mca_zone"), end_time=1e-7,
                  supports=[Support("bottom")], name="corner zone")
    scene = replace(scene, output=replace(scene.output, progress=False))
    with pytest.raises(ValueError, match=r"own no cell of the MCA zone 'mca_zone'"):
        run(scene, "coupled", shared_dir / "refused", progress=False)
    COMM.Barrier()
    if COMM.rank == 0:
        assert not (shared_dir / "refused" / "summary.json").exists()


def test_coupled_3d_distributed_equals_serial(shared_dir, monkeypatch):
    """The loaded 3D block of tests/scenes/test_coupled_loaded.py (FCC automata, tetrahedra),
    4 µs: positions within 1e-8 of the displacement scale on 2 ranks (automata by FE cell;
    measured 5.6e-11). Before the geometric choice of an automaton's cell
    (``coupling.layer.locate_cells``) the two runs tied some layer automata to different
    neighbouring cells and differed by 5e-4."""
    from mca_fem.scene import Load, MCASettings, MeshBuilder, Output, Scene, Support, glass

    r = 2.5e-4
    geo = MeshBuilder("box", {"Lx": 0.008, "Ly": 0.008, "Lz": 0.004, "h": 0.001,
                              "zone": [0.0025, 0.0025, 0.001, 0.0055, 0.0055, 0.003],
                              "layer": 0.001, "h_zone": 2 * r})
    mat = glass(None)
    scene = Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                  MCASettings(radius=r, zone="mca_zone", packing="fcc"), end_time=4e-6,
                  supports=[Support("bottom")],
                  loads=[Load("top", "pressure", 1e6, [[0.0, 0.0], [4e-6, 1.0]])],
                  output=Output(frames=1, energy_every=20, progress=False))
    res, ref, rel, scale = _coupled_against_serial(scene, shared_dir, monkeypatch, "3")
    counts = res.solver.mca.counts()
    print(f"\nper-rank automata (3D coupled): {counts.tolist()}")
    if COMM.rank == 0:
        print(f"3D coupled: max position difference / max displacement {rel:.3e}")
        assert scale > 1e-9 and rel <= 1e-8 and counts.min() > 0
