"""The coupled run's figures against the all-MCA run's on one lattice (``mca-fem bench
adaptive`` and its sibling cases), the scene's plate written for an automatic zone, and the
interface band over an ensemble of runs whose projectile speed differs below any physical
significance (:func:`band_ensemble`)."""

from __future__ import annotations

import statistics

import numpy as np

from mca_fem.bench.damage_measures import band_count, damage_overlap, ratio_of_means

__all__ = ["compare", "auto_scene", "auto_figures", "run_both", "with_speed_factor",
           "ensemble_factors", "band_ensemble"]


def _relative(a: float, ref: float) -> float:
    return float((a - ref) / ref) if ref else float("nan")


def compare(coupled, allmca) -> dict:
    """The coupled run's figures against the all-MCA run's (two :class:`mca_fem.runner.api.
    Result` of the same scene with one projectile, moving along y; the keys:
    :mod:`mca_fem.bench.adaptive`)."""
    cs, mca = coupled.solver, allmca.solver
    sc, sm = coupled.summary, allmca.summary
    r = float(sc["radius_m"])
    n_body = int(cs.n_body)
    xc = np.asarray(cs.mca.model.x0)[:n_body]
    hc = cs.mca.damage()[:n_body] > 0
    xm = np.asarray(mca.model.x0)
    hm = mca.damage() > 0
    body_m = xm.shape[0] - (cs.mca.model.n - n_body)  # the same projectile automata last
    xm, hm = xm[:body_m], hm[:body_m]
    edge = cs.zone_outline_initial
    band_c = band_count(xc, hc, edge, 4.0 * r)
    band_m = band_count(xm, hm, edge, 4.0 * r)
    name = next(iter(sc["projectiles"]))  # the scene's one projectile (the disc, the ball)
    vc = sc["projectiles"][name]["residual_velocity"][1]
    vm = sm["projectiles"][name]["residual_velocity"][1]
    z = sc["zone"]
    return {
        "automata_mca": int(sm["automata"]), "automata_initial": int(z["automata_initial"]),
        "automata_final": int(z["automata_final"]),
        "zone_fraction_final": float(z["zone_fraction_final"]),
        "conversions": int(z["conversions"]), "growth_wall_s": float(z["growth_wall_s"]),
        "conversion_energy_max": float(z["conversion_energy_max"]),
        "broken_pairs_mca": int(sm["broken_pairs"]), "broken_pairs": int(sc["broken_pairs"]),
        "broken_pairs_error": _relative(sc["broken_pairs"], sm["broken_pairs"]),
        "crack_surface_error": _relative(sc["crack_surface"], sm["crack_surface"]),
        "rebound_error": _relative(vc, vm),
        "damage_overlap": damage_overlap(xm, hm, xc, hc, r),
        "interface_band_ratio": band_c / band_m if band_m else float("nan"),
        "interface_band": [band_c, band_m],
    }


def auto_scene(scene):
    """``scene`` (a :func:`mca_fem.scene.plate_impact` plate, one material everywhere) written
    without its zone: the rectangle alone, one cell group, ``mca.zone = "auto"``."""
    from dataclasses import replace

    from mca_fem.scene import MeshBuilder

    args = {k: scene.geometry.args[k] for k in ("L", "H", "h")}
    material = scene.materials[scene.mca.zone]
    return replace(scene, geometry=MeshBuilder("rectangle", args),
                   materials={"domain": material}, mca=replace(scene.mca, zone="auto"),
                   name=f"{scene.name} (automatic zone)")


def auto_figures(res, allmca, wall: float, wall_mca: list[float]) -> dict:
    """The figures of a ``mca.zone = "auto"`` coupled run ``res`` (wall time ``wall`` [s])
    against the all-MCA run ``allmca`` (wall times ``wall_mca`` [s]): its preparation's cost
    and first zone, and ``auto_*`` keys of :func:`compare`'s."""
    z = res.summary["zone_auto"]
    errors = compare(res, allmca)
    keep = ("automata_initial", "automata_final", "zone_fraction_final", "conversions",
            "broken_pairs", "broken_pairs_error", "crack_surface_error", "rebound_error",
            "damage_overlap", "interface_band_ratio")
    return {"pre_analysis_fraction": float(z["fraction_of_run"]),
            "pre_analysis_s": float(z["wall_s"]),
            "pre_analysis_steps_s": float(z["pre_analysis"]["wall_s"]),
            "pre_analysis_steps_fraction": float(z["pre_analysis_fraction"]),
            "remesh_s": float(z["remesh_wall_s"]), "zone_pictures_s": float(z["output_wall_s"]),
            "zone_fraction_initial": float(z["zone_fraction_initial"]),
            "wall_auto_s": wall, "speedup_auto": statistics.median(wall_mca) / wall,
            **{f"auto_{k}": errors[k] for k in keep}}


def run_both(scenes: dict, label: str) -> tuple[dict, dict]:
    """Run each of ``scenes`` ({mode: Scene}, e.g. "mca" and "coupled") one after the other in
    a temporary folder; returns (results, wall times [s]) by mode. A run that does not
    complete raises RuntimeError naming ``label`` and the mode."""
    import tempfile
    import time
    import warnings
    from pathlib import Path

    from mca_fem.runner.api import run

    walls, res = {}, {}
    with tempfile.TemporaryDirectory(prefix="mca-fem-adaptive-") as tmp, \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zone-growth and scene notes
        for mode, sc in scenes.items():
            t0 = time.perf_counter()
            res[mode] = run(sc, mode, Path(tmp) / mode, progress=False)
            walls[mode] = time.perf_counter() - t0
            if res[mode].status != "completed":
                raise RuntimeError(f"bench adaptive, {label}: the {mode} run ended "
                                   f"{res[mode].status}: {res[mode].summary.get('message')}")
    return res, walls


def with_speed_factor(scene, factor: float):
    """``scene`` with every projectile's velocity [m/s] multiplied by ``factor`` (> 0)."""
    import math
    from dataclasses import replace

    if not (math.isfinite(factor) and factor > 0.0):
        raise ValueError(f"with_speed_factor: factor must be a finite number > 0, got {factor!r}")
    return replace(scene, projectiles=[replace(p, velocity=[float(c) * factor
                                                            for c in p.velocity])
                                       for p in scene.projectiles])


def ensemble_factors(count: int, spread: float = 1e-4) -> list[float]:
    """``count`` speed factors 1, 1 + s, 1 − s, 1 + 2 s, 1 − 2 s, ... (s = ``spread``): the
    main job's impact speed changed by a few parts in 10⁴ (2 mm/s at 20 m/s; round-off,
    1e-12 to 1e-6, leaves its every broken pair as it is: docs/coupling.md, "The interface
    measure's own spread")."""
    if count < 1:
        raise ValueError(f"ensemble_factors: count must be >= 1, got {count!r}")
    if not (spread > 0.0 and spread < 0.01):
        raise ValueError(f"ensemble_factors: spread must be in (0, 0.01), got {spread!r}")
    return [1.0 + spread * ((k + 1) // 2) * (1 if k % 2 else -1) for k in range(count)]


def band_ensemble(scene, factors, width_radii: float = 4.0) -> dict:
    """The interface band (damaged automata within ``width_radii`` automaton radii of the first
    zone's edge) of ``scene`` run coupled and all-MCA at each of the projectile speed
    ``factors`` (:func:`with_speed_factor`); returns {"factors", "band_coupled",
    "band_mca" (one count per factor), "ratio" (their means' ratio), "ratio_se" (its standard
    error, :func:`ratio_of_means`), "ratio_each" (per factor), "band_mca_spread" (the all-MCA
    counts' relative standard deviation)}."""
    counts: dict[str, list[int]] = {"coupled": [], "mca": []}
    for f in factors:
        sc = with_speed_factor(scene, f)
        res, _ = run_both({"coupled": sc, "mca": sc}, f"band ensemble, speed x {f!r}")
        cs, mca = res["coupled"].solver, res["mca"].solver
        r = float(res["coupled"].summary["radius_m"])
        n_body = int(cs.n_body)
        edge = cs.zone_outline_initial
        body_m = mca.model.n - (cs.mca.model.n - n_body)  # the projectile automata last
        counts["coupled"].append(band_count(np.asarray(cs.mca.model.x0)[:n_body],
                                            cs.mca.damage()[:n_body] > 0, edge,
                                            width_radii * r))
        counts["mca"].append(band_count(np.asarray(mca.model.x0)[:body_m],
                                        mca.damage()[:body_m] > 0, edge, width_radii * r))
    ratio, se = ratio_of_means(counts["coupled"], counts["mca"])
    m = np.asarray(counts["mca"], float)
    spread = float(m.std(ddof=1) / m.mean()) if m.size > 1 and m.mean() > 0 else 0.0
    return {"factors": list(factors), "band_coupled": counts["coupled"],
            "band_mca": counts["mca"], "ratio": ratio, "ratio_se": se,
            "ratio_each": [c / b if b else float("nan")
                           for c, b in zip(counts["coupled"], counts["mca"])],
            "band_mca_spread": spread}
