"""Regular packings of equal automata filling a region.

Lattices (neighbour distance 2r in all; geometry per automaton from its Voronoi cell, as in the
MCA formulation notes, §1):

=========  ===  ====  =============  ==============
kind       dim  N_c   V0             S0
=========  ===  ====  =============  ==============
"square"   2    4     4 r²           2 r
"hex"      2    6     2√3 r²         2 r/√3
"sc"       3    6     8 r³           4 r²
"fcc"      3    12    4√2 r³         √2 r²
"hcp"      3    12    4√2 r³         √2 r²
=========  ===  ====  =============  ==============

2D values are per unit thickness (V0 in m², S0 in m). In every packing ``N_c · r · S0 = dim · V0``
(the identity behind Hooke's law of the many-body pair law). HCP has the ideal ratio
c/a = √(8/3); it is not centrosymmetric, but the pair law's normal and tangential stiffnesses are
equal (both 2G), so homogeneous strain is still an equilibrium of its bulk.

Points are ``(N, dim)`` float64 arrays [m]. A region is a vectorised predicate
``points (N, dim) -> bool (N,)``; :func:`box`, :func:`ball` (:func:`disc`), :func:`union`,
:func:`intersection` and :func:`difference` build common ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mca_fem.mca.topology import neighbour_pairs

__all__ = [
    "KINDS",
    "PackingGeometry",
    "Packing",
    "lattice_geometry",
    "fill_region",
    "check_points",
    "surface_flags",
    "CutPacking",
    "box",
    "ball",
    "disc",
    "union",
    "intersection",
    "difference",
]

Predicate = Callable[[np.ndarray], np.ndarray]

KINDS: dict[str, int] = {"square": 2, "hex": 2, "sc": 3, "fcc": 3, "hcp": 3}
"""Packing kinds and their dimension."""

_BOND_TOL = 1e-3  # relative tolerance on the neighbour distance 2r when counting neighbours
#: the bonds' cutoff is 2 r (1 + BOND_TOL) (:meth:`Packing.bonds`)
BOND_TOL = _BOND_TOL
_OVERLAP_TOL = 1e-6  # automata overlap when their centre distance < (1 - tol/2)(r_i + r_j)


class PackingGeometry(NamedTuple):
    """Geometry of one automaton of a regular packing (the argument of the linear reference).

    Attributes
    ----------
    dim : int
        2 or 3.
    n_c : int
        Coordination number N_c.
    cell_volume : float
        V0 [m² per unit thickness in 2D, m³ in 3D].
    contact_area : float
        S0 [m per unit thickness in 2D, m² in 3D].
    radius : float
        r [m]; the neighbour distance is 2r.
    """

    dim: int
    n_c: int
    cell_volume: float
    contact_area: float
    radius: float


def _check_radius(radius: float) -> float:
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a finite number > 0 [m], got {radius!r}") from None
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"radius must be a finite number > 0 [m], got {radius!r}")
    return r


def _check_kind(kind: str) -> int:
    if kind not in KINDS:
        valid = ", ".join(f'"{k}"' for k in KINDS)
        raise ValueError(f"kind must be one of {valid}, got {kind!r}")
    return KINDS[kind]


def lattice_geometry(kind: str, radius: float) -> PackingGeometry:
    """Coordination number, cell volume and contact area of a packing kind.

    Parameters
    ----------
    kind : {"square", "hex", "sc", "fcc", "hcp"}
    radius : float [m], > 0

    Returns
    -------
    PackingGeometry
    """
    dim = _check_kind(kind)
    r = _check_radius(radius)
    table = {
        "square": (4, 4.0 * r**2, 2.0 * r),
        "hex": (6, 2.0 * math.sqrt(3.0) * r**2, 2.0 * r / math.sqrt(3.0)),
        "sc": (6, 8.0 * r**3, 4.0 * r**2),
        "fcc": (12, 4.0 * math.sqrt(2.0) * r**3, math.sqrt(2.0) * r**2),
        "hcp": (12, 4.0 * math.sqrt(2.0) * r**3, math.sqrt(2.0) * r**2),
    }
    n_c, v0, s0 = table[kind]
    return PackingGeometry(dim, n_c, v0, s0, r)


@dataclass(frozen=True, eq=False)
class Packing:
    """Automata of one radius on a regular lattice, cut to a region.

    Attributes
    ----------
    points : (N, dim) float64, read-only [m]
        Automaton centres.
    radius : float [m]
        Automaton radius r (neighbour distance 2r).
    kind : str
        Lattice kind, see :data:`KINDS`.
    dim : int
        2 or 3.
    n_c : int
        Coordination number of the full lattice.
    cell_volume : float
        V0 [m² per unit thickness in 2D, m³ in 3D].
    contact_area : float
        S0 [m per unit thickness in 2D, m² in 3D].
    surface : (N,) bool, read-only
        True where the automaton has fewer than ``n_c`` lattice neighbours inside the region.
    """

    points: np.ndarray
    radius: float
    kind: str
    dim: int
    n_c: int
    cell_volume: float
    contact_area: float
    surface: np.ndarray

    @property
    def n(self) -> int:
        """Number of automata N."""
        return int(self.points.shape[0])

    @property
    def geometry(self) -> PackingGeometry:
        """(dim, n_c, V0, S0, radius) for :func:`mca_fem.mca.linear.linear_stiffness`."""
        return PackingGeometry(self.dim, self.n_c, self.cell_volume, self.contact_area, self.radius)

    def bonds(self) -> np.ndarray:
        """Nearest-neighbour pairs (P, 2) int64, i < j, sorted (centre distance 2r ± 0.1 %)."""
        return neighbour_pairs(self.points, 2.0 * self.radius * (1.0 + _BOND_TOL))


@dataclass(frozen=True, eq=False)
class CutPacking(Packing):
    """A packing with cut cells at its surfaces (``fill_region(..., surface_fit="cut")``,
    :mod:`mca_fem.mca.cut_cells`; its model and solver: :mod:`mca_fem.mca.cut_body`).

    Attributes (beyond :class:`Packing`; ``surface`` also flags every cut cell):
        pairs (P, 2) int64: the bonds (i < j, lexsorted), returned by :meth:`bonds`.
        cell_fraction (N,): the part of each cell inside the body [-].
        mass_fraction (N,): the same with the dropped neighbours' parts [-].
        face_fraction (P,): the part of each bond's face inside the body [-].
        lost_fraction: the dropped cells' part given to no neighbour [cell volumes].
    """

    pairs: np.ndarray = None  # type: ignore[assignment]
    cell_fraction: np.ndarray = None  # type: ignore[assignment]
    mass_fraction: np.ndarray = None  # type: ignore[assignment]
    face_fraction: np.ndarray = None  # type: ignore[assignment]
    lost_fraction: float = 0.0

    def bonds(self) -> np.ndarray:
        """The bonds (P, 2) int64 (i < j, lexsorted)."""
        return self.pairs


# --------------------------------------------------------------------------- lattices


def _lattice(kind: str, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer form of a lattice: site = scale * (n @ prim + basis), componentwise.

    Returns the per-axis scale (dim,) [m], the primitive vectors (dim, dim) as rows and the basis
    offsets (nb, dim), both in integer units. Coordinates are then one integer times one scale,
    so sites on the axis planes through the origin are exact (a box predicate at a lattice plane
    keeps them).
    """
    s3 = math.sqrt(3.0)
    if kind == "square":
        return np.array([2 * r, 2 * r]), np.eye(2), np.zeros((1, 2))
    if kind == "hex":  # (2r, 0), (r, √3 r)
        return np.array([r, s3 * r]), np.array([[2.0, 0.0], [1.0, 1.0]]), np.zeros((1, 2))
    if kind == "sc":
        return np.full(3, 2 * r), np.eye(3), np.zeros((1, 3))
    if kind == "fcc":  # conventional cube a = 2√2 r, primitive vectors a/2 (0,1,1), ...
        prim = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
        return np.full(3, math.sqrt(2.0) * r), prim, np.zeros((1, 3))
    # hcp, ideal c/a = √(8/3): (2r, 0, 0), (r, √3 r, 0), (0, 0, c); basis (r, r/√3, c/2)
    scale = np.array([r, r / s3, r * math.sqrt(8.0 / 3.0)])
    prim = np.array([[2.0, 0.0, 0.0], [1.0, 3.0, 0.0], [0.0, 0.0, 2.0]])
    return scale, prim, np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])


def _rotation_matrix(rotation: ArrayLike | float | None, dim: int) -> np.ndarray:
    if rotation is None:
        return np.eye(dim)
    if dim == 2 and np.ndim(rotation) == 0:
        a = float(rotation)
        if not math.isfinite(a):
            raise ValueError(f"rotation (2D angle [rad]) must be finite, got {rotation!r}")
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    q = np.asarray(rotation, dtype=np.float64)
    if q.shape != (dim, dim) or not np.all(np.isfinite(q)):
        raise ValueError(
            f"rotation must be a finite ({dim}, {dim}) matrix"
            + (" or an angle [rad]" if dim == 2 else "")
            + f", got shape {q.shape}"
        )
    if not np.allclose(q.T @ q, np.eye(dim), atol=1e-10) or np.linalg.det(q) < 0:
        raise ValueError("rotation must be a proper rotation matrix (orthonormal, det = +1)")
    return q


def _box_bounds(lower: ArrayLike, upper: ArrayLike, dim: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(lower, dtype=np.float64).reshape(-1)
    hi = np.asarray(upper, dtype=np.float64).reshape(-1)
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise ValueError(
            f"lower and upper must have {dim} components, got {lo.shape} and {hi.shape}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("lower and upper must be finite")
    if np.any(lo >= hi):
        raise ValueError(f"lower must be < upper in every component, got lower={lo}, upper={hi}")
    return lo, hi


def _lattice_points(
    kind: str, r: float, lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, rot: np.ndarray
) -> np.ndarray:
    """All lattice points x = origin + rot (n·a + b) inside the box [lo, hi] (tolerance 1e-9 r)."""
    rotation_free = bool(np.all(rot == np.eye(rot.shape[0])))
    scale, prim, basis = _lattice(kind, r)
    a = prim * scale  # primitive vectors [m], rows
    dim = a.shape[0]
    corners = np.array(np.meshgrid(*[[lo[k], hi[k]] for k in range(dim)], indexing="ij"))
    corners = corners.reshape(dim, -1).T
    local = (corners - origin) @ rot  # rot^T (x - origin), row form
    frac = np.linalg.solve(a.T, local.T).T  # lattice coordinates of the corners
    nmin = np.floor(frac.min(axis=0)).astype(np.int64) - 1
    nmax = np.ceil(frac.max(axis=0)).astype(np.int64) + 1
    count = np.prod((nmax - nmin + 1).astype(np.float64)) * basis.shape[0]
    if count > 2e8:
        raise ValueError(f"the box would hold about {count:.3g} lattice sites; radius too small")
    grids = np.meshgrid(*[np.arange(nmin[k], nmax[k] + 1) for k in range(dim)], indexing="ij")
    ints = np.stack([g.ravel() for g in grids], axis=1).astype(np.float64)
    cells = ints @ prim
    pts = (cells[:, None, :] + basis[None, :, :]).reshape(-1, dim) * scale
    x = origin + (pts if rotation_free else pts @ rot.T)
    tol = 1e-9 * r
    inside = np.all((x >= lo - tol) & (x <= hi + tol), axis=1)
    return x[inside]


def lattice_sites(kind: str, radius: float, lower: np.ndarray, upper: np.ndarray,
                  origin: np.ndarray) -> np.ndarray:
    """The sites (M, dim) [m] of the unrotated ``kind`` lattice of ``radius`` [m] through
    ``origin`` inside the box [lower, upper] [m], in the order :func:`fill_region` tests them
    (the same floats: a grown zone's new sites, :mod:`mca_fem.runner.automata_setup`)."""
    dim = _check_kind(kind)
    r = _check_radius(radius)
    lo, hi = _box_bounds(lower, upper, dim)
    return _lattice_points(kind, r, lo, hi, np.asarray(origin, np.float64), np.eye(dim))


def lattice_scale(kind: str, radius: float) -> np.ndarray:
    """Per-axis scale (dim,) [m] of the ``kind`` lattice: its unrotated sites are ``origin +
    scale * m`` with m integer (componentwise)."""
    _check_kind(kind)
    return _lattice(kind, _check_radius(radius))[0]


def _apply_predicate(predicate: Predicate, x: np.ndarray) -> np.ndarray:
    keep = predicate(x)
    keep = np.asarray(keep)
    if keep.shape != (x.shape[0],) or keep.dtype != np.bool_:
        raise ValueError(
            f"predicate must return a bool array of shape ({x.shape[0]},) for points of shape "
            f"{x.shape}, got {keep.dtype} {keep.shape}"
        )
    return keep


def surface_flags(points: np.ndarray, radius: float, n_c: int) -> np.ndarray:
    """(N,) bool: automata with fewer than ``n_c`` neighbours at distance 2r (± 0.1 %)."""
    pairs = neighbour_pairs(points, 2.0 * radius * (1.0 + _BOND_TOL))
    deg = np.bincount(pairs.ravel(), minlength=points.shape[0])
    return deg < n_c


def fill_region(
    kind: str,
    radius: float,
    predicate: Predicate,
    lower: ArrayLike,
    upper: ArrayLike,
    origin: ArrayLike | None = None,
    rotation: ArrayLike | float | None = None,
    surface_fit: str | None = None,
    min_fraction: float = 0.2,
) -> Packing:
    """Fill a region with a regular packing.

    Parameters
    ----------
    kind : {"square", "hex"} in 2D, {"sc", "fcc", "hcp"} in 3D
        Lattice kind.
    radius : float [m], > 0
        Automaton radius r; neighbours are 2r apart.
    predicate : callable, points (M, dim) float64 -> (M,) bool
        Vectorised membership test of the region.
    lower, upper : (dim,) array [m]
        Bounding box searched for lattice sites (``lower < upper``); sites outside are dropped
        even where the predicate holds.
    origin : (dim,) array [m], optional
        A lattice site; default ``lower``.
    rotation : float [rad] (2D) or (dim, dim) rotation matrix, optional
        Orientation of the lattice: sites are ``origin + rotation @ (lattice vector)``.
    surface_fit : {None, "cut"}, optional
        None (default): the sites inside the region (its surfaces step with the lattice).
        "cut" (2D "hex"/"square"): the body is the region within the box; every site whose
        cell reaches into it is kept with the part of its cell (and of each face) inside as
        weights, cells below ``min_fraction`` dropped (their area to a neighbour's mass):
        a :class:`mca_fem.mca.cut_cells.CutPacking`, whose model is
        :func:`mca_fem.mca.cut_body.cut_model` and solver
        :func:`mca_fem.mca.cut_body.cut_solver` (docs/theory-mca.md, "Cut cells").
    min_fraction : float in [0, 1)
        "cut" only: the smallest cell fraction kept [-].

    Returns
    -------
    Packing
        Sites sorted in lattice order (deterministic), with the surface flags computed.
    """
    dim = _check_kind(kind)
    r = _check_radius(radius)
    if not callable(predicate):
        raise ValueError(f"predicate must be callable (points (N, {dim}) -> bool (N,))")
    lo, hi = _box_bounds(lower, upper, dim)
    o = lo if origin is None else np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.shape != (dim,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin must be a finite point with {dim} components, got {origin!r}")
    rot = _rotation_matrix(rotation, dim)
    if surface_fit is not None:
        return _fit_surface(kind, r, predicate, lo, hi, o, rot, surface_fit, min_fraction)
    x = _lattice_points(kind, r, lo, hi, o, rot)
    x = x[_apply_predicate(predicate, x)] if x.shape[0] else x
    if x.shape[0] == 0:
        raise ValueError(
            f"no automaton centre falls inside the region (kind {kind!r}, radius {r:g} m, box "
            f"{lo} .. {hi}): enlarge the region or the box, or reduce the radius"
        )
    x = np.ascontiguousarray(x)
    geo = lattice_geometry(kind, r)
    surf = surface_flags(x, r, geo.n_c)
    x.setflags(write=False)
    surf.setflags(write=False)
    return Packing(x, r, kind, dim, geo.n_c, geo.cell_volume, geo.contact_area, surf)


def _fit_surface(kind: str, r: float, predicate: Predicate, lo: np.ndarray, hi: np.ndarray,
                 o: np.ndarray, rot: np.ndarray, surface_fit: str, min_fraction: float
                 ) -> Packing:
    """fill_region's ``surface_fit`` (:mod:`mca_fem.mca.cut_cells`)."""
    from mca_fem.mca.cut_cells import cut_cells

    if surface_fit != "cut":
        raise ValueError(f"surface_fit must be None or 'cut', got {surface_fit!r}")
    pad = 2.0 * r  # the sites just outside the box whose cells reach into it
    x = _lattice_points(kind, r, lo - pad, hi + pad, o, rot)
    tol = 1e-9 * r

    def body(p: np.ndarray) -> np.ndarray:
        inbox = np.all((p >= lo - tol) & (p <= hi + tol), axis=1)
        out = np.zeros(p.shape[0], bool)
        if inbox.any():
            out[inbox] = _apply_predicate(predicate, p[inbox])
        return out

    c = cut_cells(kind, r, x, body, rot, min_fraction)
    geo = lattice_geometry(kind, r)
    n = c.points.shape[0]
    surf = (np.bincount(c.pairs.ravel(), minlength=n) < geo.n_c) | (c.cell_fraction < 1.0)
    for a in (c.points, surf, c.pairs, c.cell_fraction, c.mass_fraction, c.face_fraction):
        a.setflags(write=False)
    return CutPacking(c.points, r, kind, geo.dim, geo.n_c, geo.cell_volume, geo.contact_area,
                      surf, pairs=c.pairs, cell_fraction=c.cell_fraction,
                      mass_fraction=c.mass_fraction, face_fraction=c.face_fraction,
                      lost_fraction=c.lost_fraction)


# --------------------------------------------------------------------------- checks


def check_points(points: np.ndarray, radius: float | np.ndarray) -> None:
    """Raise ValueError for non-finite, duplicated or overlapping automata.

    Automata i, j overlap when their centre distance is below ``(1 - 5e-7)(r_i + r_j)``, i.e.
    ``(2 - 1e-6) r`` for equal radii. The search is a cell list (O(N)).

    Parameters
    ----------
    points : (N, dim) float64 [m], dim in {2, 3}
    radius : float or (N,) float64 [m], > 0
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (N, 2) or (N, 3), got {p.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(p), axis=1))
    if bad.size:
        raise ValueError(f"points must be finite; automaton {int(bad[0])} is at {p[bad[0]]}")
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (p.shape[0],))
    if not np.all(np.isfinite(r) & (r > 0)):
        raise ValueError("radius must be finite and > 0 [m] for every automaton")
    if p.shape[0] < 2:
        return
    pairs = neighbour_pairs(p, 2.0 * float(r.max()))
    if pairs.size == 0:
        return
    d = np.linalg.norm(p[pairs[:, 1]] - p[pairs[:, 0]], axis=1)
    limit = (1.0 - 0.5 * _OVERLAP_TOL) * (r[pairs[:, 0]] + r[pairs[:, 1]])
    hit = np.flatnonzero(d < limit)
    if hit.size:
        i, j = (int(v) for v in pairs[hit[0]])
        what = "are duplicated (same centre)" if d[hit[0]] == 0 else "overlap"
        raise ValueError(
            f"automata {i} and {j} {what}: centre distance {d[hit[0]]:.6g} m < "
            f"(1 - 5e-7)(r_i + r_j) = {limit[hit[0]]:.6g} m"
        )


# --------------------------------------------------------------------------- predicates


def box(lower: ArrayLike, upper: ArrayLike) -> Predicate:
    """Closed box ``lower <= x <= upper`` (componentwise, [m])."""
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.shape != hi.shape or lo.ndim != 1 or np.any(lo >= hi):
        raise ValueError(f"box needs lower < upper of equal length, got {lower!r}, {upper!r}")
    return lambda x: np.all((x >= lo) & (x <= hi), axis=1)


def ball(center: ArrayLike, R: float) -> Predicate:
    """Closed ball (disc in 2D) ``|x - center| <= R`` [m]."""
    c = np.asarray(center, dtype=np.float64)
    R = float(R)
    if c.ndim != 1 or not (math.isfinite(R) and R > 0):
        raise ValueError(f"ball needs a 1-D center and a finite R > 0, got {center!r}, {R!r}")
    return lambda x: np.sum((x - c) ** 2, axis=1) <= R * R


disc = ball


def union(*preds: Predicate) -> Predicate:
    """Points in any of the regions."""
    return lambda x: np.logical_or.reduce([p(x) for p in preds])


def intersection(*preds: Predicate) -> Predicate:
    """Points in all of the regions."""
    return lambda x: np.logical_and.reduce([p(x) for p in preds])


def difference(a: Predicate, b: Predicate) -> Predicate:
    """Points in region ``a`` and not in region ``b``."""
    return lambda x: a(x) & ~b(x)
