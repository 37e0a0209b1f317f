"""``mca-fem bench fem``: throughput of the explicit FE step against a bare PETSc mat-vec.

For a 2D (plane strain, P1 triangles) and a 3D (P1 tetrahedra) structured mesh it prints
dof-updates per second of :class:`mca_fem.fem.ExplicitSolver`, the ratio of its step time to a
bare PETSc mat-vec plus the four vector updates of the same size (the floor of any explicit
step; target ≤ 1.5x), the 'assemble the form' internal-force variant relative to the stored-K
mat-vec, and memory per dof as the slope of peak RSS between a quarter-size and the full mesh.
Figures, not a test: the machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from mca_fem.bench.children import peak_rss

if TYPE_CHECKING:
    from mca_fem.fem import ExplicitSolver

SIZES = {  # dim -> (cells per side of the full mesh, of the small mesh)
    False: {2: (400, 200), 3: (40, 20)},
    True: {2: (60, 30), 3: (12, 6)},
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench fem``."""
    parser.add_argument("--quick", action="store_true", help="small meshes (a few seconds, CI)")
    parser.add_argument("--json", action="store_true", help="print a JSON list, one per mesh")
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default 50; 200 quick)")
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    parser.add_argument("--rss-worker", type=int, nargs=2, metavar=("DIM", "N"),
                        help=argparse.SUPPRESS)


def wave_solver(dim: int, n: int) -> ExplicitSolver:
    """The benchmark's FE region: the unit square (``dim`` 2: ``n`` x ``n`` cells, P1
    triangles, plane strain) or cube (3: ``n``^3 cells, P1 tetrahedra) of steel on
    ``MPI.COMM_WORLD``, fixed on the left face (x = 0), with the initial velocity field
    sin(50 x) cos(30 y) [m/s] in every component (x, y [m]); lumped mass, stored K, energy
    book off. Its dofs: dim x (nodes), in ``solver.state.u.x.array``."""
    import dolfinx.mesh as dmesh
    import numpy as np
    from mpi4py import MPI

    from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, from_dolfinx
    from mca_fem.fem.geometry import box_faces
    from mca_fem.materials import STEEL

    comm = MPI.COMM_WORLD
    if dim == 2:
        mesh = dmesh.create_rectangle(comm, [[0.0, 0.0], [1.0, 1.0]], [n, n])
    else:
        mesh = dmesh.create_box(comm, [[0.0] * 3, [1.0] * 3], [n, n, n])
    geo = from_dolfinx(mesh, {"left": box_faces(np.zeros(dim), np.ones(dim))["left"]})
    model = ElasticModel.create(geo, STEEL, plane="strain")
    solver = ExplicitSolver(model, [bcs.Fixed("left")], track_energy=False)
    x = model.V.tabulate_dof_coordinates()
    solver.set_initial(v0=np.repeat(np.sin(50 * x[:, 0]) * np.cos(30 * x[:, 1]), dim))
    return solver


def _time(fn, steps: int, comm) -> float:
    """Wall time [s] of ``steps`` calls of fn (max over ranks, after a warm-up call)."""
    import time

    fn()
    comm.barrier()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    comm.barrier()
    return comm.allreduce(time.perf_counter() - t0, op=__import__("mpi4py").MPI.MAX)


def _bare(solver):
    """One bare step: K u, a = f / m and three axpys on vectors of the same size."""
    K, minv, dt = solver.K, solver.minv, solver.dt
    u, v, a, f = (solver.m.duplicate() for _ in range(4))
    u.set(1e-9)
    v.set(1e-3)
    a.set(0.0)

    def step():
        v.axpy(0.5 * dt, a)
        u.axpy(dt, v)
        K.mult(u, f)
        a.pointwiseMult(f, minv)
        v.axpy(0.5 * dt, a)

    return step


def _measure(dim: int, n: int, steps: int, rounds: int = 3) -> dict:
    """Step and bare-loop times, alternated ``rounds`` times (min of each: shared machines)."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    solver = wave_solver(dim, n)
    ndofs = solver.model.V.dofmap.index_map.size_global * dim
    bare = _bare(solver)
    t_step = t_bare = float("inf")
    for _ in range(rounds):
        t_step = min(t_step, _time(solver.step, steps, comm))
        t_bare = min(t_bare, _time(bare, steps, comm))
    assembling = type(solver)(solver.model, [], dt=solver.dt, track_energy=False,
                              internal_force="assemble")
    n_asm = max(5, steps // 5)
    t_asm = _time(assembling.step, n_asm, comm) / n_asm * steps
    return {"dim": dim, "ndofs": ndofs, "ranks": comm.size, "steps": steps,
            "step_time_s": t_step / steps,
            "dof_updates_per_s": ndofs * steps / t_step,
            "ratio_to_petsc_matvec": t_step / t_bare,
            "assemble_over_matvec": t_asm / t_step,
            "dt_crit_over_h_cp": solver.dt_crit * n * solver.model.material.c_p}


def _rss_worker(dim: int, n: int) -> dict:
    """Build and step one mesh; its ndofs and this process's peak RSS [B] (summed over ranks)."""
    from mpi4py import MPI

    s = wave_solver(dim, n)
    s.step(3)
    ndofs = s.model.V.dofmap.index_map.size_global * dim
    return {"ndofs": ndofs, "peak": MPI.COMM_WORLD.allreduce(peak_rss())}


def _bytes_per_dof(dim: int, sizes: tuple[int, int]) -> tuple[float, int]:
    """Slope of peak RSS [B] between the small and the full mesh, each in a fresh process
    (serial runs; under MPI in this process, small mesh first, which can only underestimate)."""
    import subprocess

    from mpi4py import MPI

    n_full, n_small = sizes
    runs = []
    for n in (n_small, n_small, n_full):  # the first run warms the form/JIT caches
        if MPI.COMM_WORLD.size == 1:
            out = subprocess.run([sys.executable, "-m", "mca_fem.bench.fem", "--rss-worker",
                                  str(dim), str(n)], capture_output=True, text=True, check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        else:
            runs.append(_rss_worker(dim, n))
    slope = (runs[2]["peak"] - runs[1]["peak"]) / (runs[2]["ndofs"] - runs[1]["ndofs"])
    return slope, runs[2]["peak"]


def main(args: argparse.Namespace) -> int:
    """Run the benchmark; print a table (or JSON with ``--json``). Returns 0."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    from mpi4py import MPI

    if getattr(args, "rss_worker", None):
        print(json.dumps(_rss_worker(*args.rss_worker)))
        return 0
    steps = args.steps or (200 if args.quick else 50)
    results = []
    for dim in args.dims:
        sizes = SIZES[bool(args.quick)][dim]
        bpd, peak = _bytes_per_dof(dim, sizes)
        r = _measure(dim, sizes[0], steps)
        r.update(bytes_per_dof=bpd, peak_rss_bytes=peak)
        results.append(r)
    if MPI.COMM_WORLD.rank == 0:
        _print(results, args.json)
    return 0


def _print(results: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(results))  # one line: the last line of stdout is the JSON
        return
    print("explicit FE step (P1, lumped mass, stored-K mat-vec)")
    print(f"{'dim':>3} {'ndofs':>9} {'ranks':>5} {'dof-upd/s':>11} {'vs bare':>8} "
          f"{'assemble/K':>10} {'B/dof':>8}")
    for r in results:
        print(f"{r['dim']:>3} {r['ndofs']:>9} {r['ranks']:>5} {r['dof_updates_per_s']:>11.3e} "
              f"{r['ratio_to_petsc_matvec']:>8.2f} {r['assemble_over_matvec']:>10.2f} "
              f"{r['bytes_per_dof']:>8.0f}")
    print("vs bare: step time / (PETSc MatMult + 4 vector updates of the same size); target <= 1.5")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    sys.exit(main(p.parse_args()))
