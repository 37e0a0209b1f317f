"""Static linear elasticity K u = f with the same supports and loads as the explicit solver.

Solvers: 'cg-gamg' (CG preconditioned by PETSc GAMG with the rigid-body near-nullspace; the
default) or 'mumps' (direct LU). Dirichlet conditions by symmetric row/column elimination
(PETSc ``zeroRowsColumns``), which keeps K symmetric for CG.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.fem
    from petsc4py import PETSc

from .bcs import BC, resolve
from .model import ElasticModel


def rigid_body_modes(model: ElasticModel) -> PETSc.NullSpace:
    """PETSc near-nullspace of the rigid motions (3 in 2D, 6 in 3D), orthonormalised."""
    import dolfinx.fem.petsc as fpetsc
    from petsc4py import PETSc

    V, dim = model.V, model.dim
    nloc = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:nloc]
    modes = []
    rot = [(0, 1)] if dim == 2 else [(0, 1), (1, 2), (2, 0)]
    fields = [("t", k) for k in range(dim)] + [("r", ij) for ij in rot]
    for kind, what in fields:
        vec = fpetsc.create_vector(V)
        arr = vec.array.reshape(nloc, dim)
        arr[:] = 0.0
        if kind == "t":
            arr[:, what] = 1.0
        else:
            i, j = what
            arr[:, i], arr[:, j] = -x[:, j], x[:, i]
        modes.append(vec)
    for k, vk in enumerate(modes):  # Gram–Schmidt
        for vj in modes[:k]:
            vk.axpy(-vk.dot(vj), vj)
        vk.normalize()
    return PETSc.NullSpace().create(vectors=modes, comm=model.mesh.comm)


def solve_static(model: ElasticModel, bcs: Sequence[BC], *, solver: str = "cg-gamg",
                 rtol: float = 1e-10) -> dolfinx.fem.Function:
    """Solve the static problem; return the displacement Function [m].

    Args:
        bcs: Fixed/Displacement supports and Traction/Pressure/BodyForce loads (at history = 1).
        solver: 'cg-gamg' or 'mumps'.
        rtol: relative residual tolerance of CG.
    """
    import dolfinx.fem as fem

    if solver not in ("cg-gamg", "mumps"):
        raise ValueError(f"solver must be 'cg-gamg' or 'mumps', got {solver!r}")
    res = resolve(model, bcs, static=True)
    if not res.constraints:
        raise ValueError("a static solve needs at least one support (Fixed or Displacement)")
    K = model.assemble_stiffness()
    b, x = K.createVecRight(), K.createVecRight()
    b.set(0.0)
    for load in res.loads:
        b.axpy(1.0, load.vec)
    rows, vals = _global_constraints(model, res.constraints)
    x.setValues(rows, vals)
    x.assemble()
    K.zeroRowsColumns(rows, 1.0, x, b)
    ksp = _ksp(model, K, solver, rtol)
    ksp.solve(b, x)
    if ksp.getConvergedReason() <= 0:
        raise RuntimeError(f"static solve did not converge (reason {ksp.getConvergedReason()})")
    u = fem.Function(model.V, name="u")
    u.x.petsc_vec.array[:] = x.array
    u.x.scatter_forward()
    ksp.destroy()
    return u


def _global_constraints(model: ElasticModel, constraints) -> tuple[np.ndarray, np.ndarray]:
    """Owned constrained rows as global PETSc indices with their prescribed values."""
    imap, bs = model.V.dofmap.index_map, model.V.dofmap.index_map_bs
    nown = imap.size_local * bs
    dofs = np.concatenate([c.dofs for c in constraints])
    vals = np.concatenate([c.values for c in constraints])
    own = dofs < nown
    dofs, vals = dofs[own], vals[own]
    dofs, idx = np.unique(dofs, return_index=True)
    return (dofs + imap.local_range[0] * bs).astype(PETSc_int()), vals[idx]


def PETSc_int() -> type:
    from petsc4py import PETSc

    return PETSc.IntType


def _ksp(model: ElasticModel, K, solver: str, rtol: float):
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(model.mesh.comm)
    ksp.setOperators(K)
    if solver == "mumps":
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        return ksp
    K.setNearNullSpace(rigid_body_modes(model))
    ksp.setType("cg")
    ksp.setTolerances(rtol=rtol, atol=1e-300, max_it=5000)
    pc = ksp.getPC()
    pc.setType("gamg")
    opts = PETSc.Options()
    opts["mg_levels_ksp_type"] = "chebyshev"
    opts["mg_levels_pc_type"] = "jacobi"
    opts["pc_gamg_coarse_eq_limit"] = 1000
    ksp.setFromOptions()
    return ksp
