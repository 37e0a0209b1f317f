"""``mca-fem bench coupling``: cost of a coupled step against the two regions stepping alone.

The conforming coupled strip (``mca_fem.coupling.scenes``: FE | overlap | MCA | overlap | FE,
plane strain, steel) is stepped three ways at the same sizes and the same time step: the
coupled solver (both regions plus the constraint correction), the FE solver alone and the MCA
solver alone (each built the same way, without the coupling). ``overhead_fraction`` is
``coupled / (fe + mca) - 1`` (target <= 10 %, issue #17) at the common step (k = 1). Each region alone
runs in its own loop and so has the caches to itself; ``overhead_vs_alternated`` compares with
the two regions stepped alternately in one loop (no coupling), which is what the coupled step's
regions cost before any coupling work. Every loop is timed by the process's CPU time
(:data:`CLOCK`, one thread).

``fixed_cost_s`` (target <= 1e-4 s): the per-step cost of the coupling that does not grow with
the layer, the intercept of the coupling overhead (coupled − FE alone − MCA alone) against the
constraint rows from two layer widths of a smaller strip (:func:`measure_fixed_cost`).

The default k (``graded`` in the JSON): the elastic plate of ``plate_impact`` with its FE mesh
graded from h = d at the layer to a coarse far field, in three ways: the plain multi-rate step
(every FE cell at the step of the smallest, the automata at theirs), the multi-rate step with
element groups (:mod:`mca_fem.coupling.graded`: the far field at its own step Δ, the layer's
cells with the automata, k substeps), and the two regions alone (one FE step of the whole mesh +
k automaton steps). Reported: seconds per simulated microsecond of both coupled ways (their
ratio is the gain of the far field's own step) and the overhead of one element-group step
against FE + k MCA steps alone. Figures only; nothing is asserted.

The 3D block (``block3d`` in the JSON, :mod:`mca_fem.bench.coupling3d`): a steel sphere over a
glass block, coupled (layer 2.5 d, FE size 2 d in zone and layer), its step against the FE
and MCA steps alone (target ratio ≤ 1.15), the layer's share of the automata; full size also
``block3d_h1``, the same block with FE size d in the layer (the factor of K 4x larger).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


#: the clock of the strip's loops: the process's CPU time (one thread). On the shared machine
#: the wall clock also counts the waits for a core, which fall unevenly on the loops (load 7-9:
#: overhead_fraction 0.22 and fixed_cost_s 110 µs by the wall clock, 2026-12-25 session 15)
CLOCK = time.process_time


def _best(step, reps: int, steps: int) -> float:
    step(2)  # warm
    best = float("inf")
    for _ in range(reps):
        t0 = CLOCK()
        step(steps)
        best = min(best, (CLOCK() - t0) / steps)
    return best


def _strip(rows: int, cols: int, layer: int = 4):
    """The coupled strip (``layer`` overlap columns on each side) and the two regions built
    alone at its step: (coupled solver, FE alone, MCA alone)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.coupling import CoupledSolver
    from mca_fem.coupling.scenes import StripLayout, strip_fe_mesh, strip_mca_model
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.materials import STEEL
    from mca_fem.mca.solver import MCASolver

    layout = StripLayout(radius=1e-3, rows=rows, fe_left=cols, layer=layer, mca=cols,
                         fe_right=cols)

    def regions():
        fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(layout), STEEL, plane="strain"))
        return fe, MCASolver(strip_mca_model(layout, STEEL))

    cs = CoupledSolver.create(*regions(), layout.zone(), inline_axis=0, record=False)
    fe_alone, mca_alone = regions()
    fe_alone.dt = mca_alone.dt = cs.dt
    return cs, fe_alone, mca_alone


def measure(rows: int, cols: int, steps: int, reps: int = 3) -> dict:
    """Seconds per step of the coupled strip and of each region alone (best of ``reps``)."""
    import numba

    numba.set_num_threads(1)
    cs, fe_alone, mca_alone = _strip(rows, cols)
    fe, mca, dt = cs.fe, cs.mca, cs.dt

    def alternated(n: int) -> None:
        for _ in range(n):
            fe_alone.step(1)
            mca_alone.step(1)

    coupled = _best(cs.step, reps, steps)
    fe_s = _best(fe_alone.step, reps, steps)
    mca_s = _best(mca_alone.step, reps, steps)
    both = _best(alternated, reps, steps)
    return {"coupled_step_s": coupled, "fe_step_s": fe_s, "mca_step_s": mca_s,
            "overhead_fraction": coupled / (fe_s + mca_s) - 1.0, "subcycles": 1,
            "n_automata": mca.model.n, "ndofs": int(fe.state.u.x.array.size), "dt_s": dt,
            "alternated_step_s": both, "overhead_vs_alternated": coupled / both - 1.0,
            "layer_rows": cs.constraint.n_rows}


def _interleaved(loops, steps: int, blocks: int) -> np.ndarray:
    """Seconds per step (blocks, len(loops)) of each loop (a callable of the step count), the
    loops run in turn in ``blocks`` blocks of ``steps`` steps: the loops of one block see the
    same load of a shared machine."""
    for loop in loops:
        loop(2)  # warm
    times = np.empty((blocks, len(loops)))
    for b in range(blocks):
        for i, loop in enumerate(loops):
            t0 = CLOCK()
            loop(steps)
            times[b, i] = (CLOCK() - t0) / steps
    return times


def measure_fixed_cost(rows: int, cols: int, steps: int = 10, layers: tuple[int, int] = (2, 16),
                       blocks: int = 100) -> dict:
    """The coupled step's fixed cost [s]: the part of its overhead that does not grow with the
    layer.

    The strip is built with ``layers`` overlap columns (two layer sizes, n₁ < n₂ constraint
    rows). At each, the overhead is o = coupled step − FE step alone − MCA step alone: the three
    loops (each its own solver) run in turn in ``blocks`` blocks of ``steps`` steps
    (:func:`_interleaved`), o the median over the blocks of each block's difference. The line o(n) = o₀ + b n through the two points
    gives ``fixed_cost_s`` = o₀ (its intercept at no layer rows) and ``per_row_s`` = b [s per
    constraint row]. The FE and MCA steps alone are subtracted at each size, so a region that
    grows with the layer does not count as coupling cost.
    """
    import numba

    numba.set_num_threads(1)
    o, n, coupled = [], [], []
    for layer in layers:
        cs, fe, mca = _strip(rows, cols, layer)
        t = _interleaved([cs.step, fe.step, mca.step], steps, blocks)
        o.append(float(np.median(t[:, 0] - t[:, 1] - t[:, 2])))
        n.append(cs.constraint.n_rows)
        coupled.append(float(np.median(t[:, 0])))
    b = (o[1] - o[0]) / (n[1] - n[0])
    return {"fixed_cost_s": o[0] - b * n[0], "per_row_s": b, "layers": list(layers),
            "layer_rows": n, "overhead_s": o, "coupled_step_s": coupled}


def measure_graded(quick: bool, steps: int, reps: int = 3) -> dict:
    """The default-k figures (module docstring) on a plate with a coarse far field."""
    import tempfile
    from pathlib import Path

    import numba

    from mca_fem.bench.graded import launch_pulse, pulse_scene
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.mca.solver import MCASolver

    numba.set_num_threads(1)
    plate = ({} if quick else {"W": 0.4, "H": 0.2, "h": 4e-3})
    tmp = Path(tempfile.mkdtemp(prefix="bench-graded-"))
    plain = pulse_scene(1.0, tmp / "plain", plate=plate)
    launch_pulse(plain)
    groups = pulse_scene(1.0, tmp / "groups", plate=plate)
    groups.coupler.use_element_groups()
    launch_pulse(groups)
    cp, pp = groups.coupler, plain.coupler
    fe_alone = ExplicitSolver(ElasticModel.create(groups.geo_fe, groups.fe.model.material))
    mca_alone = MCASolver(groups.mca.model)
    coupled_s = _best(cp.step, reps, steps)
    plain_s = _best(pp.step, reps, steps * cp.k // max(pp.k, 1))
    fe_s = _best(fe_alone.step, reps, steps)
    mca_s = _best(mca_alone.step, reps, steps * cp.k)
    g = cp.groups
    return {"coupled_step_s": coupled_s, "fe_step_s": fe_s, "mca_step_s": mca_s,
            "overhead_fraction": coupled_s / (fe_s + cp.k * mca_s) - 1.0, "subcycles": cp.k,
            "n_automata": groups.mca.model.n, "ndofs": int(groups.fe.state.u.x.array.size),
            "fine_cells": g.n_fine_global, "cells": g.n_cells_global, "dt_s": cp.dt,
            "dt_fine_s": cp.dt_fine, "plain_subcycles": pp.k, "plain_dt_s": pp.dt,
            "s_per_us_groups": coupled_s / cp.dt * 1e-6,
            "s_per_us_plain": plain_s / pp.dt * 1e-6,
            "gain": (plain_s / pp.dt) / (coupled_s / cp.dt)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench coupling``."""
    parser.add_argument("--quick", action="store_true", help="a small strip (CI)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--ranks", type=str, default=None, metavar="R1,R2",
                        help="instead: the main job's coupled scene on these MPI rank counts "
                             "(mpiexec, one thread per rank), time per FE step and speed-up")


def main(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    if args.ranks:
        from mca_fem.bench import coupled_mpi

        try:
            ranks = [int(r) for r in args.ranks.split(",")]
        except ValueError:
            print(f"mca-fem bench coupling: --ranks must be integers like 1,2, got "
                  f"{args.ranks!r}", file=sys.stderr)
            return 2
        rows = coupled_mpi.run_ranks(ranks, args.quick, 40 if args.quick else 200)
        print(json.dumps(rows) if args.json else coupled_mpi.report(rows))
        return 0
    r = measure(8, 20, 50) if args.quick else measure(40, 150, 200)
    fixed = (measure_fixed_cost(8, 20, blocks=10) if args.quick
             else measure_fixed_cost(16, 40))
    r["fixed_cost_s"] = fixed["fixed_cost_s"]
    r["fixed_cost"] = fixed
    r["graded"] = measure_graded(args.quick, 10 if args.quick else 40)
    from mca_fem.bench import coupling3d

    r["block3d"] = coupling3d.measure_block("quick" if args.quick else "full")
    if not args.quick:
        r["block3d_h1"] = coupling3d.measure_block("full", h_over_d=1.0)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"coupled strip: {r['n_automata']} automata, {r['ndofs']} FE dofs, common step "
          f"(k = 1), one thread")
    print(f"  coupled step {1e3 * r['coupled_step_s']:.3f} ms; FE alone "
          f"{1e3 * r['fe_step_s']:.3f} ms + MCA alone {1e3 * r['mca_step_s']:.3f} ms")
    print(f"  overhead of the coupling: {100 * r['overhead_fraction']:.1f} % (target <= 10 %); "
          f"against both regions alternated in one loop ({1e3 * r['alternated_step_s']:.3f} "
          f"ms): {100 * r['overhead_vs_alternated']:.1f} %")
    f = r["fixed_cost"]
    print(f"  fixed cost per step {1e6 * r['fixed_cost_s']:.1f} µs (target <= 100 µs) and "
          f"{1e9 * f['per_row_s']:.1f} ns per layer row, from overheads "
          f"{1e6 * f['overhead_s'][0]:.1f} / {1e6 * f['overhead_s'][1]:.1f} µs at "
          f"{f['layer_rows'][0]} / {f['layer_rows'][1]} rows")
    g = r["graded"]
    print(f"graded plate: {g['n_automata']} automata, {g['ndofs']} FE dofs, fine group "
          f"{g['fine_cells']} of {g['cells']} cells, default k = {g['subcycles']} "
          f"(plain step: k = {g['plain_subcycles']})")
    print(f"  element groups {g['s_per_us_groups']:.3f} s per simulated µs, plain "
          f"{g['s_per_us_plain']:.3f} s: gain {g['gain']:.2f}x")
    print(f"  one FE step (k = {g['subcycles']}) {1e3 * g['coupled_step_s']:.3f} ms; FE alone "
          f"{1e3 * g['fe_step_s']:.3f} ms + {g['subcycles']} x MCA alone "
          f"{1e3 * g['mca_step_s']:.3f} ms: overhead {100 * g['overhead_fraction']:.1f} %")
    for key in ("block3d", "block3d_h1"):
        if key in r:
            print(coupling3d.report(r[key]))
    return 0
