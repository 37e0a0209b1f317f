"""The cost of building a coupled scene, and of rebuilding it at each growth event (issues 14
and 17): ``python -m mca_fem.bench.setup_cost [--quick] [--json] [--steps N]``.

Two figures, one thread, printed (no target is asserted; issue 17 asks set-up ≤ 25 % of the
stepping):

* **the main job** (``mca-fem demo``, :func:`mca_fem.demo.impact_scene`: coupled, the zone
  grows): ``setup_s`` (mesh, fill, weights, stable steps, factor: the run's own ``setup_s``),
  the growth rebuilds (``growth_wall_s``, per event), the stepping (the loop less the
  rebuilds) and ``setup_fraction`` = set-up / stepping. ``--quick``: the demo's quick plate;
* **a 3D sphere on a glass block** (issue 17's scene, :func:`block_scene`: 30 × 12 × 30 mm,
  zone 10 × 5 × 10 mm under the top face's middle, 1.5 mm layer, FCC r = 0.3 mm, tetrahedra
  of one automaton diameter in zone and layer, 3 mm away, a steel sphere R = 2.2 mm at
  30 m/s, the size graded over 2 h beyond the layer, meshed by gmsh's HXT; ``--quick``:
  12 × 6 × 12 mm, zone 4 × 2 × 4 mm, r = 0.25 mm, R = 1 mm): the set-up
  (mesh + :func:`mca_fem.coupled_run.build_coupled`), the coupled step (median over blocks
  of steps before contact) and ``setup_fraction`` = set-up / (``RUN_STEPS`` × step): the
  stepping of issue 17's run of that scene (21 s at 87 ms a step). The set-up is the first
  scene of a fresh process: it includes the kernels' Numba cache loads (and any compilation)
  and the imports made inside the build, not those of dolfinx and the package before it.
  ``setup_warm_s`` / ``setup_fraction_warm``: the same scene built again in that process (a
  second scene of a session, or a growth rebuild's share of it). ``*_cpu_s``: the process's
  CPU time of the same, ``setup_fraction_cpu`` / ``setup_fraction_warm_cpu`` their ratios
  to 241 steps' CPU time (less sensitive to the other processes of a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

#: FE steps of issue 17's 3D run (21 s of stepping at 87 ms per step)
RUN_STEPS = 241
#: the block's size transition beyond the layer, in far sizes h (``meshes.box``'s
#: ``transition``): its zone does not grow, so 2 h (docs/benchmarks.md, 2026-12-25d)
TRANSITION = 2.0
#: the block's 3D meshing algorithm (``meshes.box``'s ``algorithm3d``): gmsh's HXT meshes it
#: ~5x faster than its default Delaunay (14 % fewer tetrahedra; the FE stable step 4.6 %
#: shorter, so the run takes ~5 % more steps than the 241 the fractions count)
#: (docs/benchmarks.md, "3D set-up: gmsh and the pre-analysis (2026-12-25, session 13)")
ALGORITHM_3D = "hxt"

def block_scene(size: str = "full", transition: float | None = TRANSITION,
                algorithm3d: str | None = ALGORITHM_3D):
    """Issue 17's sphere on a glass block (module docstring), coupled, no growth: the scene of
    ``bench coupling``'s 3D block (:func:`mca_fem.bench.coupling3d.sphere_block`) with a
    layer of 2.5 d, tetrahedra of one d in zone and layer, the sphere 1.1 r above, 20 µs; the
    mesh graded to the far size over ``transition`` × h beyond the layer (the ``box``
    builder's keyword; None: its default 5 h), meshed by gmsh's ``algorithm3d`` (None: gmsh's
    default, Delaunay)."""
    from dataclasses import replace

    from mca_fem.bench.coupling3d import sphere_block

    sc = replace(sphere_block(size, layer_d=2.5, h_over_d=1.0, gap=1.1), end_time=2e-5)
    args = dict(sc.geometry.args)
    if transition is not None:
        args["transition"] = transition * args["h"]
    if algorithm3d is not None:
        args["algorithm3d"] = algorithm3d
    return replace(sc, geometry=replace(sc.geometry, args=args))


def _timed_build(sc, folder):
    """Mesh and build ``sc`` in ``folder``: (geo, coupled scene, mesh wall [s], build wall [s],
    process CPU of both [s])."""
    import warnings
    from pathlib import Path

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    c0, t0 = time.process_time(), time.perf_counter()
    geo = load(sc.geometry)
    t1 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, geo, Path(folder))  # folder: an existing directory
    return geo, cs, t1 - t0, time.perf_counter() - t1, time.process_time() - c0


def measure_block(size: str = "full", steps: int = 5, blocks: int = 6,
                  transition: float | None = TRANSITION,
                  algorithm3d: str | None = ALGORITHM_3D) -> dict:
    """The 3D block's set-up [s] (mesh, build; cold and again warm) and coupled step [s]
    (median of ``blocks`` blocks of ``steps`` FE steps, after 2 warm steps)."""
    import tempfile

    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numpy as np

    sc = block_scene(size, transition, algorithm3d)
    with tempfile.TemporaryDirectory(prefix="setup-cost-") as tmp:
        geo, cs, mesh_s, build_s, cpu = _timed_build(sc, tmp)
        cp = cs.coupler
        cs_n = (cs.mca.model.n, cs.n_body, cs.fe.state.u.x.array.size)
        cp.step(2)
        per, per_cpu = [], []
        for _ in range(blocks):
            t, c = time.perf_counter(), time.process_time()
            cp.step(steps)
            per.append((time.perf_counter() - t) / steps)
            per_cpu.append((time.process_time() - c) / steps)
        step, step_cpu = float(np.median(per)), float(np.median(per_cpu))
        setup = mesh_s + build_s
        cells = int(geo.mesh.topology.index_map(geo.dim).size_global)
        fe_crit = float(cp.fe.dt_crit)
        dt = float(cp.dt)
        del cs, cp, geo
        _, _, mesh_warm, build_warm, cpu_warm = _timed_build(sc, tmp)
    warm = mesh_warm + build_warm
    return {"size": size, "algorithm3d": algorithm3d, "automata": int(cs_n[0]),
            "n_body": int(cs_n[1]),
            "dofs": int(cs_n[2]), "cells": cells, "dt_s": dt, "fe_crit_s": fe_crit,
            "mesh_s": mesh_s, "build_s": build_s,
            "setup_s": setup, "step_s": step, "setup_in_steps": setup / step,
            "setup_fraction": setup / (RUN_STEPS * step),
            "setup_cpu_s": cpu, "mesh_warm_s": mesh_warm, "build_warm_s": build_warm,
            "setup_warm_s": warm, "setup_warm_cpu_s": cpu_warm, "step_cpu_s": step_cpu,
            "setup_fraction_cpu": cpu / (RUN_STEPS * step_cpu),
            "setup_fraction_warm_cpu": cpu_warm / (RUN_STEPS * step_cpu),
            "setup_fraction_warm": warm / (RUN_STEPS * step)}


def measure_main_job(quick: bool = False) -> dict:
    """The main job coupled with growth (module docstring): set-up, rebuilds, stepping [s]."""
    import tempfile
    import warnings
    from pathlib import Path

    from mca_fem.demo import impact_scene
    from mca_fem.runner.api import run

    sc = impact_scene(quick=True) if quick else impact_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        res = run(sc, "coupled", Path(tempfile.mkdtemp(prefix="setup-cost-")) / "o",
                  progress=False)
        wall = time.perf_counter() - t
    s = res.summary
    zone = s.get("zone") or {}
    growth = float(zone.get("growth_wall_s", 0.0))
    events = int(zone.get("conversions", 0))
    stepping = s["wall_s"] - growth
    return {"quick": quick, "wall_s": wall, "setup_s": s["setup_s"], "loop_s": s["wall_s"],
            "growth_s": growth, "events": events,
            "growth_per_event_s": growth / events if events else 0.0,
            "stepping_s": stepping, "setup_fraction": s["setup_s"] / stepping,
            "automata_final": zone.get("automata_final"), "broken_pairs": s["broken_pairs"]}


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring)."""
    import numba

    ap = argparse.ArgumentParser(prog="python -m mca_fem.bench.setup_cost")
    ap.add_argument("--quick", action="store_true", help="the small plate and block")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--only", choices=("main", "block"), help="one of the two figures")
    ap.add_argument("--transition", type=float, default=TRANSITION,
                    help="the block's size transition beyond the layer in far sizes h "
                         "(0: the box builder's default, 5 h)")
    ap.add_argument("--algorithm3d", default=ALGORITHM_3D,
                    help="gmsh's 3D algorithm for the block (hxt, delaunay, frontal; "
                         "'gmsh': gmsh's own default)")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    out = {}
    if args.only in (None, "main"):
        out["main_job"] = measure_main_job(args.quick)
    if args.only in (None, "block"):
        out["block_3d"] = measure_block("quick" if args.quick else "full",
                                        transition=args.transition or None,
                                        algorithm3d=None if args.algorithm3d == "gmsh"
                                        else args.algorithm3d)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for name, figures in out.items():
            print(name + ": " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else
                                          f"{k} {v}" for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
