"""A coupled scene on 1 and 2 MPI ranks: ``mca-fem bench coupling --ranks 1,2``.

The driver starts ``mpiexec -n R python -m mca_fem.bench.coupled_mpi --child`` once per rank
count R (one Numba thread per rank) on the main job's scene made large
(:func:`large_scene`: the disc impact on the 80 × 40 mm glass plate of
:func:`mca_fem.demo.impact_scene` with automata of r = 75 µm, about 30,000 in the zone and its
layer; ``--quick``: the small plate of the quick demo). Each child builds the coupled scene, steps it a few FE steps to
compile and warm up, then times ``steps`` FE steps (k automaton steps each) of the impact,
fracture and contact searches included, no output. Printed per R: the wall time per FE step,
the speed-up against the 1-rank run, automata and FE nodes per rank. Figures only.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path


def large_scene():
    """The main job's coupled disc impact with half the automaton radius (r = 75 µm, FE size
    2 r in zone and layer): four times the automata, the same physics."""
    from mca_fem.scene import plate_impact

    return plate_impact(W=0.08, H=0.04, zone_w=0.03, zone_h=0.015, layer=1e-3, radius=7.5e-5,
                        h=3e-3, R=2.5e-3, speed=20.0, end_time=25e-6, frames=25)


def child(quick: bool, steps: int) -> dict:
    """Run under mpiexec: build and time the scene; figures on every rank (rank 0 prints)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numpy as np
    from mpi4py import MPI

    from mca_fem.coupled_run import build_coupled
    from mca_fem.demo import impact_scene
    from mca_fem.fem.geometry import load

    comm = MPI.COMM_WORLD
    scene = impact_scene(quick=True) if quick else large_scene()
    t0 = MPI.Wtime()
    geo = load(scene.geometry, comm)
    whole = load(scene.geometry, MPI.COMM_SELF) if comm.size > 1 else None
    folder = comm.bcast(tempfile.mkdtemp(prefix="mca-fem-bench-") if comm.rank == 0 else None)
    cs = build_coupled(scene, geo, Path(folder), whole)
    setup = MPI.Wtime() - t0
    cp = cs.coupler
    cp.step(3)  # kernels compiled, buffers made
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
            "automata_per_rank": [int(c) for c in counts], "fe_nodes_per_rank": fe_counts}


def run_ranks(ranks: list[int], quick: bool, steps: int) -> list[dict]:
    """The child once per rank count; one figure dict per rank count, with
    ``speedup_vs_serial`` (1-rank time per step over this one's)."""
    from mca_fem.bench.children import run_children

    out = run_children("mca_fem.bench.coupled_mpi", ranks,
                       ["--steps", str(steps)] + (["--quick"] if quick else []))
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
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m mca_fem.bench.coupled_mpi [--child] ...``; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--child", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--steps", type=int, default=200)
    a = p.parse_args(argv)
    if a.child:
        res = child(a.quick, a.steps)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(res), flush=True)
        return 0
    print(report(run_ranks([1, 2], a.quick, a.steps)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
