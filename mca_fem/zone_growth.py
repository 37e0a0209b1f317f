"""A zone of automata that grows with the fracture during a coupled run.

At a synchronisation point (after a full FE step, positions and velocities at one time) the
triggers flag continuum cells that should be automata:

* **a crack approaching**: damaged automata (a broken initial pair) within ``crack_distance``
  automaton diameters of the handshake layer's inner edge;
* **contact ahead**: automata of a projectile, or a rigid ball, within the distance they travel
  in ``lookahead`` automaton steps (at least two FE steps, :func:`contact_reach`; plus
  ``margin``) of a continuum cell, so that every contact happens
  with automata;
* **the continuum approaching failure**: continuum cells whose strain is over ``fe_fraction`` of
  their material's strength by the automata's own criterion (:mod:`mca_fem.zone_strain`).

The flagged cells, every cell within ``margin`` diameters of them (around a crack: within
:func:`~mca_fem.zone_reach.crack_margin`, and on along the crack's direction by its run in
``crack_ahead`` automaton steps, :mod:`mca_fem.zone_reach`) and the layer cells next to
them join the zone; the layer moves outward and keeps its width (cells whose centre lies within
the layer's width of the new zone). The coupled scene is then built again on the same mesh with
the new cell groups (:func:`mca_fem.coupled_run.build_coupled` with a
:class:`~mca_fem.coupled_run.Carry`): the automata model is the old one extended (the old
automata in their order, the grown zone's new sites of the same lattice behind them, then the
projectiles; bonds searched around the new sites only:
:func:`~mca_fem.runner.automata_setup.extended_body_model`; where it cannot apply, the zone is
filled again), the old automata keep their whole state
(:mod:`mca_fem.mca.remap`), the new ones, on the same lattice, take the continuum's displacement,
velocity, rotation, spin and strain (:func:`mca_fem.mca.conversion.adopt_affine_state`), the
continuum loses the converted cells and keeps the state of its remaining nodes
(:mod:`mca_fem.coupling.fe_transfer`), the weights, constraint rows and the layer's factor are rebuilt,
and the multi-rate step keeps its k and steps (the lattice's limit is known; the continuum's
element bound does not fall when cells leave it). The change of the coupled energy measure is
booked on the energy book's ``conversion`` line.

2D and 3D (FCC automata in tetrahedra: the conversion patch and a sphere on a glass block
against the all-MCA run, ``tests/coupling/test_zone_growth_3d.py``). Serial and MPI: under MPI
every rank flags from the whole arrays (gathered) on its whole copy of the mesh and takes rank
0's decision, grows the whole mesh alike, gathers the old automata and continuum whole
(:func:`gathered_state`), carries them as a serial run does and distributes the grown
mesh again (:mod:`mca_fem.fem.distribute`); a GrowthError on one rank is raised on all with one
message.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.zone_reach import (BODY_SHARE_MAX, anticipation, contact_cells,
                                contact_growth_radius, crack_ahead_length, crack_directions,
                                crack_margin, crack_tips, rayleigh_speed, reach_ahead)
from mca_fem.coupling.zone_regroup import NewZone, close_pockets

if TYPE_CHECKING:
    from mca_fem.coupled_run import CoupledScene
    from mca_fem.fem.geometry import Geometry

__all__ = ["GrowthSettings", "GrowthEvent", "GrowthBuild", "flag_cells", "close_pockets",
           "grown_geometry", "grow", "GrowthError", "agreed", "gathered_state",
           "continuum_tree", "whole_automata", "contact_reach", "crack_margin",
           "rayleigh_speed", "check_supports", "DRIVEN"]


class GrowthError(ValueError):
    """The zone cannot grow where it should (the message says why)."""


@dataclass(frozen=True)
class GrowthSettings:
    """When and how far the zone grows (lengths in automaton diameters d = 2r).

    Attributes:
        crack_distance: damaged automata this close to the layer's inner edge trigger [d].
        margin: cells within this distance of the flagged ones join the zone too [d].
        lookahead: automaton steps of travel an impactor is looked ahead by, the same time
            for any multi-rate k, and at least two FE steps (:func:`contact_reach`) [-].
        fe_fraction: continuum cells whose strain is over this fraction of their material's
            automata strength trigger (:mod:`mca_fem.zone_strain`) [-].
        crack_ahead: a crack that triggers grows the zone along its direction by its run at
            the Rayleigh speed in this many automaton steps (:mod:`mca_fem.zone_reach`; at
            most :data:`~mca_fem.zone_reach.BODY_SHARE_MAX` of the body per event; 0: the
            discs around the trigger only) [-].
    """

    crack_distance: float = 4.0
    margin: float = 6.0
    lookahead: float = 20.0
    fe_fraction: float = 0.9
    crack_ahead: float = 50.0

    @classmethod
    def of(cls, settings) -> "GrowthSettings":
        """The growth settings of a scene's :class:`~mca_fem.scene.MCASettings`."""
        return cls(settings.grow_crack_distance, settings.grow_margin, settings.grow_lookahead,
                   settings.grow_fe_fraction, settings.grow_crack_ahead)

    def __post_init__(self) -> None:
        for name in ("crack_distance", "margin", "lookahead", "fe_fraction", "crack_ahead"):
            v = getattr(self, name)
            zero = name == "crack_ahead"  # 0: no reach along the crack
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    and (v >= 0 if zero else v > 0)):
                raise ValueError(f"mca.grow_{name} must be a number {'>=' if zero else '>'} 0, "
                                 f"got {v!r}")


def _cell_centres(geo: Geometry) -> np.ndarray:
    import dolfinx.mesh as dm

    imap = geo.mesh.topology.index_map(geo.dim)
    cells = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    return dm.compute_midpoints(geo.mesh, geo.dim, cells)[:, : geo.dim]


def contact_reach(cs: CoupledScene, settings: GrowthSettings) -> float:
    """The look-ahead time [s] of the contact trigger: ``settings.lookahead`` automaton steps
    δ, the same interval for any multi-rate k (with element groups an FE step is k δ), and at
    least two FE steps (the pre-check looks once an FE step: the next look must still be
    ahead of the contact). A projectile's points are looked at ``reach × v`` ahead."""
    cp = cs.coupler
    return max(settings.lookahead * cp.dt_fine, 2.0 * cp.dt)


def flag_cells(cs: CoupledScene, scene, settings: GrowthSettings, interval: float = 0.0,
               damaged: np.ndarray | None = None) -> np.ndarray:
    """The continuum cells (local indices of the whole mesh) the triggers want converted now
    (empty: no growth); ``interval`` [s]: the time to the next check (:func:`crack_margin`);
    ``damaged``: the body's damaged automata (D,) if known (:meth:`~mca_fem.runner.
    growth_watch.GrowthWatch.damaged`), else counted from the slots."""
    d = 2.0 * scene.mca.radius
    comm = cs.fe.model.mesh.comm
    x_all, v_all, damage = whole_automata(cs, with_damage=damaged is None)
    x = x_all[: cs.n_body]
    h = cs.layer_h
    triggers = []  # (points, how far around them the zone grows [m])
    which = np.flatnonzero(damage[: cs.n_body] > 0) if damaged is None else damaged
    damaged = x[which]
    tips = np.zeros((0, x.shape[1]))
    r_crack = crack_margin(scene, settings, interval) * d + h
    if damaged.shape[0] and cs.zone.inner.shape[0]:
        limit = settings.crack_distance * d
        # with the fronts that would trigger soon (zone_reach.crack_tips)
        soon = anticipation(scene, settings, cs.coupler.dt_fine)
        tips = crack_tips(damaged, _crack_distances(cs, which, damaged, limit + soon), limit,
                          soon, r_crack)
        if tips.shape[0]:
            triggers.append((tips, r_crack))
    # impactors ahead: projectile automata and rigid balls, looked ahead along their velocity
    reach = contact_reach(cs, settings)
    contact = None  # (points, trigger radius, growth radius [m]): zone_reach.contact_cells
    if x_all.shape[0] > cs.n_body:
        xp, vp = x_all[cs.n_body:], v_all[cs.n_body:]
        speed = float(np.sqrt((vp * vp).sum(axis=1).max()))
        r_t = settings.margin * d + h
        contact = (np.concatenate([xp, xp + reach * vp]), r_t,
                   contact_growth_radius(r_t, speed, reach, h))
    # the continuum approaching failure: its strain by the automata's own criterion
    from mca_fem.zone_strain import failing_cells

    triggers.append((failing_cells(cs, scene, settings.fe_fraction), settings.margin * d + h))
    triggers = [(p, r) for p, r in triggers if p.shape[0]]
    if not triggers and contact is None:
        return np.zeros(0, np.int64)
    fe_cells, centres, tree = _continuum(cs, scene)
    hits = [_near_tree(p, tree, r) for p, r in triggers]
    if contact is not None:
        hits.append(contact_cells(_near_tree, tree, *contact))
    near = np.unique(np.concatenate(hits))
    if tips.shape[0]:  # on along the cracks' directions, at most a share of the body
        length = crack_ahead_length(scene, settings, cs.coupler.dt_fine)
        measure, continuum, held = _measures(cs, scene)
        cap = BODY_SHARE_MAX * (held + float(measure[continuum].sum()))
        near, _ = reach_ahead(_near_tree, tree, measure, continuum, near, tips,
                              crack_directions(damaged, tips, r_crack), length, r_crack, cap)
    cells = fe_cells[near]
    # every rank judged the same whole arrays on the same whole mesh; rank 0's answer is the
    # decision of all (the same cells, the same event, in the same order)
    return comm.bcast(cells, root=0) if comm.size > 1 else cells


#: (weak reference to the coupled scene, each body automaton's last exact distance to the
#: layer's inner edge [m] (-inf: none yet) and its position then) of :func:`_crack_distances`
_CRACK: list = []


def _crack_distances(cs: CoupledScene, which: np.ndarray, points: np.ndarray, limit: float
                     ) -> np.ndarray:
    """Distances (K,) [m] of the body automata ``which`` (K,) at ``points`` (K, dim) to the
    layer's inner edge, exact (``distance_to_facets``) where below ``limit`` [m], elsewhere a
    lower bound ≥ ``limit``: a distance is 1-Lipschitz in the point, so an automaton whose
    last exact distance less its move since (with a 1e-9 relative allowance) is ≥ ``limit``
    is not measured again. So ``points[result < limit]`` is the exact answer's set, in the same
    order; the last distances are kept while ``cs`` lives (its inner edge does not move)."""
    import weakref

    from mca_fem.coupling.zones import distance_to_facets

    if not (_CRACK and _CRACK[0]() is cs):
        n, dim = cs.n_body, points.shape[1]
        _CRACK[:] = [weakref.ref(cs), np.full(n, -np.inf), np.zeros((n, dim))]
    last, at = _CRACK[1], _CRACK[2]
    move = np.sqrt(((points - at[which]) ** 2).sum(axis=1))
    bound = last[which] - move - 1e-9 * (np.abs(last[which]) + move)
    again = ~(bound >= limit)  # (-inf - inf: nan, measured too)
    out = bound.copy()
    if again.any():
        out[again] = distance_to_facets(points[again], cs.zone.inner)
        last[which[again]] = out[again]
        at[which[again]] = points[again]
    return out


def _measures(cs: CoupledScene, scene) -> tuple[np.ndarray, np.ndarray, float]:
    """Of :func:`_continuum`'s cells: their measures (C,) [m² or m³], which are continuum
    (not layer) (C,) bool; the zone's and layer's measure [m² or m³] (kept with them)."""
    cells = _continuum(cs, scene)[0]
    if len(_CONTINUUM) == 3:
        from mca_fem.fem.regroup import cell_group_of

        geo = cs.geo_whole
        x = geo.mesh.geometry.x[:, : geo.dim][geo.mesh.geometry.dofmaps[0]]
        vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / math.factorial(geo.dim)
        layer = cell_group_of(geo)[cells] == geo.groups[scene.mca.layer][1]
        held = float(vol.sum() - vol[cells].sum() + vol[cells][layer].sum())
        _CONTINUUM.append((vol[cells], ~layer, held))
    return _CONTINUUM[3]


def continuum_tree(cs: CoupledScene, scene):
    """The k-d tree (scipy cKDTree) of the centres [m] of the whole mesh's cells outside the
    zone (the continuum and the layer: the cells the triggers may flag), kept per coupled
    scene as the full check keeps it (:func:`_continuum`)."""
    return _continuum(cs, scene)[2]


def _near_tree(points: np.ndarray, tree, radius: float) -> np.ndarray:
    """Indices (sorted, unique) of the centres of ``tree`` (a k-d tree) within ``radius`` [m]
    of any point (:func:`_near` with the centres' tree kept)."""
    if points.shape[0] == 0:
        return np.zeros(0, np.int64)
    from scipy.spatial import cKDTree

    pairs = tree.sparse_distance_matrix(cKDTree(points), radius, output_type="ndarray")
    return np.unique(pairs["i"]).astype(np.int64)


#: (weak reference to the coupled scene, zone name, (cells, centres)) of the last one asked
_CONTINUUM: list = []


def _continuum(cs: CoupledScene, scene) -> tuple:
    """(:func:`_fe_cells`, their centres (C, dim) [m], the centres' k-d tree) of ``cs``, kept
    while ``cs`` lives (a growth event builds a new coupled scene: built again)."""
    import weakref

    from scipy.spatial import cKDTree

    if _CONTINUUM and _CONTINUUM[0]() is cs and _CONTINUUM[1] == scene.mca.zone:
        return _CONTINUUM[2]
    cells = _fe_cells(cs, scene)
    centres = _cell_centres(cs.geo_whole)[cells]
    value = (cells, centres, cKDTree(centres))
    _CONTINUUM[:] = [weakref.ref(cs), scene.mca.zone, value]
    return value


def whole_automata(cs: CoupledScene, with_damage: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Positions (N, dim) [m], velocities (N, dim) [m/s] and damage (N,) of every automaton
    in global order (gathered on every rank under MPI; collective; serial without damage:
    None)."""
    mca = cs.mca
    if cs.fe.model.mesh.comm.size == 1:
        return mca.state.x, mca.state.v, mca.damage() if with_damage else None
    return mca.gather("x"), mca.gather("v"), mca.damage()


def _fe_cells(cs: CoupledScene, scene) -> np.ndarray:
    """Local cells of the whole mesh outside the zone (the continuum and the layer)."""
    from mca_fem.fem.regroup import cell_group_of

    geo = cs.geo_whole
    tag = cell_group_of(geo)
    return np.flatnonzero(tag != geo.groups[scene.mca.zone][1])


#: the largest FE cell size of a moved layer, in automaton diameters, unless the first layer's
#: cells are larger: inside the handshake's range (h/d ≤ 4 without a warning), and a cell
#: refined once from just above it leaves children of ≥ 1.5 d, whose stable step is above the
#: automata's (P1 cells of 0.6 d, children of two refinements to 2 d, cut the main job's step
#: to 0.66 of the automata's; with 3 d: 872 FE steps against the all-MCA run's 823, and 10
#: growth events instead of 16; docs/coupling.md)
LAYER_H_OVER_D = 3.0


def _target_size(scene, cs: CoupledScene) -> float:
    """The largest FE cell size [m] the moved layer may have: the first layer's own size, or
    :data:`LAYER_H_OVER_D` automaton diameters if larger."""
    return max(cs.layer_h, LAYER_H_OVER_D * 2.0 * scene.mca.radius) * (1.0 + 1e-9)


def _refined_for(geo: Geometry, c, add: np.ndarray, width: float, h_max: float,
                 rounds: int = 6) -> tuple[Geometry, int, tuple[np.ndarray, np.ndarray]]:
    """The mesh refined (dolfinx's refinement of marked cells) until every cell of the grown
    zone's new layer is at most ``h_max`` [m]; returns (geometry, the number of refinement
    rounds, :func:`~mca_fem.coupling.zone_regroup.new_groups` on it). GrowthError when
    ``rounds`` do not suffice."""
    from mca_fem.fem.refine import cell_sizes, refine_cells

    for k in range(rounds + 1):
        h = cell_sizes(geo)
        split = NewZone(geo, c.zone, c.layer, add)
        zone_cells, layer_cells = split.groups([width])[0]
        if not np.any(h[layer_cells] > h_max):
            return geo, k, (zone_cells, layer_cells)
        if k == rounds:
            break
        # every coarse cell within the layer's width and two target sizes of the new zone:
        # the closure's coarse neighbours then stay outside the layer
        _, band = split.groups([width + 2.0 * h_max])[0]
        marked = np.zeros(h.size, bool)
        marked[add] = True
        geo, parent = refine_cells(geo, band[h[band] > h_max])
        add = np.flatnonzero(marked[parent])  # the children of the cells to add
    raise GrowthError(f"the layer would move into cells coarser than {h_max:.4g} m after "
                      f"{rounds} refinements")


@dataclass(frozen=True)
class GrowthEvent:
    """One growth event, as the geometry saw it: the cells that join the zone (local cells of
    the whole mesh before the event) (n,) int64, the layer's width [m] and the largest FE cell
    size the moved layer may have [m]."""

    cells: np.ndarray
    width: float
    h_max: float


@dataclass
class GrowthBuild:
    """How the last growth event built its coupled scene: the multi-rate step it continued
    (``k``, FE step ``dt`` [s]), the automata state it started from (the old automata carried
    over, the new ones in the continuum's state) and the slot capacity of its model;
    ``sites``: where the model extended the old one (:func:`grow`), the model's sites in its
    order, as (x0 (N, dim) [m], mid (N,) int32, number of body automata, automata per
    projectile (n_proj,) int64), for a restart to rebuild the same order; None where the
    zone was filled again (the fill's order)."""

    k: int
    dt: float
    state: object
    capacity: int
    sites: tuple | None = None


def grown_geometry(geo: Geometry, c, event: GrowthEvent) -> tuple[Geometry, int]:
    """The whole mesh with the zone and layer groups after ``event`` (``c``: the scene's
    MCASettings: the group names), refined first where the moved layer would be coarser than
    ``event.h_max``; returns (geometry, refinement rounds). Deterministic: a restart replays the
    events of a run on its first mesh and gets the same mesh."""
    from mca_fem.fem.regroup import with_cell_groups

    geo, refined, (zone_cells, layer_cells) = _refined_for(geo, c, event.cells, event.width,
                                                          event.h_max)
    if layer_cells.size == 0:
        raise GrowthError(f"the zone would take the whole body ({zone_cells.size} cells): no "
                          "cell is left for the handshake layer; run the scene all automata "
                          "(mode mca), or with a larger body, a smaller mca.grow_margin or "
                          "more frequent checks (output.energy_every)")
    return with_cell_groups(geo, {c.layer: layer_cells, c.zone: zone_cells}), refined


#: support kinds whose face is not converted to automata: a face the continuum drives
#: (velocity, rotation) would pass its drive from the FE nodes to a band of automata mid-run
DRIVEN = ("velocity", "rotation")


def _zone_face(geo: Geometry, zone: str, boundary: str) -> float:
    """The measure [m or m²] of the facets of group ``boundary`` on cells of group ``zone``."""
    import dolfinx.mesh as dm

    from mca_fem.fem.regroup import cell_group_of

    tdim, mesh = geo.dim, geo.mesh
    _, facets = geo.entities(boundary)
    if facets.size == 0:
        return 0.0
    mesh.topology.create_connectivity(tdim - 1, tdim)
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    in_zone = cell_group_of(geo) == geo.groups[zone][1]
    on = in_zone[f2c.array[f2c.offsets[facets]]]  # (a boundary facet has one cell)
    if not on.any():
        return 0.0
    x = mesh.geometry.x[dm.entities_to_geometry(mesh, tdim - 1, facets[on].astype(np.int32))]
    x = x[:, :, :tdim]
    edge = x[:, 1:] - x[:, :1]
    size = (np.linalg.norm(edge[:, 0], axis=1) if tdim == 2
            else 0.5 * np.linalg.norm(np.cross(edge[:, 0], edge[:, 1]), axis=1))
    return float(size.sum())


def check_supports(old: Geometry, new: Geometry, scene, t: float, ranks: int = 1) -> None:
    """GrowthError naming the support's group when the grown zone ``new`` (whole geometries,
    before and after the event) takes more of a face that cannot be converted than ``old``
    did: a driven support (:data:`DRIVEN`), or under MPI (``ranks`` > 1) a support with a
    free spin (the automata's free spin is serial only). A fixed support is converted: the
    automata on it are held as an all-automata run holds them (the main job's zone reaches its
    held bottom face). ``t`` [s]: the run's time, for the message."""
    c = scene.mca
    for sup in scene.supports:
        name = sup.boundary
        if name not in new.groups or new.groups[name][0] != new.dim - 1:
            continue
        why = (f"kind {sup.kind!r}: the drive would pass from the continuum's nodes to the "
               "automata mid-run" if sup.kind in DRIVEN else
               "spin 'free': the automata's free spin is not available under mpiexec"
               if ranks > 1 and sup.spin == "free" else None)
        if why is None:
            continue
        before, after = _zone_face(old, c.zone, name), _zone_face(new, c.zone, name)
        if after > before * (1.0 + 1e-9) + 1e-15:
            raise GrowthError(
                f"the zone would reach the support on {name!r} at t = {t:.6g} s ({why}; "
                f"{after:.4g} m{'' if new.dim == 2 else '²'} of its face in the zone against "
                f"{before:.4g} before): a face that cannot be converted to automata. Stopped "
                f"before the growth event, with a checkpoint: move the first zone "
                f"(mca.zone) or the support apart, or set mca.grow = false")


def agreed(comm, fn):
    """``fn()`` on every rank of ``comm``; a GrowthError on any rank is raised on every rank
    with the lowest failing rank's message (collective under MPI, so that no rank goes on into
    the rebuild's collectives while another stops). Serial: ``fn()``."""
    if comm.size == 1:
        return fn()
    out, err = None, None
    try:
        out = fn()
    except GrowthError as e:
        err = str(e)
    errs = [e for e in comm.allgather(err) if e is not None]
    if errs:
        raise GrowthError(errs[0])
    return out


def gathered_state(cs: CoupledScene, scene):
    """(whole automata model, whole automata state, whole continuum) of a distributed coupled
    scene on every rank, in a serial run's layout: the automata by
    :func:`mca_fem.mca.whole_state.whole_state`, the continuum's nodal state on the whole FE
    region of ``cs.geo_whole`` (:func:`mca_fem.coupling.fe_whole.gather_fe`; collective)."""
    from mca_fem.coupling.fe_whole import gather_fe
    from mca_fem.fem.geometry import restrict
    from mca_fem.mca.whole_state import whole_state

    geo = cs.geo_whole
    fe_names = sorted(n for n, (d, _) in geo.groups.items()
                      if d == geo.dim and n != scene.mca.zone)
    model, state = whole_state(cs.mca)
    return model, state, gather_fe(cs.fe, restrict(geo, fe_names))


def _limits_proving(scene, dt: float):
    """The continuum's limits of a rebuild that continues the FE step ``dt`` [s]: proven
    lower bounds that cover it, no eigen-solve (:func:`mca_fem.fem.stable.proving_step`: the
    same decisions); with element groups (``mca.fine_ratio``: the first step is taken from the
    limits themselves) the eigen-solve's, as before."""
    import contextlib

    from mca_fem.fem.stable import proving_step

    return contextlib.nullcontext() if scene.mca.fine_ratio is not None else proving_step(dt)


#: a growth event extends the automata model by the grown zone's new sites (the old automata
#: in their order, :func:`~mca_fem.runner.automata_setup.extended_body_model`) where it can;
#: False: the zone is filled again (the fill's order), as before (tests compare the two)
EXTEND = True


def _coupled_energy(cs: CoupledScene) -> float:
    e = cs.coupler.energies()
    return e["fe_kinetic"] + e["mca_kinetic"] + e["fe_strain"] + e["mca_elastic"]


def grow(cs: CoupledScene, scene, add: np.ndarray, checkpoint_dir: Path) -> CoupledScene:
    """The coupled scene of ``cs`` with the cells ``add`` (local cells of the whole mesh)
    converted to automata, continuing ``cs``'s state (module docstring). GrowthError (before
    any rebuild, on every rank alike) when the grown zone would take the whole body, reach a
    support that cannot be converted (:func:`check_supports`) or the layer would leave the
    handshake's size limits."""
    from dataclasses import replace

    from mca_fem.coupled_run import Carry, build_coupled
    from mca_fem.coupling.fe_sample import sample_vector_p1
    from mca_fem.coupling.fe_transfer import carry_fe_state
    from mca_fem.fem.distribute import distribute
    from mca_fem.mca.conversion import adopt_affine_state
    from mca_fem.mca.remap import carry_state

    t0 = time.perf_counter()
    geo, c = cs.geo_whole, scene.mca
    old_cp, old_mca, old_fe = cs.coupler, cs.mca, cs.fe
    comm = old_fe.model.mesh.comm
    before = _coupled_energy(cs)
    event = GrowthEvent(np.asarray(add, np.int64), cs.zone.width_min, _target_size(scene, cs))
    grown, refined = agreed(comm, lambda: grown_geometry(geo, c, event))
    agreed(comm, lambda: check_supports(geo, grown, scene, old_mca.state.t, comm.size))
    if comm.size == 1:
        old_model, old_state = old_mca.model, old_mca.state
        sampled, fields = old_fe.model, [old_fe.state.u, old_fe.state.v]

        def fe_state(fe):
            carry_fe_state(old_fe, fe)
    else:  # the old automata and continuum gathered whole on every rank
        from mca_fem.coupling.fe_whole import carry_fe_state_whole

        old_model, old_state, sampled = gathered_state(cs, scene)
        fields = [sampled.fields["u"], sampled.fields["v"]]

        def fe_state(fe):
            carry_fe_state_whole(sampled, old_fe, fe)
    added = {}

    def body(scene_, geo_w, names, materials):
        # the old automata in their order, the grown zone's new sites behind them, then the
        # projectiles (None: another lattice or layout, the zone filled again)
        from mca_fem.runner.automata_setup import extended_body_model

        ext = extended_body_model(scene_, geo_w, names, materials, old_model, cs.n_body,
                                  cs.projectiles)
        if ext is None:
            return None
        added["index"] = ext.index
        counts = np.array([ext.proj.index[k].size for k in ext.proj.names], np.int64)
        added["sites"] = (np.asarray(ext.model.x0), ext.model.mid, ext.n_body, counts)
        return ext.model, ext.n_body, ext.proj

    def mca_state(model):
        # the old automata as they were, the new ones in the continuum's state; every force
        # pass from here on sees no orientation increment (rot_prev = rot: the state just
        # after a force evaluation; the next drift sets rot_prev again)
        region = carry_state(old_model, old_state, model, added.get("index"))
        region.state.rot_prev[:] = region.state.rot
        new = region.new
        if new.size:
            x0 = np.asarray(region.model.x0)[new]
            (u, v), (gu, gv), _ = sample_vector_p1(sampled, fields, x0)
            adopt_affine_state(region, new, u, v, gu, gv, evaluate=False)
        added["automata"] = int(new.size)
        # what a restart rebuilds this scene from (mca_fem.growth_restart)
        added["state"], added["capacity"] = copy.deepcopy(region.state), region.model.capacity
        return region.model, region.state

    carry = Carry(mca_state, fe_state, old_cp.k, old_cp.dt, cs.mca_crit,
                  body if EXTEND else None)
    try:
        if comm.size == 1:
            with _limits_proving(scene, old_cp.dt):
                new_cs = build_coupled(scene, grown, checkpoint_dir, carry=carry)
        else:  # the grown whole mesh distributed for the continuum, the automata set up whole
            from mca_fem.fem.regroup import cell_group_of

            # every rank a share of the automata's cells (zone and layer) and of the rest
            tag = cell_group_of(grown)
            classes = np.isin(tag, [grown.groups[c.zone][1], grown.groups[c.layer][1]])
            new_cs = build_coupled(scene, distribute(grown, comm, classes), checkpoint_dir,
                                   grown, carry=carry)
    except ValueError as err:
        raise GrowthError(f"the zone cannot grow at t = {old_mca.state.t:.6g} s: {err}") from err
    cp = new_cs.coupler
    cp.step_count, cp.mismatch_drift = old_cp.step_count, old_cp.mismatch_drift
    cp.external_work = old_cp.external_work
    fe = new_cs.fe
    fe.energies = replace(fe.energies, external_work=old_fe.energies.external_work,
                          support_work=old_fe.energies.support_work,
                          absorbed=old_fe.energies.absorbed)
    for shift in ("load_shift0", "support_shift0"):  # the energy book's half-step origins
        if hasattr(cs, shift):
            setattr(new_cs, shift, getattr(cs, shift))
    after = _coupled_energy(new_cs)
    jump = after - before
    new_cs.conversion_energy = cs.conversion_energy + jump
    new_cs.conversions = cs.conversions + 1
    scale = max(abs(before), 1e-300)
    new_cs.conversion_energy_max = max(cs.conversion_energy_max, abs(jump) / scale)
    new_cs.automata_initial, new_cs.mca_crit = cs.automata_initial, cs.mca_crit
    new_cs.zone_outline_initial = cs.zone_outline_initial
    new_cs.refinements = cs.refinements + refined
    new_cs.growth_wall_s = cs.growth_wall_s + time.perf_counter() - t0
    new_cs.growth_log = [*cs.growth_log, event]
    new_cs.growth_build = GrowthBuild(old_cp.k, old_cp.dt, added["state"], added["capacity"],
                                      added.get("sites"))
    return new_cs
