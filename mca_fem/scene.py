"""Scenes: what to simulate, independent of how (``mca``, ``fem`` or ``coupled`` mode).

A :class:`Scene` is a geometry source (a ``mca_fem.meshes`` builder, a ``.geo``/``.msh`` path),
materials by cell-group name, supports and loads by boundary-group name, impactors, an end time
and output settings. Physical-group names are the contract (docs/physical-groups.md); nothing
refers to gmsh tags. Units SI throughout; 2D is plane strain per metre of thickness.

Checks that need no mesh run when a record is made (``__post_init__``); checks against the
geometry (group names, impactor position) run in :meth:`Scene.check`, which :func:`mca_fem.run`
calls after loading the mesh.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mca_fem.materials import Material
from mca_fem.scene_parts import (LOAD_KINDS, PACKINGS, SUPPORT_KINDS, FEMSettings, FlatPunch,
                                 HistoryLike, Load, MCASettings, MeshBuilder, Notch, Output,
                                 Projectile, RigidBall, Support, finite_number, history_function)

#: what a scene's geometry may be
GeometrySource = MeshBuilder | str | os.PathLike | Callable[[object], None]

__all__ = ["MeshBuilder", "Support", "Load", "FlatPunch", "RigidBall", "Projectile", "MCASettings",
           "FEMSettings", "Output", "Notch",
           "Scene",
           "history_function", "HistoryLike", "GeometrySource", "SUPPORT_KINDS", "LOAD_KINDS",
           "PACKINGS", "glass",
           "bar_in_tension", "punch_on_block", "plate_impact", "steel"]


@dataclass(frozen=True)
class Scene:
    """A simulation scene.

    Attributes:
        geometry: a :class:`MeshBuilder`, a ``.geo``/``.msh`` path, or any builder
            ``build(gmsh.model)`` (the last is not serialisable to TOML).
        materials: cell-group name -> :class:`Material`; every cell group of the mesh needs one.
        mca: automaton size and packing (:class:`MCASettings`).
        end_time: simulated time [s], > 0.
        supports, loads: by boundary-group name.
        impactors: rigid flat punches (:class:`FlatPunch`) and rigid balls (:class:`RigidBall`).
        output: :class:`Output`.
        projectiles: deformable projectiles (:class:`Projectile`), automata in modes ``mca``
            and ``coupled``, free rigid bodies in ``fem`` (:mod:`mca_fem.runner.fem_setup`).
        name: label in outputs.
        notch: the geometry's :class:`Notch`, or None; with one, summary.json reports the
            crack path and angle from it (:func:`mca_fem.crack.crack_summary`).
        fem: the continuum's :class:`FEMSettings` (formulation linear or corotational).
    """

    geometry: GeometrySource
    materials: Mapping[str, Material]
    mca: MCASettings
    end_time: float
    supports: Sequence[Support] = ()
    loads: Sequence[Load] = ()
    impactors: Sequence[FlatPunch | RigidBall] = ()
    output: Output = field(default_factory=Output)
    name: str = "scene"
    projectiles: Sequence[Projectile] = ()
    notch: Notch | None = None
    fem: FEMSettings = field(default_factory=FEMSettings)

    def __post_init__(self) -> None:
        finite_number("end_time [s]", self.end_time, positive=True)
        if not self.materials:
            raise ValueError("materials must name at least one cell group")
        for key, mat in self.materials.items():
            if not isinstance(mat, Material):
                raise ValueError(f"materials[{key!r}] must be a Material, got {mat!r}")
        for attr, cls in (("supports", Support), ("loads", Load),
                          ("impactors", (FlatPunch, RigidBall)), ("projectiles", Projectile)):
            items = tuple(getattr(self, attr))
            bad = [x for x in items if not isinstance(x, cls)]
            if bad:
                kinds = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
                raise ValueError(f"{attr} must hold {kinds} records, got {bad[0]!r}")
            object.__setattr__(self, attr, items)
        object.__setattr__(self, "materials", dict(self.materials))
        if not isinstance(self.mca, MCASettings):
            raise ValueError(f"mca must be an MCASettings record, got {self.mca!r}")
        if not isinstance(self.fem, FEMSettings):
            raise ValueError(f"fem must be an FEMSettings record, got {self.fem!r}")
        if not isinstance(self.output, Output):
            raise ValueError(f"output must be an Output record, got {self.output!r}")
        if self.notch is not None and not isinstance(self.notch, Notch):
            raise ValueError(f"notch must be a Notch record or None, got {self.notch!r}")
        if isinstance(self.geometry, (str, os.PathLike)):
            suffix = Path(self.geometry).suffix.lower()
            if suffix not in (".geo", ".msh"):
                raise ValueError(f"geometry path {str(self.geometry)!r} must be a .geo or .msh "
                                 "file")
        elif not callable(self.geometry):
            raise ValueError(f"geometry must be a MeshBuilder, a .geo/.msh path or a builder "
                             f"function, got {self.geometry!r}")
        names = [s.boundary for s in self.supports]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"boundary group(s) {dup} have more than one support")

    # ------------------------------------------------------------------ checks on the mesh

    def check(self, geo) -> None:
        """Check the scene against its loaded :class:`mca_fem.fem.geometry.Geometry`: group
        names and dimensions, vector sizes, packing dimension, impactor positions.

        Collective on a distributed mesh: the positions are checked against the whole mesh
        (bounds and minima over every rank's nodes), so that every rank takes the same
        decision and raises the same message (:func:`mca_fem.io.collective.agree`)."""
        from mca_fem.io.collective import agree

        agree(geo.comm, self._check_on, geo)

    def _check_on(self, geo) -> None:
        dim = geo.dim
        cells = sorted(n for n, (d, _) in geo.groups.items() if d == dim)
        facets = sorted(n for n, (d, _) in geo.groups.items() if d == dim - 1)
        found = geo.describe_groups()
        for key in self.materials:
            if key not in cells:
                raise ValueError(f"materials: cell group {key!r} not found in {geo.source}; "
                                 f"the mesh has {found}")
        missing = [c for c in cells if c not in self.materials]
        if missing:
            raise ValueError(f"materials: cell group(s) {missing} of {geo.source} have no "
                             f"material (materials given for {sorted(self.materials)})")
        if self.mca.zone not in (None, "auto") and self.mca.zone not in cells:
            raise ValueError(f"mca.zone: cell group {self.mca.zone!r} not found in "
                             f"{geo.source}; the mesh has {found} (or give \"auto\": the "
                             f"first zone from a pre-analysis)")
        for rec in (*self.supports, *self.loads):
            what = "support" if isinstance(rec, Support) else "load"
            if isinstance(rec, Support) and rec.kind == "rotation":
                if rec.boundary not in facets + cells:
                    raise ValueError(f"support: group {rec.boundary!r} (a boundary or cell "
                                     f"group for a rotation) not found in {geo.source}; the "
                                     f"mesh has {found}")
                if rec.rotation_dim() != dim:
                    raise ValueError(f"support on {rec.boundary!r}: a rotation in {dim}D needs "
                                     f"centre ({dim} numbers) and omega "
                                     f"({'a number' if dim == 2 else '3 numbers'}), got "
                                     f"centre {list(rec.centre)}, omega {rec.omega!r}")
                continue
            if rec.boundary not in facets:
                raise ValueError(f"{what}: boundary group {rec.boundary!r} not found in "
                                 f"{geo.source}; the mesh has {found}")
            vec = rec.velocity if isinstance(rec, Support) else (
                rec.value if rec.kind == "traction" else None)
            if vec is not None and len(vec) != dim:
                raise ValueError(f"{what} on {rec.boundary!r}: vector has {len(vec)} components,"
                                 f" the mesh is {dim}D")
        if self.mca.packing not in PACKINGS[dim]:
            raise ValueError(f"mca.packing {self.mca.packing!r} is not a {dim}D packing; use one "
                             f"of {PACKINGS[dim]}")
        for rec in (*self.impactors, *self.projectiles):
            vec = rec.point if isinstance(rec, FlatPunch) else rec.center
            if len(vec) != dim:
                kind = "projectile" if isinstance(rec, Projectile) else "impactor"
                raise ValueError(f"{kind} {rec.name!r}: vectors have {len(vec)} components, "
                                 f"the mesh is {dim}D")
        if self.notch is not None and len(self.notch.tip) != dim:
            raise ValueError(f"notch.tip {self.notch.tip} has {len(self.notch.tip)} "
                             f"components, the mesh is {dim}D")
        # the checks above read the group names and the scene only (the same on every rank), so
        # every rank reaches the reductions over the whole mesh below
        mesh = _WholeMesh(geo)
        for imp in self.impactors:
            self._check_impactor(imp, mesh)
        for p in self.projectiles:
            self._check_projectile(p, mesh)
        names = [i.name for i in self.impactors] + [p.name for p in self.projectiles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"impactor/projectile name(s) {dup} are used more than once")
        if self.notch is not None:
            self._check_notch(self.notch, mesh)

    def _check_notch(self, notch: Notch, mesh: _WholeMesh) -> None:
        lo, hi, tol = mesh.lo, mesh.hi, mesh.tol
        tip = np.asarray(notch.tip)
        if np.any(tip < lo - tol) or np.any(tip > hi + tol):
            raise ValueError(f"notch.tip {notch.tip} of notch {notch.name!r} lies outside the "
                             f"mesh bounds {tuple(lo.tolist())} .. {tuple(hi.tolist())} [m]")

    def crack_summary(self, solver, n_body: int | None = None) -> dict | None:
        """The ``crack`` entry of summary.json: :func:`mca_fem.crack.crack_summary` of the
        solver's final state (the first ``n_body`` automata are the body); None without a
        notch."""
        from mca_fem.crack import crack_summary

        return crack_summary(self, solver, n_body)

    def _check_projectile(self, p: Projectile, mesh: _WholeMesh) -> None:
        where = f"projectile {p.name!r}"
        if p.radius < 2 * self.mca.radius:
            raise ValueError(f"{where}: radius {p.radius:g} m is less than two automaton radii "
                             f"(2 x mca.radius = {2 * self.mca.radius:g} m)")
        # overlap with the body is checked against the automata when they are made
        # (mca_fem.projectiles.add_projectiles); here only the reach of the whole mesh's box
        lo, hi = mesh.lo, mesh.hi
        c = np.asarray(p.center)
        far = np.linalg.norm(np.maximum(np.maximum(lo - c, c - hi), 0.0)) - p.radius
        if far > 0 and far / p.speed >= self.end_time:
            raise ValueError(f"{where} does not reach the body before end_time = "
                             f"{self.end_time:.4g} s ({far:.4g} m at {p.speed:.4g} m/s takes "
                             f"{far / p.speed:.4g} s)")

    def _check_ball(self, b: RigidBall, mesh: _WholeMesh) -> None:
        where = f"impactor {b.name!r}"
        c, v, x = np.asarray(b.center), np.asarray(b.velocity), mesh.x
        # the mesh nodes of every rank (the automata: at the run)
        gap = mesh.min(np.linalg.norm(x - c, axis=1) - b.radius)
        if gap < -mesh.tol:
            raise ValueError(f"{where}: the ball (centre {b.center}, radius {b.radius:g} m) "
                             f"overlaps the body by {-gap:.4g} m; start it outside the "
                             "domain")
        # first time a mesh node comes within R + r of the centre: |x - c - t v| = R + r
        reach_r = b.radius + self.mca.radius
        dx = x - c
        vv = float(v @ v)
        bq = dx @ v
        disc = bq * bq - vv * ((dx * dx).sum(axis=1) - reach_r * reach_r)
        hit = disc >= 0
        t_hit = (bq[hit] - np.sqrt(disc[hit])) / vv
        first = mesh.min(t_hit[t_hit >= 0])
        if not np.isfinite(first) or first >= self.end_time:
            when = "never" if not np.isfinite(first) else f"only at t = {first:.4g} s"
            raise ValueError(f"{where} does not reach the body before end_time = "
                             f"{self.end_time:.4g} s (moving at {b.velocity} m/s it reaches "
                             f"the mesh {when})")

    def _check_impactor(self, imp: FlatPunch | RigidBall, mesh: _WholeMesh) -> None:
        if isinstance(imp, RigidBall):
            self._check_ball(imp, mesh)
            return
        gap = mesh.min((mesh.x - np.asarray(imp.point)) @ np.asarray(imp.normal))  # > 0: body
        if gap < -mesh.tol:
            raise ValueError(
                f"impactor {imp.name!r}: the punch face at {imp.point} (normal {imp.normal}) "
                f"cuts into the body by {-gap:.4g} m; start it outside the domain")
        if imp.approach_speed() <= 0:
            raise ValueError(f"impactor {imp.name!r}: velocity {imp.velocity} does not move "
                             f"the face towards the body (along the normal {imp.normal})")
        reach = (gap - self.mca.radius) / imp.approach_speed()
        if reach >= self.end_time:
            raise ValueError(
                f"impactor {imp.name!r} is outside the domain and does not reach it before "
                f"end_time = {self.end_time:.4g} s (gap {gap:.4g} m at "
                f"{imp.approach_speed():.4g} m/s takes {reach:.4g} s)")


class _WholeMesh:
    """The mesh nodes this rank holds, with the whole (distributed) mesh's bounds ``lo``,
    ``hi`` (dim,) [m], its tolerance ``tol`` (1e-9 of the extent) [m] and :meth:`min` over
    every rank (collective)."""

    def __init__(self, geo):
        from mca_fem.io.collective import bounds

        self.comm, self.x = geo.comm, geo.mesh.geometry.x[:, : geo.dim]
        self.lo, self.hi = bounds(self.comm, self.x)
        self.tol = 1e-9 * float((self.hi - self.lo).max())

    def min(self, values: np.ndarray) -> float:
        """The smallest of the per-node ``values`` of every rank (+inf where none)."""
        from mca_fem.io.collective import global_min

        return global_min(self.comm, values)


# --------------------------------------------------------------------------- standard scenes
# Setup functions shared by tests/scenes and examples/ (2D plane strain, SI units).


def glass(eps_crit: float | None = None) -> Material:
    """Glass-like material E = 70 GPa, nu = 0.22, rho = 2500 kg/m^3; breaking at the pair strain
    ``eps_crit`` [-] (None: unbreakable)."""
    from mca_fem.mca.response import Fracture

    strength = None if eps_crit is None else Fracture("strain", eps_crit=eps_crit)
    return Material(E=70e9, nu=0.22, rho=2500.0, name="glass", strength=strength)


def bar_in_tension(L: float = 0.024, H: float = 0.004, radius: float = 2e-4, speed: float = 0.5,
                   transits: float = 10.0, ramp_transits: float = 4.0,
                   material: Material | None = None, **output) -> Scene:
    """A bar [0, L] x [0, H] [m] held on 'left' and pulled on 'right' at ``speed`` [m/s] along
    x, ramped linearly over ``ramp_transits`` P-wave transits L/c_p; runs ``transits`` transits.
    (Lengths below ~1 cm make the rectangle builder lose its boundary groups.)"""
    mat = material or glass()
    transit = L / mat.c_p
    return Scene(MeshBuilder("rectangle", {"L": L, "H": H, "h": max(H / 2, radius)}),
                 {"domain": mat}, MCASettings(radius=radius), end_time=transits * transit,
                 supports=[Support("left"), Support("right", "velocity", [speed, 0.0],
                                                    [[0.0, 0.0], [ramp_transits * transit, 1.0]])],
                 output=Output(**{"frames": 5, "energy_every": 20, **output}),
                 name="bar in tension")


def punch_on_block(W: float = 0.02, H: float = 0.01, radius: float = 2.5e-4, speed: float = 1.0,
                   transits: float = 12.0, material: Material | None = None, **output) -> Scene:
    """A block [0, W] x [0, H] [m] held on 'bottom', pressed by a frictionless flat punch moving
    down at ``speed`` [m/s]; the face starts one radius above the top row of a hex packing (in
    contact, unstressed). Runs ``transits`` P-wave transits H/c_p."""
    import math as _m

    mat = material or glass()
    row = _m.sqrt(3.0) * radius
    top = _m.floor(H / row * (1 + 1e-12)) * row
    return Scene(MeshBuilder("rectangle", {"L": W, "H": H, "h": max(H / 4, radius)}),
                 {"domain": mat}, MCASettings(radius=radius), end_time=transits * H / mat.c_p,
                 supports=[Support("bottom")],
                 impactors=[FlatPunch([0.0, top + radius * (1 + 1e-9)], [0.0, -1.0],
                                      [0.0, -speed])],
                 output=Output(**{"frames": 5, "energy_every": 20, **output}),
                 name="flat punch on a block")


def steel() -> Material:
    """Steel-like projectile material E = 200 GPa, nu = 0.3, rho = 7800 kg/m^3, unbreakable."""
    return Material(E=200e9, nu=0.3, rho=7800.0, name="steel")


def plate_impact(W: float = 0.06, H: float = 0.03, zone_w: float = 0.02, zone_h: float = 0.01,
                 layer: float | None = None, radius: float = 2.5e-4, h: float = 3e-3,
                 h_zone: float | None = None, speed: float = 30.0, R: float = 2e-3,
                 eps_crit: float = 1e-3, end_time: float = 20e-6, uniform: bool = False,
                 grow: bool = False, **output) -> Scene:
    """A glass plate [0, W] x [0, H] [m] held on 'bottom', hit at the middle of its top edge by
    a steel disc of radius R [m] at ``speed`` [m/s] (2D plane strain).

    The MCA zone 'mca_zone' is the box zone_w x zone_h under the impact point (top edge),
    surrounded by the handshake layer 'handshake' of width ``layer`` (default: two automaton
    diameters and at least two layer elements, max(2 d, 2 h_zone); 1 mm at the defaults, where
    the layer holds 21 % of the automata, 33 % at the former 2 mm); the FE mesh is graded
    from ``h_zone`` (default one automaton diameter) in zone and layer to ``h`` far away. The
    disc's lowest automaton row starts 2.1 r above the plate's top row (clear, about to touch).
    ``uniform``: the whole plate is the breakable glass (else only the zone's glass breaks: the
    layer and the continuum are its elastic twin); ``grow``: the zone grows with the crack in
    coupled mode (``mca.grow``).
    Runs the same as ``fem`` (the disc a rigid body in contact, the zone elastic), ``mca`` or
    ``coupled``."""
    x0 = 0.5 * (W - zone_w)
    zone = (x0, H - zone_h, x0 + zone_w, H)
    h_zone = 2 * radius if h_zone is None else h_zone
    layer = max(4 * radius, 2 * h_zone) if layer is None else layer
    geometry = MeshBuilder("rectangle", {"L": W, "H": H, "h": h, "zone": list(zone),
                                         "layer": layer,
                                         "h_zone": h_zone})
    mat = glass(eps_crit)
    elastic = glass(None)
    top = math.floor(H / (math.sqrt(3.0) * radius) * (1 + 1e-12)) * math.sqrt(3.0) * radius
    row = math.sqrt(3.0) * radius
    lowest = math.floor(R / row * (1 + 1e-12)) * row  # the disc's lowest row below its centre
    disc = Projectile([0.5 * W, top + 2.1 * radius + lowest], R, [0.0, -speed], steel(), "disc")
    rest = mat if uniform else elastic
    return Scene(geometry, {"mca_zone": mat, "handshake": rest, "domain": rest},
                 MCASettings(radius=radius, zone="mca_zone", grow=grow), end_time=end_time,
                 supports=[Support("bottom")], projectiles=[disc],
                 output=Output(**{"frames": 10, "energy_every": 20, **output}),
                 name="disc impact on a glass plate")
