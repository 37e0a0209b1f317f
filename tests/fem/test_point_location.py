"""Point location on P1 meshes (mca_fem.fem.point_location) against dolfinx's own
compute_colliding_cells: the same colliding cells, in the same order, for random points inside,
outside, on vertices and edges/faces, and just outside the boundary (within and beyond the
collision tolerance)."""

import dolfinx_solver  # noqa: F401  (must precede dolfinx)
import dolfinx.geometry as dgeo
import dolfinx.mesh as dm
import numpy as np
import pytest
from mpi4py import MPI

from mca_fem.fem.point_location import COLLISION_TOL, colliding_cells


def _mesh(dim: int):
    comm = MPI.COMM_SELF
    if dim == 2:
        return dm.create_unit_square(comm, 9, 7, dm.CellType.triangle, diagonal=dm.DiagonalType.crossed)
    return dm.create_unit_cube(comm, 4, 5, 3, dm.CellType.tetrahedron)


def _points(mesh, rng) -> tuple[np.ndarray, np.ndarray]:
    """Points (600, 3) and, for the last 80, the cell they were put next to: 40 at 0.4 x the
    tolerance outside one of its facets (it collides), 40 at 3 x (it does not)."""
    dim = mesh.topology.dim
    x = mesh.geometry.x[:, :dim]
    cells = mesh.geometry.dofmaps[0]
    inside = rng.uniform(-0.2, 1.2, (400, dim))
    verts = x[rng.choice(x.shape[0], 60)]
    pick = cells[rng.choice(cells.shape[0], 60)]
    edges = 0.5 * (x[pick[:, 0]] + x[pick[:, 1]])
    # next to a facet (vertices 1..dim) of a cell, outside it along the facet's normal
    owner = rng.choice(cells.shape[0], 80)
    cx = x[cells[owner]]
    shift = rng.integers(0, dim + 1, 80)  # which vertex is left out of the facet
    cx = cx[np.arange(80)[:, None], (np.arange(dim + 1)[None, :] + shift[:, None]) % (dim + 1)]
    mid = cx[:, 1:].mean(axis=1)
    if dim == 2:
        t = cx[:, 2] - cx[:, 1]
        n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    else:
        n = np.cross(cx[:, 2] - cx[:, 1], cx[:, 3] - cx[:, 1])
    n /= np.linalg.norm(n, axis=1)[:, None]
    n *= np.sign(np.einsum("kd,kd->k", mid - cx[:, 0], n))[:, None]  # away from vertex 0
    step = np.where(np.arange(80) < 40, 0.4, 3.0) * COLLISION_TOL
    near = mid + step[:, None] * n
    pts = np.zeros((600, 3))
    pts[:, :dim] = np.concatenate([inside, verts, edges, near])
    return pts, owner.astype(np.int32)


def _cells_of(off, links, i):
    return set(links[off[i]:off[i + 1]].tolist())


@pytest.mark.parametrize("dim", [2, 3])
def test_same_cells_as_dolfinx(dim):
    mesh = _mesh(dim)
    pts, owner = _points(mesh, np.random.default_rng(dim))
    imap = mesh.topology.index_map(dim)
    ents = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    tree = dgeo.bb_tree(mesh, dim, entities=ents)
    ref = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
    off, links = colliding_cells(mesh, pts, ents)
    assert np.array_equal(off, np.asarray(ref.offsets))
    assert np.array_equal(links, np.asarray(ref.array))
    # the cases the test is about occur: points on shared vertices, points outside the mesh,
    # and the tolerance: a cell collides with a point 0.4 tol outside it, not with one 3 tol out
    counts = np.diff(off)
    assert counts.max() >= 4 and (counts == 0).sum() > 50
    # (the bounding-box search finds no cell for a point outside the cell's box: a face on
    # its box's side, so only the points inside their cell's box count)
    cx = mesh.geometry.x[mesh.geometry.dofmaps[0][owner], :dim]
    in_box = np.all((pts[520:, :dim] >= cx.min(axis=1)) & (pts[520:, :dim] <= cx.max(axis=1)),
                    axis=1)
    near = [k for k in range(40) if in_box[k]]
    far = [k for k in range(40, 80) if in_box[k]]
    assert len(near) >= 10 and len(far) >= 10
    assert all(int(owner[k]) in _cells_of(off, links, 520 + k) for k in near)
    assert not any(int(owner[k]) in _cells_of(off, links, 520 + k) for k in far)


def test_a_subset_of_cells():
    mesh = _mesh(2)
    pts, _ = _points(mesh, np.random.default_rng(5))
    ents = np.arange(0, mesh.topology.index_map(2).size_local, 3, dtype=np.int32)
    tree = dgeo.bb_tree(mesh, 2, entities=ents)
    ref = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
    off, links = colliding_cells(mesh, pts, ents)
    assert np.array_equal(off, np.asarray(ref.offsets))
    assert np.array_equal(links, np.asarray(ref.array))


def test_padding_finds_a_node_just_outside_a_boundary_face():
    """A point just outside an axis-aligned boundary face (a node of a refined boundary edge
    was found at x = 0.08000000000000002 on the face x = 0.08 of a growing zone's mesh, and
    missed): outside every cell's exact box, so no cell; with the boxes padded by the collision
    tolerance, the boundary cell; beyond the tolerance, none either way."""
    mesh = _mesh(2)
    ents = np.arange(mesh.topology.index_map(2).size_local, dtype=np.int32)
    p = np.array([[1.0 + 0.1 * COLLISION_TOL, 0.3, 0.0]])
    off, _ = colliding_cells(mesh, p, ents)
    assert off[-1] == 0
    off, links = colliding_cells(mesh, p, ents, padding=COLLISION_TOL)
    assert off[-1] >= 1
    cx = mesh.geometry.x[mesh.geometry.dofmaps[0][links], 0]
    assert np.all(cx.max(axis=1) == 1.0)  # boundary cells
    far = np.array([[1.0 + 3 * COLLISION_TOL, 0.3, 0.0]])
    assert colliding_cells(mesh, far, ents, padding=COLLISION_TOL)[0][-1] == 0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pad", [1.0, 0.4])
def test_padded_boxes_give_dolfinx_padded_trees_cells(dim, pad):
    """With padding (no dolfinx tree: a k-d tree of the boxes' centres and dolfinx's box test):
    for every point the same colliding cells as dolfinx's tree of the padded boxes and its
    compute_colliding_cells, in ascending order; the points of the test plus 200 just outside
    the axis-aligned boundary faces (within 0.1-0.9 of the padding); all cells and a third."""
    mesh = _mesh(dim)
    rng = np.random.default_rng(10 + dim)
    pts, _ = _points(mesh, rng)
    face = rng.uniform(0.0, 1.0, (200, 3))
    face[:, dim:] = 0.0
    axis = rng.integers(0, dim, 200)
    side = rng.integers(0, 2, 200)
    face[np.arange(200), axis] = side + (2 * side - 1) * rng.uniform(0.1, 0.9, 200) * pad * \
        COLLISION_TOL
    pts = np.concatenate([pts, face])
    n = mesh.topology.index_map(dim).size_local
    for ents in (np.arange(n, dtype=np.int32), np.arange(0, n, 3, dtype=np.int32)):
        padding = pad * COLLISION_TOL
        tree = dgeo.bb_tree(mesh, dim, entities=ents, padding=padding)
        ref = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
        off, links = colliding_cells(mesh, pts, ents, padding=padding)
        assert np.array_equal(off, np.asarray(ref.offsets))
        ro, rl = np.asarray(ref.offsets), np.asarray(ref.array)
        for i in range(len(pts)):
            mine = links[off[i]:off[i + 1]]
            assert np.array_equal(mine, np.sort(rl[ro[i]:ro[i + 1]]))
        assert (np.diff(off)[600:] > 0).sum() > 50  # the boundary points found their cells


@pytest.mark.parametrize("dim", [2, 3])
def test_nearest_facet_distance_equals_the_brute_force_minimum(dim):
    """The k-d tree search of mca.geometry_fill.nearest_facet_distance against the minimum of
    facet_distance over every facet (the brute force it replaced), bit for bit, on facets of
    mixed sizes (the pruning bound uses the largest)."""
    from mca_fem.fem.point_location import facet_distance
    from mca_fem.mca.geometry_fill import nearest_facet_distance

    rng = np.random.default_rng(10 + dim)
    nf = 400
    facets = rng.random((nf, 1, dim)) + 0.05 * rng.standard_normal((nf, dim, dim))
    facets[: nf // 4] *= 3.0
    points = rng.random((300, dim)) * 1.5
    brute = facet_distance(np.repeat(points, nf, axis=0),
                           np.tile(facets, (len(points), 1, 1))).reshape(len(points), nf)
    assert np.array_equal(nearest_facet_distance(points, facets), brute.min(axis=1))
