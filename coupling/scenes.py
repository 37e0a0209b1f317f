"""A 2D coupled strip shared by the coupling tests and examples: conforming (h_FE = d) or coarse
(h_FE = 2d, non-conforming).

The hexagonal lattice is laid out in *columns* x_c = c·√3 r (c = 0 … n−1), each holding
``rows`` automata at y = (2j + c mod 2) r: neighbours are the column pairs (Δy = 2r) and the
diagonals to the next column ((√3 r, ±r)). The FE mesh triangulates the same points (equilateral
triangles, h = d = 2r), so every FE node of the overlap sits on an automaton centre and the
columns are mesh lines: α, linear in x between columns, has its kinks on lattice rows (the
conforming layer of docs/coupling.md).

Layout along x (column indices)::

    FE  [0 ........ a1]               [b0 ......... n-1]
    MCA          [a0 ................... b1]
    α = 1 for c <= a0, ramps to 0 at a1; 0 on [a1, b0]; ramps back to 1 at b1.

Coarse FE (``StripLayout.fe_size = 2``, :func:`coarse_column_ys`): the FE nodes are the hex
sub-lattice of every other column (c even) and every other row (in column c the rows
j ≡ c/2 mod 2), i.e. the same lattice scaled by 2: equilateral triangles of side 2d between
neighbouring even columns. Every automaton then lies on an FE node (one in four) or at the
midpoint of an FE edge (three in four; anywhere in the elements next to the top face): a
non-conforming layer, the automata are slaved to interpolated values. The lattice's zigzag
faces cannot be followed at that spacing, so the strip's faces are straight, through the
outermost automaton centres: y = 0 (the bottom automata of the even columns) and
y = (2 rows − 1) r (the top ones of the odd columns). Every automaton lies inside or on the
boundary of the FE mesh (no overlap automaton is left free), and the FE strip is r narrower
than the automata strip's 2 rows r (h_FE = d: 2r narrower). Each even column has a node on
both faces; the sub-lattice node r below the top face is left out (it would make a sliver and
cut the FE step; the elements there are up to 2.5 d long). The band between two even columns
is triangulated by :func:`zipper_triangles`. The columns 0, a0, a1, b0, b1 and n − 1 must be
even (checked), so that both pieces, the reference strip and the α kinks share FE columns.

Lengths in metres, 2D plane strain per unit thickness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.model import MCAModel, build_model
from mca_fem.mca.packing import Packing, lattice_geometry, surface_flags

from .layer import BoxZone

if TYPE_CHECKING:
    from mpi4py import MPI
    
    from mca_fem.fem.geometry import Geometry


@dataclass
class StripLayout:
    """Column indices of the coupled strip (see the module docstring) and the lattice radius r [m]."""

    radius: float
    rows: int
    fe_left: int  # FE columns 0 .. a1 (a1 = fe_left - 1 + layer)
    layer: int  # overlap width in columns
    mca: int  # pure-MCA columns strictly between the two overlaps
    fe_right: int  # FE-only columns right of the right overlap
    fe_size: int = 1  # h_FE / d: 1 (FE nodes on every automaton centre) or 2 (coarse, above)

    def __post_init__(self) -> None:
        if self.fe_size not in (1, 2):
            raise ValueError(f"fe_size (h_FE / d) must be 1 or 2, got {self.fe_size!r}")
        if self.fe_size == 2:
            odd = [name for name in ("fe_left", "layer", "mca", "fe_right")
                   if getattr(self, name) % 2]
            if odd:
                raise ValueError(f"fe_size = 2 needs even column counts, odd: {odd}")
            if self.rows < 3:
                raise ValueError(f"fe_size = 2 needs rows >= 3, got {self.rows}")

    @property
    def a0(self) -> int:
        return self.fe_left

    @property
    def a1(self) -> int:
        return self.fe_left + self.layer

    @property
    def b0(self) -> int:
        return self.a1 + self.mca

    @property
    def b1(self) -> int:
        return self.b0 + self.layer

    @property
    def n_cols(self) -> int:
        return self.b1 + 1 + self.fe_right

    @property
    def dx(self) -> float:
        """Column spacing √3 r [m]."""
        return math.sqrt(3.0) * self.radius

    def x(self, col: float) -> float:
        return col * self.dx

    @property
    def height(self) -> float:
        """y range of the points [m]: 0 … (2 rows − 1) r."""
        return (2 * self.rows - 1) * self.radius

    def zone(self) -> BoxZone:
        """The pure-MCA zone [x_a1, x_b0] (full height) and the overlap width [m]."""
        big = 1e3 * (self.height + self.n_cols * self.dx)
        return BoxZone(np.array([self.x(self.a1), -big]), np.array([self.x(self.b0), big]),
                       self.layer * self.dx)


def column_points(layout: StripLayout, c0: int, c1: int) -> np.ndarray:
    """Lattice points of columns c0 … c1 (inclusive), column by column, (M, 2) [m]."""
    r, rows = layout.radius, layout.rows
    pts = [(layout.x(c), (2 * j + c % 2) * r) for c in range(c0, c1 + 1) for j in range(rows)]
    return np.array(pts, dtype=np.float64)


def ladder_triangles(layout: StripLayout, c0: int, c1: int) -> np.ndarray:
    """Triangles (T, 3) int64 of the points of :func:`column_points` (c0 … c1): between two
    neighbouring columns the points, merged by y, alternate sides; each three consecutive ones
    form an equilateral triangle."""
    rows = layout.rows
    tris = []
    for c in range(c0, c1):
        left = [(2 * j + c % 2, (c - c0) * rows + j) for j in range(rows)]
        right = [(2 * j + (c + 1) % 2, (c + 1 - c0) * rows + j) for j in range(rows)]
        merged = [p for _, p in sorted(left + right)]
        tris += [merged[k:k + 3] for k in range(len(merged) - 2)]
    return np.array(tris, dtype=np.int64)


def coarse_column_ys(layout: StripLayout, c: int) -> np.ndarray:
    """y [m] (K,), increasing, of the FE nodes of even column c of the coarse mesh (fe_size 2):
    the face nodes y = 0 and y = (2 rows − 1) r and the sub-lattice nodes y = 2 j r,
    j ≡ c/2 (mod 2), strictly between them and at least 2r below the top face."""
    if c % 2:
        raise ValueError(f"coarse FE columns are the even ones, got {c}")
    r, rows = layout.radius, layout.rows
    j = np.arange((c // 2) % 2, rows - 1, 2)  # sub-lattice rows of this column, j <= rows - 2
    inner = 2.0 * j[j > 0] * r
    return np.concatenate([[0.0], inner, [layout.height]])


def zipper_triangles(y_left: np.ndarray, y_right: np.ndarray) -> np.ndarray:
    """Triangulation (T, 3) int64 of the band between two node columns (node ids: left
    0 … K_L − 1, then right K_L …), both columns increasing in y, sharing their first and last
    heights: a zipper from the bottom pair that each time adds the side whose next node is
    lower (a tie: the side whose current node is lower, i.e. the shorter diagonal)."""
    nl, nr = len(y_left), len(y_right)
    i = k = 0
    tris = []
    while i < nl - 1 or k < nr - 1:
        if i == nl - 1:
            right = True
        elif k == nr - 1:
            right = False
        elif y_right[k + 1] != y_left[i + 1]:
            right = y_right[k + 1] < y_left[i + 1]
        else:
            right = y_right[k] <= y_left[i]
        if right:
            tris.append((i, nl + k, nl + k + 1))
            k += 1
        else:
            tris.append((i, nl + k, i + 1))
            i += 1
    return np.array(tris, dtype=np.int64)


def coarse_piece(layout: StripLayout, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (M, 2) [m] and triangles (T, 3) int64 of the coarse FE mesh (fe_size 2) of the
    even columns c0, c0 + 2, …, c1 (:func:`coarse_column_ys`, :func:`zipper_triangles`)."""
    if c0 % 2 or c1 % 2:
        raise ValueError(f"coarse FE pieces start and end on even columns, got {c0} … {c1}")
    ys = [coarse_column_ys(layout, c) for c in range(c0, c1 + 1, 2)]
    pts = np.vstack([np.column_stack([np.full(len(y), layout.x(c)), y])
                     for c, y in zip(range(c0, c1 + 1, 2), ys)])
    start = np.concatenate([[0], np.cumsum([len(y) for y in ys])])
    tris = []
    for m in range(len(ys) - 1):
        t = zipper_triangles(ys[m], ys[m + 1])
        tris.append(t + start[m])  # left ids 0 … K_L − 1 and right ids K_L … run on in order
    return pts, np.vstack(tris)


def fe_piece(layout: StripLayout, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (M, 2) [m] and triangles (T, 3) of the FE mesh of columns c0 … c1 at the layout's
    FE size: h = d the lattice's own triangulation, h = 2d :func:`coarse_piece`."""
    if layout.fe_size == 1:
        return column_points(layout, c0, c1), ladder_triangles(layout, c0, c1)
    return coarse_piece(layout, c0, c1)


def strip_fe_mesh(layout: StripLayout, comm: MPI.Comm | None = None) -> Geometry:
    """The FE mesh of the strip (two pieces: columns 0 … a1 and b0 … n−1) as a dolfinx mesh,
    wrapped in a :class:`mca_fem.fem.geometry.Geometry` with facet groups 'left' (x = 0) and
    'right' (x = x_max)."""
    return _columns_mesh(layout, [(0, layout.a1), (layout.b0, layout.n_cols - 1)], comm)


def strip_fe_full_mesh(layout: StripLayout, comm: MPI.Comm | None = None) -> Geometry:
    """The all-FE reference of the same strip: one piece, columns 0 … n−1 (the coupled FE
    mesh's nodes and triangles plus the pure-MCA columns), groups as :func:`strip_fe_mesh`."""
    return _columns_mesh(layout, [(0, layout.n_cols - 1)], comm)


def _columns_mesh(layout: StripLayout, pieces, comm=None):
    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import basix.ufl
    import dolfinx.mesh as dmesh
    import ufl
    from mpi4py import MPI

    from mca_fem.fem.geometry import from_dolfinx

    comm = MPI.COMM_WORLD if comm is None else comm
    pts, tris, n = [], [], 0
    for c0, c1 in pieces:
        p, t = fe_piece(layout, c0, c1)
        tris.append(t + n)
        pts.append(p)
        n += len(p)
    x = np.vstack(pts)
    cells = np.vstack(tris)
    if comm.rank != 0:
        x, cells = np.zeros((0, 2)), np.zeros((0, 3), np.int64)
    domain = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    mesh = dmesh.create_mesh(comm, cells, domain, x)
    xmax = layout.x(layout.n_cols - 1)
    tol = 1e-6 * layout.radius
    groups = {"left": lambda p: np.isclose(p[0], 0.0, atol=tol),
              "right": lambda p: np.isclose(p[0], xmax, atol=tol)}
    return from_dolfinx(mesh, groups, source="coupling strip")


def strip_mca_model(layout: StripLayout, material: Material, c_moment: float = 0.25) -> MCAModel:
    """The automata of columns a0 … b1, bonded nearest neighbours (hexagonal, N_c = 6)."""
    r = layout.radius
    pts = column_points(layout, layout.a0, layout.b1)
    geo = lattice_geometry("hex", r)
    surf = surface_flags(pts, r, geo.n_c)
    pts.setflags(write=False)
    surf.setflags(write=False)
    pk = Packing(pts, r, "hex", 2, geo.n_c, geo.cell_volume, geo.contact_area, surf)
    return build_model(pk, material, c_moment=c_moment)
