"""Scenes as TOML case files: :func:`load_case` / :func:`parse_case` and :func:`dump_case`.

The schema is in docs/scenes.md. Every error is a :class:`CaseError` (a ValueError) that names
the file and the key: unknown keys, wrong types, missing keys and out-of-range values. Group
names are checked against the mesh when the scene runs (:meth:`mca_fem.scene.Scene.check`).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.scene import (FEMSettings, FlatPunch, Load, MCASettings, MeshBuilder, Notch, Output,
                           Projectile, RigidBall, Scene, Support)

__all__ = ["CaseError", "load_case", "parse_case", "dump_case", "SCHEMA"]


class CaseError(ValueError):
    """A case file that cannot become a Scene; the message names the file and the key."""


NUM, INT, STR, BOOL, VEC, HIST, TABLE = "number", "integer", "string", "boolean", "vector", \
    "history", "table"
#: mca.grow: true, false or "auto" (the same as absent: :func:`mca_fem.scene_parts.growth_on`)
AUTO_BOOL = 'boolean or "auto"'

#: section -> key -> (type, required)
SCHEMA: dict[str, dict[str, tuple[str, bool]]] = {
    "": {"name": (STR, False), "end_time": (NUM, True), "geometry": (TABLE, True),
         "materials": (TABLE, True), "mca": (TABLE, True), "supports": ("list", False),
         "loads": ("list", False), "impactors": ("list", False), "projectiles": ("list", False),
         "output": (TABLE, False), "notch": (TABLE, False), "fem": (TABLE, False)},
    "fem": {"formulation": (STR, False)},
    "geometry": {"builder": (STR, False), "args": (TABLE, False), "path": (STR, False)},
    "material": {"E": (NUM, True), "nu": (NUM, True), "rho": (NUM, True), "name": (STR, False),
                 "yield_stress": (NUM, False), "hardening": (NUM, False),
                 "kinematic": (BOOL, False), "friction": (NUM, False),
                 "healing_pressure": (NUM, False), "healing_time": (NUM, False),
                 "contact_onset": (NUM, False), "fracture": (TABLE, False)},
    "fracture": {"kind": (STR, True), "eps_crit": (NUM, False), "sigma_crit": (NUM, False),
                 "sigma_t": (NUM, False), "sigma_c": (NUM, False), "measure": (STR, False)},
    "mca": {"radius": (NUM, True), "packing": (STR, False), "zone": (STR, False),
            "layer": (STR, False), "layer_breakable": (BOOL, False),
            "band": (NUM, False), "c_moment": (NUM, False), "safety": (NUM, False),
            "fine_ratio": (NUM, False), "grow": (AUTO_BOOL, False),
            "grow_crack_distance": (NUM, False), "grow_margin": (NUM, False),
            "grow_lookahead": (NUM, False), "grow_fe_fraction": (NUM, False),
            "grow_crack_ahead": (NUM, False),
            "auto_threshold": (NUM, False), "auto_margin": (NUM, False),
            "auto_layer": (NUM, False), "auto_h_over_d": (NUM, False),
            "auto_coarse": (NUM, False)},
    "support": {"boundary": (STR, True), "kind": (STR, False), "velocity": (VEC, False),
                "history": (HIST, False), "centre": (VEC, False),
                "omega": ("number or vector", False), "spin": (STR, False)},
    "load": {"boundary": (STR, True), "kind": (STR, True), "value": ("number or vector", True),
             "history": (HIST, False)},
    "impactor": {"kind": (STR, False), "name": (STR, False), "point": (VEC, True),
                 "normal": (VEC, True), "velocity": (VEC, True), "friction": (NUM, False)},
    "ball": {"kind": (STR, False), "name": (STR, False), "center": (VEC, True),
             "radius": (NUM, True), "velocity": (VEC, True)},
    "projectile": {"name": (STR, False), "center": (VEC, True), "radius": (NUM, True),
                   "velocity": (VEC, True), "material": (TABLE, True)},
    "output": {"frames": (INT, False), "energy_every": (INT, False), "progress": (BOOL, False)},
    "notch": {"name": (STR, False), "tip": (VEC, True), "direction": (VEC, True)},
}


def _is(kind: str, v) -> bool:
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)  # noqa: E731
    if kind == NUM:
        return num(v)
    if kind == INT:
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == STR:
        return isinstance(v, str)
    if kind == BOOL:
        return isinstance(v, bool)
    if kind == AUTO_BOOL:
        return isinstance(v, bool) or v == "auto"
    if kind == VEC:
        return isinstance(v, list) and all(num(x) for x in v)
    if kind == HIST:
        return isinstance(v, list) and all(isinstance(p, list) and len(p) == 2
                                           and all(num(x) for x in p) for p in v)
    if kind == TABLE:
        return isinstance(v, dict)
    if kind == "list":
        return isinstance(v, list) and all(isinstance(x, dict) for x in v)
    return num(v) or _is(VEC, v)  # "number or vector"


def _check(src: str, where: str, table: dict, section: str) -> dict:
    spec = SCHEMA[section]
    label = f"[{where}]" if where else "the top level"
    for key, value in table.items():
        if key not in spec:
            raise CaseError(f"{src}: unknown key {key!r} in {label}; allowed: "
                            f"{', '.join(sorted(spec))}")
        kind = spec[key][0]
        if not _is(kind, value):
            shown = "a list of [time, scale] pairs" if kind == HIST else (
                "an array of tables" if kind == "list" else f"a {kind}")
            raise CaseError(f"{src}: {label}.{key} must be {shown}, got {value!r}")
    for key, (_, required) in spec.items():
        if required and key not in table:
            raise CaseError(f"{src}: missing key {key!r} in {label}")
    return table


def _build(src: str, where: str, make):
    try:
        return make()
    except CaseError:
        raise
    except (ValueError, TypeError) as err:
        raise CaseError(f"{src}: [{where}]: {err}") from None


def _geometry(src: str, t: dict, base: Path | None):
    _check(src, "geometry", t, "geometry")
    if ("builder" in t) == ("path" in t):
        raise CaseError(f"{src}: [geometry] needs exactly one of 'builder' (with 'args') or "
                        f"'path', got {sorted(t)}")
    if "path" in t:
        if "args" in t:
            raise CaseError(f"{src}: [geometry].args goes with 'builder', not 'path'")
        p = Path(t["path"])
        return str(p if p.is_absolute() or base is None else base / p)
    return _build(src, "geometry", lambda: MeshBuilder(t["builder"], t.get("args", {})))


def _material(src: str, group: str, t: dict) -> Material:
    where = f"materials.{group}"
    _check(src, where, t, "material")
    kw = {k: v for k, v in t.items() if k != "fracture"}
    if "fracture" in t:
        fr = _check(src, f"{where}.fracture", t["fracture"], "fracture")
        kw["strength"] = _build(src, f"{where}.fracture", lambda: Fracture(**fr))
    return _build(src, where, lambda: Material(**kw))


def parse_case(text: str, source: str = "<case>", base: Path | None = None) -> Scene:
    """A Scene from TOML text; relative geometry paths are taken from ``base``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"{source}: not valid TOML ({err})") from None
    _check(source, "", data, "")
    geometry = _geometry(source, data["geometry"], base)
    if not data["materials"]:
        raise CaseError(f"{source}: [materials] is empty: name at least one cell group")
    mats = {}
    for group, t in data["materials"].items():
        if not isinstance(t, dict):
            raise CaseError(f"{source}: [materials].{group} must be a table, got {t!r}")
        mats[group] = _material(source, group, t)
    mca = _check(source, "mca", data["mca"], "mca")
    if mca.get("grow") == "auto":  # the default: resolved when the run is built
        mca = {k: v for k, v in mca.items() if k != "grow"}
    mca_rec = _build(source, "mca", lambda: MCASettings(**mca))
    sups = [_build(source, f"supports[{k}]", lambda t=_check(source, f"supports[{k}]", t,
                                                             "support"): Support(**t))
            for k, t in enumerate(data.get("supports", []))]
    loads = [_build(source, f"loads[{k}]", lambda t=_check(source, f"loads[{k}]", t, "load"):
                    Load(**t)) for k, t in enumerate(data.get("loads", []))]
    imps = []
    for k, t in enumerate(data.get("impactors", [])):
        kind = t.get("kind", "flat_punch") if isinstance(t, dict) else "flat_punch"
        if kind not in ("flat_punch", "ball"):
            raise CaseError(f"{source}: [impactors[{k}]].kind must be 'flat_punch' or 'ball', "
                            f"got {kind!r}")
        t = dict(_check(source, f"impactors[{k}]", t,
                        "impactor" if kind == "flat_punch" else "ball"))
        t.pop("kind", None)
        rec = FlatPunch if kind == "flat_punch" else RigidBall
        imps.append(_build(source, f"impactors[{k}]", lambda t=t, rec=rec: rec(**t)))
    projs = []
    for k, t in enumerate(data.get("projectiles", [])):
        t = dict(_check(source, f"projectiles[{k}]", t, "projectile"))
        t["material"] = _material(source, f"projectiles[{k}].material", t["material"])
        projs.append(_build(source, f"projectiles[{k}]", lambda t=t: Projectile(**t)))
    fem = _check(source, "fem", data.get("fem", {}), "fem")
    fem_rec = _build(source, "fem", lambda: FEMSettings(**fem))
    out = _check(source, "output", data.get("output", {}), "output")
    out_rec = _build(source, "output", lambda: Output(**out))
    notch = None
    if "notch" in data:
        nt = {"name": "notch", **_check(source, "notch", data["notch"], "notch")}
        notch = _build(source, "notch", lambda: Notch(**nt))
    return _build(source, "scene", lambda: Scene(
        geometry, mats, mca_rec, data["end_time"], sups, loads, imps, out_rec,
        data.get("name", Path(source).stem if source != "<case>" else "scene"), projs, notch,
        fem_rec))


def load_case(path: str | Path) -> Scene:
    """Read a TOML case file into a :class:`~mca_fem.scene.Scene` (CaseError on bad input)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise CaseError(f"{path}: cannot read the case file ({err.strerror})") from None
    return parse_case(text, str(path), path.parent)


# --------------------------------------------------------------------------- writing


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write the non-finite number {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()
                               if x is not None) + "}"
    raise ValueError(f"cannot write {v!r} to TOML")


def _history(name: str, h):
    if h is None:
        return None
    if callable(h):
        raise ValueError(f"{name}: a history given as a function cannot be written to TOML; "
                         "use a table [[t, scale], ...]")
    return [list(p) for p in h]


def _table(header: str, items: dict) -> list[str]:
    lines = [header]
    lines += [f"{k} = {_value(v)}" for k, v in items.items() if v is not None]
    return lines + [""]


def _material_table(m: Material) -> dict:
    keys = ("E", "nu", "rho", "name", "yield_stress", "hardening", "kinematic", "friction",
            "healing_pressure", "healing_time", "contact_onset")
    t = {k: getattr(m, k) for k in keys}
    if m.strength is not None:
        s = m.strength
        t["fracture"] = {k: getattr(s, k) for k in ("kind", "eps_crit", "sigma_crit",
                                                     "sigma_t", "sigma_c")
                         if getattr(s, k) is not None}
        if s.kind == "strain":
            t["fracture"]["measure"] = s.measure
    return t


def dump_case(scene: Scene) -> str:
    """The TOML text of a scene (inverse of :func:`parse_case`). Geometries given as plain
    functions and histories given as functions cannot be written (ValueError)."""
    g = scene.geometry
    if isinstance(g, MeshBuilder):
        geo = {"builder": g.name, "args": dict(g.args)}
    elif callable(g):
        raise ValueError("the scene's geometry is a function; only a MeshBuilder or a path can "
                         "be written to TOML")
    else:
        geo = {"path": str(g)}
    lines = [f"name = {_value(scene.name)}", f"end_time = {_value(float(scene.end_time))}", ""]
    lines += _table("[geometry]", geo)
    for group, m in scene.materials.items():
        lines += _table(f"[materials.{json.dumps(group)}]", _material_table(m))
    c = scene.mca
    lines += _table("[mca]", {"radius": c.radius, "packing": c.packing, "zone": c.zone,
                              "layer": c.layer, "layer_breakable": c.layer_breakable,
                              "band": c.band, "c_moment": c.c_moment, "safety": c.safety,
                              "fine_ratio": c.fine_ratio, "grow": c.grow,
                              "grow_crack_distance": c.grow_crack_distance,
                              "grow_margin": c.grow_margin,
                              "grow_lookahead": c.grow_lookahead,
                              "grow_fe_fraction": c.grow_fe_fraction,
                              "grow_crack_ahead": c.grow_crack_ahead,
                              "auto_threshold": c.auto_threshold,
                              "auto_margin": c.auto_margin, "auto_layer": c.auto_layer,
                              "auto_h_over_d": c.auto_h_over_d,
                              "auto_coarse": c.auto_coarse})
    for s in scene.supports:
        lines += _table("[[supports]]", {
            "boundary": s.boundary, "kind": s.kind,
            "velocity": list(s.velocity) if s.velocity is not None else None,
            "centre": list(s.centre) if s.centre is not None else None,
            "omega": list(s.omega) if isinstance(s.omega, tuple) else s.omega,
            "spin": s.spin if s.spin != "held" else None,
            "history": _history(f"support on {s.boundary!r}", s.history)})
    for ld in scene.loads:
        lines += _table("[[loads]]", {
            "boundary": ld.boundary, "kind": ld.kind,
            "value": list(ld.value) if isinstance(ld.value, tuple) else ld.value,
            "history": _history(f"load on {ld.boundary!r}", ld.history)})
    for i in scene.impactors:
        if isinstance(i, RigidBall):
            lines += _table("[[impactors]]", {"kind": "ball", "name": i.name,
                                              "center": list(i.center), "radius": i.radius,
                                              "velocity": list(i.velocity)})
            continue
        lines += _table("[[impactors]]", {"kind": "flat_punch", "name": i.name,
                                          "point": list(i.point), "normal": list(i.normal),
                                          "velocity": list(i.velocity), "friction": i.friction})
    for p in scene.projectiles:
        lines += _table("[[projectiles]]", {"name": p.name, "center": list(p.center),
                                            "radius": p.radius, "velocity": list(p.velocity),
                                            "material": _material_table(p.material)})
    if scene.notch is not None:
        n = scene.notch
        lines += _table("[notch]", {"name": n.name, "tip": list(n.tip),
                                    "direction": list(n.direction)})
    if scene.fem != FEMSettings():
        lines += _table("[fem]", {"formulation": scene.fem.formulation})
    o = scene.output
    lines += _table("[output]", {"frames": o.frames, "energy_every": o.energy_every,
                                 "progress": o.progress})
    return "\n".join(lines)
