"""The exact mean of a P1 field along straight segments (the bonds of the automata): the
``pair_rule="segment"`` weights w_p = 1 − (1/|b_p|) ∫_{b_p} α_h ds of
:func:`mca_fem.coupling.layer.compute_weights`.

Each bond is split where it enters or leaves a cell; on each piece α_h is linear, so its mean is
the value at the piece's midpoint. Shapes: points (P, dim) [m]. Serial.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .cells import barycentric, locate_cells

if TYPE_CHECKING:
    import dolfinx.fem
    import dolfinx.mesh

__all__ = ["segment_mean"]


def _cell_scale(mesh, cells: np.ndarray) -> float:
    """A lower bound [m] of the smallest height of ``cells``: dim!·|e| / (longest edge)^(dim−1)."""
    dim = mesh.topology.dim
    x = mesh.geometry.x[:, :dim][mesh.geometry.dofmaps[0][cells]]  # (C, dim+1, dim)
    vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1]))  # dim! |e|
    nv = x.shape[1]
    edge = np.max([np.linalg.norm(x[:, a] - x[:, b], axis=1)
                   for a in range(nv) for b in range(a)], axis=0)
    return float((vol / edge ** (dim - 1)).min())


def _vertex_neighbours(mesh, pid: np.ndarray, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (pair, cell) combinations (pid, cell) widened to every cell sharing a vertex."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim, 0)
    mesh.topology.create_connectivity(0, tdim)
    c2v = mesh.topology.connectivity(tdim, 0).array.reshape(-1, tdim + 1)
    v2c = mesh.topology.connectivity(0, tdim)
    off, links = v2c.offsets, v2c.array
    verts = c2v[cell].ravel()
    vp = np.repeat(pid, tdim + 1)
    cnt = off[verts + 1] - off[verts]
    start = np.repeat(off[verts], cnt)
    local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return np.repeat(vp, cnt), links[start + local]


def segment_mean(space: dolfinx.fem.FunctionSpace, mesh: dolfinx.mesh.Mesh,
                 nodal: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean (P,) of the scalar P1 field (dof values ``nodal``) along the segments a → b
    (P, dim) [m]: the exact line integral over the pieces in each cell, divided by the length;
    the field counts 0 outside the mesh (the pure zone).

    Breakpoints: the parameters where a segment enters or leaves a candidate cell (the cells of
    sample points closer than the smallest cell height, widened by their vertex neighbours);
    between breakpoints the field is linear, so its mean is the value at the sub-segment's
    midpoint. Exact up to round-off, also for segments along cell edges."""
    npair, dim = a.shape
    if npair == 0:
        return np.zeros(0)
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    ends = locate_cells(mesh, np.vstack([a, b]))
    near = ends[ends >= 0]
    if near.size == 0:
        return np.zeros(npair)
    spacing = 0.5 * _cell_scale(mesh, np.unique(near))
    ns = int(min(64, np.ceil(length.max() / spacing) + 1))
    t = np.linspace(0.0, 1.0, ns)
    pts = (a[:, None, :] + t[None, :, None] * seg[:, None, :]).reshape(-1, dim)
    sc = locate_cells(mesh, pts)
    pid = np.repeat(np.arange(npair), ns)[sc >= 0]
    pid, cell = _vertex_neighbours(mesh, pid, sc[sc >= 0])
    ncell = np.int64(mesh.topology.index_map(mesh.topology.dim).size_local
                     + mesh.topology.index_map(mesh.topology.dim).num_ghosts)
    key = np.unique(pid.astype(np.int64) * ncell + cell)
    pid, cell = (key // ncell).astype(np.int64), (key % ncell).astype(np.int32)
    la = barycentric(mesh, cell, a[pid])[0]
    lb = barycentric(mesh, cell, b[pid])[0]
    dl = lb - la  # λ_k(t) = la_k + t dl_k >= 0 inside the cell
    with np.errstate(divide="ignore", invalid="ignore"):
        tk = -la / dl
    lo = np.maximum(np.where(dl > 0, tk, -np.inf).max(axis=1), 0.0)
    hi = np.minimum(np.where(dl < 0, tk, np.inf).min(axis=1), 1.0)
    inside = np.where(dl == 0, la >= 0, True).all(axis=1) & (hi > lo)
    # breakpoints per segment: 0, 1 and every entry/exit, sorted; padded with 1
    bp_pid = np.concatenate([np.arange(npair), np.arange(npair), pid[inside], pid[inside]])
    bp_t = np.concatenate([np.zeros(npair), np.ones(npair), lo[inside], hi[inside]])
    order = np.lexsort((bp_t, bp_pid))
    bp_pid, bp_t = bp_pid[order], bp_t[order]
    count = np.bincount(bp_pid, minlength=npair)
    first = np.cumsum(count) - count
    col = np.arange(bp_pid.size) - first[bp_pid]
    T = np.ones((npair, count.max()))
    T[bp_pid, col] = bp_t
    dt = np.diff(T, axis=1)  # (P, K-1), zero on the padding
    tm = 0.5 * (T[:, 1:] + T[:, :-1])
    use = dt > 1e-14
    rows = np.nonzero(use)[0]
    mid = a[rows] + tm[use][:, None] * seg[rows]
    mc = locate_cells(mesh, mid)
    val = np.zeros(mid.shape[0])
    ok = mc >= 0
    if ok.any():
        vals, _ = barycentric(mesh, mc[ok], mid[ok])
        val[ok] = (vals * nodal[space.dofmap.list[mc[ok]]]).sum(axis=1)
    return np.bincount(rows, dt[use] * val, minlength=npair)
