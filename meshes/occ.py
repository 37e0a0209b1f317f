"""Small gmsh/OCC helpers shared by the scene builders (classification by bounding box)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import gmsh

BBox = tuple[float, float, float, float, float, float]  # xmin, ymin, zmin, xmax, ymax, zmax


def on_plane(axis: int, value: float, tol: float) -> Callable[[BBox], bool]:
    """Predicate: the entity's bounding box lies in the plane x[axis] = value (within tol [m])."""
    return lambda bb: abs(bb[axis] - value) < tol and abs(bb[axis + 3] - value) < tol


def inside_box(lo: Sequence[float], hi: Sequence[float], tol: float) -> Callable[[BBox], bool]:
    """Predicate: the entity's bounding box lies inside [lo, hi] (within tol [m])."""
    lo3 = list(lo) + [-np.inf] * (3 - len(lo))
    hi3 = list(hi) + [np.inf] * (3 - len(hi))
    return lambda bb: all(bb[i] > lo3[i] - tol and bb[i + 3] < hi3[i] + tol for i in range(3))


def outer_boundary(model: type[gmsh.model], dim: int) -> list[int]:
    """Tags of the (dim-1)-entities on the outer boundary of all dim-entities."""
    cells = model.getEntities(dim)
    return [abs(t) for (_, t) in model.getBoundary(cells, combined=True, oriented=False)]


def classify(
    model: type[gmsh.model], dim: int, tags: Sequence[int], rules: dict[str, Callable[[BBox], bool]]
) -> dict[str, list[int]]:
    """Assign each entity to the first rule its bounding box satisfies; unmatched are dropped."""
    out: dict[str, list[int]] = {name: [] for name in rules}
    for t in tags:
        bb = model.getBoundingBox(dim, t)
        for name, rule in rules.items():
            if rule(bb):
                out[name].append(t)
                break
    return {k: v for k, v in out.items() if v}


def add_groups(model: type[gmsh.model], dim: int, groups: dict[str, list[int]]) -> None:
    """Add one named physical group of dimension ``dim`` per non-empty entry."""
    for name, tags in groups.items():
        if tags:
            model.addPhysicalGroup(dim, sorted(set(tags)), name=name)


def zone_rules(
    dim: int, zone: Sequence[float] | None, layer: float, tol: float
) -> dict[str, Callable[[BBox], bool]]:
    """Cell-group rules: 'mca_zone' inside ``zone``, 'handshake' inside the layer, else 'domain'.

    ``zone`` = (x0, y0[, z0], x1, y1[, z1]) [m]; ``layer`` [m] is the handshake width around it.
    """
    rules: dict[str, Callable[[BBox], bool]] = {}
    if zone is not None:
        lo, hi = list(zone[:dim]), list(zone[dim:])
        rules["mca_zone"] = inside_box(lo, hi, tol)
        if layer > 0:
            rules["handshake"] = inside_box([a - layer for a in lo], [b + layer for b in hi], tol)
    rules["domain"] = lambda bb: True
    return rules
