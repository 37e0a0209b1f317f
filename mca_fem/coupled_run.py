"""A scene in ``coupled`` mode: automata in the MCA zone and its handshake layer, a P1 continuum
in the layer and beyond, stepping together (``run(scene, mode="coupled")``).

Set-up (the groups are named by ``scene.mca``: ``zone`` and ``layer``, default 'handshake'):

1. the continuum is the mesh without the zone cells (:func:`mca_fem.fem.geometry.restrict`),
   with the one material of its cell groups (which must agree);
2. the automata fill the zone and the layer (plus the scene's projectiles); the layer's
   automata take the layer group's material without its fracture criterion unless
   ``mca.layer_breakable``;
3. supports and loads act on the FE region where their boundary group has FE facets, and on
   the pure-zone automata (outside the FE mesh) near the group's facets; rigid punches and
   projectiles meet the automata only;
4. the weights α (FE) and 1 − α (automata) ramp across the layer
   (:class:`mca_fem.coupling.zones.GroupZone`), the overlap automata are tied to the FE
   velocity field (strong constraint), and :class:`mca_fem.coupling.MultiRateSolver` steps the
   FE at its own stable step with the automata subcycled k times.

Checks: a layer narrower than two automaton diameters, or an FE size in the layer outside
[d/2, 8 d] (d = 2 r), is refused with the numbers; h/d above 4 draws a warning.

Energy book (``energy.csv``): the coupled half-step kinetic and stored energies of both regions,
the automata's dissipation (broken pairs, plasticity, friction, clipping), the work of the
supports, loads and punches of both regions; ``residual`` = what is left over. A pair broken
next to an overlap automaton (a crack reaching the layer) draws one warning and is reported in
``summary.json``; the run goes on.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np


__all__ = ["CoupledScene", "build_coupled", "subcycling", "coupled_book", "layer_cracks",
           "finite_state", "coupler_file", "save_coupled_checkpoint", "LayerCrackWarning"]

#: FE size / automaton diameter in the layer: warn above, refuse outside [MIN, MAX]
H_OVER_D_WARN, H_OVER_D_MAX, H_OVER_D_MIN = 4.0, 8.0, 0.5
#: the layer must be at least this many automaton diameters wide
MIN_LAYER_DIAMETERS = 2.0


class LayerCrackWarning(UserWarning):
    """A crack reached the handshake layer (pairs broken next to automata tied to the FE)."""


class CoupledScene:
    """The built coupled scene.

    Attributes:
        coupler: :class:`mca_fem.coupling.MultiRateSolver`.
        geo_fe: the FE region's Geometry; zone: the :class:`GroupZone`.
        groups: boundary name -> zone automata under a support/load.
        totals: load totals on automata (as in ``mca`` mode).
        projectiles: :class:`mca_fem.projectiles.ProjectileSet`; n_body: body automata.
        layer_h: mean FE cell size in the layer [m].
        geo_whole: the whole scene's Geometry on this rank (the zone and layer by their cell
            groups), from which a growing zone is rebuilt.
        conversion_energy: the energy [J; J/m in 2D] the zone's growth changed the coupled
            measure by, summed over the conversions (a line of the energy book).
        conversions: the number of growth events so far.
        automata_initial: the automata of the first zone (before any growth).
        zone_outline_initial: the first zone's boundary facets (F, dim, dim) [m] (the inner
            edge of its layer), kept through growth for the damage picture.
    """

    def __init__(self, coupler, geo_fe, zone, groups, totals, projectiles, n_body, layer_h,
                 geo_whole=None):
        self.coupler, self.geo_fe, self.zone = coupler, geo_fe, zone
        self.groups, self.totals, self.projectiles = groups, totals, projectiles
        self.n_body, self.layer_h, self.geo_whole = n_body, layer_h, geo_whole
        self.conversion_energy, self.conversions = 0.0, 0
        # (the whole region's count: a distributed region's model holds the rank's part)
        self.conversion_energy_max = 0.0
        self.automata_initial = coupler.mca.whole_model.n
        self.mca_crit = coupler.mca.dt_crit  # the automata's unweighted limit [s]
        self.refinements, self.growth_wall_s = 0, 0.0  # mesh refinements, growth time [s]
        self.zone_outline_initial = zone.inner
        self.growth_log: list = []  # the growth events so far (zone_growth.GrowthEvent)
        self.growth_build = None  # how the last one built this scene (zone_growth.GrowthBuild)
        self.resume_origin: dict | None = None  # a restarted grown run's record origins

    @property
    def fe(self):
        return self.coupler.fe

    @property
    def mca(self):
        return self.coupler.mca


def _fe_material(scene, fe_names: list[str]):
    mats = {n: scene.materials[n] for n in fe_names}
    first = next(iter(mats.values()))
    same = all((m.E, m.nu, m.rho) == (first.E, first.nu, first.rho) for m in mats.values())
    if not same:
        raise ValueError(f"mode 'coupled': the continuum cell groups {sorted(mats)} must share "
                         f"one elastic material (E, nu, rho), got "
                         f"{ {n: (m.E, m.nu, m.rho) for n, m in mats.items()} }")
    return first.with_(strength=None)


def _cell_size(geo, name: str) -> float:
    """Mean cell diameter (longest edge) [m] of cell group ``name``."""
    import dolfinx.mesh as dm

    _, cells = geo.entities(name)
    x = geo.mesh.geometry.x[dm.entities_to_geometry(geo.mesh, geo.dim, cells.astype(np.int32))]
    x = x[:, :, : geo.dim]
    nv = x.shape[1]
    edges = [np.linalg.norm(x[:, a] - x[:, b], axis=1) for a in range(nv) for b in range(a)]
    return float(np.max(edges, axis=0).mean())


def _check_sizes(scene, zone, layer_h: float, unsafe: bool = False) -> None:
    """Refuse a layer narrower than 2 d or an FE size outside [d/2, 8 d] (``unsafe``: let
    them through, for stability studies); warn above h/d = 4."""
    d = 2.0 * scene.mca.radius
    if unsafe:
        return
    if zone.width_min < MIN_LAYER_DIAMETERS * d * (1 - 1e-6):
        raise ValueError(
            f"mca.layer: the handshake layer {zone.layer!r} is {zone.width_min:.4g} m wide at "
            f"its narrowest, less than {MIN_LAYER_DIAMETERS:g} automaton diameters "
            f"({MIN_LAYER_DIAMETERS * d:.4g} m for mca.radius = {scene.mca.radius:g} m); "
            f"widen the layer or use smaller automata")
    ratio = layer_h / d
    if not H_OVER_D_MIN <= ratio <= H_OVER_D_MAX:
        raise ValueError(
            f"mca.layer: the FE cells of {zone.layer!r} are {layer_h:.4g} m on average, "
            f"{ratio:.3g} automaton diameters (d = {d:.4g} m); the handshake needs h/d in "
            f"[{H_OVER_D_MIN:g}, {H_OVER_D_MAX:g}]: refine or coarsen the mesh in the layer")
    if ratio > H_OVER_D_WARN:
        warnings.warn(f"mca.layer: FE size / automaton diameter = {ratio:.3g} in "
                      f"{zone.layer!r} (> {H_OVER_D_WARN:g}): the layer reflects short waves; "
                      f"h ≈ d–2d is the design point", stacklevel=3)


def _fe_bcs(scene, geo_fe):
    from mca_fem.runner.fem_setup import fem_records

    present = {n for n, (d, _) in geo_fe.groups.items() if d == geo_fe.dim - 1}
    return [r for r in fem_records(scene) if r.group in present]


@dataclass
class Carry:
    """How a rebuilt coupled scene continues a running one (a grown zone, serial or MPI):
    ``mca_state(model) -> (model, state)`` gives the automata region's model and state,
    ``fe_state(solver)`` puts the continuum's state into the new FE solver, and the multi-rate
    step keeps its ``k`` and FE step ``dt`` [s] unless the continuum's limit fell below ``dt``
    (refined cells: then both follow from the limits again; ``mca_crit``: the automata's
    unweighted limit [s]). ``body(scene, geo_whole, names, materials)``, when given, builds
    the automata model itself (the old model extended by the grown zone's sites:
    :func:`mca_fem.runner.automata_setup.extended_body_model`) as (model, n_body,
    projectiles), or None for :func:`~mca_fem.runner.automata_setup.body_model`'s fill."""

    mca_state: Callable
    fe_state: Callable
    k: int
    dt: float
    mca_crit: float
    body: Callable | None = None


def build_coupled(scene, geo, checkpoint_dir: Path, geo_whole=None, *,
                  unsafe: bool = False, carry: Carry | None = None) -> CoupledScene:
    """Build the coupled solver of ``scene`` on its loaded whole-scene ``geo`` (distributed
    under MPI). ``geo_whole``: the whole mesh on this rank (COMM_SELF) for the automata set-up
    of a distributed run (default ``geo``: serial). ``unsafe``: skip the refusal of a layer
    narrower than two diameters or of an FE size outside [d/2, 8 d] (the stability map's
    explicit unsafe mode, ``mca-fem bench stability``; not offered in scenes). ``carry``: the
    state of a running scene to continue (a grown zone, :mod:`mca_fem.zone_growth`)."""
    from mca_fem.coupling.layer import locate_cells
    from mca_fem.coupling.zones import GroupZone
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import restrict
    from mca_fem.runner.automata_setup import body_model

    c = scene.mca
    geo_w = geo if geo_whole is None else geo_whole
    if c.zone is None:
        raise ValueError("mode 'coupled' needs mca.zone: the cell group of the MCA zone (and "
                         f"mca.layer, default 'handshake', around it); the mesh has "
                         f"{geo.describe_groups()}")
    zone = GroupZone.create(geo_w, c.zone, c.layer)
    layer_h = _cell_size(geo_w, c.layer)
    _check_sizes(scene, zone, layer_h, unsafe)
    cells = sorted(n for n, (d, _) in geo.groups.items() if d == geo.dim)
    fe_names = [n for n in cells if n != c.zone]
    fe_mat = _fe_material(scene, fe_names)
    geo_fe = restrict(geo, fe_names)
    if geo.comm.size > 1:
        _every_rank_has_fe_cells(geo_fe, c)
    geo_fe_w = geo_fe if geo_w is geo else restrict(geo_w, fe_names)
    layer_mat = scene.materials[c.layer]
    if not c.layer_breakable:
        layer_mat = layer_mat.with_(strength=None)
    names, mats = [c.zone, c.layer], {c.zone: scene.materials[c.zone], c.layer: layer_mat}
    built = None if carry is None or carry.body is None else carry.body(scene, geo_w, names,
                                                                        mats)
    model, n_body, proj = body_model(scene, geo_w, names, mats) if built is None else built
    overlap = locate_cells(geo_fe_w.mesh, np.asarray(model.x0)) >= 0
    fe = ExplicitSolver(ElasticModel.create(geo_fe, fe_mat), _fe_bcs(scene, geo_fe),
                        safety=c.safety, internal_force=scene.fem.internal_force)
    parts = (scene, geo_w, geo_fe_w, zone, model, proj, overlap, n_body, fe, checkpoint_dir)
    if geo.comm.size == 1:
        coupler, groups, totals = _serial_coupler(*parts, carry)
    else:
        coupler, groups, totals = _distributed_coupler(*parts, geo, carry)
    return CoupledScene(coupler, geo_fe, zone, groups, totals, proj, n_body, layer_h, geo_w)


def _every_rank_has_fe_cells(geo_fe, c) -> None:
    """ValueError on every rank when some rank holds no continuum cell (collective)."""
    counts = np.array(geo_fe.comm.allgather(geo_fe.mesh.topology.index_map(geo_fe.dim)
                                            .size_local))
    if counts.min() == 0:
        raise ValueError(
            f"mode 'coupled' on {counts.size} MPI ranks: rank(s) "
            f"{np.flatnonzero(counts == 0).tolist()} hold no continuum cell outside the MCA "
            f"zone {c.zone!r} (continuum cells per rank {counts.tolist()}). Use fewer ranks "
            f"or a smaller zone")


def _conditions(mca, scene, geo_w, geo_fe_w, overlap, n_body):
    """Supports, loads and impactors on the automata (those tied to the FE take none)."""
    from mca_fem.coupling.layer import locate_cells
    from mca_fem.runner.automata_setup import apply_impactors, apply_loads, apply_supports

    band = scene.mca.band
    taken = overlap.copy()  # tied to the FE: no condition of their own
    groups = apply_supports(mca, scene, geo_w, band, taken, n_body, optional=True)

    def outside_fe(pts):
        return locate_cells(geo_fe_w.mesh, pts) < 0

    load_groups, totals = apply_loads(mca, scene, geo_w, band, taken, n_body, outside_fe)
    groups.update(load_groups)
    apply_impactors(mca, scene)
    return groups, totals


def _contacts(proj) -> bool | None:
    """The automata's contact search: always with projectiles (they meet the body through
    contact pairs only, a body that cannot break included), else the solver's default (when
    fracture is possible)."""
    return True if proj.names else None


def grown_mca_limit(model, limit: float) -> float:
    """The automata's stable step [s] of a grown zone's ``model`` (unweighted), given the
    first zone's ``limit``. A zone of one material (or of several with no bond between two
    of different elastic constants) keeps it: the lattice's limit does not depend on the
    zone's extent. Bonds between two materials make the limit the body's own eigen-solve
    (:func:`mca_fem.mca.time_step.model_critical_time_step`), which falls as the interface
    grows (docs/theory-mca.md, "Several materials"): it is solved again, and the smaller of
    the two is kept."""
    from mca_fem.mca.time_step import interface_bonds, model_critical_time_step

    if not interface_bonds(model):
        return limit
    return min(limit, model_critical_time_step(model))


def _serial_coupler(scene, geo_w, geo_fe_w, zone, model, proj, overlap, n_body, fe,
                    checkpoint_dir, carry: Carry | None = None):
    from mca_fem.coupling.multirate import MultiRateSolver
    from mca_fem.mca.solver import MCASolver

    c = scene.mca
    if carry is None:
        mca = MCASolver(model, safety=c.safety, checkpoint_dir=checkpoint_dir,
                        contacts=_contacts(proj))
        proj.set_velocities(mca.state.v)
        mca_crit = mca.dt_crit  # unweighted
        k, dt = subcycling(fe.dt_crit, mca_crit, c.safety)
    else:  # the lattice's limit is known: no new eigen-solve
        model, state = carry.mca_state(model)
        k, dt, mca_crit = carry.k, carry.dt, grown_mca_limit(model, carry.mca_crit)
        if dt > fe.dt_crit or mca_crit < carry.mca_crit:  # a smaller limit, a shorter step
            k, dt = subcycling(fe.dt_crit, mca_crit, c.safety)
        mca = MCASolver(model, dt=dt / k, state=state, checkpoint_dir=checkpoint_dir,
                        dt_crit=mca_crit, contacts=_contacts(proj))
        carry.fe_state(fe)
    groups, totals = _conditions(mca, scene, geo_w, geo_fe_w, overlap, n_body)
    coupler = MultiRateSolver.create(fe, mca, zone, k=k, dt=dt, safety=c.safety)
    if coupler.fe.dt_crit < dt:
        # the weighted layer has a smaller limit than the cells alone (the 3D block at h = d:
        # 4.48e-8 s against a step of 4.77e-8 s): step at the safety fraction of it
        k, dt = subcycling(coupler.fe.dt_crit, mca_crit, c.safety)
        coupler = MultiRateSolver(coupler.coupled, k, dt)
        coupler.coupled.dt = dt / k
        coupler.initialise()
    _element_groups(coupler, c, mca_crit)
    return coupler, groups, totals


def _element_groups(coupler, c, mca_crit: float) -> None:
    """Multi-rate with element groups when ``mca.fine_ratio`` is set (the far field at its own
    step); a warning and one FE step when every FE cell falls into the fine group."""
    if c.fine_ratio is None:
        return
    if not coupler.use_element_groups(c.fine_ratio, safety=c.safety, mca_crit=mca_crit):
        warnings.warn(f"mca.fine_ratio = {c.fine_ratio:g}: every FE cell is at most "
                      f"{c.fine_ratio:g} x the height of the layer {c.layer!r}'s tallest cell, "
                      "so there is no far field to step on its own; all cells step with the "
                      "automata (grade the mesh coarser away from the layer, or lower the "
                      "ratio)", UserWarning, stacklevel=2)


def _distributed_coupler(scene, geo_w, geo_fe_w, zone, model, proj, overlap, n_body, fe,
                         checkpoint_dir, geo, carry: Carry | None = None):
    """The coupled solver with the automata distributed by the rank owning their cell of the
    distributed mesh ``geo`` (:mod:`mca_fem.coupling.distributed`): the same steps, weights and
    constraint rows as a serial run. The weights are computed on the whole mesh (every rank),
    put into the whole model before it is distributed. ``carry``: as serially (a grown zone:
    the whole carried state, the same on every rank, is distributed; the per-rank
    accumulators of the automata's energy book stay on rank 0)."""
    from dataclasses import replace

    from mca_fem.coupling.distributed import DistributedConstraint, cell_owners
    from mca_fem.coupling.layer import compute_weights_on
    from mca_fem.coupling.multirate import MultiRateSolver
    from mca_fem.coupling.stepper import CoupledSolver
    from mca_fem.mca.parallel import ParallelMCASolver
    from mca_fem.mca.solver import model_critical_time_step
    from mca_fem.mca.state import initial_state

    c, comm = scene.mca, geo.comm
    if carry is None:
        dt_crit_mca = model_critical_time_step(model)  # unweighted, as the serial run's
        k, dt = subcycling(fe.dt_crit, dt_crit_mca, c.safety)
        state = initial_state(model)
    else:  # the lattice's limit is known: no new eigen-solve
        model, state = carry.mca_state(model)
        k, dt, dt_crit_mca = carry.k, carry.dt, grown_mca_limit(model, carry.mca_crit)
        if dt > fe.dt_crit or dt_crit_mca < carry.mca_crit:  # a smaller limit, a shorter step
            k, dt = subcycling(fe.dt_crit, dt_crit_mca, c.safety)
        state = state.copy()
        if comm.rank != 0:  # summed over the ranks: the whole account on rank 0 only
            from mca_fem.mca.parallel_layout import PER_RANK

            for name in PER_RANK:
                getattr(state, name)[:] = 0.0
    weights = compute_weights_on(geo_fe_w, model, state, zone)
    model = replace(model, wi=weights.wi.copy(), wm=weights.wm.copy())  # the weighted model
    state.wp = np.array(weights.wp, dtype=float)  # a 3D state holds wp only when weighted
    if carry is None:
        proj.set_velocities(state.v)
    owner = cell_owners(geo.mesh, np.asarray(model.x0))
    # an automaton tied to the FE goes with its FE cell (the constraint finds it among the
    # rank's own FE cells): on a zone/layer face the whole mesh may give it the zone's cell
    # of another rank
    tied = np.flatnonzero(overlap)
    owner_fe = cell_owners(fe.model.mesh, np.asarray(model.x0)[tied])
    owner[tied] = np.where(owner_fe >= 0, owner_fe, owner[tied])
    owner[owner < 0] = 0  # outside the mesh (projectiles): rank 0
    counts = np.bincount(owner, minlength=comm.size)
    if counts.min() == 0:
        raise ValueError(
            f"mode 'coupled' on {comm.size} MPI ranks: rank(s) "
            f"{np.flatnonzero(counts == 0).tolist()} own no cell of the MCA zone "
            f"{c.zone!r} or its layer {c.layer!r} (automata per rank {counts.tolist()}); the "
            f"automata go with the FE cell they sit in. Use fewer ranks or a larger zone")
    # the unweighted limit, as a serial run reports it
    mca = ParallelMCASolver(model, comm, dt=dt / k, safety=c.safety, allow_unsafe=True,
                            checkpoint_dir=checkpoint_dir, owner=owner, state=state,
                            dt_crit=dt_crit_mca, contacts=_contacts(proj))
    mca.allow_unsafe = False
    if carry is not None:  # (the distributed layout starts its clock at 0)
        mca.state.t, mca.state.step = state.t, state.step
        carry.fe_state(fe)
    groups, totals = _conditions(mca, scene, geo_w, geo_fe_w, overlap, n_body)
    fe.dt = dt / k
    fe.book_half_step = False  # not in the coupled book: two reductions per FE step saved
    fe.model.alpha.x.array[:] = zone.nodal_alpha(fe.model)
    fe.model.alpha.x.scatter_forward()
    unsafe, fe.allow_unsafe = fe.allow_unsafe, True
    try:
        fe.reassemble()
    finally:
        fe.allow_unsafe = unsafe
    inv_m, inv_j = model.inverse_masses()
    kinematic = mca.gather(mca.constrained.astype(float)) > 0.5
    minv = np.where(fe.mass > 0, 1.0 / np.where(fe.mass > 0, fe.mass, 1.0), 0.0)
    minv[fe.constrained_dofs] = 0.0
    con = DistributedConstraint(fe.model, mca, overlap, np.where(kinematic, 0.0, inv_m),
                                np.where(kinematic, 0.0, inv_j), minv, model.dim)
    cs = CoupledSolver(fe, mca, weights, con, dt / k, record=False)
    cs.initialise()
    coupler = MultiRateSolver(cs, k, dt)
    coupler.initialise()
    if coupler.fe.dt_crit < dt:  # as serially
        k, dt = subcycling(coupler.fe.dt_crit, dt_crit_mca, c.safety)
        coupler = MultiRateSolver(coupler.coupled, k, dt)
        coupler.coupled.dt = dt / k
        coupler.initialise()
    _element_groups(coupler, c, dt_crit_mca)
    return coupler, groups, totals


def subcycling(dt_crit_fe: float, dt_crit_mca: float, safety: float) -> tuple[int, float]:
    """(k, Δt_FE): k = floor(Δt_crit,FE / Δt_crit,MCA) (at least 1) automaton steps per FE
    step, Δt_FE = safety · min(Δt_crit,FE, k Δt_crit,MCA). Rounding k down shortens the FE step
    by less than a factor (k+1)/k instead of adding a whole round of automaton steps (ceil):
    for equal limits k = 1 at the common step, not k = 2 at half of it."""
    k = max(1, int(math.floor(dt_crit_fe / dt_crit_mca * (1 + 1e-12))))
    return k, safety * min(dt_crit_fe, k * dt_crit_mca)


# --------------------------------------------------------------------------- energy


def coupled_book(cs: CoupledScene, initial: float | None) -> dict[str, float]:
    """The energy book [J; J/m in 2D] of the coupled scene (module docstring)."""
    cp = cs.coupler
    e = cp.energies()
    m = cs.mca.energies()
    fe = cs.fe.energies
    # the FE's load work up to t_n, the time of the coupled measure (not its half step); with
    # element groups the coupler books it (the FE solver sees only the coarse kicks)
    if cp.groups is None:
        shift, booked = cs.fe.half_step_external_work(cp.H), fe.external_work
    else:
        shift, booked = cp.half_step_external_work(), cp.external_work
    # the same for the driven supports' work (booked to t_{n+1/2} by the FE solver)
    support_shift = cs.fe.half_step_support_work()
    if initial is None:
        cs.load_shift0, cs.support_shift0 = shift, support_shift
    external = booked + shift - getattr(cs, "load_shift0", 0.0)
    support = fe.support_work + support_shift - getattr(cs, "support_shift0", 0.0)
    book = {"kinetic": e["fe_kinetic"] + e["mca_kinetic"],
            "elastic": e["fe_strain"] + e["mca_elastic"],
            "plastic": m["plastic"], "friction": m["friction"], "broken": m["broken"],
            "clipped": m["clipped"], "absorbed": m["absorbed"] + fe.absorbed,
            "boundary": m["boundary"] + support, "external": m["external"] + external,
            "conversion": cs.conversion_energy}
    book["initial"] = book["kinetic"] + book["elastic"] if initial is None else initial
    book["residual"] = (book["kinetic"] + book["elastic"] + book["plastic"] + book["friction"]
                        + book["broken"] + book["clipped"] + book["absorbed"]
                        - book["boundary"] - book["external"] - book["conversion"]
                        - book["initial"])
    return book


def layer_cracks(cs: CoupledScene) -> int:
    """Broken initial bonds with an end on an overlap automaton."""
    from mca_fem.mca import params as P

    view = cs.mca.snapshot(("st", "nbr"))  # the whole region (gathered when distributed)
    s, model = view.state, view.model
    overlap = cs.coupler.coupled.weights.overlap
    b = model.bonds
    touch = overlap[b[:, 0]] | overlap[b[:, 1]]
    if not touch.any():
        return 0
    cap = model.capacity
    rows = np.repeat(np.arange(model.n), cap)
    linked = (s.st == P.LINKED)
    sel = linked & overlap[rows]
    a, c = rows[sel], s.nbr[sel]
    key_linked = np.unique(np.minimum(a, c) * model.n + np.maximum(a, c))
    keys = b[touch, 0] * model.n + b[touch, 1]
    return int(np.count_nonzero(~np.isin(keys, key_linked)))


# --------------------------------------------------------------------------- checks, checkpoint


def finite_state(cs: CoupledScene) -> bool:
    """Finite positions, velocities and FE displacements on every rank (collective)."""
    from mca_fem.runner.records import any_rank

    s = cs.mca.state
    ok = bool(np.isfinite(s.x).all() and np.isfinite(s.v).all()
              and np.isfinite(cs.fe.state.u.x.array).all())
    return not any_rank(not ok)


COUPLER_FILE = "coupler.npz"


def coupler_file(comm) -> str:
    """The coupler part of a checkpoint: ``coupler.npz``, one per rank under MPI (the FE
    acceleration it holds is the rank's local array)."""
    from mca_fem.io.ranks import rank_part

    return COUPLER_FILE if comm.size == 1 else rank_part(COUPLER_FILE, comm.rank, comm.size).name


def fine_group_facts(cp) -> dict | None:
    """The element groups of the multi-rate step for ``summary.json`` (None: one FE step)."""
    g = cp.groups
    if g is None:
        return None
    return {"fine_cells": g.n_fine_global, "cells": g.n_cells_global,
            "dt_crit_fine_s": g.dt_crit_fine, "dt_crit_coarse_s": g.dt_crit_coarse,
            "fine_step_limit_s": cp.fine_crit}


def save_coupled_checkpoint(cs: CoupledScene, out: Path, stem: str) -> str:
    """The folder ``out/stem``: ``automata.npz`` (the automata, carried constraint force
    included in their forces), ``fe/`` (the FE state) and ``coupler.npz``: the FE acceleration
    with the carried constraint force of the next opening kick (the FE checkpoint recomputes
    only the free one) [m/s^2], the FE step count, the largest drift mismatch and the load work
    the coupler books with element groups [J]."""
    from mca_fem.fem.output import save_checkpoint
    from mca_fem.io.atomic import atomic_path

    folder = out / stem
    folder.mkdir(parents=True, exist_ok=True)
    cs.fe.model.mesh.comm.Barrier()  # the folder exists before any rank writes into it
    cs.mca.save(folder / "automata.npz")
    save_checkpoint(cs.fe, folder / "fe")
    cp = cs.coupler
    with atomic_path(folder / coupler_file(cs.fe.model.mesh.comm)) as tmp, \
            open(tmp, "wb") as fh:
        np.savez(fh, a=cs.fe.state.a.x.array, step_count=cp.step_count,
                 mismatch_drift=cp.mismatch_drift, external_work=cp.external_work)
    return str(folder)
