"""Strong scaling of the distributed MCA region: ``mca-fem bench mca --ranks 1,2``.

The driver starts ``mpiexec -n R python -m mca_fem.bench.mca_mpi ...`` once per rank count R
(one Numba thread per rank) on the same lattice and prints, per R, automaton-steps/s, the
speed-up against the 1-rank run and the share of the step spent in halo exchanges (time inside
the exchange hooks, waiting included). Figures only: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys


def child(dim: int, cells: int, steps: int) -> dict:
    """Run under mpiexec: time ``steps`` steps of the benchmark lattice; rank 0 returns figures."""
    import numpy as np
    from mpi4py import MPI

    from mca_fem.bench.mca import bench_model, excite
    from mca_fem.mca.parallel import ParallelMCASolver

    comm = MPI.COMM_WORLD
    model = bench_model(dim, cells)
    solver = ParallelMCASolver(model, comm=comm, threads=1)
    excite(solver)
    comm_time = [0.0]
    sync = solver._sync

    def timed_sync(stage: str, count: int = 0) -> int:
        t0 = MPI.Wtime()
        out = sync(stage, count)
        comm_time[0] += MPI.Wtime() - t0
        return out

    solver._sync = timed_sync
    solver.step(5)  # kernels compiled, buffers allocated
    comm.Barrier()
    comm_time[0] = 0.0
    t0 = MPI.Wtime()
    solver.step(steps)
    comm.Barrier()
    wall = MPI.Wtime() - t0
    comm_share = comm.allreduce(comm_time[0], op=MPI.MAX) / wall
    counts = solver.counts()
    return {"ranks": comm.Get_size(), "n_automata": model.n, "steps": steps, "wall_s": wall,
            "automaton_steps_per_s": model.n * steps / wall, "comm_fraction": comm_share,
            "counts": [int(c) for c in np.asarray(counts)]}


def run_ranks(ranks: list[int], dim: int, cells: int, steps: int) -> list[dict]:
    """Run the child once per rank count; returns one figure dict per rank count."""
    from mca_fem.bench._mpi import run_children

    out = run_children("mca_fem.bench.mca_mpi", ranks,
                       ["--dim", str(dim), "--cells", str(cells), "--steps", str(steps)])
    base = out[0]["automaton_steps_per_s"]
    for r in out:
        r["speedup_vs_serial"] = r["automaton_steps_per_s"] / base
    return out


def report(rows: list[dict]) -> str:
    lines = [f"MCA strong scaling, {rows[0]['n_automata']} automata, {rows[0]['steps']} steps, "
             "1 Numba thread per rank (target >= 1.7x on 2 ranks):"]
    for r in rows:
        lines.append(f"  {r['ranks']} rank(s): {r['automaton_steps_per_s'] / 1e6:.3f} M "
                     f"automaton-steps/s, speed-up {r['speedup_vs_serial']:.2f}x, halo share "
                     f"{100 * r['comm_fraction']:.1f} %, automata per rank {r['counts']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--child", action="store_true")
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--cells", type=int, default=100)
    p.add_argument("--steps", type=int, default=200)
    a = p.parse_args(argv)
    if a.child:
        res = child(a.dim, a.cells, a.steps)
        from mpi4py import MPI

        if MPI.COMM_WORLD.Get_rank() == 0:
            print(json.dumps(res), flush=True)
        return 0
    print(report(run_ranks([1, 2], a.dim, a.cells, a.steps)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
