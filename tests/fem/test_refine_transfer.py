"""Refinement of marked cells (mca_fem.fem.refine.refine_cells) and the continuum's state carried
onto a refined, smaller region (mca_fem.coupling.fe_transfer.carry_fe_state), the two mesh
operations of a growing zone of automata (issue 14, item 3).

References (independent of the code under test):
* geometry: a child of a split triangle lies inside its parent (barycentric coordinates of its
  vertices w.r.t. the parent >= 0), the children tile the parent (total area unchanged), the
  boundary's pieces tile the old boundary facets (total length per facet group unchanged);
* transfer: a P1 field linear in x is represented exactly on any P1 mesh, so its value at a new
  node (a split edge's midpoint) is A x + b at that node's coordinates; a node the two regions
  share keeps its value bit for bit (copied, not interpolated).

Scene: a 12 x 6 mm rectangle with a 6 x 3 mm zone at the top and a 1 mm layer (gmsh, h = 1.5 mm
far away, 0.5 mm in the zone and layer), 560 triangles.
"""

from functools import cache

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem.materials import Material

MAT = Material(E=70e9, nu=0.25, rho=2500.0)


@cache
def _geo():
    from mca_fem.fem.geometry import load
    from mca_fem.scene import MeshBuilder

    return load(MeshBuilder("rectangle", {"L": 0.012, "H": 0.006, "h": 1.5e-3,
                                          "zone": [0.003, 0.003, 0.009, 0.006],
                                          "layer": 1e-3, "h_zone": 5e-4}))


def _cell_coords(geo) -> np.ndarray:
    """(C, 3, 2) vertex coordinates of every local cell."""
    return geo.mesh.geometry.x[geo.mesh.geometry.dofmaps[0]][:, :, :2]


def _areas(c: np.ndarray) -> np.ndarray:
    e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (M, 3) of points p (M, 2) in triangles tri (M, 3, 2)."""
    t = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=-1)  # (M, 2, 2)
    l12 = np.linalg.solve(t, (p - tri[:, 0])[..., None])[..., 0]
    return np.column_stack([1.0 - l12.sum(axis=1), l12])


def _facet_lengths(geo) -> dict[int, float]:
    import dolfinx.mesh as dm

    ft = geo.facet_tags
    nodes = dm.entities_to_geometry(geo.mesh, 1, ft.indices.astype(np.int32))
    x = geo.mesh.geometry.x[nodes][:, :, :2]
    length = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
    return {int(v): float(length[ft.values == v].sum()) for v in np.unique(ft.values)}


def _marked(geo) -> np.ndarray:
    """Some cells to refine: every cell whose centre lies in a band across the layer and the
    continuum below the zone (y in [1.5, 3.5] mm), zone-, layer- and domain-tagged cells."""
    c = _cell_coords(geo).mean(axis=1)
    return np.flatnonzero((c[:, 1] > 1.5e-3) & (c[:, 1] < 3.5e-3))


def test_refine_cells_children_in_parent_groups_kept():
    """Measured: worst barycentric coordinate of a child vertex in its parent -2.4e-15 (the
    new vertices are edge midpoints, round-off), centroids >= 1/6; children's area against
    their parent's 1.6e-15 of the largest cell, total area 0 relative; facet-group lengths
    2.9e-16 relative (tolerances 1e-12, as asked)."""
    from mca_fem.fem.refine import cell_sizes, refine_cells
    from mca_fem.fem.regroup import cell_group_of

    geo = _geo()
    marked = _marked(geo)
    assert 20 < marked.size < 0.5 * _cell_coords(geo).shape[0]
    tags_old = cell_group_of(geo)
    assert {1, 2, 3} <= set(tags_old[marked].tolist())  # zone, layer and domain cells marked
    fine, parent = refine_cells(geo, marked)
    c_old, c_new = _cell_coords(geo), _cell_coords(fine)
    assert parent.shape == (c_new.shape[0],)
    assert c_new.shape[0] > c_old.shape[0] + 3 * marked.size  # each marked cell split in >= 4
    # every marked cell has been split: it has at least 4 children, smaller than itself
    kids = np.bincount(parent, minlength=c_old.shape[0])
    assert np.all(kids[marked] >= 4) and np.all(kids >= 1)
    assert np.all(cell_sizes(fine) <= cell_sizes(geo)[parent] * (1 + 1e-12))
    # children inside their parent: centroid and every vertex
    tri = c_old[parent]
    lam_c = _barycentric(tri, c_new.mean(axis=1))
    lam_v = np.stack([_barycentric(tri, c_new[:, k]) for k in range(3)], axis=1)
    print(f"min barycentric: centroid {lam_c.min():.3e}, vertices {lam_v.min():.3e}")
    assert lam_c.min() > 0.0  # a centroid strictly inside
    assert lam_v.min() >= -1e-12
    # children's areas sum to their parent's, the total unchanged
    a_old, a_new = _areas(c_old), _areas(c_new)
    per_parent = np.bincount(parent, weights=a_new, minlength=a_old.size)
    d_parent = np.abs(per_parent - a_old).max() / a_old.max()
    d_total = abs(a_new.sum() - a_old.sum()) / a_old.sum()
    print(f"area: per parent {d_parent:.2e}, total {d_total:.2e} relative")
    assert d_parent <= 1e-12 and d_total <= 1e-12
    assert np.isclose(a_old.sum(), 0.012 * 0.006, rtol=1e-12, atol=0)
    # cell groups of the children: their parent's (every cell tagged)
    tags_new = cell_group_of(fine)
    assert np.all(tags_new >= 0)
    assert np.array_equal(tags_new, tags_old[parent])
    assert fine.groups == {n: g for n, g in geo.groups.items() if g[0] in (1, 2)}
    # facet groups keep their total length (each group's pieces tile its old facets)
    l_old, l_new = _facet_lengths(geo), _facet_lengths(fine)
    assert l_old.keys() == l_new.keys() == {4, 5, 6, 7}
    worst = max(abs(l_new[k] - l_old[k]) / l_old[k] for k in l_old)
    print(f"facet group lengths: worst {worst:.2e} relative; {l_old}")
    assert worst <= 1e-12
    # the split reached the boundary: the left and right groups gained facets
    n_old = np.bincount(geo.facet_tags.values, minlength=8)
    n_new = np.bincount(fine.facet_tags.values, minlength=8)
    assert n_new[4] > n_old[4] and n_new[5] > n_old[5]


def _linear(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (x @ a.T + b).ravel()


A = np.array([[1.3e-4, -0.7e-4], [0.4e-4, 2.1e-4]])
B = np.array([[3.0, -1.0], [2.0, 0.5]])
C = np.array([[-0.2, 1.1], [0.9, 0.3]])
b0, c0, d0 = np.array([1e-6, -2e-6]), np.array([0.7, -0.3]), np.array([0.1, 0.2])


def test_carry_fe_state_linear_field_exact_on_refined_smaller_region():
    """u = A x + b, v = B x + c and the half-step velocity C x + d on the continuum (layer +
    domain) carried onto the refined mesh's domain only: exact at every new node, bit-identical
    at shared nodes (values; the positions of a vertex kept by refinement differ by 3.5e-18 m,
    one ulp, checked at 1e-15 m). Measured (363 nodes, 195 new, 168 shared): new-node error
    3.3e-16 (u), 3.0e-16 (v), 2.6e-16 (half step) of the field's max (tolerance 1e-13)."""
    from mca_fem.coupling.fe_transfer import carry_fe_state
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import restrict
    from mca_fem.fem.refine import refine_cells

    geo = _geo()
    old = ExplicitSolver(ElasticModel.create(restrict(geo, ["handshake", "domain"]), MAT))
    xo = old.model.V.tabulate_dof_coordinates()[:, :2]
    old.state.u.x.array[:] = _linear(xo, A, b0)
    old.state.v.x.array[:] = _linear(xo, B, c0)
    with old.previous_velocity.localForm() as pv:
        pv.array[:] = _linear(xo, C, d0)
    old.state.t, old.state.step = 3.25e-6, 41
    u_old = old.state.u.x.array.copy()
    v_old = old.state.v.x.array.copy()

    fine, _ = refine_cells(geo, _marked(geo))
    new = ExplicitSolver(ElasticModel.create(restrict(fine, ["domain"]), MAT))
    idx = carry_fe_state(old, new)
    xn = new.model.V.tabulate_dof_coordinates()[:, :2]
    fresh, shared = np.flatnonzero(idx < 0), np.flatnonzero(idx >= 0)
    print(f"new region: {xn.shape[0]} nodes, {fresh.size} new, {shared.size} shared "
          f"(old region {xo.shape[0]} nodes)")
    assert fresh.size > 20 and shared.size > 20
    assert xn.shape[0] != xo.shape[0]
    # shared nodes: bit for bit, and the map points at the same position
    dx = float(np.abs(xn[shared] - xo[idx[shared]]).max())
    print(f"shared node positions differ by {dx:.1e} m at most")
    assert dx <= 1e-15  # the same vertex (refinement may round a coordinate by one ulp)
    un, vn = new.state.u.x.array.reshape(-1, 2), new.state.v.x.array.reshape(-1, 2)
    assert np.array_equal(un[shared], u_old.reshape(-1, 2)[idx[shared]])
    assert np.array_equal(vn[shared], v_old.reshape(-1, 2)[idx[shared]])
    with new.previous_velocity.localForm() as pv:
        hn = pv.array.copy().reshape(-1, 2)
    with old.previous_velocity.localForm() as pv:
        ho = pv.array.copy().reshape(-1, 2)
    assert np.array_equal(hn[shared], ho[idx[shared]])
    # new nodes: the linear field's value at their coordinates
    errs = {}
    for name, got, (a, b) in (("u", un, (A, b0)), ("v", vn, (B, c0)), ("half step", hn, (C, d0))):
        ref = _linear(xn, a, b).reshape(-1, 2)
        errs[name] = float(np.abs(got[fresh] - ref[fresh]).max() / np.abs(ref).max())
    print("new-node error / max: " + ", ".join(f"{k} {v:.2e}" for k, v in errs.items()))
    assert max(errs.values()) <= 1e-13
    assert (new.state.t, new.state.step) == (3.25e-6, 41)


if __name__ == "__main__":
    pytest.main([__file__, "-q", "-s"])


@pytest.mark.parametrize("dim", [2, 3])
def test_serial_refinement_is_the_default_partitioners(dim):
    """refine_cells serially refines without a partitioner (faster): the refined mesh is the one
    dolfinx's default (identity partitioner, ghost layer rebuilt) gives, bit for bit: node
    coordinates, cells, their input order, parent cells, the facet groups carried (by the parent
    facets), and the cell-to-vertex and facet-to-vertex topology."""
    import dolfinx.mesh as dm

    from mca_fem.fem.geometry import load
    from mca_fem.fem.refine import refine_cells
    from mca_fem.scene import MeshBuilder

    geo = _geo() if dim == 2 else load(MeshBuilder("box", {"Lx": 0.006, "Ly": 0.004, "Lz": 0.004,
                                                           "h": 1.5e-3}))
    mesh, tdim = geo.mesh, geo.dim
    cells = np.arange(0, mesh.topology.index_map(tdim).size_local, 3, dtype=np.int32)
    fine, parent = refine_cells(geo, cells)
    mesh.topology.create_entities(1)
    mesh.topology.create_connectivity(tdim, 1)
    edges = dm.compute_incident_entities(mesh.topology, cells, tdim, 1)
    ref, ref_cell, ref_facet = dm.refine(mesh, edges,
                                         option=dm.RefinementOption.parent_cell_and_facet)
    a, b = fine.mesh, ref
    assert np.array_equal(a.geometry.x, b.geometry.x)
    assert np.array_equal(a.geometry.dofmaps[0], b.geometry.dofmaps[0])
    order = np.asarray(b.topology.original_cell_index, np.int64)
    assert np.array_equal(np.asarray(a.topology.original_cell_index), order)
    assert np.array_equal(parent, np.asarray(ref_cell, np.int64)[order])
    b.topology.create_connectivity(tdim - 1, 0)
    for d0, d1 in ((tdim, 0), (tdim - 1, 0)):
        assert np.array_equal(a.topology.connectivity(d0, d1).array,
                              b.topology.connectivity(d0, d1).array)
    assert a.topology.index_map(tdim).num_ghosts == 0
    assert a.topology.index_map(tdim).size_local > mesh.topology.index_map(tdim).size_local
    for d in range(tdim + 1):
        b.topology.create_connectivity(d, tdim)
    tags = dm.transfer_meshtag(geo.facet_tags, b, ref_cell, ref_facet)
    assert np.array_equal(fine.facet_tags.indices, tags.indices)
    assert np.array_equal(fine.facet_tags.values, tags.values)
