"""The cell an automaton is tied to does not depend on the partition, and holds the point
(issue #15, defect 2). Run under ``mpiexec -n 2`` / ``-n 3`` (and serially: the same checks on
one rank).

The old rule nudged each point by 1e-6 of the *rank's* mesh extent before scoring the candidate
cells: on a 0.5 m strip a point 0.25 µm inside a cell (against the nudge) was pushed into the
neighbour serially (an extrapolated shape function, −3.1e-5) and not on two ranks.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def _strip(comm):
    import dolfinx_solver  # noqa: F401  (must precede dolfinx)
    import dolfinx.mesh as dm

    return dm.create_rectangle(comm, [[0.0, 0.0], [0.5, 0.05]], [100, 10], dm.CellType.triangle)


def _points_near_faces() -> np.ndarray:
    """Points just inside a cell at every interior facet midpoint of the (serial) strip, moved
    against the nudge direction by half the old nudge's normal component, and points on the
    facets themselves (ties)."""
    import dolfinx.mesh as dm

    from mca_fem.coupling.cells import NUDGE

    mesh = _strip(MPI.COMM_SELF)
    mesh.topology.create_connectivity(1, 2)
    f2c = mesh.topology.connectivity(1, 2)
    inner = np.flatnonzero(np.diff(f2c.offsets) == 2).astype(np.int32)
    nodes = dm.entities_to_geometry(mesh, 1, inner)
    x = mesh.geometry.x[:, :2]
    mid = x[nodes].mean(axis=1)
    t = x[nodes[:, 1]] - x[nodes[:, 0]]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    d = NUDGE[:2] / np.linalg.norm(NUDGE[:2])
    n *= -np.sign(n @ d)[:, None]
    inside = mid + (0.5 * 1e-6 * 0.5 * np.abs(n @ d))[:, None] * n
    return np.vstack([inside, mid])


def _chosen(mesh, pts):
    """(cell vertex coordinates (N, 3, 2) sorted, smallest shape value (N,)) of the cell each
    point is tied to; NaN where this rank does not own it."""
    from mca_fem.coupling.cells import barycentric, locate_cells

    cells = locate_cells(mesh, pts, owned_only=True)
    out = np.full((len(pts), 3, 2), np.nan)
    low = np.full(len(pts), np.nan)
    ok = cells >= 0
    if ok.any():
        verts = mesh.geometry.x[mesh.geometry.dofmaps[0][cells[ok]]][:, :, :2]
        order = np.lexsort((verts[:, :, 1], verts[:, :, 0]), axis=1)
        out[ok] = np.take_along_axis(verts, order[:, :, None], axis=1)
        low[ok] = barycentric(mesh, cells[ok], pts[ok])[0].min(axis=1)
    return out, low


def test_the_cell_of_a_point_is_the_serial_one_and_holds_it():
    from mca_fem.coupling.cells import ROUND_OFF
    from mca_fem.coupling.distributed import cell_owners

    pts = _points_near_faces()
    ser, low_ser = _chosen(_strip(MPI.COMM_SELF), pts)
    assert np.isfinite(low_ser).all()
    assert low_ser.min() >= -ROUND_OFF  # no extrapolated shape function
    mesh = _strip(COMM)
    owner = cell_owners(mesh, pts)
    assert (owner >= 0).all()
    par, low_par = _chosen(mesh, pts)
    mine = owner == COMM.rank
    assert np.isfinite(low_par[mine]).all()
    assert np.array_equal(par[mine], ser[mine])  # the same cell (by its vertices)
    assert COMM.allreduce(int(mine.sum())) == len(pts)
    if COMM.rank == 0:
        print(f"\n{len(pts)} points near faces on {COMM.size} ranks: the serial cells, smallest "
              f"shape value {low_ser.min():.2e}")
