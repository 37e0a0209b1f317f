"""A coupled scene on 1 and 2 MPI ranks: ``mca-fem bench coupling --ranks 1,2``.

The driver starts ``mpiexec -n R python -m mca_fem.bench.coupled_mpi --child`` once per rank
count R (one Numba thread per rank) on one of three scenes (``--scene``): ``large`` (default,
:func:`large_scene`: the disc impact on the 80 × 40 mm glass plate of
:func:`mca_fem.demo.impact_scene` with automata of r = 75 µm, about 30,000 in the zone and its
layer), ``main`` (the main job's own scene, :func:`mca_fem.demo.impact_scene`: 7,630 automata
in its first zone) or ``quick`` (``--quick``: the small plate of the quick demo, 1,412). Each
child builds the coupled scene, steps it a few FE steps to compile and warm up, then times
``steps`` FE steps (k automaton steps each) of the impact, fracture and contact searches
included, no output. Printed per R: the wall time per FE step, the speed-up against the
1-rank run, automata and FE nodes per rank; ``--rounds n`` alternates the rank counts n times
(the median and range per R). ``--profile``: per rank, the time per FE step [ms] of each phase
(the automata's step and, inside it, its halo exchanges; the FE step; the FE ghost update; the
closing rows' gather; the layer solve) and the synchronisations per FE step: the halo rounds,
the automata's collectives, the constraint's scatter and gather (PETSc's scatter inside the FE
step's product is not counted). Figures only.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path


def large_scene():
    """The main job's coupled disc impact with half the automaton radius (r = 75 µm, FE size
    2 r in zone and layer): four times the automata, the same physics."""
    from mca_fem.scene import plate_impact

    return plate_impact(W=0.08, H=0.04, zone_w=0.03, zone_h=0.015, layer=1e-3, radius=7.5e-5,
                        h=3e-3, R=2.5e-3, speed=20.0, end_time=25e-6, frames=25)


SCENES = ("large", "main", "quick")


def bench_scene(name: str):
    """The scene of ``--scene`` (module docstring)."""
    from mca_fem.demo import impact_scene

    if name not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {name!r}")
    return large_scene() if name == "large" else impact_scene(quick=name == "quick")


class _Counting:
    """An mpi4py communicator that counts its collective calls by name into ``counts`` (point
    to point calls and every other attribute are the wrapped one's)."""

    def __init__(self, comm, tag: str, counts: dict):
        self._comm, self._tag, self._counts = comm, tag, counts

    def __getattr__(self, name: str):
        a = getattr(self._comm, name)
        if not callable(a) or name.startswith("Get_") or name in ("Isend", "Irecv", "Send",
                                                                   "Recv"):
            return a
        counts, key = self._counts, f"{self._tag}.{name}"

        def call(*args, **kw):
            counts[key] = counts.get(key, 0) + 1
            return a(*args, **kw)
        return call


@contextmanager
def _instrument(cp) -> Iterator[tuple[dict, dict]]:
    """Wrap the coupler's public phases with timers and count its synchronisations while the
    context is open; yields (seconds per phase, calls per name), filled while stepping. The
    halo exchanges are timed and counted on :class:`mca_fem.mca.halo.HaloPlan` (one round of
    messages with the neighbour ranks each), restored on exit."""
    import time

    from mca_fem.mca.halo import HaloPlan

    spent: dict[str, float] = {}
    counts: dict[str, int] = {}

    def timed(fn, key, count=False):
        def call(*args, **kw):
            if count:
                counts[key] = counts.get(key, 0) + 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0
        return call

    mca, c = cp.mca, cp.constraint
    originals = {name: getattr(HaloPlan, name) for name in ("exchange", "exchange_marks")}
    if cp.fe.model.mesh.comm.size > 1:
        for name, fn in originals.items():
            setattr(HaloPlan, name, timed(fn, f"halo {name}", count=True))
        mca.comm = _Counting(mca.comm, "automata", counts)
        c.sync_fe = timed(c.sync_fe, "FE ghosts (one scatter)", count=True)
        c.close_mismatch = timed(c.close_mismatch, "closing rows (one Allgatherv)",
                                 count=True)
    mca.step = timed(mca.step, "automata step")
    cp.fe.step = timed(cp.fe.step, "FE step")
    c.multipliers = timed(c.multipliers, "layer solve")
    try:
        yield spent, counts
    finally:
        for name, fn in originals.items():
            setattr(HaloPlan, name, fn)


def child(quick: bool, steps: int, scene: str | None = None, profile: bool = False) -> dict:
    """Run under mpiexec: build and time the scene (``scene``, default ``quick`` or
    ``large`` from ``quick``); figures on every rank (rank 0 prints). ``profile``: the phases
    and MPI calls per FE step (module docstring) of every rank, ``phases_ms`` and ``calls``."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numpy as np
    from mpi4py import MPI

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    comm = MPI.COMM_WORLD
    scene = bench_scene(scene or ("quick" if quick else "large"))
    t0 = MPI.Wtime()
    geo = load(scene.geometry, comm)
    whole = load(scene.geometry, MPI.COMM_SELF) if comm.size > 1 else None
    folder = comm.bcast(tempfile.mkdtemp(prefix="mca-fem-bench-") if comm.rank == 0 else None)
    cs = build_coupled(scene, geo, Path(folder), whole)
    setup = MPI.Wtime() - t0
    cp = cs.coupler
    cp.step(3)  # kernels compiled, buffers made
    with _instrument(cp) if profile else nullcontext(({}, {})) as (spent, calls):
        comm.Barrier()
        t1 = MPI.Wtime()
        cp.step(steps)
        comm.Barrier()
        wall = MPI.Wtime() - t1
    mca = cs.mca
    counts = mca.counts() if hasattr(mca, "counts") else np.array([mca.model.n])
    nodes = cs.fe.model.V.dofmap.index_map
    fe_counts = comm.allgather(int(nodes.size_local))
    return {"ranks": comm.size, "n_automata": int(mca.whole_model.n),
            "fe_nodes": int(nodes.size_global), "subcycles": int(cp.k), "fe_steps": steps,
            "wall_s": wall, "fe_step_s": wall / steps, "setup_s": setup,
            "automata_per_rank": [int(c) for c in counts], "fe_nodes_per_rank": fe_counts,
            **({"phases_ms": comm.allgather({k: 1e3 * v / steps for k, v in spent.items()}),
                "calls": comm.allgather({k: v / steps for k, v in calls.items()})}
               if profile else {})}


def run_ranks(ranks: list[int], quick: bool, steps: int, scene: str | None = None,
              profile: bool = False) -> list[dict]:
    """The child once per rank count; one figure dict per rank count, with
    ``speedup_vs_serial`` (1-rank time per step over this one's)."""
    from mca_fem.bench.children import run_children

    extra = (["--quick"] if quick else []) + (["--scene", scene] if scene else []) \
        + (["--profile"] if profile else [])
    out = run_children("mca_fem.bench.coupled_mpi", ranks, ["--steps", str(steps)] + extra)
    base = out[0]["fe_step_s"]
    for r in out:
        r["speedup_vs_serial"] = base / r["fe_step_s"]
    return out


def report(rows: list[dict]) -> str:
    """The figures as text."""
    r0 = rows[0]
    lines = [f"coupled scene on MPI ranks: {r0['n_automata']} automata, {r0['fe_nodes']} FE "
             f"nodes, k = {r0['subcycles']}, {r0['fe_steps']} FE steps timed (impact, fracture, "
             "contact searches), 1 Numba thread per rank:"]
    for r in rows:
        lines.append(f"  {r['ranks']} rank(s): {1e3 * r['fe_step_s']:.2f} ms per FE step, "
                     f"speed-up {r['speedup_vs_serial']:.2f}x, automata per rank "
                     f"{r['automata_per_rank']}, FE nodes per rank {r['fe_nodes_per_rank']}")
        for q, (ph, ca) in enumerate(zip(r.get("phases_ms", []), r.get("calls", []))):
            lines.append(f"    rank {q}: " + ", ".join(f"{k} {v:.3f}" for k, v in ph.items())
                         + " ms; MPI calls per FE step: "
                         + (", ".join(f"{k} {v:.2f}" for k, v in ca.items()) or "none"))
    return "\n".join(lines)


def rounds(ranks: list[int], n: int, steps: int, scene: str) -> dict:
    """The rank counts alternated in ``n`` rounds (each round every count once, in turn);
    returns {R: [ms per FE step of each round]} and the medians (``median_ms``)."""
    per: dict[int, list[float]] = {r: [] for r in ranks}
    for _ in range(n):
        for row in run_ranks(ranks, False, steps, scene):
            per[row["ranks"]].append(1e3 * row["fe_step_s"])
    import numpy as np

    return {"scene": scene, "steps": steps, "ms_per_fe_step": per,
            "median_ms": {r: float(np.median(v)) for r, v in per.items()}}


def main(argv: list[str] | None = None) -> int:
    """``python -m mca_fem.bench.coupled_mpi [--child] ...``; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--child", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--scene", choices=SCENES, default=None)
    p.add_argument("--profile", action="store_true")
    p.add_argument("--rounds", type=int, default=0)
    p.add_argument("--ranks", type=str, default="1,2")
    a = p.parse_args(argv)
    if a.child:
        res = child(a.quick, a.steps, a.scene, a.profile)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(res), flush=True)
        return 0
    try:
        ranks = [int(r) for r in a.ranks.split(",")]
    except ValueError:
        p.error(f"--ranks must be integers like 1,2, got {a.ranks!r}")
    if a.rounds > 0:
        scene = a.scene or ("quick" if a.quick else "large")
        print(json.dumps(rounds(ranks, a.rounds, a.steps, scene)))
        return 0
    print(report(run_ranks(ranks, a.quick, a.steps, a.scene, a.profile)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
