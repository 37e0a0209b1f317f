"""The continuum's P1 vector fields sampled at points: values and (cellwise constant) gradients,
for automata that take over the continuum's state (a growing zone)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .cells import barycentric, locate_cells

if TYPE_CHECKING:
    import dolfinx.fem

    from mca_fem.fem.model import ElasticModel

__all__ = ["sample_vector_p1"]


def sample_vector_p1(model: ElasticModel, fields: list[dolfinx.fem.Function],
                     points: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Values (N, dim) and gradients (N, dim, dim) (``grad[:, i, j] = d f_i / d x_j``) of each
    P1 vector field of ``fields`` (on ``model.V``) at points (N, dim) [m], and the cell (N,)
    holding each point. ValueError when a point lies outside the model's mesh or the space is
    not P1."""
    if model.degree != 1:
        raise ValueError(f"sampling the continuum needs P1 elements, the model has degree "
                         f"{model.degree}")
    mesh, dim = model.mesh, model.dim
    cells = locate_cells(mesh, points)
    if np.any(cells < 0):
        bad = points[cells < 0][0]
        raise ValueError(f"{int(np.sum(cells < 0))} point(s) lie outside the continuum (first "
                         f"at {bad.tolist()} m)")
    vals, grads = barycentric(mesh, cells, points)  # (N, dim+1), (N, dim+1, dim)
    nodes = model.V.dofmap.list[cells]  # (N, dim+1) node blocks in the cells' vertex order
    out_v, out_g = [], []
    for f in fields:
        a = f.x.array.reshape(-1, dim)[nodes]  # (N, dim+1, dim)
        out_v.append(np.einsum("nk,nki->ni", vals, a))
        out_g.append(np.einsum("nki,nkj->nij", a, grads))
    return out_v, out_g, cells
