"""The point location and P1 values of :mod:`coupling.cells` in their cheaper forms (a point
with one candidate cell takes it unscored; values without the gradients' inverse) against
their former forms bit for bit, on the box and hole layers' automata and pair midpoints."""

import numpy as np
import pytest

from coupling import cells as CL
from nonconforming_helpers import build


def _every_candidate_scored(mesh, points):
    """The cell of each point as located before: every candidate scored, the best taken."""
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    pts = np.zeros((len(points), 3))
    pts[:, : points.shape[1]] = points
    off, links = CL._colliding(mesh, pts, np.arange(imap.size_local + imap.num_ghosts,
                                                     dtype=np.int32))
    out = np.full(len(points), -1, np.int32)
    rows = np.repeat(np.arange(len(points)), np.diff(off))
    score = CL.candidate_scores(mesh, links.astype(np.int32), pts[rows][:, :tdim])
    order = np.lexsort((-score, rows))
    first = order[np.unique(rows[order], return_index=True)[1]]
    out[rows[first]] = links[first]
    return out, (np.diff(off) > 1).sum()


@pytest.mark.parametrize("kind", ["box", "hole"])
def test_location_and_values_are_their_former_forms(kind):
    cfg = build(kind)
    mesh, space = cfg.fe.model.mesh, cfg.fe.model.alpha.function_space
    m, s = cfg.mca.model, cfg.mca.state
    x0 = np.asarray(m.x0)
    rows = np.repeat(np.arange(m.n), m.capacity)
    once = np.flatnonzero((s.nbr >= 0) & (rows < s.nbr))
    mid = 0.5 * (x0[rows[once]] + x0[s.nbr[once]])
    nodal = np.random.default_rng(2).random(space.dofmap.index_map.size_local)
    for pts in (x0, mid):
        mesh.__dict__.pop("_mca_fem_located", None)
        cells = CL.locate_cells(mesh, pts)
        ref, shared = _every_candidate_scored(mesh, pts)
        assert np.array_equal(cells, ref) and shared > 0  # (points with several candidates)
        _, score = CL.locate_cells(mesh, pts, with_score=True)  # scored after an unscored call
        assert np.isfinite(score[cells >= 0]).all() and np.isinf(score[cells < 0]).all()
        inside = cells >= 0
        vals, _ = CL.barycentric(mesh, cells[inside], pts[inside])
        ref_v = np.zeros(len(pts))
        ref_v[inside] = (vals * nodal[space.dofmap.list[cells[inside]]]).sum(axis=1)
        assert np.array_equal(CL.interpolate_p1(space, mesh, cells, pts, nodal), ref_v)


@pytest.mark.parametrize("kind", ["box", "hole"])
def test_candidates_without_a_tree_are_the_tree_s_set_and_ties_keep_its_order(kind, monkeypatch):
    """The compiled box pass gives each point the same colliding cells as dolfinx's tree (as
    sets: its order is ascending); where two candidates share the best score the cell taken is
    the first in the tree's order, as before: with every score made equal (all multi-candidate
    points tied) the located cell is each point's first tree candidate, which for some points
    is not the first of the box pass's order (so the test would see a wrong tie-break). The
    points: the automata centres and the mesh's nodes (each in several cells)."""
    cfg = build(kind)
    mesh = cfg.fe.model.mesh
    dim = mesh.topology.dim
    x0 = np.concatenate([np.asarray(cfg.mca.model.x0), mesh.geometry.x[:, :dim]])
    imap = mesh.topology.index_map(mesh.topology.dim)
    ents = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    pts = np.zeros((len(x0), 3))
    pts[:, : x0.shape[1]] = x0
    off_t, links_t = CL._colliding(mesh, pts, ents)
    off_b, links_b = CL.candidate_cells(mesh, pts, ents, 0.0)
    assert np.array_equal(off_t, off_b)
    rows = np.repeat(np.arange(len(pts)), np.diff(off_t))
    assert np.array_equal(links_t[np.lexsort((links_t, rows))], links_b)  # same sets
    multi = np.flatnonzero(np.diff(off_t) > 1)
    first_t, first_b = links_t[off_t[multi]], links_b[off_b[multi]]
    assert (first_t != first_b).any()  # the orders differ: the tie-break is exercised
    monkeypatch.setattr(CL, "candidate_scores", lambda m, c, p: np.zeros(len(c)))
    mesh.__dict__.pop("_mca_fem_located", None)
    cells = CL.locate_cells(mesh, x0)
    assert np.array_equal(cells[multi], first_t)
    single = np.diff(off_t) == 1
    assert np.array_equal(cells[single], links_t[off_t[:-1][single]])
