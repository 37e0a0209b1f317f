"""PETSc matrices assembled in the same order on every run (:func:`petsc_matrix`).

``dolfinx.fem.petsc.assemble_matrix`` adds a rank's contributions to rows another rank owns
through PETSc's matrix stash, which sums the messages in the order they *arrive*. With three
or more ranks an entry may get contributions from two other ranks, and its last bits then
depend on which message came first: the same coupled scene on 3 ranks assembled its stiffness
with entries 1 ulp apart from one run to the next, its stable step (SLEPc's ω_max of that
matrix) with it (5.6476889805496335e-08 s against 5.647688980549632e-08 s), and two runs of
one scene in one process ended 4.5e-14 m/s apart in the velocities (the restart test after
growth on 3 ranks failed on it).

:func:`petsc_matrix` assembles into dolfinx's own CSR matrix instead, whose reverse scatter
sums the other ranks' rows in the fixed order of its neighbours, and builds the PETSc matrix
from the owned rows alone (no stash). Serial runs keep dolfinx's PETSc assembly (one rank has
nothing to receive).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from petsc4py import PETSc

__all__ = ["petsc_matrix"]


def petsc_matrix(form) -> PETSc.Mat:
    """The assembled PETSc matrix (MPIAIJ, block size of the space) of the bilinear dolfinx
    ``form`` (compiled, no boundary conditions), the same values bit for bit on every run on
    a given rank count. Collective."""
    import dolfinx.fem as fem
    import dolfinx.fem.petsc as fpetsc
    from petsc4py import PETSc

    V0, V1 = form.function_spaces
    comm = V0.mesh.comm
    if comm.size == 1:
        K = fpetsc.assemble_matrix(form)
        K.assemble()
        return K
    A = fem.assemble_matrix(form)
    A.scatter_reverse()
    local = A.to_scipy(ghosted=False).tocsr()  # owned rows, local (unrolled) columns
    bs0, bs1 = A.block_size
    im0, im1 = A.index_map(0), A.index_map(1)  # the column map holds the sparsity's ghosts
    n_col_blocks = im1.size_local + im1.num_ghosts
    glob_block = im1.local_to_global(np.arange(n_col_blocks, dtype=np.int32)).astype(np.int64)
    cols = glob_block[local.indices // bs1] * bs1 + local.indices % bs1
    rows = np.repeat(np.arange(local.shape[0], dtype=np.int64), np.diff(local.indptr))
    order = np.lexsort((cols, rows))  # PETSc wants each row's columns sorted
    indptr = local.indptr.astype(PETSc.IntType)
    indices = cols[order].astype(PETSc.IntType)
    values = np.ascontiguousarray(local.data[order], dtype=PETSc.ScalarType)
    n_rows, n_cols = im0.size_local * bs0, im1.size_local * bs1
    N_rows, N_cols = im0.size_global * bs0, im1.size_global * bs1
    bsize = bs0 if bs0 == bs1 else (bs0, bs1)
    K = PETSc.Mat().createAIJ(((n_rows, N_rows), (n_cols, N_cols)), bsize=bsize,
                              csr=(indptr, indices, values), comm=comm)
    K.assemble()
    return K
