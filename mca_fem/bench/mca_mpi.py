"""Strong scaling of the distributed MCA region: ``mca-fem bench mca --ranks 1,2``.

The driver starts ``mpiexec -n R python -m mca_fem.bench.mca_mpi ...`` once per rank count R
(one Numba thread per rank) on the same lattice and prints, per R, automaton-steps/s, the
speed-up against the 1-rank run and the share of the step spent in halo exchanges (time inside
the public :meth:`~mca_fem.mca.halo.HaloPlan.exchange` and ``exchange_marks`` of the halo plans,
waiting included; wrapped in the child process only, see :func:`halo_timer`). Figures only:
nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from mca_fem.bench.children import run_children
from mca_fem.bench.lattice import bench_model, excite


@contextmanager
def halo_timer() -> Iterator[list[float]]:
    """Time every halo exchange of this process while the context is open: yields a one-item
    list, the seconds [s] spent inside :meth:`HaloPlan.exchange` and
    :meth:`HaloPlan.exchange_marks` (``MPI.Wtime``, waiting for the neighbours included).

    The two public methods are wrapped on the class (every plan of the process) and restored on
    exit: meant for a benchmark child that runs one solver. Not timed: the marks stage's one
    integer ``Allreduce`` (a latency; the imbalance before it waits in ``exchange_marks``).
    """
    from mpi4py import MPI

    from mca_fem.mca.halo import HaloPlan

    spent = [0.0]
    originals = {name: getattr(HaloPlan, name) for name in ("exchange", "exchange_marks")}

    def timed(fn):
        def wrapper(*args, **kwargs):
            t0 = MPI.Wtime()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[0] += MPI.Wtime() - t0

        wrapper.__doc__ = fn.__doc__
        return wrapper

    for name, fn in originals.items():
        setattr(HaloPlan, name, timed(fn))
    try:
        yield spent
    finally:
        for name, fn in originals.items():
            setattr(HaloPlan, name, fn)


def child(dim: int, cells: int, steps: int) -> dict:
    """Run under mpiexec: time ``steps`` steps of the benchmark lattice (``dim`` 2 or 3,
    ``cells`` per side, :func:`mca_fem.bench.lattice.bench_model`), one thread per rank.

    Returns (all ranks; rank 0 prints it) ``ranks``, ``n_automata``, ``steps``, ``wall_s`` [s],
    ``automaton_steps_per_s`` [1/s], ``comm_fraction`` (largest rank's halo time / wall) and
    ``counts`` (owned automata per rank, list of R ints).
    """
    import numpy as np
    from mpi4py import MPI

    from mca_fem.mca.parallel import ParallelMCASolver

    comm = MPI.COMM_WORLD
    model = bench_model(dim, cells)
    solver = ParallelMCASolver(model, comm=comm, threads=1)
    excite(solver)
    with halo_timer() as comm_time:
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
    """Run the child (:func:`child`) under ``mpiexec`` once per rank count of ``ranks``;
    returns one figure dict per rank count, each with ``speedup_vs_serial`` (its
    automaton-steps/s over the first rank count's)."""
    out = run_children("mca_fem.bench.mca_mpi", ranks,
                       ["--dim", str(dim), "--cells", str(cells), "--steps", str(steps)])
    base = out[0]["automaton_steps_per_s"]
    for r in out:
        r["speedup_vs_serial"] = r["automaton_steps_per_s"] / base
    return out


def report(rows: list[dict]) -> str:
    """The printed table of :func:`run_ranks`' rows, one line per rank count."""
    lines = [f"MCA strong scaling, {rows[0]['n_automata']} automata, {rows[0]['steps']} steps, "
             "1 Numba thread per rank (target >= 1.7x on 2 ranks):"]
    for r in rows:
        lines.append(f"  {r['ranks']} rank(s): {r['automaton_steps_per_s'] / 1e6:.3f} M "
                     f"automaton-steps/s, speed-up {r['speedup_vs_serial']:.2f}x, halo share "
                     f"{100 * r['comm_fraction']:.1f} %, automata per rank {r['counts']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m mca_fem.bench.mca_mpi [--child] ...``; returns the exit code."""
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
