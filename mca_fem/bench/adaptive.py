"""Automata only where needed: the main job's plate coupled with a growing zone against the
same plate all automata, side by side.

``mca-fem bench adaptive [--quick] [--rounds N] [--json]``: the scene of ``mca-fem demo``
(:func:`mca_fem.demo.impact_scene`: a glass plate breakable everywhere, a disc at 20 m/s; the
first zone under the impact point grows with the cone crack) in mode ``coupled`` and in mode
``mca``, alternated in ``rounds`` (one thread each, one after the other in this process,
after a warm-up of both on a tiny plate).
Printed (and ``--json``):

* ``speedup``: all-MCA wall time over coupled wall time, median of the per-round ratios (set-up
  included: a growing zone's rebuilds are part of its cost), with ``rounds`` and each run's
  wall time;
* ``automata_mca``, ``automata_initial``, ``automata_final``, ``zone_fraction_final``,
  ``conversions``, ``growth_wall_s``;
* the coupled run's errors against the all-MCA run: ``broken_pairs_error``,
  ``crack_surface_error``, ``rebound_error`` (relative), ``damage_overlap`` (the all-MCA run's
  damaged automata whose lattice site is damaged in the coupled run too, as a fraction; the
  two runs share the lattice) and ``interface_band_ratio`` (damaged automata within 2
  diameters of the first zone's edge, coupled over all-MCA: an artefact of the old layer
  shows as > 1).

The same plate written without any zone group (the body, its support and the disc) then runs
once more in mode ``coupled`` with ``mca.zone = "auto"`` (:mod:`mca_fem.zone_auto`: the first
zone from a pre-analysis, then growth): ``pre_analysis_fraction`` (the preparation's wall time
over the coupled run's own: the pre-analysis, the new mesh and the zone's pictures;
``pre_analysis_steps_fraction`` the pre-analysis' FE steps and probes alone),
``zone_fraction_initial`` (its first zone and layer over the
plate), ``wall_auto_s``, ``speedup_auto`` (the all-MCA rounds' median wall time over it) and
its errors against the last all-MCA run, ``auto_*`` (the keys of the hand-drawn zone's).

Last, a crack that runs out of its first zone (:mod:`mca_fem.bench.adaptive_crack`: the
Kalthoff–Winkler plate at r = 0.5 mm, quick 1 mm, one run per mode): ``crack_length_error``
and the ``strip_*`` keys. Then the large plate of issue 16 (:mod:`mca_fem.bench.adaptive_large`:
200 x 100 mm at r = 0.15 mm, quick 120 x 60 mm at r = 0.3 mm; all-MCA against ``mca.zone =
"auto"``, one run per mode): ``speedup_large_2d`` and the ``large_2d`` block (the issue's keys
``zone_fraction_initial``, ``zone_fraction_final``, ``pre_analysis_fraction``,
``damage_overlap``, ``crack_surface_error``, ``rebound_error`` of that plate, its automata
counts and wall times). Last the 3D plate (:mod:`mca_fem.bench.adaptive_large3d`: a steel
sphere on a glass plate 40 x 6 x 40 mm at r = 0.25 mm, quick 20 x 4 x 20 mm; all-MCA against
``mca.zone = "auto"``): ``speedup_large_3d`` and the ``large_3d`` block (the same keys).
``speedup_vs_mca`` and ``interface_damage_ratio`` are the issue's
names of ``speedup`` and ``interface_band_ratio``.

``--ensemble K`` (default 0: none) runs the scene K more times in both modes, the disc's speed
multiplied by 1, 1 ± 1e-4, 1 ± 2e-4, ... (:func:`mca_fem.bench.adaptive_compare.band_ensemble`):
``interface_band_ensemble`` holds each run's band count, the ratio of the means with its
standard error and the all-MCA counts' relative spread. One pair of runs is one draw of the
band ratio (the main job's all-MCA band moves by 17 % for a speed 1e-4 faster:
docs/coupling.md, "The interface measure's own spread").

Figures only: nothing is asserted on speed (tests/bench checks the measures).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from mca_fem.bench.adaptive_compare import (auto_figures, auto_scene, band_ensemble, compare,
                                            ensemble_factors)
from mca_fem.bench.damage_measures import band_count, damage_overlap

__all__ = ["damage_overlap", "band_count", "compare", "auto_scene", "run_adaptive",
           "add_arguments", "main"]


def _warm_up() -> None:
    """Compile (or load from the caches) the kernels and forms of both modes on a tiny plate,
    so that no round pays for them."""
    import warnings

    from mca_fem.runner.api import run
    from mca_fem.scene import plate_impact

    tiny = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3,
                        radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, end_time=2e-7,
                        frames=1, uniform=True, grow=True)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in ("coupled", "mca"):
            run(tiny, mode, Path(tmp) / mode, progress=False)


def run_adaptive(quick: bool, rounds: int, ensemble: int = 0) -> dict:
    """The side-by-side runs (module docstring; ``ensemble`` perturbed pairs more, 0: none);
    returns the figures."""
    import numba

    from mca_fem.demo import impact_scene
    from mca_fem.runner.api import run

    numba.set_num_threads(1)
    scene = impact_scene(quick)
    _warm_up()
    walls: dict[str, list[float]] = {"coupled": [], "mca": []}
    last = {}
    with tempfile.TemporaryDirectory(prefix="mca-fem-adaptive-") as tmp:
        for k in range(rounds):
            order = ("coupled", "mca") if k % 2 == 0 else ("mca", "coupled")
            for mode in order:
                t0 = time.perf_counter()
                res = run(scene, mode, Path(tmp) / f"{mode}-{k}", progress=False)
                walls[mode].append(time.perf_counter() - t0)
                if res.status != "completed":
                    raise RuntimeError(f"bench adaptive: the {mode} run ended {res.status}: "
                                       f"{res.summary.get('message')}")
                last[mode] = res
        figures = compare(last["coupled"], last["mca"])
        t0 = time.perf_counter()
        res = run(auto_scene(scene), "coupled", Path(tmp) / "auto", progress=False)
        wall = time.perf_counter() - t0
        if res.status != "completed":
            raise RuntimeError(f"bench adaptive: the automatic zone's run ended {res.status}: "
                               f"{res.summary.get('message')}")
        figures.update(auto_figures(res, last["mca"], wall, walls["mca"]))
    if ensemble > 0:
        figures["interface_band_ensemble"] = band_ensemble(scene, ensemble_factors(ensemble))
    from mca_fem.bench.adaptive_crack import run_crack_case

    strip = run_crack_case(1e-3 if quick else 0.5e-3)
    from mca_fem.bench.adaptive_large import run_large_case

    large = run_large_case(quick)
    from mca_fem.bench.adaptive_large3d import run_large3d_case

    large3d = run_large3d_case(quick)
    ratios = [m / c for m, c in zip(walls["mca"], walls["coupled"])]
    speedup = statistics.median(ratios)
    return {"scene": scene.name, "quick": quick, "rounds": rounds,
            "speedup": speedup, "speedup_vs_mca": speedup, "speedups": ratios,
            "wall_coupled_s": walls["coupled"], "wall_mca_s": walls["mca"], **figures,
            "interface_damage_ratio": figures["interface_band_ratio"],
            "crack_length_error": strip["crack_length_error"],
            **{"strip_" + k: v for k, v in strip.items()},
            "speedup_large_2d": large["speedup_large_2d"], "large_2d": large,
            "speedup_large_3d": large3d["speedup_large_3d"], "large_3d": large3d}


def _print(f: dict) -> None:
    print(f"bench adaptive: {f['scene']} ({'quick' if f['quick'] else 'full'}), "
          f"{f['rounds']} round(s) alternated, one thread")
    print(f"  all-MCA {f['automata_mca']} automata: "
          + ", ".join(f"{w:.1f}" for w in f["wall_mca_s"]) + " s")
    print(f"  coupled, growing zone {f['automata_initial']} -> {f['automata_final']} automata "
          f"({100 * f['zone_fraction_final']:.0f} % of the plate, {f['conversions']} "
          f"conversions, {f['growth_wall_s']:.1f} s of rebuilds in the last): "
          + ", ".join(f"{w:.1f}" for w in f["wall_coupled_s"]) + " s")
    print(f"  speedup (all-MCA over coupled, median of the rounds): {f['speedup']:.2f}")
    print(f"  against all-MCA: broken pairs {100 * f['broken_pairs_error']:+.1f} %, crack "
          f"surface {100 * f['crack_surface_error']:+.1f} %, rebound "
          f"{100 * f['rebound_error']:+.1f} %, damage overlap {f['damage_overlap']:.3f}, "
          f"interface band {f['interface_band'][0]} / {f['interface_band'][1]} "
          f"(ratio {f['interface_band_ratio']:.2f})")
    print(f"  the plate without a zone group, mca.zone = \"auto\": pre-analysis "
          f"{f['pre_analysis_s']:.1f} s ({100 * f['pre_analysis_fraction']:.0f} % of the coupled "
          f"run's {f['wall_auto_s'] - f['pre_analysis_s']:.1f} s; FE and probes "
          f"{f['pre_analysis_steps_s']:.1f} s = {100 * f['pre_analysis_steps_fraction']:.0f} "
          f"%, mesh {f['remesh_s']:.1f} s, pictures "
          f"{f['zone_pictures_s']:.1f} s), first zone {100 * f['zone_fraction_initial']:.0f} % "
          f"of the plate, {f['auto_automata_initial']} -> {f['auto_automata_final']} automata "
          f"({f['auto_conversions']} conversions), speedup {f['speedup_auto']:.2f}")
    print(f"    against all-MCA: broken pairs {100 * f['auto_broken_pairs_error']:+.1f} %, crack "
          f"surface {100 * f['auto_crack_surface_error']:+.1f} %, rebound "
          f"{100 * f['auto_rebound_error']:+.1f} %, damage overlap "
          f"{f['auto_damage_overlap']:.3f}, interface band ratio "
          f"{f['auto_interface_band_ratio']:.2f}")
    print(f"  a crack out of its first zone (Kalthoff-Winkler plate, r = "
          f"{1e3 * f['strip_radius_m']:g} mm, first zone 12 d at the notch tip): all-MCA "
          f"{f['strip_automata_mca']} automata {f['strip_wall_mca_s']:.1f} s, coupled "
          f"{f['strip_automata_initial']} -> {f['strip_automata_final']} automata "
          f"({f['strip_conversions']} conversions) {f['strip_wall_coupled_s']:.1f} s "
          f"(speedup {f['strip_speedup']:.2f}); crack length error "
          f"{100 * f['crack_length_error']:.1f} % of the final reach, path within "
          f"{f['strip_path_distance_d']:.2f} d, broken pairs "
          f"{100 * f['strip_broken_pairs_error']:+.1f} %, angles {f['strip_angle_deg']}, "
          f"interface band {f['strip_interface_band']}")
    ens = f.get("interface_band_ensemble")
    if ens:
        print(f"  interface band over {len(ens['factors'])} disc speeds x (1 +- k 1e-4): coupled "
              f"{ens['band_coupled']}, all-MCA {ens['band_mca']} (spread "
              f"{100 * ens['band_mca_spread']:.0f} %), ratio of the means {ens['ratio']:.3f} "
              f"+- {ens['ratio_se']:.3f}")
    from mca_fem.bench.adaptive_large import print_large

    print_large(f["large_2d"])
    from mca_fem.bench.adaptive_large3d import print_large3d

    print_large3d(f["large_3d"])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench adaptive``."""
    parser.add_argument("--quick", action="store_true",
                        help="the demo's quick plate (60 x 30 mm, r = 0.25 mm) and the large "
                        "plate at 120 x 60 mm, r = 0.3 mm and the 3D plate at 20 x 4 x 20 mm "
                        "instead")
    parser.add_argument("--rounds", type=int, default=None,
                        help="alternated rounds (default 3, quick 1)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--ensemble", type=int, default=0,
                        help="K more pairs of runs at disc speeds x (1 +- k 1e-4) for the "
                        "interface band's ensemble ratio (default 0: none)")


def main(args: argparse.Namespace) -> int:
    """Run the benchmark; exit code 0, or 2 for a bad option."""
    rounds = args.rounds if args.rounds is not None else (1 if args.quick else 3)
    if rounds < 1:
        print(f"--rounds must be >= 1, got {rounds}")
        return 2
    ensemble = getattr(args, "ensemble", 0)
    if ensemble < 0:
        print(f"--ensemble must be >= 0, got {ensemble}")
        return 2
    figures = run_adaptive(args.quick, rounds, ensemble)
    if args.json:
        print(json.dumps(figures))
    else:
        _print(figures)
    return 0
