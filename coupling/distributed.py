"""The strong velocity constraint of :mod:`.constraint` with both regions distributed over MPI
ranks (``mpiexec``): the FE region by dolfinx, the automata by the rank that owns the FE cell
they sit in (:func:`cell_owners`), so that each overlap automaton's row of G = [N; R] is built
from local cells on its own rank.

The constraint rows stay those of the serial run: the overlap automata in global-id order,
translations first, then rotations. What is distributed and what is replicated:

* row values of G v (FE side) and of the automata's (v, ω): computed by the owning rank for its
  own rows and gathered into the full row vector on every rank (one ``Allgatherv`` of a few
  thousand numbers);
* S = diag(1/m, 1/J) + G M⁻¹ Gᵀ: assembled from the gathered triplets of G (set-up) and
  factorised on every rank. It is the serial matrix (the same rows, the FE columns in global
  dof numbering), so the multipliers are the serial ones up to round-off in the FE sums. A
  replicated factor of the layer system is cheap up to ~10⁵ rows; beyond that a distributed
  solve (PETSc, the layer rows as a parallel matrix) is the next step (docs/mpi.md);
* corrections: every rank applies the impulses to its owned automata and to all its local FE
  dofs (owned and ghost), from the full multiplier vector, so ghost values stay consistent
  without a scatter.

The FE velocities and accelerations must have current ghost values when the rows are taken
(:meth:`sync_fe`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI

from .cells import locate_cells
from .layer import LayerMap, build_layer_map
from .layer_kernels import LayerFactor

if TYPE_CHECKING:
    import dolfinx.mesh


def cell_owners(mesh: dolfinx.mesh.Mesh, points: np.ndarray) -> np.ndarray:
    """The rank (N,) int32 owning the cell of ``mesh`` (distributed) that holds each point
    (N, dim) [m], −1 for points outside the mesh (collective; every rank passes the same
    points). The cell is the one :func:`mca_fem.coupling.cells.locate_cells` picks (the best
    :func:`~mca_fem.coupling.cells.candidate_scores`, a geometric rule on each cell's own
    size), so the owner holds the cell a serial run ties the automaton to; equal scores on two
    ranks go to the lower rank.

    Each rank scores its owned cells; two ``Allreduce`` (MAX of the score, MIN of the rank)
    settle the owner.
    (``dolfinx.geometry.determine_point_ownership`` answers for the points a rank *sends*; with
    every rank sending the same points its ``src_owner`` came back −1 for points inside other
    ranks' cells in dolfinx 0.11, so the rule is written out.)"""
    comm = mesh.comm
    _, score = locate_cells(mesh, points, owned_only=True, with_score=True)
    best = score.copy()
    comm.Allreduce(MPI.IN_PLACE, best, op=MPI.MAX)
    mine = np.isfinite(score) & (score == best)
    owner = np.where(mine, comm.rank, comm.size).astype(np.int32)
    comm.Allreduce(MPI.IN_PLACE, owner, op=MPI.MIN)
    owner[owner == comm.size] = -1
    return owner


class RowGather:
    """Own rows of this rank -> the full row vector on every rank (``Allgatherv``)."""

    def __init__(self, comm: MPI.Comm, own_rows: np.ndarray, n_rows: int):
        self.comm, self.n_rows = comm, n_rows
        self.own_rows = np.asarray(own_rows, np.int64)
        counts = np.array(comm.allgather(self.own_rows.size), np.int64)
        self.counts = counts
        self.displs = np.concatenate([[0], np.cumsum(counts)[:-1]])
        order = np.concatenate(comm.allgather(self.own_rows))
        if order.size != n_rows or np.unique(order).size != n_rows:
            raise RuntimeError(f"the constraint rows are not owned once each: {order.size} "
                               f"gathered, {np.unique(order).size} distinct, {n_rows} rows")
        self.order = order
        self._buf = np.empty(n_rows)

    def __call__(self, own_values: np.ndarray) -> np.ndarray:
        """Own values (n_own,) or (n_own, k) -> all rows (n_rows,) or (n_rows, k) in row
        order: one ``Allgatherv`` whatever k (the columns travel together)."""
        send = np.ascontiguousarray(own_values, np.float64)
        k = 1 if send.ndim == 1 else send.shape[1]
        if self._buf.size != self.n_rows * k:
            self._buf = np.empty(self.n_rows * k)
        self.comm.Allgatherv([send, MPI.DOUBLE],
                             [self._buf, (self.counts * k, self.displs * k), MPI.DOUBLE])
        out = np.empty((self.n_rows,) + send.shape[1:])
        out[self.order] = self._buf.reshape(out.shape)
        return out


class PairScatter:
    """Current ghost values of two dof vectors of one FE space in one forward scatter (instead
    of one per vector): their owned blocks side by side in a vector of twice the block size,
    scattered, the ghost blocks copied back (the same values as two ``scatter_forward``)."""

    def __init__(self, V):
        import dolfinx.la as dla

        imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
        self._w = dla.vector(imap, 2 * bs)
        self._bs, self._n_own = bs, imap.size_local

    def __call__(self, a: np.ndarray, b: np.ndarray) -> None:
        """Ghost entries of the local dof arrays ``a`` and ``b`` (ndof_local,) set from their
        owners (collective, in place)."""
        bs, n = self._bs, self._n_own
        w = self._w.array.reshape(-1, 2, bs)
        w[:n, 0] = a[: n * bs].reshape(n, bs)
        w[:n, 1] = b[: n * bs].reshape(n, bs)
        self._w.scatter_forward()
        a[n * bs:] = w[n:, 0].ravel()
        b[n * bs:] = w[n:, 1].ravel()


class DistributedConstraint:
    """:class:`mca_fem.coupling.constraint.VelocityConstraint` over MPI ranks (module docstring).

    Args:
        fe_model: the distributed P1 FE model (local cells).
        mca: the :class:`mca_fem.mca.parallel.ParallelMCASolver` (owned automata first, in
            global-id order).
        overlap (N,) bool: the overlap automata, global order (the same on every rank).
        inv_m (N,), inv_j (N,): weighted inverse masses and inertias of all automata [1/kg,
            1/(kg m²)], global order; 0 where the automaton is under a kinematic condition.
        minv_fe (ndof_local,): inverse lumped FE masses per local unrolled dof (owned values
            are used); 0 at constrained dofs.
        dim: 2 or 3.

    Attributes as the serial constraint where the stepping reads them: ``layer.automata``
    (local indices of this rank's overlap automata), ``inv_mca`` (all rows), ``n_rows``,
    ``fe_dofs`` (local FE dofs touched by any row), ``minv_fe`` (ndof_local,), ``GfeT_minv``
    (ndof_local × rows).
    """

    def __init__(self, fe_model, mca, overlap: np.ndarray, inv_m: np.ndarray,
                 inv_j: np.ndarray, minv_fe: np.ndarray, dim: int):
        comm = mca.comm
        self.comm, self.dim = comm, dim
        self.nrot = nrot = 1 if dim == 2 else 3
        gids_overlap = np.flatnonzero(overlap)  # global ids, the serial row order
        self.L = L = gids_overlap.size
        self.n_rows = L * (dim + nrot)
        # this rank's overlap automata: local indices and positions among the rows
        own_gid = mca.gid[: mca.n_own]
        mine = overlap[own_gid]
        local = np.flatnonzero(mine).astype(np.int64)
        pos = np.searchsorted(gids_overlap, own_gid[mine])
        x0 = np.asarray(mca.model.x0)[local]
        cells = locate_cells(fe_model.mesh, x0)
        lost = np.count_nonzero(cells < 0)
        if comm.allreduce(lost) > 0:
            raise RuntimeError(f"{lost} overlap automata of rank {comm.rank} lie in no local FE "
                               "cell: the automata must be owned by the rank of their FE cell")
        lmap = build_layer_map(fe_model, x0, local, cells)
        self.layer = LayerMap(local, lmap.N, lmap.R)
        own_rows = np.concatenate([(pos[:, None] * dim + np.arange(dim)).ravel(),
                                   (L * dim + pos[:, None] * nrot + np.arange(nrot)).ravel()])
        self._gather = RowGather(comm, own_rows, self.n_rows)
        self._G_own = lmap.G  # (own rows, ndof_local), own-row order of own_rows
        self._pair = PairScatter(fe_model.V)
        self._own_rows = own_rows
        self._n_own_t = local.size * dim
        # global triplets of G: rows (global), FE columns (global unrolled dofs)
        V = fe_model.V
        imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
        n_loc_blocks = imap.size_local + imap.num_ghosts
        glob_block = imap.local_to_global(np.arange(n_loc_blocks, dtype=np.int32))
        coo = lmap.G.tocoo()
        g_cols = glob_block[coo.col // bs].astype(np.int64) * bs + coo.col % bs
        trip = [np.concatenate(a) for a in zip(*comm.allgather(
            (own_rows[coo.row], g_cols, coo.data)))]
        rows_g, cols_g, vals_g = trip
        layer_cols, col_index = np.unique(cols_g, return_inverse=True)
        # the owners' inverse masses of the layer dofs
        glob_of_local = (np.repeat(glob_block.astype(np.int64) * bs, bs)
                         + np.tile(np.arange(bs), n_loc_blocks))
        n_owned = imap.size_local * bs
        sorter = np.argsort(glob_of_local)
        at = np.minimum(np.searchsorted(glob_of_local, layer_cols, sorter=sorter),
                        glob_of_local.size - 1)
        local_of_layer = np.where(glob_of_local[sorter[at]] == layer_cols, sorter[at], -1)
        owned = (local_of_layer >= 0) & (local_of_layer < n_owned)
        minv_layer = np.zeros(layer_cols.size)
        minv_layer[owned] = np.asarray(minv_fe)[local_of_layer[owned]]
        comm.Allreduce(MPI.IN_PLACE, minv_layer, op=MPI.SUM)  # one owner per dof
        Gc = sp.csr_matrix((vals_g, (rows_g, col_index)), shape=(self.n_rows, layer_cols.size))
        self.inv_mca = np.concatenate([np.repeat(inv_m[gids_overlap], dim),
                                       np.repeat(inv_j[gids_overlap], nrot)])
        self._inv_own = self.inv_mca[own_rows]
        # the serial run's factor and sweeps
        self.factor = LayerFactor.for_layer(self.inv_mca, Gc, minv_layer, dim)
        # G on this rank's local FE dofs (every row, the columns this rank holds)
        here = local_of_layer[col_index] >= 0
        ndof_local = n_loc_blocks * bs
        self._G_loc = sp.csr_matrix((vals_g[here], (rows_g[here],
                                                    local_of_layer[col_index[here]])),
                                    shape=(self.n_rows, ndof_local))
        minv_cols = np.zeros(ndof_local)
        has = local_of_layer >= 0
        minv_cols[local_of_layer[has]] = minv_layer[has]
        self.minv_fe = minv_cols  # the owners' values on every local layer dof, 0 elsewhere
        self.GfeT_minv = (sp.diags(minv_cols) @ self._G_loc.T).tocsr()
        self.fe_dofs = np.unique(self._G_loc.indices).astype(np.int32)

    # -- rows ------------------------------------------------------------------------------
    def mca_vector(self, v: np.ndarray, om: np.ndarray) -> np.ndarray:
        """(v_L, ω_L) of all overlap automata in row order (collective) [m/s, rad/s]."""
        idx = self.layer.automata
        own = np.concatenate([v[idx].ravel(), om.reshape(om.shape[0], -1)[idx].ravel()])
        return self._gather(own)

    def fe_rows(self, a: np.ndarray) -> np.ndarray:
        """G a for a local FE dof vector a (ndof_local,) with current ghosts, all rows."""
        return self._gather(self._G_own @ a)

    def close_mismatch(self, v: np.ndarray, om: np.ndarray, f: np.ndarray, trq: np.ndarray,
                       v_fe: np.ndarray, kick_fe: np.ndarray, h: float) -> np.ndarray:
        """Both right-hand sides of a closing projection in one gather (collective): column 0
        the mismatch g = (v_L, ω_L) − G v_FE [m/s, rad/s], column 1 what the next opening
        kicks add to the rows, h M⁻¹ (F_L, T_L) − G kick_FE; (rows, 2). Each rank computes its
        own rows with the operations :meth:`mismatch` and the serial opening mismatch apply
        to all rows (elementwise: the same numbers), then one ``Allgatherv`` instead of four.

        Args:
            v (n_local, dim), om, f (n_local, dim), trq: the automata's velocities [m/s],
                spins [rad/s], forces [N] and torques [N m] (local rows).
            v_fe, kick_fe (ndof_local,): the FE velocity and its next opening kick [m/s] with
                current ghost values.
            h: the automata's half step [s]."""
        idx = self.layer.automata
        n = om.shape[0]
        z = np.concatenate([v[idx].ravel(), om.reshape(n, -1)[idx].ravel()])
        zf = np.concatenate([f[idx].ravel(), trq.reshape(n, -1)[idx].ravel()])
        own = np.empty((z.size, 2))
        own[:, 0] = z - self._G_own @ v_fe
        own[:, 1] = h * self._inv_own * zf - self._G_own @ kick_fe
        return self._gather(own)

    def sync_fe(self, v_fe: np.ndarray, a_fe: np.ndarray) -> None:
        """Current ghost values of the FE velocity and acceleration (ndof_local,), which the
        rows read, in one scatter (collective, in place)."""
        self._pair(v_fe, a_fe)

    def on_dofs(self, dofs: np.ndarray
                ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
        """(rows, dv) for the local FE dof subset ``dofs`` (as
        :meth:`mca_fem.coupling.constraint.VelocityConstraint.on_dofs`; rows() is collective)."""
        G = self._G_own[:, dofs].tocsr()
        A = self.GfeT_minv[dofs].tocsr()
        return (lambda x: self._gather(G @ x)), (lambda mu: -(A @ mu))

    def mismatch(self, z_mca: np.ndarray, v_fe: np.ndarray) -> np.ndarray:
        """g = (v_L, ω_L) − G v_FE over all rows (z_mca from :meth:`mca_vector`)."""
        return z_mca - self.fe_rows(v_fe)

    def multipliers(self, g: np.ndarray) -> np.ndarray:
        """Impulses μ with S μ = −g (the replicated factor; g (rows,) or (rows, k))."""
        return -self.factor.solve(g)

    # -- back to the regions -----------------------------------------------------------------
    def _own(self, full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        own = full[self._own_rows]
        n = self._n_own_t
        L = self.layer.automata.size
        return own[:n].reshape(L, self.dim), own[n:].reshape(L, self.nrot)

    def corrections(self, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity changes of this rank's overlap automata: (L_own, dim), (L_own, nrot); the
        FE's come from :meth:`on_dofs`."""
        return self._own(self.inv_mca * mu)

    def impulses(self, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constraint impulses on this rank's overlap automata [N s]."""
        return self._own(mu)

    def displacement_mismatch(self, u_auto: np.ndarray, u_fe: np.ndarray) -> float:
        """max |u_i − Σ N_I u_I| over all overlap automata [m] (collective); ``u_auto``
        (L_own, dim) of this rank's overlap automata, ``u_fe`` local FE dofs."""
        n = self._n_own_t
        mine = np.abs(u_auto.ravel() - (self._G_own @ u_fe)[:n]).max(initial=0.0)
        return float(self.comm.allreduce(mine, op=MPI.MAX))
