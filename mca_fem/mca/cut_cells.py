"""Boundary-fitted rim of a 2D packing by cut cells (issue 18, item 2):
``fill_region(..., surface_fit="cut")``.

A regular packing cut to a curved surface keeps the sites inside it; the body its automata make
(the union of their cells) then steps by a row wherever the lattice crosses the surface, and the
row ends carry about half of the continuum's hoop stress at the rim of a hole (docs/theory-mca.md,
"The rim at the lattice steps"). Here the lattice stays as it is and each automaton whose cell
the surface cuts stands for the part of its cell inside the true body:

* the cell fraction ``phi_i`` (the area of its Voronoi cell inside the body over V0, sampled on
  a grid of ``SAMPLES``^2 points over the cell's box) is its energy weight ``wi`` (the pressure
  term and its stored energy, :class:`~mca_fem.mca.model.MCAModel`);
* the face fraction ``alpha_ij`` (the part of the Voronoi face between i and j inside the body,
  ``FACE_SAMPLES`` points along it) is the pair's weight ``wp`` (its normal, shear and moment
  forces and their stored energy: the coupling's weights, coupling.md, so the forces stay the
  gradient of the weighted energy);
* sites *outside* the body whose cells reach into it are kept (the staircase's missing half
  rows), sites inside whose cells mostly lie outside are weighted down;
* a cell with ``phi_i < min_fraction`` is dropped (a sliver's mass would shorten the stable
  step: 0.59 of the lattice's with 0.05, 0.84 with 0.2 at the hole of the bench) and its area
  added to the mass of its kept neighbour with the largest fraction, so the body's mass is rho
  times its area (to the sampling's 1/SAMPLES^2 per cut cell); ``wm`` = that mass fraction;
* pairs whose face lies wholly outside (alpha = 0) are not bonded.

The stress an automaton reports (:mod:`mca_fem.mca.surface`) is its material's, not weighted:
the weights act on the forces only. Interior automata (phi = 1, every face whole) are the
lattice's, bit for bit, and a body whose surfaces run along the cells' faces (a box on the
lattice planes) has no cut cell at all.

Scope: 2D, "hex" and "square"; an all-MCA region (the coupling's handshake sets its own weights
in ``wi``, ``wm``, ``wp`` and would replace these: not supported in a coupled region). The model, state, stable step and
solver of a cut packing (:class:`mca_fem.mca.packing.CutPacking`) are :mod:`mca_fem.mca.cut_body`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_fem.mca.pair_search import neighbour_pairs

__all__ = ["CutCells", "cut_cells", "MIN_FRACTION", "SAMPLES", "FACE_SAMPLES"]

MIN_FRACTION = 0.2  #: default: cells with less of their area inside the body are dropped
SAMPLES = 48  #: cell sampling grid (per side of the cell's box)
FACE_SAMPLES = 24  #: points along a face
_BOND_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class CutCells:
    """The kept sites of a cut-cell fill and their fractions (module docstring).

    Attributes:
        points (N, 2) [m]: the kept sites, in the lattice's order.
        pairs (P, 2) int64: the bonds (lattice neighbours with a face inside the body; i < j,
            lexsorted).
        cell_fraction (N,): phi_i, the part of the cell inside the body [-] (energy weight).
        mass_fraction (N,): phi_i plus the dropped neighbours' fractions [-] (mass weight).
        face_fraction (P,): alpha of each bond [-] (pair weight).
        lost_fraction: dropped cells' fraction given to no neighbour (none kept beside them),
            in cell volumes [-].
    """

    points: np.ndarray
    pairs: np.ndarray
    cell_fraction: np.ndarray
    mass_fraction: np.ndarray
    face_fraction: np.ndarray
    lost_fraction: float


def _neighbour_offsets(kind: str, r: float) -> np.ndarray:
    if kind == "hex":
        s3 = math.sqrt(3.0)
        return np.array([[2 * r, 0], [-2 * r, 0], [r, s3 * r], [-r, s3 * r], [r, -s3 * r],
                         [-r, -s3 * r]])
    return np.array([[2 * r, 0], [-2 * r, 0], [0, 2 * r], [0, -2 * r]])


def _cell_samples(kind: str, r: float, rot: np.ndarray) -> np.ndarray:
    """Sample points (S, 2) [m] of the Voronoi cell of a site at the origin (a uniform grid
    over its box, those nearer the site than any neighbour), in the lattice's orientation."""
    off = _neighbour_offsets(kind, r)
    ext = 2.0 * r / math.sqrt(3.0) if kind == "hex" else r * math.sqrt(2.0)
    u = (np.arange(SAMPLES) + 0.5) / SAMPLES * 2.0 - 1.0
    p = ext * np.array(np.meshgrid(u, u, indexing="ij")).reshape(2, -1).T
    d0 = np.einsum("ij,ij->i", p, p)
    near = np.all(d0[:, None] < np.einsum("ijk,ijk->ij", p[:, None] - off[None], p[:, None]
                                          - off[None]), axis=1)
    return p[near] @ rot.T


def _vertices(kind: str, r: float, rot: np.ndarray) -> np.ndarray:
    if kind == "hex":
        a = np.radians(30.0 + 60.0 * np.arange(6))
        v = 2.0 * r / math.sqrt(3.0) * np.column_stack([np.cos(a), np.sin(a)])
    else:
        v = r * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    return v @ rot.T


def cut_cells(kind: str, radius: float, sites: np.ndarray, predicate,
              rotation: np.ndarray | None = None, min_fraction: float = MIN_FRACTION
              ) -> CutCells:
    """The cut cells (module docstring) of lattice ``sites`` (M, 2) [m] (every site of
    the lattice in the box, inside the region or not) for the body ``predicate`` (points
    (K, 2) -> (K,) bool); ``rotation`` (2, 2) the lattice's orientation; ``min_fraction`` in
    [0, 1): cells with less of their area inside are dropped."""
    if kind not in ("hex", "square"):
        raise ValueError(f"surface_fit='cut' is 2D only ('hex', 'square'), got {kind!r}")
    if not 0.0 <= min_fraction < 1.0:
        raise ValueError(f"min_fraction must lie in [0, 1), got {min_fraction!r}")
    r = float(radius)
    rot = np.eye(2) if rotation is None else np.asarray(rotation, float)
    x = np.asarray(sites, float)
    # which cells the surface may cut: the centre and the vertices do not all agree
    verts = _vertices(kind, r, rot)
    probe = x[:, None, :] + np.concatenate([np.zeros((1, 2)), verts])[None]
    inside = predicate(probe.reshape(-1, 2)).reshape(x.shape[0], -1)
    full = inside.all(axis=1)
    mixed = np.flatnonzero(inside.any(axis=1) & ~full)
    frac = full.astype(float)
    if mixed.size:
        cell = _cell_samples(kind, r, rot)
        pts = (x[mixed][:, None, :] + cell[None]).reshape(-1, 2)
        frac[mixed] = predicate(pts).reshape(mixed.size, -1).mean(axis=1)
    cand = frac > 0.0
    # bonds of the candidate cells, their face fractions
    idx = np.flatnonzero(cand)
    xs = x[idx]
    pairs = neighbour_pairs(xs, 2.0 * r * (1.0 + _BOND_TOL)).astype(np.int64)
    alpha = np.ones(len(pairs))
    cut = ~(full[idx[pairs[:, 0]]] & full[idx[pairs[:, 1]]])
    if cut.any():
        a, b = xs[pairs[cut, 0]], xs[pairs[cut, 1]]
        mid = 0.5 * (a + b)
        d = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
        t = np.column_stack([-d[:, 1], d[:, 0]])
        half = r / math.sqrt(3.0) if kind == "hex" else r  # half the face length
        s = ((np.arange(FACE_SAMPLES) + 0.5) / FACE_SAMPLES * 2.0 - 1.0) * half
        q = (mid[:, None, :] + s[None, :, None] * t[:, None, :]).reshape(-1, 2)
        alpha[cut] = predicate(q).reshape(-1, FACE_SAMPLES).mean(axis=1)
    f = frac[idx]
    keep = f >= max(min_fraction, 1e-300)
    # the dropped cells' area: to the kept neighbour with the largest fraction
    mass = f.copy()
    lost = 0.0
    drop = np.flatnonzero(~keep)
    if drop.size:
        lo, hi = pairs[:, 0], pairs[:, 1]
        ends = np.concatenate([np.column_stack([lo, hi]), np.column_stack([hi, lo])])
        ends = ends[~keep[ends[:, 0]] & keep[ends[:, 1]]]  # (dropped, kept)
        best = np.full(len(f), -1)
        e = ends[np.lexsort((f[ends[:, 1]], ends[:, 0]))]  # by dropped cell, fraction last
        last = np.r_[e[1:, 0] != e[:-1, 0], True] if len(e) else np.zeros(0, bool)
        best[e[last, 0]] = e[last, 1]
        gets = best[drop] >= 0
        np.add.at(mass, best[drop[gets]], f[drop[gets]])
        lost = float(f[drop[~gets]].sum())
    new = np.cumsum(keep) - 1
    good = keep[pairs[:, 0]] & keep[pairs[:, 1]] & (alpha > 0.0)
    pairs, alpha = new[pairs[good]], alpha[good]
    pts = np.ascontiguousarray(xs[keep])
    if pts.shape[0] == 0:
        raise ValueError("no cell of the lattice reaches into the region")
    return CutCells(pts, pairs, f[keep], mass[keep], alpha, lost)
