"""The large 3D scene of issue 16: a steel sphere on a glass plate, all automata against coupled
with an automatic first zone.

A glass plate (E = 70 GPa, ν = 0.22, ε_crit = 3e-3, breakable everywhere) of L x T x L (the
thickness T along y), held on its bottom face (y = 0), hit at the middle of its top face by a
steel sphere (R = 1 mm, 55 FCC automata) at 60 m/s, its lowest automaton 2.1 radii above the
plate's top row of automata (0.1 r clear, as :func:`mca_fem.scene.plate_impact` places its
disc), 5 µs. The plate is written without
any zone group (:func:`plate3d_scene`: the box, its support and the sphere, ``mca.zone =
"auto"``): mode ``coupled`` finds its first zone by the pre-analysis of
:mod:`mca_fem.zone_auto` and grows it; mode ``mca`` fills the whole plate with FCC automata
on the same lattice. Sizes (:data:`FULL`: 40 x 6 x 40 mm at r = 0.25 mm, about 108,000
automata all-MCA; :data:`QUICK`: 20 x 4 x 20 mm at r = 0.25 mm, about 18,000).

Both runs step at :data:`SAFETY` of their stable step: 3D all-MCA fracture has converged broken
pairs at 0.6, not at the default 0.9 (examples/sphere_impact_3d.py: 298 broken pairs at 0.9,
256 at 0.733 and 0.6 on the 10 x 5 x 10 mm block).

Figures (:func:`run_large3d_case`; ``mca-fem bench adaptive`` reports them in its ``large_3d``
block and ``speedup_large_3d``): the keys of the 2D plate (:mod:`mca_fem.bench.adaptive_large`)
with ``speedup_large_3d``.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np

__all__ = ["FULL", "QUICK", "SAFETY", "plate3d_scene", "run_large3d_case", "print_large3d",
           "warm_up_3d"]

#: the full plate: side L, thickness T, automaton radius r [m]
FULL = (0.04, 0.006, 2.5e-4)
#: the quick plate: side L, thickness T, automaton radius r [m]
QUICK = (0.02, 0.004, 2.5e-4)
#: the sphere: radius [m], speed [m/s]; the run's end [s]
SPHERE_R, SPEED, END_TIME = 1e-3, 60.0, 5e-6
#: both runs' step as a fraction of their stable step (module docstring)
SAFETY = 0.6


def _top_row(T: float, radius: float) -> float:
    """The height [m] of the plate's top row of FCC sites (the lattice starts at the mesh's
    lower corner, :mod:`mca_fem.runner.automata_setup`)."""
    from mca_fem.mca.packing import fill_region

    side = 6.0 * radius
    pk = fill_region("fcc", radius, lambda x: np.ones(len(x), bool), [0.0, 0.0, 0.0],
                     [side, T, side], origin=[0.0, 0.0, 0.0])
    return float(np.asarray(pk.points)[:, 1].max())


def _lowest_site(radius: float) -> float:
    """How far [m] the sphere's lowest FCC site lies below its centre (the sphere's own
    lattice, centred on it: :func:`mca_fem.projectiles.add_projectiles`)."""
    from mca_fem.mca.packing import ball, fill_region

    c = np.zeros(3)
    pad = np.full(3, SPHERE_R + 2.0 * radius)
    pk = fill_region("fcc", radius, ball(c, SPHERE_R), c - pad, c + pad, origin=c)
    return float(-np.asarray(pk.points)[:, 1].min())


def plate3d_scene(L: float, T: float, radius: float, h: float | None = None,
                  end_time: float = END_TIME, safety: float = SAFETY):
    """The plate of the module docstring without any zone group (a :class:`mca_fem.scene.
    Scene` with ``mca.zone = "auto"``): side ``L`` [m], thickness ``T`` [m], automaton radius
    ``radius`` [m], tetrahedra of ``h`` [m] (default 2.5 mm, at most T / 1.5), end time [s]."""
    from mca_fem.scene import (MCASettings, MeshBuilder, Output, Projectile, Scene, Support,
                               glass, steel)

    for name, v in (("L", L), ("T", T), ("radius", radius), ("end_time", end_time)):
        if not (isinstance(v, (int, float)) and v > 0):
            raise ValueError(f"plate3d_scene: {name} must be a positive number, got {v!r}")
    if L < 8 * SPHERE_R or T < 8 * radius:
        raise ValueError(f"plate3d_scene: the plate ({L} x {T} m) must be at least "
                         f"{8 * SPHERE_R} m wide and 8 automaton radii ({8 * radius} m) thick")
    h = min(2.5e-3, T / 1.5) if h is None else h
    c = 0.5 * L
    top, lowest = _top_row(T, radius), _lowest_site(radius)
    ball = Projectile([c, top + 2.1 * radius + lowest, c], SPHERE_R, [0.0, -SPEED, 0.0],
                      steel(), "ball")
    return Scene(MeshBuilder("box", {"Lx": L, "Ly": T, "Lz": L, "h": h}),
                 {"domain": glass(3e-3)},
                 MCASettings(radius=radius, zone="auto", packing="fcc", grow=True,
                             grow_margin=3.0, grow_crack_distance=2.0, safety=safety),
                 end_time=end_time, supports=[Support("bottom")], projectiles=[ball],
                 output=Output(frames=1, energy_every=5, progress=False),
                 name=f"steel sphere on a glass plate {1e3 * L:g} x {1e3 * T:g} x {1e3 * L:g} mm")


def run_large3d_case(quick: bool = False, radius: float | None = None,
                     h: float | None = None) -> dict:
    """Both runs of the plate (:data:`QUICK` or :data:`FULL`; ``radius`` [m] and ``h`` [m]
    override the automaton radius and the far tetrahedra) one after the other, mode ``mca``
    first, after :func:`warm_up_3d`, and their figures (module docstring). The caller sets
    the threads."""
    from mca_fem.bench.adaptive_compare import auto_figures, compare, run_both

    L, T, r = QUICK if quick else FULL
    scene = plate3d_scene(L, T, r if radius is None else radius, h)
    warm_up_3d()
    res, walls = run_both({"mca": scene, "coupled": scene}, "3D plate")
    err = compare(res["coupled"], res["mca"])
    auto = auto_figures(res["coupled"], res["mca"], walls["coupled"], [walls["mca"]])
    sc, sm = res["coupled"].summary, res["mca"].summary
    z = sc["zone_auto"]
    return {"plate_m": [L, T, L], "radius_m": scene.mca.radius,
            "h_far_m": scene.geometry.args["h"],
            "speedup_large_3d": walls["mca"] / walls["coupled"],
            "wall_mca_s": walls["mca"], "wall_coupled_s": walls["coupled"],
            "setup_mca_s": float(sm["setup_s"]), "stepping_mca_s": float(sm["wall_s"]),
            "setup_coupled_s": float(sc["setup_s"]), "stepping_coupled_s": float(sc["wall_s"]),
            "fe_nodes": int(sc.get("fe_nodes", 0)), "dt_coupled_s": float(sc["dt_fe_s"]),
            "dt_mca_s": float(sm["dt_s"]),
            "zone_fraction_initial": auto["zone_fraction_initial"],
            "zone_fraction_final": err["zone_fraction_final"],
            "pre_analysis_fraction": auto["pre_analysis_fraction"],
            "pre_analysis_s": auto["pre_analysis_s"],
            "pre_analysis_steps_s": auto["pre_analysis_steps_s"],
            "remesh_s": auto["remesh_s"], "zone_pictures_s": auto["zone_pictures_s"],
            "indicator_max": float(z["indicator_max"]), "flagged_cells": int(z["flagged_cells"]),
            "contact_sites": int(z["contact_sites"]),
            "velocity_mca": sm["projectiles"]["ball"]["residual_velocity"],
            "velocity_coupled": sc["projectiles"]["ball"]["residual_velocity"],
            **{k: err[k] for k in ("damage_overlap", "crack_surface_error", "rebound_error",
                                   "broken_pairs_error", "broken_pairs_mca", "broken_pairs",
                                   "automata_mca", "automata_initial", "automata_final",
                                   "conversions", "growth_wall_s")}}


def print_large3d(f: dict) -> None:
    """The lines of ``mca-fem bench adaptive``'s report on the 3D plate."""
    L, T, _ = f["plate_m"]
    print(f"  3D plate {1e3 * L:g} x {1e3 * T:g} x {1e3 * L:g} mm, r = {1e3 * f['radius_m']:g} "
          f"mm, steel sphere: all-MCA {f['automata_mca']} automata {f['wall_mca_s']:.1f} s "
          f"(set-up {f['setup_mca_s']:.1f} s), coupled (zone \"auto\") "
          f"{f['automata_initial']} -> {f['automata_final']} automata "
          f"({f['conversions']} conversions, {f['fe_nodes']} FE nodes) "
          f"{f['wall_coupled_s']:.1f} s (set-up {f['setup_coupled_s']:.1f} s, growth "
          f"{f['growth_wall_s']:.1f} s): speedup {f['speedup_large_3d']:.2f}")
    print(f"    zone {100 * f['zone_fraction_initial']:.1f} -> "
          f"{100 * f['zone_fraction_final']:.1f} % of the plate, preparation "
          f"{100 * f['pre_analysis_fraction']:.0f} % of the run (pre-analysis "
          f"{f['pre_analysis_steps_s']:.1f} s, mesh {f['remesh_s']:.1f} s, pictures "
          f"{f['zone_pictures_s']:.1f} s); against all-MCA: broken pairs "
          f"{100 * f['broken_pairs_error']:+.1f} %, crack surface "
          f"{100 * f['crack_surface_error']:+.1f} %, rebound {100 * f['rebound_error']:+.1f} %, "
          f"damage overlap {f['damage_overlap']:.3f}")


def warm_up_3d() -> None:
    """Compile (or load from the caches) the 3D kernels and forms of both modes, the
    pre-analysis and the growth on a small plate (16 x 2 x 16 mm, four steps), so that the
    timed runs do not pay for them."""
    from mca_fem.runner.api import run

    tiny = plate3d_scene(0.016, 0.002, 2.5e-4)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in ("mca", "coupled"):
            run(tiny, mode, Path(tmp) / mode, progress=False, stop_after_steps=4)
