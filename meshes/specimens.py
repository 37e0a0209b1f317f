"""Builders of test-specimen geometries (see docs/physical-groups.md).

Like :mod:`.scenes`, each builder takes the specimen's dimensions [m] and returns
``build(model)``, which draws the geometry in ``gmsh.model`` (OCC kernel) with its named
physical groups and element size; :func:`mca_fem.fem.geometry.load` meshes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .occ import add_groups, classify, outer_boundary
from .scenes import Builder, check_sizes

if TYPE_CHECKING:
    import gmsh


def disc(D: float, h: float, *, flat: float = 0.0,
         center: Sequence[float] = (0.0, 0.0)) -> Builder:
    """A disc of diameter D [m] (2D, the Brazilian test specimen), element size h [m].

    The outline is drawn as arcs whose ends lie at the extreme points of the disc, so the mesh
    has nodes at x = x0 +- D/2 (and, without flats, at y = y0 +- D/2): an automaton lattice
    filled from the lower corner of the mesh's bounding box then starts exactly there.

    Args:
        D: diameter [m].
        h: element size [m] (the chord of a boundary edge sits at most h^2 / (4 D) inside the
            circle).
        flat: width [m] of two loading flats, chords normal to y at
            y = y0 +- sqrt((D/2)^2 - (flat/2)^2) (the "flattened Brazilian disc"); 0 = none.
            The loading angle 2 alpha of each flat is 2 asin(flat / D).
        center: (x0, y0) [m].

    Groups: cells 'domain'; boundaries 'rim' (the circular part), and with flats 'top' and
    'bottom' (the flats at y max and y min).
    """
    check_sizes(D=D, h=h)
    if not (isinstance(flat, (int, float)) and math.isfinite(flat) and 0.0 <= flat < D):
        raise ValueError(f"flat (width of the loading flats) must be a number in [0, D = {D}) "
                         f"[m], got {flat!r}")
    if h > D / 4:
        raise ValueError(f"element size h = {h} is too coarse for a disc of diameter D = {D} "
                         "(need h <= D/4)")
    x0, y0 = (float(c) for c in center)
    R = D / 2.0

    def build(model: type[gmsh.model]) -> None:
        occ = model.occ
        c = occ.addPoint(x0, y0, 0.0)
        east, west = occ.addPoint(x0 + R, y0, 0.0), occ.addPoint(x0 - R, y0, 0.0)
        if flat > 0:
            b, yf = flat / 2.0, math.sqrt(R * R - flat * flat / 4.0)
            ne, nw = occ.addPoint(x0 + b, y0 + yf, 0.0), occ.addPoint(x0 - b, y0 + yf, 0.0)
            sw, se = occ.addPoint(x0 - b, y0 - yf, 0.0), occ.addPoint(x0 + b, y0 - yf, 0.0)
            curves = [occ.addCircleArc(east, c, ne), occ.addLine(ne, nw),
                      occ.addCircleArc(nw, c, west), occ.addCircleArc(west, c, sw),
                      occ.addLine(sw, se), occ.addCircleArc(se, c, east)]
        else:
            north, south = occ.addPoint(x0, y0 + R, 0.0), occ.addPoint(x0, y0 - R, 0.0)
            curves = [occ.addCircleArc(east, c, north), occ.addCircleArc(north, c, west),
                      occ.addCircleArc(west, c, south), occ.addCircleArc(south, c, east)]
        occ.addPlaneSurface([occ.addCurveLoop(curves)])
        occ.remove([(0, c)])
        occ.synchronize()
        add_groups(model, 2, {"domain": [t for _, t in model.getEntities(2)]})
        tol = max(1e-5 * D, 1e-6)  # above OCC's bounding-box padding (~1e-7 m)
        rules = {}
        if flat > 0:
            yf = math.sqrt(R * R - flat * flat / 4.0)
            rules["top"] = lambda bb: bb[1] > y0 + yf - tol and bb[4] < y0 + yf + tol
            rules["bottom"] = lambda bb: bb[1] > y0 - yf - tol and bb[4] < y0 - yf + tol
        rules["rim"] = lambda bb: True
        add_groups(model, 1, classify(model, 1, outer_boundary(model, 2), rules))
        model.mesh.setSize(model.getEntities(0), h)

    return build


def notched_beam(L: float, H: float, h: float, *, notch_x: float, notch_depth: float,
                 notch_width: float, bottom_points: Sequence[float] = (),
                 top_points: Sequence[float] = ()) -> Builder:
    """A beam [0, L] x [0, H] [m] (2D) with a straight edge notch cut up from its bottom edge:
    the slot [notch_x -+ notch_width/2] x [0, notch_depth], flat-ended; element size h [m].

    Args:
        notch_x: x of the notch centre line [m], at least one notch width from either end.
        notch_depth: depth a [m], 0 < a < H.
        notch_width: slot width [m] (at least about 2.2 automaton radii, so that every lattice
            row loses an automaton and no bond spans the slot).
        bottom_points, top_points: x [m] of extra mesh nodes on the bottom and top edges, e.g.
            where supports and a loading nose touch (a rigid ball's reach is checked against
            the mesh nodes).

    Groups: cells 'domain'; boundaries 'bottom' (both sides of the notch), 'notch' (its two
    faces and its end at y = notch_depth; the tip is (notch_x, notch_depth)), 'top', 'left',
    'right'. The outline is drawn point by point, so every corner is a mesh node and the
    groups come from the drawing, not from a classification.
    """
    check_sizes(L=L, H=H, h=h, notch_depth=notch_depth, notch_width=notch_width)
    a, w = float(notch_depth), float(notch_width)
    x0, x1 = notch_x - w / 2, notch_x + w / 2
    if not a < H:
        raise ValueError(f"notch_depth = {a} must be less than the depth H = {H} [m]")
    if not (w <= notch_x <= L - w):
        raise ValueError(f"notch_x = {notch_x} must lie in [notch_width, L - notch_width] = "
                         f"[{w}, {L - w}] [m]")
    bottom = sorted(float(x) for x in bottom_points)
    top = sorted((float(x) for x in top_points), reverse=True)
    if any(not (0 < x < L) or x0 <= x <= x1 for x in bottom) or any(not 0 < x < L for x in top):
        raise ValueError(f"bottom_points {bottom} and top_points {top} must lie inside (0, {L}) "
                         f"[m], the bottom ones off the notch [{x0}, {x1}]")

    def build(model: type[gmsh.model]) -> None:
        occ = model.occ
        left = [(x, 0.0, "bottom") for x in bottom if x < x0]
        right = [(x, 0.0, "bottom") for x in bottom if x > x1]
        corners = ([(0.0, 0.0, "bottom")] + left + [(x0, 0.0, "notch"), (x0, a, "notch"),
                                                    (x1, a, "notch"), (x1, 0.0, "bottom")]
                   + right + [(L, 0.0, "right"), (L, H, "top")]
                   + [(x, H, "top") for x in top] + [(0.0, H, "left")])
        pts = [occ.addPoint(x, y, 0.0) for x, y, _ in corners]
        lines = [occ.addLine(pts[k], pts[(k + 1) % len(pts)]) for k in range(len(pts))]
        occ.addPlaneSurface([occ.addCurveLoop(lines)])
        occ.synchronize()
        add_groups(model, 2, {"domain": [t for _, t in model.getEntities(2)]})
        groups: dict[str, list[int]] = {}
        for (_, _, name), line in zip(corners, lines):  # the line from this corner on
            groups.setdefault(name, []).append(line)
        add_groups(model, 1, groups)
        model.mesh.setSize(model.getEntities(0), h)

    return build
