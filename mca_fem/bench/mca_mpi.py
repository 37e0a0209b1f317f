"""Strong scaling of the distributed MCA region: ``mca-fem bench mca --ranks 1,2``.

The driver starts ``mpiexec -n R python -m mca_fem.bench.mca_mpi ...`` once per rank count R
(one Numba thread per rank) on the same lattice and prints, per R, automaton-steps/s, the
speed-up against the 1-rank run and the share of the step spent communicating (the halo
exchanges and the marks' ``Allreduce``, waiting included; see :func:`comm_timer`). Figures only:
nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mca_fem.bench.children import run_children
from mca_fem.bench.lattice import bench_model, excite


class TimedComm:
    """An mpi4py communicator whose ``Allreduce`` adds its wall time [s] (``MPI.Wtime``,
    waiting included) to ``spent[0]``; every other attribute is the wrapped communicator's."""

    def __init__(self, comm: Any, spent: list[float]):
        self.comm, self.spent = comm, spent

    def Allreduce(self, *args: Any, **kwargs: Any) -> None:  # noqa: N802  (the mpi4py name)
        from mpi4py import MPI

        t0 = MPI.Wtime()
        try:
            self.comm.Allreduce(*args, **kwargs)
        finally:
            self.spent[0] += MPI.Wtime() - t0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.comm, name)


@contextmanager
def comm_timer(comm: Any) -> Iterator[tuple[TimedComm, list[float]]]:
    """Time the communication of a distributed MCA region while the context is open.

    Yields (a :class:`TimedComm` of ``comm`` to build the
    :class:`~mca_fem.mca.parallel.ParallelMCASolver` on, a one-item list): the seconds [s] spent
    in the public :meth:`HaloPlan.exchange <mca_fem.mca.halo.HaloPlan.exchange>` and
    :meth:`~mca_fem.mca.halo.HaloPlan.exchange_marks` (the halo exchanges of the "positions",
    "sides" and "marks" stages) and in the solver's ``Allreduce`` calls (the global number of
    marks every step; the contact search's, at most every 100 steps), waiting for the other
    ranks included, all by ``MPI.Wtime``. The two ``HaloPlan`` methods are wrapped on the class
    (every plan of this process) and restored on exit: meant for a benchmark child that runs one
    solver. Reset the figure (``spent[0] = 0.0``) where timing starts.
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
        yield TimedComm(comm, spent), spent
    finally:
        for name, fn in originals.items():
            setattr(HaloPlan, name, fn)


def child(dim: int, cells: int, steps: int) -> dict:
    """Run under mpiexec: time ``steps`` steps of the benchmark lattice (``dim`` 2 or 3,
    ``cells`` per side, :func:`mca_fem.bench.lattice.bench_model`), one thread per rank.

    Returns (all ranks; rank 0 prints it) ``ranks``, ``n_automata``, ``steps``, ``wall_s`` [s],
    ``automaton_steps_per_s`` [1/s], ``comm_fraction`` (largest rank's communication time / wall) and
    ``counts`` (owned automata per rank, list of R ints).
    """
    import numpy as np
    from mpi4py import MPI

    from mca_fem.mca.parallel import ParallelMCASolver

    comm = MPI.COMM_WORLD
    model = bench_model(dim, cells)
    with comm_timer(comm) as (timed_comm, comm_time):
        solver = ParallelMCASolver(model, comm=timed_comm, threads=1)
        excite(solver)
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
