"""Packings: lattice geometry against Voronoi cells, region filling, orientation, checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Voronoi

from mca_fem.mca import packing as pk

R = 0.5e-3  # automaton radius [m]


def _patch(kind: str, cells: int) -> pk.Packing:
    dim = pk.KINDS[kind]
    return pk.fill_region(
        kind, R, pk.box([0.0] * dim, [cells * 2 * R] * dim), [0.0] * dim, [cells * 2 * R] * dim
    )


def _facet_area(vertices: np.ndarray, dim: int) -> float:
    """Length (2D) or area (3D, planar convex polygon) of a Voronoi facet."""
    if dim == 2:
        return float(np.linalg.norm(vertices[1] - vertices[0]))
    c = vertices.mean(axis=0)
    normal = np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0])
    normal /= np.linalg.norm(normal)
    e1 = vertices[0] - c
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    xy = np.stack([(vertices - c) @ e1, (vertices - c) @ e2], axis=1)
    order = np.argsort(np.arctan2(xy[:, 1], xy[:, 0]))
    x, y = xy[order, 0], xy[order, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize("kind", ["square", "hex", "sc", "fcc", "hcp"])
def test_geometry_table_matches_voronoi_cells(kind):
    """N_c, V0, S0 and the neighbour distance 2r of the table equal those of the Voronoi cell of
    a central automaton (reference: scipy.spatial.Voronoi). Tolerance 1e-9 relative. Every facet
    has area S0 (HCP's 6 rhombi and 6 trapezoids alike), and N_c · r · S0 = dim · V0 (divergence
    theorem) to 1e-12."""
    p = _patch(kind, 6)
    geo = pk.lattice_geometry(kind, R)
    centre = p.points.mean(axis=0)
    i = int(np.argmin(np.linalg.norm(p.points - centre, axis=1)))
    vor = Voronoi(p.points)
    region = vor.regions[vor.point_region[i]]
    assert -1 not in region
    volume = ConvexHull(vor.vertices[region]).volume
    assert volume == pytest.approx(geo.cell_volume, rel=1e-9)
    areas, dists = [], []
    for (a, b), ridge in zip(vor.ridge_points, vor.ridge_vertices):
        if i in (a, b):
            area = _facet_area(vor.vertices[ridge], p.dim)
            if area > 1e-9 * R ** (p.dim - 1):
                areas.append(area)
                dists.append(np.linalg.norm(p.points[a] - p.points[b]))
    assert len(areas) == geo.n_c == p.n_c
    assert np.allclose(dists, 2 * R, rtol=1e-9)
    assert np.mean(areas) == pytest.approx(geo.contact_area, rel=1e-9)
    assert geo.n_c * R * geo.contact_area == pytest.approx(geo.dim * geo.cell_volume, rel=1e-12)
    assert np.allclose(areas, geo.contact_area, rtol=1e-9)  # HCP's trapezoids too


@pytest.mark.parametrize(
    "kind, cells, expected",
    [
        ("square", 4, 25),  # (n+1)^2 sites in a closed square of n spacings
        ("sc", 3, 64),  # (n+1)^3
        ("fcc", 2, 63),  # closed cube of 2 conventional cells: 27 corners + 36 face centres
    ],
)
def test_closed_box_site_count(kind, cells, expected):
    """Sites on the faces of a closed box are kept (exact lattice coordinates): the count of a
    closed box equals the closed-form count (exact integer)."""
    dim = pk.KINDS[kind]
    edge = cells * (2 * R if kind != "fcc" else 2 * math.sqrt(2) * R)
    p = pk.fill_region(kind, R, pk.box([0.0] * dim, [edge] * dim), [0.0] * dim, [edge] * dim)
    assert p.n == expected


@pytest.mark.parametrize("kind, n", [("square", 7), ("sc", 5)])
def test_surface_flags_of_a_box(kind, n):
    """In a box of n^dim sites of a cubic lattice, the interior ((n-2)^dim sites, exact) are the
    automata with all N_c neighbours; the rest are flagged as surface."""
    dim = pk.KINDS[kind]
    edge = (n - 1) * 2 * R
    p = pk.fill_region(kind, R, pk.box([0.0] * dim, [edge] * dim), [0.0] * dim, [edge] * dim)
    assert p.n == n**dim
    assert int((~p.surface).sum()) == (n - 2) ** dim
    inner = np.all((p.points > 0.5 * R) & (p.points < edge - 0.5 * R), axis=1)
    assert np.array_equal(~p.surface, inner)


def test_rotated_hex_disc_is_the_rotated_packing():
    """A hex packing of a disc centred on a lattice site, filled with a lattice rotated by 0.3 rad,
    equals the unrotated packing rotated by 0.3 rad (same site set to 1e-12 r); all bonds are 2r
    long (1e-12) and the site count approximates the disc area / V0 (within the perimeter layer)."""
    rad = 20 * R
    pred = pk.disc([0.0, 0.0], rad)
    lo, hi = [-rad, -rad], [rad, rad]
    a = 0.3
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    p0 = pk.fill_region("hex", R, pred, lo, hi, origin=[0.0, 0.0])
    p1 = pk.fill_region("hex", R, pred, lo, hi, origin=[0.0, 0.0], rotation=a)
    q = p0.points @ rot.T
    key = lambda x: x[np.lexsort(np.round(x / (1e-6 * R)).T[::-1])]  # noqa: E731
    assert p0.n == p1.n
    assert np.allclose(key(q), key(np.asarray(p1.points)), rtol=0, atol=1e-12 * R)
    bonds = p1.bonds()
    d = np.linalg.norm(p1.points[bonds[:, 1]] - p1.points[bonds[:, 0]], axis=1)
    assert np.allclose(d, 2 * R, rtol=1e-12)
    area_count = math.pi * rad**2 / p1.cell_volume
    assert abs(p1.n - area_count) < 2 * math.pi * rad / (2 * R)


def test_rotated_fcc_ball_keeps_bond_geometry():
    """An FCC ball with a rotated lattice (a 3x3 rotation about (1, 2, 3)): every interior
    automaton has 12 neighbours at 2r (1e-12) whose unit vectors, rotated back, are the FCC
    directions (0, ±1, ±1)/√2 and permutations (1e-12)."""
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    ang = 0.7
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx
    rad = 5 * R
    p = pk.fill_region(
        "fcc", R, pk.ball([0.0] * 3, rad), [-rad] * 3, [rad] * 3, origin=[0.0] * 3, rotation=rot
    )
    bonds = p.bonds()
    i = int(np.argmin(np.linalg.norm(p.points, axis=1)))
    mine = bonds[(bonds[:, 0] == i) | (bonds[:, 1] == i)]
    other = np.where(mine[:, 0] == i, mine[:, 1], mine[:, 0])
    n = (p.points[other] - p.points[i]) / (2 * R)
    assert len(other) == 12 and not p.surface[i]
    back = np.sort(np.round(np.abs(n @ rot) * math.sqrt(2), 9), axis=1)
    assert np.allclose(back, [[0, 1, 1]] * 12, atol=1e-12)


def test_fill_region_rejects_bad_input():
    """Bad input raises ValueError naming the parameter and the accepted range (exact text)."""
    box2 = pk.box([0, 0], [1, 1])
    with pytest.raises(ValueError, match='kind must be one of "square", "hex", "sc", "fcc", "hcp"'):
        pk.fill_region("bcc", 0.1, box2, [0, 0], [1, 1])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="radius must be a finite number > 0"):
            pk.fill_region("hex", bad, box2, [0, 0], [1, 1])
    with pytest.raises(ValueError, match="no automaton centre falls inside the region"):
        pk.fill_region("hex", 0.1, pk.disc([5, 5], 0.01), [0, 0], [1, 1])
    with pytest.raises(ValueError, match="predicate must return a bool array of shape"):
        pk.fill_region("hex", 0.1, lambda x: (x[:, 0] > 0.5).astype(int), [0, 0], [1, 1])
    with pytest.raises(ValueError, match="predicate must return a bool array of shape"):
        pk.fill_region("hex", 0.1, lambda x: np.ones((x.shape[0], 2), bool), [0, 0], [1, 1])
    with pytest.raises(ValueError, match="lower must be < upper"):
        pk.fill_region("hex", 0.1, box2, [0, 1], [1, 1])
    with pytest.raises(ValueError, match="proper rotation matrix"):
        pk.fill_region(
            "fcc", 0.1, pk.ball([0] * 3, 1), [-1] * 3, [1] * 3, rotation=np.diag([1.0, 1.0, -1.0])
        )


def test_check_points_names_the_first_offending_pair():
    """check_points accepts an exact lattice (distance 2r) and reports non-finite, duplicated and
    overlapping automata (distance < (2 - 1e-6) r) with the indices of the first pair."""
    p = _patch("hex", 8)
    x = np.array(p.points)
    pk.check_points(x, R)  # touching neighbours are fine
    y = x.copy()
    y[5] = y[17]
    with pytest.raises(ValueError, match="automata 5 and 17 are duplicated"):
        pk.check_points(y, R)
    i, j = (int(v) for v in p.bonds()[10])
    unit = (x[i] - x[j]) / (2 * R)
    y = x.copy()
    y[j] += 1.5e-6 * R * unit  # pair (i, j) at 2r - 1.5e-6 r (neighbours at 60° lose only half)
    with pytest.raises(ValueError, match=f"automata {i} and {j} overlap"):
        pk.check_points(y, R)
    y = x.copy()
    y[j] += 0.5e-6 * R * unit  # within the tolerance: accepted
    pk.check_points(y, R)
    y = x.copy()
    y[9, 1] = np.nan
    with pytest.raises(ValueError, match="automaton 9"):
        pk.check_points(y, R)
