"""``mca-fem bench coupling``: cost of a coupled step against the two regions stepping alone.

The conforming coupled strip (``mca_fem.coupling.scenes``: FE | overlap | MCA | overlap | FE,
plane strain, steel) is stepped three ways at the same sizes and the same time step: the
coupled solver (both regions plus the constraint correction), the FE solver alone and the MCA
solver alone (each built the same way, without the coupling). ``overhead_fraction`` is
``coupled / (fe + mca) - 1`` (target <= 15 %). Common step only (k = 1): multi-rate stepping is
not implemented yet. Figures only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def _best(step, reps: int, steps: int) -> float:
    step(2)  # warm
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        step(steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def measure(rows: int, cols: int, steps: int, reps: int = 3) -> dict:
    """Seconds per step of the coupled strip and of each region alone (best of ``reps``)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numba

    from mca_fem.coupling import CoupledSolver
    from mca_fem.coupling.scenes import StripLayout, strip_fe_mesh, strip_mca_model
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.materials import STEEL
    from mca_fem.mca.solver import MCASolver

    numba.set_num_threads(1)
    layout = StripLayout(radius=1e-3, rows=rows, fe_left=cols, layer=4, mca=cols, fe_right=cols)

    def regions():
        fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(layout), STEEL, plane="strain"))
        return fe, MCASolver(strip_mca_model(layout, STEEL))

    fe, mca = regions()
    cs = CoupledSolver.create(fe, mca, layout.zone(), inline_axis=0, record=False)
    dt = cs.dt
    fe_alone, mca_alone = regions()
    fe_alone.dt = mca_alone.dt = dt
    coupled = _best(cs.step, reps, steps)
    fe_s = _best(fe_alone.step, reps, steps)
    mca_s = _best(mca_alone.step, reps, steps)
    return {"coupled_step_s": coupled, "fe_step_s": fe_s, "mca_step_s": mca_s,
            "overhead_fraction": coupled / (fe_s + mca_s) - 1.0, "subcycles": 1,
            "n_automata": mca.model.n, "ndofs": int(fe.state.u.x.array.size), "dt_s": dt}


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
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"coupled strip: {r['n_automata']} automata, {r['ndofs']} FE dofs, common step "
          f"(k = 1), one thread")
    print(f"  coupled step {1e3 * r['coupled_step_s']:.3f} ms; FE alone "
          f"{1e3 * r['fe_step_s']:.3f} ms + MCA alone {1e3 * r['mca_step_s']:.3f} ms")
    print(f"  overhead of the coupling: {100 * r['overhead_fraction']:.1f} % (target <= 15 %)")
    return 0
