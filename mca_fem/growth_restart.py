"""Checkpoints of a coupled run whose zone grew, and the restart that continues it.

A restart builds its solvers again from the scene (:mod:`mca_fem.restart`) and puts the
checkpoint's state over them. After growth the scene's own mesh and zone are no longer the
run's: the checkpoint folder then also holds

* ``growth.npz``: every growth event as the geometry saw it (the cells that joined the zone,
  the layer's width, the largest layer cell size: :class:`mca_fem.zone_growth.GrowthEvent`),
  the multi-rate step the last event continued, the growth book (conversions, conversion
  energy, refinements, ...) and the record origins of the run (the initial energy of the
  book, its load- and support-work half-step origins, the record and frame schedule);
* ``growth-state.npz``: the automata state the last event built its scene from;
* in ``growth.npz`` also, where the last event extended the automata model (the old automata
  in their order, the new sites behind them: :func:`mca_fem.zone_growth.grow`), the model's
  sites in that order and their materials (``sites_*``): the restart builds the same model
  from them instead of filling the zone.

:func:`grown_scene` replays the events on the scene's first mesh (the refinement of marked
cells and the regrouping are deterministic: the same mesh, cell for cell) and builds the
coupled scene of the last event from its saved state, as the run did; the weights, constraint
rows and the layer's factor are then the run's own, bit for bit, and the restart's restore of
the automata, FE and coupler state completes it. Serial and MPI (on the run's rank count: the
whole mesh replayed on every rank and distributed as the run distributed it).
"""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = ["GROWTH_FILE", "GROWTH_STATE", "save_growth", "grown_scene"]

GROWTH_FILE = "growth.npz"
GROWTH_STATE = "growth-state.npz"
_BOOK = ("conversions", "conversion_energy", "conversion_energy_max", "automata_initial",
         "refinements", "growth_wall_s", "mca_crit")
_ORIGIN = ("initial", "load_shift0", "support_shift0", "record_every", "n_steps")


def save_growth(cs, folder: Path, origin: dict) -> None:
    """Write ``growth.npz`` and ``growth-state.npz`` of the grown coupled scene ``cs`` into the
    checkpoint ``folder`` (nothing when its zone never grew). ``origin``: the run's record
    origins (keys of :data:`_ORIGIN`: the book's initial energy [J; J/m in 2D], its half-step
    origins [J], the FE steps per record and the FE step count of the frame schedule).
    Collective under MPI (rank 0 writes: every rank holds the same events and state)."""
    if cs.conversions == 0:
        return
    comm = cs.fe.model.mesh.comm
    if comm.rank == 0:  # the same on every rank (the whole events and state): rank 0 writes
        _write_growth(cs, folder, origin)
    comm.Barrier()


def _write_growth(cs, folder: Path, origin: dict) -> None:
    from mca_fem.io.atomic import atomic_path
    from mca_fem.mca.state import save_state

    log, build = cs.growth_log, cs.growth_build
    sizes = np.array([e.cells.size for e in log], np.int64)
    sites = {} if build.sites is None else dict(
        zip(("sites_x0", "sites_mid", "sites_n_body", "sites_projectiles"), build.sites))
    with atomic_path(folder / GROWTH_FILE) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **sites, cells=np.concatenate([e.cells for e in log]),
                 offsets=np.concatenate([[0], np.cumsum(sizes)]),
                 widths=np.array([e.width for e in log]),
                 h_max=np.array([e.h_max for e in log]),
                 k=build.k, dt=build.dt, capacity=build.capacity,
                 outline=np.asarray(cs.zone_outline_initial),
                 **{name: getattr(cs, name) for name in _BOOK},
                 **{"origin_" + name: origin[name] for name in _ORIGIN})
    save_state(build.state, folder / GROWTH_STATE)


def _min():
    from mpi4py import MPI

    return MPI.MIN


def _sites_body(scene, saved: dict):
    """``Carry.body`` of a restart whose last event extended the automata model: the model of
    the saved sites in their order (:func:`mca_fem.mca.model.sites_model`; the bonds searched
    again: the same nearest-neighbour pairs, sorted as the run's), the run's own model."""
    from mca_fem.mca.model import sites_model
    from mca_fem.mca.packing import BOND_TOL
    from mca_fem.mca.pair_search import forget_kept_search, neighbour_pairs
    from mca_fem.projectiles import ProjectileSet
    from mca_fem.runner.automata_setup import body_materials

    x0, mid = saved["sites_x0"], saved["sites_mid"]
    n_body, counts = int(saved["sites_n_body"]), saved["sites_projectiles"]

    def body(scene_, geo_w, names, materials):
        c = scene_.mca
        bonds = neighbour_pairs(x0, 2.0 * c.radius * (1.0 + BOND_TOL))
        forget_kept_search()
        model = sites_model(x0.copy(), bonds, c.packing, c.radius,
                            body_materials(scene_, names, materials), mid, c.c_moment)
        ends = n_body + np.concatenate([[0], np.cumsum(counts)])
        names_p = [p.name for p in scene_.projectiles]
        proj = ProjectileSet(names_p, {k: np.arange(ends[i], ends[i + 1], dtype=np.int64)
                                       for i, k in enumerate(names_p)},
                             {p.name: np.asarray(p.velocity, float)
                              for p in scene_.projectiles})
        return model, n_body, proj
    return body


def grown_scene(scene, geo, folder: Path, checkpoint_dir: Path):
    """The coupled scene (:class:`mca_fem.coupled_run.CoupledScene`) the run saved in the
    checkpoint ``folder`` had reached by growth, built from ``scene`` on its first mesh ``geo``
    (distributed under MPI: the events are replayed on the whole mesh loaded on every rank,
    which is then distributed as the run distributed it; module docstring); None when the
    run's zone never grew (no ``growth.npz``). Its ``resume_origin`` holds the run's record
    origins for the stepper. Collective under MPI."""
    from mca_fem.coupled_run import Carry, build_coupled
    from mca_fem.mca.state import load_state
    from mca_fem.zone_growth import GrowthBuild, GrowthEvent, grown_geometry

    path = folder / GROWTH_FILE
    comm = geo.comm
    if not comm.allreduce(int(path.is_file()), op=_min()):  # one answer on every rank
        return None
    if comm.size > 1:  # the whole first mesh on every rank, as the run set its automata up
        from mpi4py import MPI

        from mca_fem.fem.geometry import load

        geo = load(scene.geometry, MPI.COMM_SELF)
    with np.load(path) as d:
        saved = {name: d[name] for name in d.files}
    off = saved["offsets"]
    events = [GrowthEvent(saved["cells"][off[i]:off[i + 1]], float(saved["widths"][i]),
                          float(saved["h_max"][i])) for i in range(off.size - 1)]
    for event in events:
        geo, _ = grown_geometry(geo, scene.mca, event)
    state, _ = load_state(folder / GROWTH_STATE)
    capacity = int(saved["capacity"])
    sites = None if "sites_x0" not in saved else tuple(
        saved[k] if saved[k].ndim else saved[k].item()
        for k in ("sites_x0", "sites_mid", "sites_n_body", "sites_projectiles"))
    build = GrowthBuild(int(saved["k"]), float(saved["dt"]), state, capacity, sites)
    carry = Carry(lambda model: (replace(model, capacity=capacity), copy.deepcopy(state)),
                  lambda fe: None, build.k, build.dt, float(saved["mca_crit"]),
                  None if sites is None else _sites_body(scene, saved))
    if comm.size == 1:
        cs = build_coupled(scene, geo, checkpoint_dir, carry=carry)
    else:  # the grown whole mesh distributed as the run distributed it (zone_growth.grow)
        from mca_fem.fem.distribute import distribute
        from mca_fem.fem.regroup import cell_group_of

        tag, c = cell_group_of(geo), scene.mca
        classes = np.isin(tag, [geo.groups[c.zone][1], geo.groups[c.layer][1]])
        cs = build_coupled(scene, distribute(geo, comm, classes), checkpoint_dir, geo,
                           carry=carry)
    for name in _BOOK:
        value = saved[name]
        setattr(cs, name, value.item() if value.ndim == 0 else value)
    cs.zone_outline_initial = saved["outline"]
    cs.growth_log, cs.growth_build = events, build
    cs.resume_origin = {name: saved["origin_" + name].item() for name in _ORIGIN}
    return cs
