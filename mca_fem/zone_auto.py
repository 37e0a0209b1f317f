"""The first zone from a pre-analysis: ``mca.zone = "auto"`` in coupled mode.

A scene written with its body, supports and impactors only (no zone group) runs coupled: the
zone of automata is chosen by the scene itself, before the run.

1. **Pre-analysis** (:func:`pre_analysis`): the scene as one P1 continuum on a coarse mesh
   (:func:`pre_analysis_size`: ``mca.auto_coarse`` automaton diameters, at most 1.5 radii of a
   projectile; the scene's own mesh when it has that size), with mode ``fem``'s solver
   (:func:`mca_fem.runner.fem_setup.build_fem`): rigid impactors and projectiles act on the
   FE boundary by contact (:mod:`mca_fem.fem.rigid_contact`), to the scene's end time. Every
   time a P wave crosses two of the smallest cells, each cell's strain is judged by its
   material's automata strength criterion exactly as the growth trigger judges it
   (:mod:`mca_fem.zone_strain`: a probe of lattice sites in the cell's affine state), and the
   cell keeps the peak of its **indicator** over time: the largest of :data:`LEVELS` (fractions
   of the strength) its strain passed. The rigid bodies' paths are kept.
2. **The first zone** (:class:`FirstZone`): every point within ``mca.auto_margin`` automaton
   diameters of a cell whose peak indicator reached ``mca.auto_threshold``, and every point
   within the contact margin of a rigid body's path (its contact sites and their
   surroundings). The contact margin is at least the growth's contact trigger distance
   (``mca.grow_margin`` diameters plus a layer cell) plus a cell and a diameter, so that the
   projectile's automata do not make the zone grow at once. The handshake layer is the band
   ``mca.auto_layer`` diameters wide around it.
3. **The mesh made again** (:mod:`mca_fem.zone_auto_mesh`): gmsh meshes the scene's geometry
   with a size field of ``mca.auto_h_over_d`` automaton diameters in the zone and the layer,
   graded to the pre-analysis mesh's own size away from them; the cells are put into the cell
   groups ``auto_zone`` and ``auto_layer`` (the scene gets their materials, from the cell
   groups they were cut from, which must agree).
4. **Outputs**: ``zone_auto.png`` (the peak indicator, the zone and the layer, the contact
   sites) and ``zone_auto.vtu`` (cell fields ``indicator`` and ``zone``: 0 continuum, 1 layer,
   2 zone; ParaView), and the ``zone_auto`` block of summary.json (:func:`prepare`'s facts).
5. The coupled run starts on the new mesh with ``mca.grow`` on.

Serial (the growing zone is serial so far).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.zone_auto_mesh import AUTO_LAYER, AUTO_ZONE

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry
    from mca_fem.scene import Scene

__all__ = ["AUTO", "AUTO_ZONE", "AUTO_LAYER", "LEVELS", "PreAnalysis", "PeakIndicator",
           "FirstZone", "pre_analysis", "pre_analysis_size", "first_zone", "contact_margin",
           "prepare", "record"]

#: the value of ``mca.zone`` that asks for the automatic first zone
AUTO = "auto"
#: the indicator's levels: fractions of the material's automata strength [-]
LEVELS = (0.5, 1.0, 2.0, 4.0)
#: the strain is judged every time a P wave crosses this fraction of the smallest cell
CHECK_CROSSING = 2.0
#: the pre-analysis' element size is at most this many radii of a projectile or rigid ball
CONTACT_RESOLUTION = 1.5
#: criteria without a cheap bound are probed at this many levels above a cell's peak per check
LEVELS_PER_CHECK = 3


@dataclass
class PreAnalysis:
    """What the pre-analysis leaves.

    Attributes:
        indicator: (C,) peak indicator of every cell of the pre-analysis mesh [-] (the largest
            level of ``levels`` its strain passed; 0: none, or a material without strength).
        levels: (L,) the levels judged [-].
        paths: per rigid body, (kind, positions (T, dim) [m], radius [m] or normal (dim,)):
            ``("ball", centres, R)`` or ``("plane", points, normal)``, every step.
        contact_sites: (P, dim) rest positions [m] of the boundary nodes a rigid body pressed.
        steps, checks, probes: FE steps, strain checks and probe patches.
        dt: the FE step [s]; wall_s: the wall time [s].
    """

    indicator: np.ndarray
    levels: np.ndarray
    paths: list
    contact_sites: np.ndarray
    steps: int
    checks: int
    probes: int
    dt: float
    wall_s: float


class PeakIndicator:
    """The peak over time of every cell's indicator (module docstring). At each check a cell is
    probed at every level between its present peak and what its strain could reach (for the
    strain criterion the bound of :func:`mca_fem.zone_strain.strain_bound`; other criteria at
    most :data:`LEVELS_PER_CHECK` levels), all cells and levels in one probe: a strain over a
    level is over every lower one (the criteria are homogeneous of degree one in an elastic
    affine state), so the highest level passed is the cell's new peak.

    Args:
        scene: the scene (materials by cell group, the lattice of ``scene.mca``).
        geo: its mesh; fe: the :class:`~mca_fem.fem.explicit.ExplicitSolver` on it (P1).
        levels: (L,) increasing levels [-].

    Attributes: ``peak`` (C,) [-] (0 below the first level), ``checks``, ``probes``.
    """

    def __init__(self, scene, geo, fe, levels: np.ndarray):
        import dolfinx.mesh as dm

        from mca_fem.fem.regroup import cell_group_of
        from mca_fem.mca.law import strain_calibration
        from mca_fem.zone_strain import BOUND_FACTOR

        dim = geo.dim
        self.scene, self.fe, self.levels = scene, fe, levels
        ncell = geo.mesh.topology.index_map(dim).size_local
        self.cells = np.arange(ncell, dtype=np.int32)
        self.centres = dm.compute_midpoints(geo.mesh, dim, self.cells)[:, :dim]
        names = sorted(n for n, (d, _) in geo.groups.items() if d == dim)
        self.mats = [scene.materials[n] for n in names]
        tag = cell_group_of(geo)[:ncell]
        index = np.full(int(tag.max(initial=0)) + 1, -1, np.int64)
        for k, n in enumerate(names):
            index[geo.groups[n][1]] = k
        self.which = index[tag]
        strong = np.array([getattr(m.strength, "kind", "none") != "none" for m in self.mats])
        # the cheap bound's scale per material (strain criterion): indicator <= scale |A|_2
        scale = np.array([BOUND_FACTOR * strain_calibration(dim, m.nu) / m.strength.eps_crit
                          if s and m.strength.kind == "strain" else np.inf
                          for m, s in zip(self.mats, strong)])
        safe = np.maximum(self.which, 0)
        self.judged = (self.which >= 0) & strong[safe]
        self.scale = scale[safe]
        self.peak = np.zeros(ncell)
        self.next = np.zeros(ncell, np.int64)  # the index of the next level to pass
        self.checks = self.probes = 0

    def check(self) -> None:
        """Judge the continuum's present strain; raise the cells' peaks."""
        from mca_fem.zone_strain import MAX_PROBES, cell_gradients, probe_failing, strain_bound

        self.checks += 1
        c, lv = self.scene.mca, self.levels
        grad = cell_gradients(self.fe, self.cells, self.centres)
        if not np.isfinite(grad).all():
            raise ValueError(f"mca.zone = \"auto\": the pre-analysis went unstable (a "
                             f"non-finite strain at t = {self.fe.state.t:.4g} s)")
        norm = strain_bound(grad)
        bounded = np.isfinite(self.scale)
        # the levels below what the strain could reach: next .. stop - 1
        reach = np.searchsorted(lv, np.where(bounded, self.scale * norm, 0.0), side="left")
        stop = np.where(bounded, reach, np.minimum(self.next + LEVELS_PER_CHECK, lv.size))
        stop = np.where(self.judged & (norm > 0), np.minimum(stop, lv.size), 0)
        cand = np.flatnonzero(stop > self.next)
        if cand.size == 0:
            return
        if cand.size > MAX_PROBES:  # the most strained first
            cand = cand[np.argsort(-norm[cand], kind="stable")[:MAX_PROBES]]
        count = stop[cand] - self.next[cand]
        cell = np.repeat(cand, count)
        level = self.next[cell] + np.arange(cell.size) - np.repeat(np.cumsum(count) - count,
                                                                   count)
        scaled = grad[cell] / lv[level][:, None, None]
        hit = probe_failing(self.mats, self.which[cell], scaled, c.packing, c.radius, 1.0,
                            c.c_moment)
        self.probes += int(cell.size)
        best = np.full(self.peak.size, -1, np.int64)
        np.maximum.at(best, cell[hit], level[hit])
        up = np.flatnonzero(best >= 0)
        self.peak[up] = lv[best[up]]
        self.next[up] = best[up] + 1


def _levels(threshold: float) -> np.ndarray:
    return np.unique(np.r_[np.asarray(LEVELS, float), float(threshold)])


def _clear_projectiles(scene: Scene, geo: Geometry) -> Scene:
    """``scene`` with each projectile's ball clear of the mesh: a projectile of automata is
    placed against the lattice, whose outer row may stand a fraction of r proud of the mesh
    boundary, so that its ball of radius R can reach into the mesh; the pre-analysis' ball is
    then shrunk to clear the nearest node by 1e-9 of the body's size."""
    x = geo.mesh.geometry.x[:, : geo.dim]
    tol = 1e-9 * float(np.ptp(x, axis=0).max())
    out = []
    for p in scene.projectiles:
        near = float(np.linalg.norm(x - np.asarray(p.center), axis=1).min())
        out.append(p if near - p.radius > tol else replace(p, radius=near - tol))
    return replace(scene, projectiles=tuple(out))


def pre_analysis(scene: Scene, geo: Geometry, threshold: float = 1.0) -> PreAnalysis:
    """Run ``scene`` as one continuum on its loaded mesh ``geo`` to the end time, rigid bodies
    by contact (a projectile's ball shrunk where it reaches into the mesh), and keep each
    cell's peak indicator (module docstring; the levels include ``threshold`` [-]).
    ValueError when the scene's materials differ in (E, nu, rho)."""
    from mca_fem.fem.refine import cell_sizes
    from mca_fem.runner.fem_setup import build_fem, check_fem_scene

    t0 = time.perf_counter()
    try:
        check_fem_scene(scene)
    except ValueError as err:
        raise ValueError(f"mca.zone = \"auto\": the pre-analysis runs the scene as one "
                         f"continuum: {err}") from None
    with warnings.catch_warnings():  # what mode fem leaves out is the pre-analysis' design
        warnings.simplefilter("ignore")
        fe = build_fem(_clear_projectiles(scene, geo), geo)
    judge = PeakIndicator(scene, geo, fe, _levels(threshold))
    contact = fe.contacts[0] if fe.contacts else None
    bodies = [] if contact is None else contact.bodies
    n_steps = max(1, int(math.ceil(scene.end_time / fe.dt * (1.0 - 1e-12))))
    c_p = max(m.c_p for m in scene.materials.values())
    every = max(1, int(CHECK_CROSSING * float(cell_sizes(geo).min()) / (c_p * fe.dt)))
    track = np.zeros((n_steps + 1, len(bodies), geo.dim))
    pressed = None
    if contact is not None:
        track[0] = contact.position
        pressed = np.zeros(contact.nodes.X.shape[0], bool)
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # the probes are small models: one thread, never spinning
    try:
        for k in range(1, n_steps + 1):
            fe.step(1)
            if contact is not None:
                track[k] = contact.position
                pressed |= contact.nodes.g.min(axis=1, initial=0.0) < 0.0
            if k % every == 0 or k == n_steps:
                judge.check()
    finally:
        numba.set_num_threads(threads)
    paths = [("ball", track[:, j], b.radius) if b.shape == "ball" else
             ("plane", track[:, j], np.asarray(b.normal)) for j, b in enumerate(bodies)]
    sites = contact.nodes.X[pressed] if contact is not None else np.zeros((0, geo.dim))
    return PreAnalysis(judge.peak, judge.levels, paths, sites, n_steps, judge.checks,
                       judge.probes, fe.dt, time.perf_counter() - t0)


def pre_analysis_size(scene: Scene) -> float:
    """The pre-analysis' element size [m]: ``mca.auto_coarse`` automaton diameters, at most
    :data:`CONTACT_RESOLUTION` radii of the smallest projectile or rigid ball (the contact's
    stress field must be resolved: on the quick plate at 2 R no cell reached its strength, at
    1.5 R the contact's cells passed it twice over)."""
    radii = [p.radius for p in scene.projectiles]
    radii += [b.radius for b in scene.impactors if hasattr(b, "radius")]
    h = scene.mca.auto_coarse * 2.0 * scene.mca.radius
    return min([h] + [CONTACT_RESOLUTION * r for r in radii])


def contact_margin(scene: Scene) -> float:
    """The first zone's margin around the rigid bodies' paths [automaton diameters]: at least
    ``mca.auto_margin``, and beyond the growth's contact trigger (``mca.grow_margin`` plus a
    layer cell) by one cell and one diameter."""
    c = scene.mca
    return max(c.auto_margin, c.grow_margin + 2.0 * c.auto_h_over_d + 1.0)


class FirstZone:
    """The first zone as a region of space: :meth:`distance` is the signed distance [m] to its
    edge (≤ 0 inside) of points within the body.

    Args:
        geo: the pre-analysis mesh; flagged: (C,) bool, its cells over the threshold.
        paths: :attr:`PreAnalysis.paths`.
        margin: how far the zone reaches beyond the flagged cells [m].
        margin_contact: how far beyond the rigid bodies' paths [m].
    """

    def __init__(self, geo: Geometry, flagged: np.ndarray, paths: list, margin: float,
                 margin_contact: float):
        self.mesh, self.flagged = geo.mesh, np.asarray(flagged, bool)
        self.facets = _region_facets(geo, self.flagged)
        self.paths, self.margin, self.margin_contact = paths, margin, margin_contact

    @property
    def empty(self) -> bool:
        """True when nothing was flagged and no rigid body acts."""
        return not self.flagged.any() and not self.paths

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance [m] of the points (N, dim) to the zone's edge."""
        return np.minimum(self._to_flagged(points) - self.margin,
                          self._to_paths(points) - self.margin_contact)

    def _to_flagged(self, points: np.ndarray) -> np.ndarray:
        from mca_fem.coupling.cells import locate_cells
        from mca_fem.coupling.zones import distance_to_facets

        out = np.full(points.shape[0], np.inf)
        if not self.flagged.any():
            return out
        cell = locate_cells(self.mesh, points)
        inside = (cell >= 0) & self.flagged[np.maximum(cell, 0)]
        out[inside] = 0.0
        rest = np.flatnonzero(~inside)
        if rest.size:
            out[rest] = distance_to_facets(points[rest], self.facets)
        return out

    def _to_paths(self, points: np.ndarray) -> np.ndarray:
        from scipy.spatial import cKDTree

        out = np.full(points.shape[0], np.inf)
        for kind, where, shape in self.paths:
            if kind == "ball":  # the distance to the swept ball
                d = cKDTree(where).query(points, k=1)[0] - shape
            else:  # a half-space behind the face: its deepest position counts
                d = points @ shape - float(np.max(where @ shape))
            out = np.minimum(out, np.maximum(d, 0.0))
        return out


def _region_facets(geo: Geometry, inside: np.ndarray) -> np.ndarray:
    """Vertex coordinates (F, dim, dim) [m] of the facets of the cells ``inside`` that no
    other such cell shares (the region's edge, the body's boundary included)."""
    import dolfinx.mesh as dm

    tdim, mesh = geo.dim, geo.mesh
    if not inside.any():
        return np.zeros((0, tdim, tdim))
    mesh.topology.create_connectivity(tdim, tdim - 1)
    c2f = mesh.topology.connectivity(tdim, tdim - 1).array.reshape(-1, tdim + 1)
    facets, count = np.unique(c2f[: inside.size][inside].ravel(), return_counts=True)
    edge = facets[count == 1].astype(np.int32)
    nodes = dm.entities_to_geometry(mesh, tdim - 1, edge)
    return mesh.geometry.x[nodes][:, :, :tdim]


def first_zone(scene: Scene, geo: Geometry, pre: PreAnalysis) -> FirstZone:
    """The :class:`FirstZone` of a pre-analysis with the scene's settings."""
    d = 2.0 * scene.mca.radius
    return FirstZone(geo, pre.indicator >= scene.mca.auto_threshold * (1.0 - 1e-12), pre.paths,
                     scene.mca.auto_margin * d, contact_margin(scene) * d)


def _check_source(scene: Scene) -> None:
    """Refuse a geometry gmsh cannot mesh again (a mesh file), before any work."""
    import os

    g = scene.geometry
    if isinstance(g, (str, os.PathLike)) and Path(g).suffix.lower() != ".geo":
        raise ValueError(f"mca.zone = \"auto\" meshes the geometry again around the zone it "
                         f"finds; {str(g)!r} holds a mesh only: give the scene its .geo file "
                         f"or a builder, or name a zone cell group")


def prepare(scene: Scene, geo: Geometry, out: str | Path | None = None
            ) -> tuple[Scene, Geometry, dict]:
    """The automatic first zone of ``scene`` (``mca.zone = "auto"``) on its loaded mesh
    ``geo``: (the scene to run coupled, with ``mca.zone = "auto_zone"``, ``mca.layer =
    "auto_layer"``, their materials and ``mca.grow`` on; its new mesh with those cell groups;
    the facts for summary.json). Writes ``zone_auto.png`` and ``zone_auto.vtu`` into ``out``
    (None: nothing written). ValueError with the reason when it cannot (MPI, a mesh file, a
    pre-analysis that flags nothing, a zone that takes the whole body, materials that differ
    across the zone)."""
    from mca_fem.fem.refine import cell_sizes
    from mca_fem.zone_auto_mesh import auto_groups, coarse_mesh, remesh, write_outputs

    if scene.mca.zone != AUTO:
        raise ValueError(f"prepare: the scene's mca.zone is {scene.mca.zone!r}, not \"auto\"")
    if geo.comm.size > 1:
        raise ValueError(f"mca.zone = \"auto\": the automatic zone (and the growth it starts) "
                         f"runs on one rank only so far, this run has {geo.comm.size} MPI "
                         f"ranks; run the scene serially, or name a zone cell group")
    _check_source(scene)
    t0 = time.perf_counter()
    c = scene.mca
    d = 2.0 * c.radius
    h_pre = pre_analysis_size(scene)
    own = float(np.median(cell_sizes(geo)))
    # the scene's own mesh when its size is the pre-analysis' within 25 % (either way)
    same = h_pre / 1.25 <= own <= 1.25 * h_pre
    coarse = geo if same else coarse_mesh(scene.geometry, geo, h_pre)
    pre = pre_analysis(scene, coarse, c.auto_threshold)
    zone = first_zone(scene, coarse, pre)
    if zone.empty:
        raise ValueError(f"mca.zone = \"auto\": the pre-analysis found no cell over "
                         f"mca.auto_threshold = {c.auto_threshold:g} of its strength (peak "
                         f"indicator {pre.indicator.max(initial=0.0):g}) and the scene has no "
                         f"impactor or projectile: there is nothing to fill with automata; "
                         f"lower mca.auto_threshold, or run the scene in mode 'fem'")
    t1 = time.perf_counter()
    fine = remesh(scene.geometry, geo, zone, c.auto_h_over_d * d, c.auto_layer * d)
    fine, material, counts = auto_groups(fine, zone, c.auto_layer * d, scene.materials)
    t2 = time.perf_counter()
    auto_scene = replace(
        scene, materials={**scene.materials, AUTO_ZONE: material, AUTO_LAYER: material},
        mca=replace(c, zone=AUTO_ZONE, layer=AUTO_LAYER, grow=True))
    facts = {
        "threshold": c.auto_threshold, "margin_d": c.auto_margin,
        "contact_margin_d": contact_margin(scene), "layer_d": c.auto_layer,
        "h_over_d": c.auto_h_over_d, "levels": pre.levels.tolist(),
        "pre_analysis": {"cells": int(pre.indicator.size), "h_m": float(np.median(
                             cell_sizes(coarse))), "own_mesh": coarse is geo, "steps": pre.steps,
                         "dt_s": pre.dt, "checks": pre.checks, "probes": pre.probes,
                         "wall_s": pre.wall_s},
        "indicator_max": float(pre.indicator.max(initial=0.0)),
        "flagged_cells": int(zone.flagged.sum()), "contact_sites": int(len(pre.contact_sites)),
        **counts, "remesh_wall_s": t2 - t1, "files": [],
    }
    if out is not None:
        facts["files"] = write_outputs(Path(out), fine, coarse, pre, auto_scene)
    t3 = time.perf_counter()
    facts["output_wall_s"] = t3 - t2
    facts["wall_s"] = t3 - t0
    return auto_scene, fine, facts


def record(result, facts: dict, root: bool = True) -> None:
    """Put the ``zone_auto`` block (:func:`prepare`'s facts, ``coupled_wall_s``: the coupled
    run's own wall time, set-up and stepping without the preparation [s], and over it
    ``fraction_of_run``: the whole preparation's wall time, ``pre_analysis_fraction``: the
    pre-analysis' alone) into the coupled run's ``result.summary`` and its summary.json
    (written again by ``root``)."""
    import json

    from mca_fem.io.atomic import atomic_write_text
    from mca_fem.runner.folder import SUMMARY

    s = result.summary
    own = float(s.get("setup_s", 0.0)) + float(s.get("wall_s", 0.0)) - facts["wall_s"]
    share = (lambda t: t / own) if own > 0 else (lambda t: float("nan"))  # noqa: E731
    facts = dict(facts, coupled_wall_s=own, fraction_of_run=share(facts["wall_s"]),
                 pre_analysis_fraction=share(facts["pre_analysis"]["wall_s"]))
    s["zone_auto"] = facts
    if root:
        atomic_write_text(Path(result.out) / SUMMARY, json.dumps(s, indent=2) + "\n")
