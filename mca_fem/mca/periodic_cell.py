"""The periodic cell of an all-MCA region: its period vectors, their prescribed motion, and the
layout of the ghost images that carry the pairs across the cell's faces.

A region periodic along some axes keeps its N automata (the *originals*, rows ``0 .. N-1``) and
appends G *images* (rows ``N .. N+G-1``): image g stands for original ``orig[g]`` translated by
the period vectors, ``x_g = x_orig + H(t) s_g`` with the integer shift ``s_g`` (dim,) in
{-1, 0, 1} per periodic axis and the cell matrix ``H(t) = F(t) diag(period)``. A pair that
crosses a face joins an original to an image, so the unchanged kernels compute it; each such
physical pair is held by two owned sides (i -> image of j, j -> image of i), as every pair is.

The cell follows a constant velocity gradient L (dim, dim) [1/s]: ``F(t) = expm(t L)`` (simple
shear, pure shear, tension, or rest for L = 0).

Image rows keep the slot layout of their original (slot c of image g is the counterpart of slot
c of ``orig[g]``): a slot of the image is linked when the counterpart's neighbour, shifted by
``s_g``, is an original (the same physical pair seen from the other side), free otherwise. The
solver (:mod:`mca_fem.mca.periodic`) copies the originals' state into the images before each
kernel pass (a "self halo", as the ghost automata of a distributed region,
:mod:`mca_fem.mca.parallel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.model import MCAModel, build_model
from mca_fem.mca.packing import Packing, box, fill_region
from mca_fem.mca.pair_search import neighbour_pairs

__all__ = ["BOND_TOL", "PeriodicCell", "PeriodicLayout", "periodic_block", "periodic_layout"]

BOND_TOL = 1e-3  # relative tolerance on the neighbour distance 2r (as Packing.bonds)

#: the repeat of each lattice kind along the box axes, in radii (hex: two rows; FCC: one cube)
_REPEAT = {"hex": (2.0, 2.0 * math.sqrt(3.0)), "square": (2.0, 2.0), "sc": (2.0, 2.0, 2.0),
           "fcc": (2.0 * math.sqrt(2.0),) * 3}


@dataclass(frozen=True)
class PeriodicCell:
    """Periods of a region and the velocity gradient its cell follows.

    Attributes:
        period (dim,) [m]: the period along each axis; 0 = not periodic along that axis.
        velocity_gradient (dim, dim) [1/s]: L, with ``dH/dt = L H`` (row i, column j:
            dv_i/dx_j); zeros = a cell at rest. Simple shear at rate g along x on y:
            ``L[0, 1] = g``; pure shear: ``diag(e, -e)``; tension: ``diag(e, 0)``.
        rate: "true" (default): L is the true velocity gradient, ``dH/dt = L H``,
            ``F(t) = expm(t L)`` (a constant true strain rate); "engineering": the cell's
            vectors move at a constant velocity, ``F(t) = I + t L`` (``dH/dt = L H0``), so an
            affine motion of the automata at ``v = L x0`` is force-free and stays homogeneous.
            The two agree for simple shear (L L = 0).
    """

    period: np.ndarray
    velocity_gradient: np.ndarray
    rate: str = "true"

    @classmethod
    def make(cls, period: ArrayLike, velocity_gradient: ArrayLike | None = None,
             dim: int | None = None, rate: str = "true") -> "PeriodicCell":
        """Checked cell: ``period`` (dim,) [m], a number >= 0 per axis (0 or None: not
        periodic); ``velocity_gradient`` (dim, dim) [1/s] or None (at rest); ``rate``
        "true" or "engineering"."""
        if rate not in ("true", "engineering"):
            raise ValueError(f"rate must be 'true' or 'engineering', got {rate!r}")
        try:
            per = np.array([0.0 if p is None else float(p) for p in np.ravel(period)])
        except (TypeError, ValueError):
            raise ValueError(f"period must give a number >= 0 [m] per axis, got {period!r}") \
                from None
        d = per.size if dim is None else int(dim)
        if per.shape != (d,) or d not in (2, 3):
            raise ValueError(f"period must have {d} components (one per axis, 0 = not "
                             f"periodic), got {period!r}")
        if not np.all(np.isfinite(per) & (per >= 0)):
            raise ValueError(f"period must be finite numbers >= 0 [m] (0 = not periodic), "
                             f"got {period!r}")
        if not np.any(per > 0):
            raise ValueError("period: no axis is periodic (every entry 0); use MCASolver")
        L = np.zeros((d, d)) if velocity_gradient is None else np.array(velocity_gradient,
                                                                         dtype=float)
        if L.shape != (d, d) or not np.all(np.isfinite(L)):
            raise ValueError(f"velocity_gradient must be a finite ({d}, {d}) matrix [1/s], got "
                             f"{velocity_gradient!r}")
        per.setflags(write=False)
        L.setflags(write=False)
        return cls(per, L, rate)

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return int(self.period.size)

    @property
    def periodic(self) -> np.ndarray:
        """(dim,) bool: the periodic axes."""
        return self.period > 0

    @property
    def deforming(self) -> bool:
        """True when the cell moves (L != 0)."""
        return bool(np.any(self.velocity_gradient != 0.0))

    def deformation(self, t: float) -> np.ndarray:
        """F(t) (dim, dim) [-], the cell's deformation gradient at time t [s]: expm(t L)
        ("true" rate) or I + t L ("engineering")."""
        if not self.deforming:
            return np.eye(self.dim)
        if self.rate == "engineering":
            return np.eye(self.dim) + t * self.velocity_gradient
        return _expm(t * self.velocity_gradient)

    def offsets(self, shifts: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Image offsets ``H(t) s`` (G, dim) [m] and their rates ``dH/dt s`` [m/s] of the
        integer shifts (G, dim)."""
        h0 = shifts * self.period
        c = h0 @ self.deformation(t).T
        return c, (h0 if self.rate == "engineering" else c) @ self.velocity_gradient.T


def _expm(a: np.ndarray) -> np.ndarray:
    """exp(a) of a small matrix: exact for a nilpotent a (a @ a = 0: simple shear) and a
    diagonal one, else Taylor series of degree 18 after scaling to norm <= 1/2, squared back
    (relative error ~1e-16; scipy's expm costs ~6 ms a call on a loaded machine)."""
    d = a.shape[0]
    if not np.any(a @ a):
        return np.eye(d) + a
    if not np.any(a - np.diag(np.diag(a))):
        return np.diag(np.exp(np.diag(a)))
    norm = float(np.abs(a).sum(axis=1).max())
    k = max(0, int(np.ceil(np.log2(norm / 0.5))) if norm > 0.5 else 0)
    b = a / 2.0**k
    out = np.eye(d)
    term = np.eye(d)
    for m in range(1, 19):
        term = term @ b / m
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


@dataclass(frozen=True, eq=False)
class PeriodicLayout:
    """Images of one periodic region (see the module docstring).

    Attributes:
        n: originals N.
        orig (G,) int64: the original of each image (rows N + g).
        shift (G, dim) float64: the image's integer shift s_g.
        bonds (P, 2) int64: the pairs of the extended region (i < j; an image is never i).
        bond_vectors (B, dim) [m], pairs (B, 2): the periodic region's pairs between
            originals (minimum image, each once) and their reference vectors, for the
            linearised law (stable step).
        seam (N, dim) bool: the original has a pair across the faces normal to that axis.
    """

    n: int
    orig: np.ndarray
    shift: np.ndarray
    bonds: np.ndarray
    pairs: np.ndarray
    bond_vectors: np.ndarray
    seam: np.ndarray

    @property
    def n_images(self) -> int:
        """Number of images G."""
        return int(self.orig.size)


def periodic_layout(points: np.ndarray, radius: float, cell: PeriodicCell,
                    n_c: int | None = None) -> PeriodicLayout:
    """The images and pairs of a periodic region (vectorised).

    Args:
        points (N, dim) [m]: the originals, within one period along each periodic axis.
        radius: automaton radius r [m] (pairs at 2r ± 0.1 %).
        cell: the periods.
        n_c: the lattice's coordination number: when given, every automaton farther than
            2.5 r from the extreme lattice planes of the non-periodic axes must have n_c pairs
            (else the lattice does not repeat with this period: ValueError).
    """
    p = np.asarray(points, dtype=float)
    n, dim = p.shape
    per = cell.period
    cutoff = 2.0 * radius * (1.0 + BOND_TOL)
    axes = np.flatnonzero(cell.periodic)
    short = [int(k) for k in axes if per[k] <= 2.0 * cutoff]
    if short:
        raise ValueError(f"period along axis {short[0]} is {per[short[0]]:.6g} m: a period must "
                         f"be larger than 2 x the pair cutoff = {2 * cutoff:.6g} m (each pair "
                         f"then has one image)")
    for k in axes:
        ext = p[:, k].max() - p[:, k].min()
        if ext > per[k] - 0.5 * radius:
            raise ValueError(f"period along axis {int(k)} is {per[k]:.6g} m but the automata span "
                             f"{ext:.6g} m: a period must exceed the span by about one spacing "
                             f"(no automaton on both faces)")
    steps = [np.array([0.0, -1.0, 1.0]) if cell.periodic[k] else np.zeros(1) for k in range(dim)]
    shifts = np.stack(np.meshgrid(*steps, indexing="ij"), -1).reshape(-1, dim)  # zero first
    tiled = (p[None] + (shifts * per)[:, None, :]).reshape(-1, dim)
    cand = neighbour_pairs(tiled, cutoff)
    cand = cand[cand[:, 0] < n]  # the first automaton is an original (shift 0 comes first)
    a, bt = cand[:, 0], cand[:, 1]
    b, sid = bt % n, bt // n
    inner = sid == 0
    # images: the distinct (original, shift) that an original's pair reaches
    key = np.unique(sid[~inner] * n + b[~inner])
    orig, img_sid = key % n, key // n
    g_of = np.searchsorted(key, sid * n + b)  # image index of each cross pair
    bonds = np.concatenate([np.stack([a[inner], b[inner]], 1),
                            np.stack([a[~inner], n + g_of[~inner]], 1)]).astype(np.int64)
    if np.unique(np.sort(bonds, 1), axis=0).shape[0] != bonds.shape[0]:
        raise ValueError("the periodic pairs repeat (a period too short for this lattice)")
    # the periodic region's pairs between originals, each physical pair once
    vec = tiled[bt] - p[a]
    keep = inner | (a < b)
    if n_c is not None:
        count = np.bincount(a, minlength=n) + np.bincount(b[inner], minlength=n)
        inside = np.ones(n, bool)
        for k in np.flatnonzero(~cell.periodic):
            inside &= (p[:, k] > p[:, k].min() + 2.5 * radius) & (
                p[:, k] < p[:, k].max() - 2.5 * radius)
        short = np.flatnonzero(inside & (count != n_c))
        if short.size:
            raise ValueError(f"period {per.tolist()} m does not repeat the lattice: "
                             f"{short.size} automata away from the free faces have other than "
                             f"N_c = {n_c} pairs (automaton {int(short[0])}: "
                             f"{int(count[short[0]])}); make each period a whole number of "
                             f"lattice repeats (periodic_block)")
    seam = np.zeros((n, dim), bool)
    for k in axes:
        cross = shifts[sid, k] != 0
        seam[a[cross], k] = True
    return PeriodicLayout(n, orig.astype(np.int64), shifts[img_sid], bonds,
                          np.stack([a[keep], b[keep]], 1).astype(np.int64), vec[keep], seam)


def extended_model(model: MCAModel, layout: PeriodicLayout, period: np.ndarray) -> MCAModel:
    """The model of the originals and their images: rows N + g copy the original's mass,
    radius, material, volume and weights, their reference positions are
    ``x0_orig + diag(period) s_g``; the pairs are the layout's."""
    n, o = model.n, layout.orig
    rows = np.concatenate([np.arange(n), o])
    pts = np.concatenate([model.x0, model.x0[o] + layout.shift * period], axis=0)
    pts.setflags(write=False)
    pk = model.packing
    surf = np.concatenate([pk.surface, np.zeros(o.size, bool)])
    surf.setflags(write=False)
    ext = replace(pk, points=pts, surface=surf)
    return replace(model, packing=ext, mid=model.mid[rows], mass=model.mass[rows],
                   inertia=model.inertia[rows], rad=model.rad[rows], vol=model.vol[rows],
                   bonds=layout.bonds, wi=model.wi[rows],
                   wm=None if model.wm is None else model.wm[rows])


def image_slots(nbr: np.ndarray, cap: int,
                layout: PeriodicLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slot layout of the images (each image's row takes its original's slot order).

    Args:
        nbr (M*cap,) int32: neighbours of the extended region's slots (``build_slots`` of
            ``layout.bonds``; only the originals' rows are read), M = N + G.
        cap: slots per row.
        layout: the images.

    Returns ``img_nbr`` (G*cap,) int32 (the original an image slot pairs with, -1 = free),
    ``owner`` (K,) int64 (the originals' slots that point to an image) and ``partner`` (K,)
    int64 (the image slot, an index into the extended slots, of the same pair).
    """
    n, g = layout.n, layout.n_images
    orig = layout.orig
    n_ext = n + g
    # slot c of image g is the counterpart of slot c of orig[g], whose neighbour is q; the
    # image's neighbour is q shifted by s_g: an original when the shifts cancel
    src = (orig[:, None] * cap + np.arange(cap)).ravel()
    q = nbr[src].astype(np.int64)
    s_img = np.repeat(layout.shift, cap, axis=0)
    q_img = q >= n
    q_orig = np.where(q_img, orig[np.clip(q - n, 0, max(g - 1, 0))], q)
    q_shift = np.zeros_like(s_img)
    q_shift[q_img] = layout.shift[q[q_img] - n]
    linked = (q >= 0) & np.all(q_shift + s_img == 0, axis=1)
    img_nbr = np.where(linked, q_orig, -1).astype(np.int32)
    # the original's slot of the same pair: row q_orig, neighbour the image (n + g)
    want = q_orig[linked] * n_ext + n + np.repeat(np.arange(g), cap)[linked]
    occ = np.flatnonzero(nbr[: n * cap] >= 0)
    have = (occ // cap) * n_ext + nbr[occ].astype(np.int64)
    order = np.argsort(have, kind="stable")
    pos = np.minimum(np.searchsorted(have[order], want), max(order.size - 1, 0))
    if want.size and not np.all(have[order][pos] == want):
        raise ValueError("periodic layout: an image's pair has no side in an original row "
                         "(inconsistent pairs)")
    owner = occ[order][pos]
    partner = n * cap + np.flatnonzero(linked)
    to_img = np.count_nonzero(nbr[occ] >= n)
    if to_img != owner.size:
        raise ValueError(f"periodic layout: {to_img} sides point to images but {owner.size} "
                         f"image sides were found (inconsistent pairs)")
    return img_nbr, owner.astype(np.int64), partner.astype(np.int64)


def periodic_block(kind: str, cells: tuple[int, ...], radius: float, material: Material | list,
                   c_moment: float = 0.25, periodic: tuple[bool, ...] | None = None,
                   **kw) -> tuple[MCAModel, np.ndarray]:
    """A lattice block of ``cells`` repeats per axis (hex: 2r by two rows 2 sqrt(3) r; square,
    sc: 2r; FCC: cubes of 2 sqrt(2) r) whose faces normal to the ``periodic`` axes (default
    all) match, starting at the origin; returns (model, period (dim,) [m], 0 on the axes
    that are not periodic). Along a non-periodic axis both faces' lattice planes are kept."""
    if kind not in _REPEAT:
        raise ValueError(f"kind must be one of {sorted(_REPEAT)} for a periodic block, "
                         f"got {kind!r}")
    rep = np.asarray(_REPEAT[kind]) * radius
    dim = rep.size
    cells_a = np.asarray(cells)
    if cells_a.shape != (dim,) or not np.all(cells_a >= 1) or not np.all(cells_a % 1 == 0):
        raise ValueError(f"cells must be {dim} integers >= 1, got {cells!r}")
    per_axes = np.ones(dim, bool) if periodic is None else np.asarray(periodic, bool)
    if per_axes.shape != (dim,):
        raise ValueError(f"periodic must have {dim} entries, got {periodic!r}")
    length = cells_a * rep
    upper = np.where(per_axes, length - 0.25 * radius, length + 1e-9 * radius)
    lower = np.full(dim, -1e-9 * radius)
    pk: Packing = fill_region(kind, radius, box(lower, upper), lower, upper,
                              origin=np.zeros(dim))
    model = build_model(pk, material, c_moment=c_moment, **kw)
    return model, np.where(per_axes, length, 0.0)


def refuse_healing(model: MCAModel) -> None:
    """A periodic region holds no healing model (pairs across the faces break, never relink)."""
    if np.any(model.mat[:, P.HEAL_P] > 0):
        raise ValueError("periodic boundaries: the materials must not heal "
                         "(healing_pressure=None): relinking across the cell faces is not "
                         "supported")
