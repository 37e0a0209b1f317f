"""The explicit FE step with the corotational internal force against the linear (stored-K
mat-vec) step, measured side by side (issue 18, item 3).

Both solvers step the same P1 model (2D plane strain on an n × n unit-square grid, 3D on an
n³ grid of tetrahedra) from the same random state, energy booking off; rounds alternate
between them and the minimum per step of each is kept. ``python -m mca_fem.bench.corotational
[--quick]`` prints a table; ``--json`` the rows.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class StepCost:
    """One mesh: dofs, seconds per step of the linear and the corotational step, their ratio."""

    dim: int
    cells: int
    dofs: int
    linear_s: float
    corotational_s: float
    ratio: float


def measure(dim: int, n: int, steps: int = 50, rounds: int = 3) -> StepCost:
    """Seconds per explicit step of both internal forces on the ``dim``-D grid of ``n`` cells
    a side (min over ``rounds`` alternating rounds of ``steps`` steps)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import dolfinx.mesh as dm
    from mpi4py import MPI

    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import from_dolfinx
    from mca_fem.materials import STEEL

    if dim == 2:
        mesh = dm.create_unit_square(MPI.COMM_WORLD, n, n, dm.CellType.triangle)
    else:
        mesh = dm.create_unit_cube(MPI.COMM_WORLD, n, n, n, dm.CellType.tetrahedron)
    model = ElasticModel.create(from_dolfinx(mesh), STEEL, plane="strain" if dim == 2 else None)
    solvers = {k: ExplicitSolver(model, internal_force=k, track_energy=False)
               for k in ("matvec", "corotational")}
    dt = min(s.dt for s in solvers.values())
    u0 = 1e-9 * np.random.default_rng(0).standard_normal(model.V.dofmap.index_map.size_local
                                                          * dim)
    best = {k: np.inf for k in solvers}
    for s in solvers.values():
        s.dt = dt
        s.set_initial(np.concatenate([u0, np.zeros(s.state.u.x.array.size - u0.size)]))
        s.step(2)  # warm-up (the kernel's first call)
    for _ in range(rounds):
        for k, s in solvers.items():
            t0 = time.perf_counter()
            s.step(steps)
            best[k] = min(best[k], (time.perf_counter() - t0) / steps)
    ncell = mesh.topology.index_map(dim).size_local
    return StepCost(dim, ncell, u0.size, best["matvec"], best["corotational"],
                    best["corotational"] / best["matvec"])


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small meshes")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cases = [(2, 100), (3, 12)] if args.quick else [(2, 400), (3, 40)]
    rows = [measure(d, n) for d, n in cases]
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=1))
        return
    print("dim  cells     dofs   linear [ms]  corotational [ms]  ratio")
    for r in rows:
        print(f"{r.dim:3d} {r.cells:8d} {r.dofs:8d} {1e3 * r.linear_s:11.3f} "
              f"{1e3 * r.corotational_s:17.3f} {r.ratio:6.2f}")


if __name__ == "__main__":
    main()
