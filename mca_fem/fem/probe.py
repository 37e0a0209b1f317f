"""Evaluation of a vector field and its rotation at arbitrary points owned by this rank.

A :class:`PointProbe` is built once for a fixed set of points (e.g. the handshake automata):
it finds the cell of each point and stores the basis values and gradients there as sparse
matrices, so each evaluation is a sparse mat-vec on the local dof array (no Python loop).
Points are passed as (N, 3) arrays (dolfinx ``determine_point_ownership`` convention),
z ignored in 2D.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.fem


class PointProbe:
    """Values and rotations ½ curl of a field in ``model.V`` at N points of this rank.

    Args:
        model: the :class:`~mca_fem.fem.model.ElasticModel`.
        points: (N, 3) coordinates [m]; each must lie in a cell of this rank (owned or ghost).
    """

    def __init__(self, model, points: np.ndarray):
        import scipy.sparse as sp

        self.model = model
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        self.points = pts
        cells = self._cells(pts)
        rows_v, rows_g = self._tabulate(pts, cells)
        ndof = (model.V.dofmap.index_map.size_local + model.V.dofmap.index_map.num_ghosts) * \
            model.V.dofmap.index_map_bs
        N, dim = len(pts), model.dim
        self._E = sp.csr_matrix(rows_v, shape=(N * dim, ndof))
        self._R = sp.csr_matrix(rows_g, shape=(N * (1 if dim == 2 else 3), ndof))

    def _cells(self, pts: np.ndarray) -> np.ndarray:
        import dolfinx.geometry as dgeo

        mesh = self.model.mesh
        tdim = mesh.topology.dim
        ncell = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
        tree = dgeo.bb_tree(mesh, tdim, entities=np.arange(ncell, dtype=np.int32))
        coll = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
        cells = np.array([coll.links(i)[0] if len(coll.links(i)) else -1 for i in range(len(pts))])
        if np.any(cells < 0):
            bad = pts[cells < 0][:3]
            raise ValueError(f"{int(np.sum(cells < 0))} point(s) lie in no cell of rank "
                             f"{mesh.comm.rank}, e.g. {bad.tolist()}")
        return cells

    def _tabulate(self, pts: np.ndarray, cells: np.ndarray):
        """COO triplets of the value matrix E and the rotation matrix R."""
        import basix

        model, dim = self.model, self.model.dim
        mesh = model.mesh
        ct = basix.CellType.triangle if dim == 2 else basix.CellType.tetrahedron
        el = basix.create_element(basix.ElementFamily.P, ct, model.degree,
                                  basix.LagrangeVariant.equispaced)
        gdofs = mesh.geometry.dofmaps[0]
        x = mesh.geometry.x[:, :dim]
        bs = dim
        ev, ei, ej, rv, ri, rj = [], [], [], [], [], []
        for p, c in enumerate(cells):
            cx = x[gdofs[c]]
            X = mesh.geometry.cmaps[0].pull_back(pts[p : p + 1, :dim], cx)
            tab = el.tabulate(1, X)[:, 0, :, 0]  # (1 + dim, ndofs_cell)
            J = (cx[1 : dim + 1] - cx[0]).T  # affine simplex: columns x_i - x_0
            grad = np.linalg.solve(J.T, tab[1:])  # physical gradients (dim, ndofs_cell)
            dofs = model.V.dofmap.cell_dofs(c)
            for k in range(dim):
                ev.extend(tab[0]); ei.extend([p * dim + k] * len(dofs)); ej.extend(dofs * bs + k)
            self._rotation_rows(p, dofs, grad, rv, ri, rj)
        return (ev, (ei, ej)), (rv, (ri, rj))

    def _rotation_rows(self, p, dofs, grad, rv, ri, rj) -> None:
        """½ curl: 2D ω = ½(∂v_y/∂x − ∂v_x/∂y); 3D ω_i = ½ ε_ijk ∂v_k/∂x_j."""
        dim, bs = self.model.dim, self.model.dim
        terms = [(0, 0, 1, +1), (0, 1, 0, -1)] if dim == 2 else [
            (0, 1, 2, +1), (0, 2, 1, -1), (1, 2, 0, +1), (1, 0, 2, -1),
            (2, 0, 1, +1), (2, 1, 0, -1)]
        ncomp = 1 if dim == 2 else 3
        for comp, j, k, sign in terms:
            rv.extend(0.5 * sign * grad[j]); ri.extend([p * ncomp + comp] * len(dofs))
            rj.extend(dofs * bs + k)

    def values(self, f: dolfinx.fem.Function) -> np.ndarray:
        """Field values at the points, shape (N, dim); f a Function (ghosts updated first)."""
        f.x.scatter_forward()
        return (self._E @ f.x.array).reshape(len(self.points), self.model.dim)

    def rotation(self, f: dolfinx.fem.Function) -> np.ndarray:
        """½ curl f at the points: shape (N,) in 2D, (N, 3) in 3D (of u: rotation angle [rad];
        of v: angular velocity [rad/s])."""
        f.x.scatter_forward()
        r = self._R @ f.x.array
        return r if self.model.dim == 2 else r.reshape(-1, 3)
