"""Measures of where two runs on one lattice broke: the overlap of their damage maps and the
damage in a band along a set of facets (an old layer's edge)."""

from __future__ import annotations

import numpy as np

__all__ = ["damage_overlap", "band_count"]


def damage_overlap(x_ref: np.ndarray, hit_ref: np.ndarray, x: np.ndarray, hit: np.ndarray,
                   radius: float) -> float:
    """The fraction of the reference's damaged sites (reference positions x_ref (N, dim) [m],
    hit_ref (N,) bool) whose site is damaged in the other run too (x (M, dim), hit (M,)); sites
    are matched within half an automaton radius [m] (the runs share one lattice). 1.0 when
    the reference has no damage."""
    from scipy.spatial import cKDTree

    ref = np.flatnonzero(hit_ref)
    if ref.size == 0:
        return 1.0
    if x.shape[0] == 0:
        return 0.0
    dist, idx = cKDTree(x).query(x_ref[ref], k=1)
    return float(np.count_nonzero((dist < 0.5 * radius) & hit[idx]) / ref.size)


def band_count(x: np.ndarray, hit: np.ndarray, facets: np.ndarray, width: float) -> int:
    """Damaged automata (x (N, dim) [m], hit (N,) bool) within ``width`` [m] of the facets
    (F, dim, dim)."""
    from mca_fem.coupling.zones import distance_to_facets

    pts = x[hit]
    if pts.shape[0] == 0 or facets.shape[0] == 0:
        return 0
    return int(np.count_nonzero(distance_to_facets(pts, facets) < width))
