"""Measures of where two runs on one lattice broke: the overlap of their damage maps and the
damage in a band along a set of facets (an old layer's edge), and the ratio of two such
counts over ensembles of runs."""

from __future__ import annotations

import numpy as np

__all__ = ["damage_overlap", "band_count", "ratio_of_means"]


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


def ratio_of_means(a, b) -> tuple[float, float]:
    """The ratio R = mean(a) / mean(b) of two independent samples (a (n,), b (m,), counts such
    as :func:`band_count` over runs perturbed below any physical significance) and its
    standard error by the delta method, R √(s_a²/(n ā²) + s_b²/(m b̄²)) (s the samples'
    standard deviations, ddof 1; a sample of one contributes no spread: its error is then
    that of the other sample alone). Raises ValueError for an empty sample or mean(b) = 0.

    One pair of runs gives one draw of the ratio; where a late crack may form on either side
    of the band (the main job: docs/coupling.md, "The interface measure's own spread") a bound
    on the ratio is only meaningful on the ensemble."""
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    for name, s in (("a", a), ("b", b)):
        if s.size == 0:
            raise ValueError(f"ratio_of_means: sample {name} is empty; expected at least one "
                             "value")
    ma, mb = float(a.mean()), float(b.mean())
    if mb == 0.0:
        raise ValueError("ratio_of_means: mean of sample b is 0; expected a nonzero mean")
    ratio = ma / mb
    va = float(a.var(ddof=1)) / (a.size * ma * ma) if a.size > 1 and ma != 0.0 else 0.0
    vb = float(b.var(ddof=1)) / (b.size * mb * mb) if b.size > 1 else 0.0
    return ratio, abs(ratio) * float(np.sqrt(va + vb))
