"""Builders of test-specimen geometries (see docs/physical-groups.md).

Like :mod:`.scenes`, each builder takes the specimen's dimensions [m] and returns
``build(model)``, which draws the geometry in ``gmsh.model`` (OCC kernel) with its named
physical groups and element size; :func:`mca_fem.fem.geometry.load` meshes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ._occ import add_groups, classify, outer_boundary
from .scenes import Builder, _check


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
    _check(D=D, h=h)
    if not (isinstance(flat, (int, float)) and math.isfinite(flat) and 0.0 <= flat < D):
        raise ValueError(f"flat (width of the loading flats) must be a number in [0, D = {D}) "
                         f"[m], got {flat!r}")
    if h > D / 4:
        raise ValueError(f"element size h = {h} is too coarse for a disc of diameter D = {D} "
                         "(need h <= D/4)")
    x0, y0 = (float(c) for c in center)
    R = D / 2.0

    def build(model) -> None:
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
