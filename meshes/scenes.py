"""Builders of the standard scenes' gmsh geometry (see docs/physical-groups.md).

Each builder takes the scene's parameters and returns ``build(model)``, which creates the
geometry, the named physical groups and the size fields in ``gmsh.model``; the mesh is generated
by :func:`mca_fem.fem.geometry.load`. Lengths in metres.

Groups: cells 'domain' (continuum), 'mca_zone' (fracture zone), 'handshake' (overlap layer);
boundaries 'left'/'right' (x min/max), 'bottom'/'top' (y), 'back'/'front' (z), plus per scene
names ('hole', 'clamp', 'tip', 'notch', 'impact', 'symmetry', ...).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from . import sizing
from .occ import add_groups, classify, on_plane, outer_boundary, zone_rules

if TYPE_CHECKING:
    import gmsh

    from .occ import BBox

Builder = Callable[[object], None]


def check_sizes(**kw: float) -> None:
    """ValueError naming the first keyword whose value is not a number > 0 [m]."""
    for name, val in kw.items():
        if not (isinstance(val, (int, float)) and val > 0):
            raise ValueError(f"{name} must be a number > 0 [m], got {val!r}")


def _zone_boxes(occ, dim: int, zone, layer: float, outer: tuple[int, int]) -> None:
    """Add the MCA-zone box and its handshake ring (outer edge), clipped to ``outer``."""
    if zone is None:
        return
    lo, hi = list(zone[:dim]), list(zone[dim:])
    for grow in ([0.0, layer] if layer > 0 else [0.0]):
        a, b = [v - grow for v in lo], [v + grow for v in hi]
        if dim == 2:
            tag = occ.addRectangle(a[0], a[1], 0, b[0] - a[0], b[1] - a[1])
        else:
            tag = occ.addBox(*a, *(bi - ai for ai, bi in zip(a, b)))
        occ.intersect([(dim, tag)], occ.copy([outer]))


def _sizes(model, dim: int, h: float, zone, layer: float, h_zone: float | None,
           transition: float | None = None) -> None:
    """Size ``h_zone`` in the zone and its layer, graded linearly to ``h`` over ``transition``
    [m] beyond the layer (None: 5 h)."""
    if zone is None or h_zone is None:
        return
    lo = [a - layer for a in zone[:dim]]
    hi = [b + layer for b in zone[dim:]]
    f = sizing.box_field(model, lo, hi, h_zone, h,
                         thickness=5 * h if transition is None else transition)
    sizing.use_fields(model, [f])


def _finish(model, dim: int, lo, hi, h: float, zone, layer: float, h_zone, extra=None,
            transition: float | None = None) -> None:
    """Fragment, classify cells into zone groups and outer boundaries by side, set sizes."""
    occ = model.occ
    cells = occ.getEntities(dim)
    if len(cells) > 1:
        occ.fragment(cells[:1], cells[1:])
    occ.synchronize()
    # OCC pads bounding boxes by ~1e-7 m: the tolerance must not fall below that on small bodies
    tol = max(1e-5 * max(b - a for a, b in zip(lo, hi)), 1e-6)
    add_groups(model, dim, classify(model, dim, [t for _, t in model.getEntities(dim)],
                                    zone_rules(dim, zone, layer, tol)))
    names = ["left", "bottom", "back"][:dim], ["right", "top", "front"][:dim]
    rules = dict(extra or {})
    for ax in range(dim):
        rules[names[0][ax]] = on_plane(ax, lo[ax], tol)
        rules[names[1][ax]] = on_plane(ax, hi[ax], tol)
    add_groups(model, dim - 1, classify(model, dim - 1, outer_boundary(model, dim), rules))
    model.mesh.setSize(model.getEntities(0), h)
    _sizes(model, dim, h, zone, layer, h_zone, transition)


def rectangle(
    L: float, H: float, h: float, *, origin: Sequence[float] = (0.0, 0.0),
    zone: Sequence[float] | None = None, layer: float = 0.0, h_zone: float | None = None,
    structured: bool = False,
) -> Builder:
    """Rectangle [x0, x0+L] x [y0, y0+H], element size h; optional MCA zone + handshake layer.

    Args:
        zone: (x0, y0, x1, y1) of the MCA zone [m], or None.
        layer: handshake-layer width [m] around the zone (0: none).
        h_zone: element size [m] in the zone and layer (graded to h over 10 h).
        structured: transfinite (crossed-diagonal-free) triangle mesh; only without a zone.
    """
    check_sizes(L=L, H=H, h=h)
    x0, y0 = origin

    def build(model: type[gmsh.model]) -> None:
        outer = (2, model.occ.addRectangle(x0, y0, 0, L, H))
        _zone_boxes(model.occ, 2, zone, layer, outer)
        _finish(model, 2, (x0, y0), (x0 + L, y0 + H), h, zone, layer, h_zone)
        if structured and zone is None:
            _transfinite(model, 2, {0: L, 1: H}, h)

    return build


def box(
    Lx: float, Ly: float, Lz: float, h: float, *, origin: Sequence[float] = (0.0, 0.0, 0.0),
    zone: Sequence[float] | None = None, layer: float = 0.0, h_zone: float | None = None,
    structured: bool = False, transition: float | None = None, algorithm3d: str | None = None,
) -> Builder:
    """Box [x0, x0+Lx] x [y0, y0+Ly] x [z0, z0+Lz] of tetrahedra; zone as in :func:`rectangle`.

    ``zone`` = (x0, y0, z0, x1, y1, z1) [m]. ``transition`` [m]: the width beyond the layer
    over which the size grades linearly from ``h_zone`` to ``h`` (None: 5 h, as
    :func:`rectangle`). For a zone that does not grow, 2 h (a size gradient of about 0.5)
    keeps the FE stable step, set by zone and layer, with far fewer cells: issue 17's 30 mm
    block 57,483 → 41,014 (56 % → 38 % of them outside zone and layer). A zone that grows
    grows into that band and refines it at each event: examples/sphere_impact_3d.py took 36
    conversions at 2 h against 21 and 4x the wall time, so the default stays 5 h.
    ``algorithm3d``: gmsh's 3D algorithm by name (:func:`mca_fem.meshes.sizing.algorithm_3d`:
    ``"hxt"`` meshes about 5x faster; None: gmsh's own setting, Delaunay by default); it is
    set as gmsh's option ``Mesh.Algorithm3D``, which holds for the gmsh session.
    """
    check_sizes(Lx=Lx, Ly=Ly, Lz=Lz, h=h)
    if transition is not None:
        check_sizes(transition=transition)
    alg = None if algorithm3d is None else sizing.algorithm_3d(algorithm3d)
    o = list(origin)

    def build(model: type[gmsh.model]) -> None:
        if alg is not None:
            import gmsh

            gmsh.option.setNumber("Mesh.Algorithm3D", alg)
        outer = (3, model.occ.addBox(*o, Lx, Ly, Lz))
        _zone_boxes(model.occ, 3, zone, layer, outer)
        hi = (o[0] + Lx, o[1] + Ly, o[2] + Lz)
        _finish(model, 3, o, hi, h, zone, layer, h_zone, transition=transition)
        if structured and zone is None:
            _transfinite(model, 3, {0: Lx, 1: Ly, 2: Lz}, h)

    return build


def _transfinite(model, dim: int, lengths: dict[int, float], h: float) -> None:
    """Transfinite curves/surfaces/volume: nodes on a regular grid of spacing ≈ h."""
    for _, c in model.getEntities(1):
        bb = model.getBoundingBox(1, c)
        ax = max(range(3), key=lambda i: bb[i + 3] - bb[i])
        model.mesh.setTransfiniteCurve(c, max(1, round(lengths.get(ax, h) / h)) + 1)
    for _, s in model.getEntities(2):
        model.mesh.setTransfiniteSurface(s)
    if dim == 3:
        for _, v in model.getEntities(3):
            model.mesh.setTransfiniteVolume(v)


def cantilever(L: float, D: float, h: float, *, structured: bool = True) -> Builder:
    """Beam [0, L] x [-D/2, D/2]: 'clamp' at x = 0, 'tip' at x = L, 'top', 'bottom'."""
    check_sizes(L=L, D=D, h=h)

    def build(model: type[gmsh.model]) -> None:
        model.occ.addRectangle(0, -D / 2, 0, L, D)
        model.occ.synchronize()
        tol = 1e-5 * L
        rules = {"clamp": on_plane(0, 0.0, tol), "tip": on_plane(0, L, tol),
                 "bottom": on_plane(1, -D / 2, tol), "top": on_plane(1, D / 2, tol)}
        add_groups(model, 2, {"domain": [t for _, t in model.getEntities(2)]})
        add_groups(model, 1, classify(model, 1, outer_boundary(model, 2), rules))
        model.mesh.setSize(model.getEntities(0), h)
        if structured:
            _transfinite(model, 2, {0: L, 1: D}, h)

    return build


def strip_with_hole(
    W: float, L: float, d: float, h: float, h_hole: float, *, quarter: bool = True
) -> Builder:
    """Strip of width W and length L with a central hole of diameter d, graded to h_hole at it.

    ``quarter``: the quarter x, y >= 0 with 'symmetry_x' (x = 0) and 'symmetry_y' (y = 0)
    groups; else the full strip with 'left' and 'bottom'. Always 'right' (x = L/2, the loaded
    end), 'top' (y = W/2) and 'hole'.
    """
    check_sizes(W=W, L=L, d=d, h=h, h_hole=h_hole)
    if d >= W:
        raise ValueError(f"hole diameter d={d} must be smaller than the width W={W}")

    def build(model: type[gmsh.model]) -> None:
        occ = model.occ
        x0, y0 = (0.0, 0.0) if quarter else (-L / 2, -W / 2)
        plate = occ.addRectangle(x0, y0, 0, L / 2 - x0, W / 2 - y0)
        disk = occ.addDisk(0, 0, 0, d / 2, d / 2)
        occ.cut([(2, plate)], [(2, disk)])
        occ.synchronize()
        tol = 1e-5 * L
        r = d / 2 + tol

        def is_hole(bb: BBox) -> bool:
            return max(abs(bb[0]), abs(bb[3])) < r and max(abs(bb[1]), abs(bb[4])) < r

        rules = {"hole": is_hole, "right": on_plane(0, L / 2, tol), "top": on_plane(1, W / 2, tol),
                 ("symmetry_x" if quarter else "left"): on_plane(0, x0, tol),
                 ("symmetry_y" if quarter else "bottom"): on_plane(1, y0, tol)}
        add_groups(model, 2, {"domain": [t for _, t in model.getEntities(2)]})
        curves = classify(model, 1, outer_boundary(model, 2), rules)
        add_groups(model, 1, curves)
        f = sizing.threshold(model, [(1, c) for c in curves["hole"]], h_hole, h,
                             d_near=0.1 * d, d_far=2.0 * d)
        sizing.use_fields(model, [f])

    return build


def kalthoff_winkler_half(
    h: float = 2e-3, *, h_zone: float | None = 5e-4, notch_width: float = 3e-4,
    zone: Sequence[float] | None = (0.045, 0.02, 0.1, 0.1), layer: float = 4e-3,
) -> Builder:
    """Half model of the Kalthoff–Winkler plate: 100 x 100 mm, notch on y = 25 mm, x in [0, 50 mm].

    Groups: 'impact' (x = 0, y < 25 mm: the projectile), 'symmetry' (y = 0), 'notch' (notch
    faces), 'free' (other edges); cells 'mca_zone' / 'handshake' / 'domain' by ``zone``
    (x0, y0, x1, y1) [m] and ``layer`` [m], graded to ``h_zone`` there.
    """
    check_sizes(h=h, notch_width=notch_width)
    a, yn, w = 0.1, 0.025, notch_width

    def build(model: type[gmsh.model]) -> None:
        occ = model.occ
        outer = (2, occ.addRectangle(0, 0, 0, a, a))
        _zone_boxes(occ, 2, zone, layer, outer)
        cells = occ.getEntities(2)
        if len(cells) > 1:
            occ.fragment(cells[:1], cells[1:])
        notch = occ.addRectangle(0, yn - w / 2, 0, 0.05, w)
        occ.cut(occ.getEntities(2), [(2, notch)])
        occ.synchronize()
        tol = 1e-6
        add_groups(model, 2, classify(model, 2, [t for _, t in model.getEntities(2)],
                                      zone_rules(2, zone, layer, tol)))

        def is_notch(bb: BBox) -> bool:
            return bb[3] < 0.05 + tol and bb[1] > yn - w / 2 - tol and bb[4] < yn + w / 2 + tol

        rules = {"notch": is_notch,
                 "impact": lambda bb: on_plane(0, 0.0, tol)(bb) and bb[4] < yn - w / 2 + tol,
                 "symmetry": on_plane(1, 0.0, tol), "free": lambda bb: True}
        add_groups(model, 1, classify(model, 1, outer_boundary(model, 2), rules))
        model.mesh.setSize(model.getEntities(0), h)
        if zone is not None and h_zone is not None:
            lo = [zone[0] - layer, zone[1] - layer]
            hi = [zone[2] + layer, zone[3] + layer]
            sizing.use_fields(model, [sizing.box_field(model, lo, hi, h_zone, h, 5 * h)])

    return build


def plate_with_hole(
    W: float, H: float, d: float, h: float, *, zone_radius: float | None = None,
    layer: float = 0.0, h_zone: float | None = None,
) -> Builder:
    """Plate [−W/2, W/2] x [−H/2, H/2] with a central hole of diameter d; optional MCA zone: the
    ring d/2 < ρ < ``zone_radius`` around the hole ('mca_zone'), the handshake ring of width
    ``layer`` around it ('handshake'), the rest 'domain'. Element size h, graded to ``h_zone``
    over the rings. Boundaries 'left', 'right', 'bottom', 'top' and 'hole'.
    """
    check_sizes(W=W, H=H, d=d, h=h)
    if d >= min(W, H):
        raise ValueError(f"hole diameter d={d} must be smaller than the plate ({W} x {H})")
    if zone_radius is not None:
        check_sizes(zone_radius=zone_radius)
        if not (d / 2 < zone_radius and zone_radius + layer < 0.5 * min(W, H)):
            raise ValueError(f"zone_radius={zone_radius} must lie between the hole radius "
                             f"{d / 2} and the plate's half size less the layer")

    def build(model: type[gmsh.model]) -> None:
        occ = model.occ
        plate = occ.addRectangle(-W / 2, -H / 2, 0, W, H)
        rings = []
        if zone_radius is not None:
            rings = [(2, occ.addDisk(0, 0, 0, zone_radius, zone_radius))]
            if layer > 0:
                R = zone_radius + layer
                rings.append((2, occ.addDisk(0, 0, 0, R, R)))
            occ.fragment([(2, plate)], rings)
        hole = occ.addDisk(0, 0, 0, d / 2, d / 2)
        occ.cut(occ.getEntities(2), [(2, hole)])
        occ.synchronize()
        tol = max(1e-5 * max(W, H), 1e-6)

        def within(radius: float) -> Callable[[BBox], bool]:
            return lambda bb: max(abs(bb[0]), abs(bb[1]), abs(bb[3]), abs(bb[4])) < radius + tol

        cell_rules = {}
        if zone_radius is not None:
            cell_rules["mca_zone"] = within(zone_radius)
            if layer > 0:
                cell_rules["handshake"] = within(zone_radius + layer)
        cell_rules["domain"] = lambda bb: True
        add_groups(model, 2, classify(model, 2, [t for _, t in model.getEntities(2)],
                                      cell_rules))
        rules = {"hole": within(d / 2), "left": on_plane(0, -W / 2, tol),
                 "right": on_plane(0, W / 2, tol), "bottom": on_plane(1, -H / 2, tol),
                 "top": on_plane(1, H / 2, tol)}
        add_groups(model, 1, classify(model, 1, outer_boundary(model, 2), rules))
        model.mesh.setSize(model.getEntities(0), h)
        if zone_radius is not None and h_zone is not None:
            R = zone_radius + layer
            f = sizing.box_field(model, [-R, -R], [R, R], h_zone, h, thickness=5 * h)
            sizing.use_fields(model, [f])

    return build


def kalthoff_winkler_turned(
    rotation_deg: float, h: float = 2e-3, *, h_zone: float | None = 5e-4,
    notch_width: float = 3e-4, zone: Sequence[float] | None = (0.045, 0.02, 0.1, 0.1),
    layer: float = 4e-3,
) -> Builder:
    """:func:`kalthoff_winkler_half` turned by ``rotation_deg`` [deg] (counter-clockwise) about
    the plate corner (0, 0): the same groups, zone, layer and sizes, in the turned frame.

    An automata lattice fills a mesh along the global axes, so turning the plate by −θ is the
    same as turning the lattice by +θ against the plate (the material is isotropic). The
    mesh is generated here, in the plate's own frame (its classification by bounding box and
    the axis-aligned size box need that), and its nodes are then turned; ``zone`` and
    ``layer`` are given in the plate's frame. A point p of the plate frame sits at R(θ) p.
    """
    import math

    base = kalthoff_winkler_half(h, h_zone=h_zone, notch_width=notch_width, zone=zone,
                                 layer=layer)
    c, s = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))

    def build(model: type[gmsh.model]) -> None:
        base(model)
        model.occ.synchronize()
        model.mesh.generate(2)
        model.mesh.affineTransform([c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0])

    return build
