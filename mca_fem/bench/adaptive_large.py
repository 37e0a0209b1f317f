"""The large 2D scene of issue 16: a big glass plate hit at one point, all automata against
coupled with an automatic first zone.

A glass plate of :data:`FULL` (200 x 100 mm, automata of r = 0.15 mm: ~256,000 of them all-MCA;
``quick``: :data:`QUICK`, 120 x 60 mm at r = 0.3 mm), breakable everywhere, hit at the middle
of its top edge by the main job's steel disc (R = 2.5 mm, 20 m/s; :func:`mca_fem.scene.
plate_impact` with ``uniform=True``), 25 µs: the cone crack under the disc stays local, most
of the plate only carries waves. One run in mode ``mca`` and one in mode ``coupled`` of the
same plate written without any zone group (:func:`mca_fem.bench.adaptive_compare.auto_scene`:
``mca.zone = "auto"``, the first zone from a pre-analysis, growth on), one after the other,
one thread (the caller warms the kernels up).

Figures (:func:`run_large_case`; ``mca-fem bench adaptive`` reports them in its ``large_2d``
block and ``speedup_large_2d``): ``speedup_large_2d`` (all-MCA wall time over the coupled
run's, the pre-analysis and the new mesh included), ``zone_fraction_initial`` and
``zone_fraction_final`` (zone and layer over the plate), ``pre_analysis_fraction``,
``damage_overlap``, ``crack_surface_error``, ``rebound_error``, ``broken_pairs_error``
(:func:`mca_fem.bench.adaptive_compare.compare`), ``automata_mca``, ``automata_initial``,
``automata_final``, ``conversions``, ``wall_mca_s``, ``wall_coupled_s``, the plate's size
and the automaton radius.
"""

from __future__ import annotations

import math

__all__ = ["FULL", "QUICK", "hex_sites", "large_scene", "run_large_case"]

#: the full plate: width, height, automaton radius [m]
FULL = (0.2, 0.1, 1.5e-4)
#: the quick plate: width, height, automaton radius [m]
QUICK = (0.12, 0.06, 3e-4)
#: the disc: radius [m], speed [m/s]; the run's end [s]
DISC_R, SPEED, END_TIME = 2.5e-3, 20.0, 25e-6


def hex_sites(W: float, H: float, radius: float) -> int:
    """About how many automata of radius ``radius`` [m] a hexagonal lattice puts in a W x H
    [m] box: the rows √3 r apart, 2 r apart along a row, both edges held (the count of
    :func:`mca_fem.mca.packing.fill_region` within a row or so)."""
    for name, v in (("W", W), ("H", H), ("radius", radius)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"hex_sites: {name} must be a positive length [m], got {v!r}")
    rows = math.floor(H / (math.sqrt(3.0) * radius) * (1 + 1e-12)) + 1
    per_row = W / (2.0 * radius) + 0.5  # rows alternate n + 1 and n sites
    return int(round(rows * per_row))


def large_scene(quick: bool = False, radius: float | None = None, h: float | None = None):
    """The plate of the module docstring (a :class:`mca_fem.scene.Scene` with a hand-drawn
    30 x 15 mm zone that only mode ``coupled`` would read; ``radius`` [m] overrides the
    automaton radius, ``h`` [m] the FE size far away: default 1 mm, 2 mm on the quick plate)."""
    from dataclasses import replace

    from mca_fem.scene import plate_impact

    W, H, r = QUICK if quick else FULL
    r = r if radius is None else radius
    scene = plate_impact(W=W, H=H, zone_w=0.03, zone_h=0.015, layer=max(2e-3, 5 * r),
                        radius=r, h=h or (2e-3 if quick else 1e-3), R=DISC_R, speed=SPEED,
                        end_time=END_TIME, frames=1, uniform=True, grow=True)
    return replace(scene, name=f"large glass plate {1e3 * W:g} x {1e3 * H:g} mm")


def run_large_case(quick: bool = False, radius: float | None = None,
                   h: float | None = None) -> dict:
    """Both runs of the plate (:func:`large_scene`'s arguments) and their figures (module
    docstring)."""
    from mca_fem.bench.adaptive_compare import auto_figures, auto_scene, compare, run_both

    scene = large_scene(quick, radius, h)
    res, walls = run_both({"mca": scene, "coupled": auto_scene(scene)}, "large plate")
    err = compare(res["coupled"], res["mca"])
    auto = auto_figures(res["coupled"], res["mca"], walls["coupled"], [walls["mca"]])
    g = scene.geometry.args
    return {"plate_m": [g["L"], g["H"]], "radius_m": scene.mca.radius, "h_far_m": g["h"],
            "speedup_large_2d": walls["mca"] / walls["coupled"],
            "wall_mca_s": walls["mca"], "wall_coupled_s": walls["coupled"],
            "zone_fraction_initial": auto["zone_fraction_initial"],
            "zone_fraction_final": err["zone_fraction_final"],
            "pre_analysis_fraction": auto["pre_analysis_fraction"],
            "pre_analysis_s": auto["pre_analysis_s"],
            **{k: err[k] for k in ("damage_overlap", "crack_surface_error", "rebound_error",
                                   "broken_pairs_error", "broken_pairs_mca", "broken_pairs",
                                   "automata_mca", "automata_initial", "automata_final",
                                   "conversions", "growth_wall_s")}}


def print_large(f: dict) -> None:
    """The two lines of ``mca-fem bench adaptive``'s report on the large plate."""
    W, H = f["plate_m"]
    print(f"  large plate {1e3 * W:g} x {1e3 * H:g} mm, r = {1e3 * f['radius_m']:g} mm: all-MCA "
          f"{f['automata_mca']} automata {f['wall_mca_s']:.1f} s, coupled (zone \"auto\") "
          f"{f['automata_initial']} -> {f['automata_final']} automata "
          f"({f['conversions']} conversions) {f['wall_coupled_s']:.1f} s: speedup "
          f"{f['speedup_large_2d']:.2f}")
    print(f"    zone {100 * f['zone_fraction_initial']:.1f} -> "
          f"{100 * f['zone_fraction_final']:.1f} % of the plate, pre-analysis "
          f"{100 * f['pre_analysis_fraction']:.0f} % of the run; against all-MCA: crack "
          f"surface {100 * f['crack_surface_error']:+.1f} %, rebound "
          f"{100 * f['rebound_error']:+.1f} %, damage overlap {f['damage_overlap']:.3f}")
