"""The grown zone's groups and the continuum carved from them, against brute-force references
(the growth event's geometry, :mod:`mca_fem.zone_growth`, :func:`mca_fem.fem.geometry.restrict`).

* The moved layer of several widths from one search (``coupling.zone_regroup.NewZone``):
  every cell outside the new zone with a vertex closer than the width to the new zone's
  boundary is layer, the old layer outside the zone stays layer, nothing else; the reference
  measures every vertex against every boundary segment (numpy, no tree), the boundary found
  from the cells' edges.
* The facet groups of a restricted region: a facet of the region carries a group exactly when
  the whole mesh's facet with the same vertex *coordinates* carries it (the reference matches
  coordinates, the code vertex numbers).

The mesh: the first mesh of a 24 x 12 mm plate of :func:`mca_fem.scene.plate_impact` (zone
6 x 4 mm, 1 mm layer, h = 1.5 mm).
"""

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np


def _geometry():
    from mca_fem.fem.geometry import load
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.024, H=0.012, zone_w=0.006, zone_h=0.004, layer=1e-3,
                      radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, frames=1,
                      end_time=1e-6, grow=True)
    return sc, load(sc.geometry)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) of points p (N, 2) to the nearest segment [a_j, b_j] (F, 2), brute force."""
    ab = b - a
    t = np.einsum("njk,jk->nj", p[:, None, :] - a[None], ab) / np.einsum("jk,jk->j", ab, ab)
    t = np.clip(t, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - q, axis=2).min(axis=1)


def test_moved_layer_of_two_widths_matches_the_brute_force_rule():
    """Cells within 4 mm of the zone's top-right corner join it; for layer widths 1.3 and
    2.9 mm the layer is the brute-force set, with no difference of a single cell."""
    import dolfinx.mesh as dm

    from mca_fem.fem.regroup import cell_group_of
    from mca_fem.coupling.zone_regroup import NewZone, close_pockets

    sc, geo = _geometry()
    c = sc.mca
    n = geo.mesh.topology.index_map(2).size_local
    mid = dm.compute_midpoints(geo.mesh, 2, np.arange(n, dtype=np.int32))[:, :2]
    tag = cell_group_of(geo)
    zone_tag, layer_tag = geo.groups[c.zone][1], geo.groups[c.layer][1]
    corner = mid[tag == zone_tag].max(axis=0)
    add = np.flatnonzero(np.linalg.norm(mid - corner, axis=1) < 4e-3)
    assert np.count_nonzero(tag[add] != zone_tag) > 5  # the zone really grows
    widths = [1.3e-3, 2.9e-3]
    got = NewZone(geo, c.zone, c.layer, add).groups(widths)

    cells = geo.mesh.geometry.dofmaps[0]
    x = geo.mesh.geometry.x[:, :2]
    in_zone = tag == zone_tag
    in_zone[add] = True
    close_pockets(cells, x.shape[0], in_zone)
    # the boundary: edges with one zone cell and one other cell on either side
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [0, 2]]]), axis=1)
    owner = np.tile(np.arange(cells.shape[0]), 3)
    uniq, inv, count = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    zone_sides = np.bincount(inv, weights=in_zone[owner].astype(float), minlength=uniq.shape[0])
    cut = uniq[(count == 2) & (zone_sides == 1)]
    dist = _segment_distance(x, x[cut[:, 0]], x[cut[:, 1]])
    for width, (zone_cells, layer_cells) in zip(widths, got):
        near = (dist < width)[cells].any(axis=1)
        ref = ((tag == layer_tag) | near) & ~in_zone
        print(f"\nwidth {1e3 * width:g} mm: zone {zone_cells.size} cells, layer "
              f"{layer_cells.size} (reference {int(ref.sum())})")
        assert np.array_equal(zone_cells, np.flatnonzero(in_zone))
        assert np.array_equal(layer_cells, np.flatnonzero(ref))
    assert got[1][1].size > got[0][1].size  # the wider layer holds more cells


def test_restricted_region_keeps_the_facet_groups_of_the_same_facets():
    """The continuum (layer and rest, without the zone): each facet's group, or none, is the
    group of the whole mesh's facet at the same vertex coordinates; the zone's outer facets
    are gone with it."""
    import dolfinx.mesh as dm

    from mca_fem.fem.geometry import restrict

    sc, geo = _geometry()
    names = [n for n, (d, _) in geo.groups.items() if d == 2 and n != sc.mca.zone]
    sub = restrict(geo, names)

    def keyed(g, facets, values):
        nodes = dm.entities_to_geometry(g.mesh, 1, facets.astype(np.int32))
        xy = np.round(g.mesh.geometry.x[nodes][:, :, :2] / 1e-9).astype(np.int64)
        xy = np.sort(xy.view([("x", np.int64), ("y", np.int64)]).reshape(-1, 2), axis=1)
        return {tuple(map(tuple, k.tolist())): int(v) for k, v in zip(xy, values)}

    whole = keyed(geo, geo.facet_tags.indices, geo.facet_tags.values)
    imap = sub.mesh.topology.index_map(1)
    every = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    sub_all = keyed(sub, every, np.zeros(every.size))
    ref = {k: whole[k] for k in sub_all if k in whole}
    got = keyed(sub, sub.facet_tags.indices, sub.facet_tags.values)
    print(f"\n{len(whole)} tagged facets in the whole mesh, {len(got)} in the continuum")
    assert got == ref
    assert 0 < len(got) < len(whole)
