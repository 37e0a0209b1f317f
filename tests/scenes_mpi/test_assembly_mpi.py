"""Matrices assembled the same on every run under MPI (``mca_fem.fem.assemble``).

PETSc's stash sums contributions to another rank's rows in the order the messages arrive; with
three ranks an entry may take two remote contributions and its last bit changed between runs
(the coupled scene's stable step 1 ulp apart, its velocities 4.5e-14 m/s). The reference: the
same form assembled by dolfinx's PETSc assembly (the values within round-off of its own), and
the matrix assembled again (the same bits every time).

Run with ``mpiexec -n 3 python -m pytest -m mpi tests/scenes_mpi/test_assembly_mpi.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

pytestmark = pytest.mark.mpi


def _elastic_form():
    import dolfinx.fem as fem
    import dolfinx.mesh as dm
    import ufl

    mesh = dm.create_rectangle(MPI.COMM_WORLD, [[0.0, 0.0], [0.036, 0.015]], [40, 17],
                               dm.CellType.triangle, diagonal=dm.DiagonalType.crossed)
    V = fem.functionspace(mesh, ("Lagrange", 1, (2,)))
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    x = ufl.SpatialCoordinate(mesh)
    mu = 3e10 * (1.0 + 10.0 * x[0])  # a varying modulus: entries no two cells share exactly
    lam = 2e10

    def eps(a):
        return ufl.sym(ufl.grad(a))

    return fem.form(2 * mu * ufl.inner(eps(u), eps(w)) * ufl.dx
                    + lam * ufl.div(u) * ufl.div(w) * ufl.dx)


def test_the_same_matrix_on_every_assembly():
    """Eight assemblies of one stiffness give the same values bit for bit on every rank, within
    1e-14 of the largest entry of dolfinx's PETSc assembly, with the same sparsity."""
    import dolfinx.fem.petsc as fpetsc

    from mca_fem.fem.assemble import petsc_matrix

    form = _elastic_form()
    runs = []
    for _ in range(8):
        K = petsc_matrix(form)
        runs.append(K.getValuesCSR())
        K.destroy()
    first = runs[0]
    same = all(np.array_equal(r[2], first[2]) and np.array_equal(r[1], first[1]) for r in runs)
    ref = fpetsc.assemble_matrix(form)
    ref.assemble()
    ip, jj, vv = ref.getValuesCSR()
    scale = MPI.COMM_WORLD.allreduce(float(np.abs(vv).max()), op=MPI.MAX)
    pattern = np.array_equal(ip, first[0]) and np.array_equal(jj, first[1])
    err = float(np.abs(vv - first[2]).max()) / scale if pattern else np.inf
    results = MPI.COMM_WORLD.allgather((same, pattern, err))
    assert all(r[0] for r in results), "the values changed between assemblies"
    assert all(r[1] for r in results), "another sparsity than dolfinx's PETSc assembly"
    assert max(r[2] for r in results) <= 1e-14, results


def test_one_coupled_scene_run_three_times_ends_the_same(tmp_path_factory):
    """A coupled scene (a disc on a glass plate, fixed zone) run three times in one process on
    the same ranks ends with the same positions, velocities, spins and FE displacement, bit
    for bit (before the deterministic assembly, on 3 ranks the runs ended 3e-11 m/s apart:
    their stable steps differed by one ulp)."""
    import warnings
    from dataclasses import replace

    from mca_fem import run
    from mca_fem.scene import glass, plate_impact

    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path_factory.mktemp("repeat")) if comm.rank == 0 else None)
    sc = plate_impact(W=0.036, H=0.015, zone_w=0.006, zone_h=0.003, layer=1e-3,
                      radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=30.0, frames=1,
                      end_time=1.5e-6, energy_every=8)
    p = sc.projectiles[0]
    sc = replace(sc, materials={n: glass(None) for n in sc.materials},
                 projectiles=(replace(p, center=(p.center[0] + 0.003, p.center[1] - 7e-5)),),
                 mca=replace(sc.mca, grow=False))
    ends = []
    for k in range(3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run(sc, "coupled", f"{folder}/run{k}", progress=False)
        s = res.solver.mca.snapshot(("x", "v", "om")).state
        ends.append((s.x.copy(), s.v.copy(), s.om.copy(), res.solver.fe.state.u.x.array.copy()))
    same = [all(np.array_equal(a, b) for a, b in zip(ends[0], e)) for e in ends[1:]]
    assert all(comm.allgather(all(same))), same
