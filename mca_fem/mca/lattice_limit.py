"""The stable step of a regular lattice from one cell (Bloch analysis), without a global eigen-solve.

For velocity Verlet the limit is ``Δt = 2 / sqrt(λ_max(M⁻¹K))`` (:mod:`mca_fem.mca.stable_step`).
On the infinite lattice of one kind, one material and one radius the linearised law of
:mod:`mca_fem.mca.linear` is translation invariant, so its spectrum is that of the Bloch
(dynamical) matrix of one repeat cell,

    D(q) = Σ_R M_0^{-1/2} K_{0R} M_R^{-1/2} exp(i q·(x_R − x_0)),   ((dim+n_rot)·n_b)²,

over the wave vectors q of the cell's Brillouin zone. The blocks K_{0R}
are read from :func:`mca_fem.mca.linear.linear_stiffness` of a periodic block of 5^dim
orthogonal repeat cells (n_b = 1–4 sites each; the mean-strain term couples second neighbours,
two cells at most, so no block wraps at 5 cells);
λ_max(D(q)) is sampled on a 10^dim grid of the zone and around the two best samples on
local 3^dim grids halved 20 times (every sample is a lower bound of the supremum; the bands are
smooth, and the top lies at q = 0, the automata's rotations in phase, on the FCC, HCP and hex
lattices of glass).

A finite body of that lattice (free faces, holes, notches, broken pairs) has its own top
eigenvalue; its pair terms are those of the lattice with bonds removed, which can only lower
the spectrum, but its mean-strain term changes at automata with missing neighbours (the
missing slots count as zero strain), and near incompressibility this term lifts surface and
corner modes above the bulk's (measured: hex at ν = 0.49 1.11–1.22 × the lattice's λ_max, FCC
1.07–1.11, SC from ν = 0.46; tests/mca/test_lattice_limit.py). Up to ν = 0.45 (every breakable
material, :data:`mca_fem.materials.NU_MAX_BREAKABLE`) the bulk's rotational mode is the top
and every body measured lies at 0.83–0.9992 × the lattice's λ_max. :func:`lattice_time_step`
therefore returns the lattice's limit only for materials with ν ≤ :data:`NU_MAX_BLOCH`, and
None otherwise (the caller then solves the body's eigenproblem).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.linear import linear_stiffness, lumped_mass, n_rot
from mca_fem.mca.packing import KINDS, lattice_geometry

__all__ = ["NU_MAX_BLOCH", "lattice_max_eigenvalue", "lattice_time_step", "bloch_matrices",
           "periodic_supercell"]

#: largest Poisson's ratio for which the lattice's limit stands for a finite body's
NU_MAX_BLOCH = 0.45

_CELLS = 5  # supercell edge in repeat cells (coupling reaches two cells: offsets -2..2)
_GRID = 10  # Brillouin-zone samples per axis
_ZOOM = 20  # halvings of the local refinement (width 2^-20 / 10 of the zone)


def _periods(kind: str, r: float) -> np.ndarray:
    """Edges (dim,) [m] of the lattice's smallest orthogonal repeat cell (its conventional cell)."""
    s3 = math.sqrt(3.0)
    return {"square": np.array([2 * r, 2 * r]), "hex": np.array([2 * r, 2 * s3 * r]),
            "sc": np.full(3, 2 * r), "fcc": np.full(3, 2 * math.sqrt(2.0) * r),
            "hcp": np.array([2 * r, 2 * s3 * r, 2 * math.sqrt(8.0 / 3.0) * r])}[kind]


def periodic_supercell(kind: str, radius: float, m: int = _CELLS
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A periodic block of ``m``^dim orthogonal repeat cells of lattice ``kind``, filled by
    :func:`mca_fem.mca.packing.fill_region` from the origin.

    Returns:
        points (N, dim) [m], pairs (P, 2) int64 (each once), bond vectors (P, dim) [m]
        (minimum image x_j − x_i), cells (N, dim) int64 (each site's repeat cell), basis (N,)
        int64 (each site's index among the sites of cell 0, ordered as in ``points``).
    """
    from scipy.spatial import cKDTree

    from mca_fem.mca.packing import box, fill_region

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
    if not (isinstance(m, int) and m >= 5):
        raise ValueError(f"m must be an integer >= 5 (cells per edge), got {m!r}")
    period = _periods(kind, radius)
    size = m * period
    hi = size - 0.25 * radius  # the far faces belong to the next period
    pts = np.array(fill_region(kind, radius, box(np.zeros(size.size), hi), np.zeros(size.size),
                               hi, origin=np.zeros(size.size)).points)
    cells = np.floor(pts / period + 1e-9).astype(np.int64)
    local = pts - cells * period
    first = np.flatnonzero(~cells.any(axis=1))
    dist = np.linalg.norm(local[:, None, :] - local[first][None, :, :], axis=2)
    basis = np.argmin(dist, axis=1)
    if not np.all(dist[np.arange(pts.shape[0]), basis] <= 1e-9 * radius):
        raise RuntimeError(f"{kind}: the repeat cell's sites do not tile the block")
    pairs = cKDTree(pts, boxsize=size).query_pairs(2 * radius * (1 + 1e-6), output_type="ndarray")
    vec = pts[pairs[:, 1]] - pts[pairs[:, 0]]
    vec -= np.round(vec / size) * size
    return pts, pairs.astype(np.int64), vec, cells, basis


def bloch_matrices(kind: str, material: Material, c_moment: float, radius: float = 1.0):
    """The Bloch blocks of the mass-scaled lattice stiffness on the orthogonal repeat cell.

    Returns:
        blocks (B, nd, nd) float64 [1/s²] (nd = (dim + n_rot)·n_b, n_b sites per repeat cell),
        offsets (B, dim) [m] (the cell vector of each block), and the reciprocal cell vectors
        (dim, dim) [1/m] as rows: ``D(q) = Σ_k blocks[k] exp(i q·offsets[k])``.
    """
    geo = lattice_geometry(kind, radius)
    pts, pairs, vec, site_cell, basis = periodic_supercell(kind, radius)
    k = linear_stiffness(pts, pairs, geo, material, c_moment, bond_vectors=vec).tocsr()
    n, dim, nr = pts.shape[0], geo.dim, n_rot(geo.dim)
    s = 1.0 / np.sqrt(lumped_mass(geo, material, n))
    period = _periods(kind, radius)
    first = np.flatnonzero(~site_cell.any(axis=1))
    nb, m, nd1 = first.size, _CELLS, dim + nr

    def dofs(site: int) -> np.ndarray:
        return np.concatenate([site * dim + np.arange(dim), n * dim + site * nr + np.arange(nr)])

    acc: dict[tuple, np.ndarray] = {}
    for site_a in first:  # the sites of cell 0
        a = int(basis[site_a])
        rows = dofs(int(site_a))
        sub = k[rows].multiply(s[rows][:, None]).tocsr()
        c = sub.indices
        sites = np.where(c < n * dim, c // dim, (c - n * dim) // nr)
        for site in np.unique(sites):
            cols = dofs(int(site))
            blk = sub[:, cols].toarray() * s[cols][None, :]
            dc = (site_cell[site] + 2) % m - 2  # couplings reach two cells at most
            key = tuple(int(x) for x in dc)
            bj = int(basis[site])
            full = acc.setdefault(key, np.zeros((nb * nd1, nb * nd1)))
            full[a * nd1:(a + 1) * nd1, bj * nd1:(bj + 1) * nd1] += blk
    keys = list(acc)
    offsets = np.array(keys, dtype=np.float64) * period
    blocks = np.stack([acc[c] for c in keys])
    recip = np.diag(2.0 * np.pi / period)
    return blocks, offsets, recip


def _top(blocks: np.ndarray, offsets: np.ndarray, q: np.ndarray) -> np.ndarray:
    """λ_max(D(q)) for wave vectors q (Q, dim) [1/m]."""
    ph = np.exp(1j * (q @ offsets.T))  # (Q, B)
    nd = blocks.shape[1]
    d = (ph @ blocks.reshape(blocks.shape[0], nd * nd)).reshape(-1, nd, nd)
    d = 0.5 * (d + np.conj(np.swapaxes(d, 1, 2)))
    return np.linalg.eigvalsh(d)[:, -1]


@functools.lru_cache(maxsize=64)
def _unit_limit(kind: str, E: float, nu: float, rho: float, c_moment: float) -> float:
    mat = Material(E=E, nu=nu, rho=rho)
    blocks, offsets, recip = bloch_matrices(kind, mat, c_moment, 1.0)
    dim = recip.shape[0]
    axes = np.meshgrid(*[np.arange(_GRID) / _GRID] * dim, indexing="ij")
    grid = np.stack([g.ravel() for g in axes], axis=1)
    lam = _top(blocks, offsets, grid @ recip)
    best = float(lam.max())
    # zoom in on the best samples: a 5^dim local grid, halved _ZOOM times (vectorised)
    local = np.stack([g.ravel() for g in np.meshgrid(*[np.linspace(-1, 1, 3)] * dim,
                                                     indexing="ij")], axis=1)
    for centre in grid[np.argsort(lam)[-2:]]:
        width = 1.0 / _GRID
        for _ in range(_ZOOM):
            pts = centre + width * local
            val = _top(blocks, offsets, pts @ recip)
            k = int(np.argmax(val))
            best = max(best, float(val[k]))
            centre, width = pts[k], 0.5 * width
    return best


def lattice_max_eigenvalue(kind: str, material: Material, c_moment: float, radius: float
                           ) -> float:
    """λ_max [1/s²] of M⁻¹K on the infinite lattice (Bloch analysis, cached per material).

    λ scales as 1/r² (stiffness over mass at fixed material), so the cell is solved at r = 1.
    """
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0 [m], got {radius!r}")
    if not (math.isfinite(c_moment) and c_moment >= 0):
        raise ValueError(f"c_moment must be a finite number >= 0, got {c_moment!r}")
    from mca_fem.mca.blas_threads import one_blas_thread

    with one_blas_thread():  # small matrices: threads cost more than they give
        lam1 = _unit_limit(kind, float(material.E), float(material.nu), float(material.rho),
                           float(c_moment))
    return lam1 / radius**2


def lattice_time_step(kind: str, materials: list[Material], c_moment: float, radius: float
                      ) -> float | None:
    """The lattice's stable step [s] (no safety factor) for a body of these materials, or None
    where it may not stand for the body (a material with ν > :data:`NU_MAX_BLOCH`).

    Several materials: the largest of their lattice limits, a bound of a body in which no bond
    joins two of them (its law is block-diagonal by material). Where bonds join them it is not
    one: the pairs between two materials are stiffer than the softer one's own while its
    automata keep their mass (a bonded glass/steel block is unstable at glass's step);
    :func:`mca_fem.mca.time_step.lattice_step` then returns None and the body's own
    eigen-solve gives the limit (tests/mca/test_lattice_limit.py).
    """
    if not materials:
        raise ValueError("materials must name at least one Material")
    if any(m.nu > NU_MAX_BLOCH for m in materials):
        return None
    lam = max(lattice_max_eigenvalue(kind, m, c_moment, radius) for m in materials)
    return math.inf if lam <= 0 else 2.0 / math.sqrt(lam)
