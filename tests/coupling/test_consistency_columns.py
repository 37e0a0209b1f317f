"""The consistency system (2) assembled with the kept rows taken once and the unknown columns
kept by :func:`coupling.consistency._keep_columns` is the system of the per-strain products
sliced by scipy (the form before): the same entries, bit for bit, on a gmsh layer."""

import numpy as np
import scipy.sparse as sp

from coupling.consistency import _keep_columns, consistency_system
from nonconforming_helpers import build


def test_keep_columns_is_scipy_column_indexing():
    rng = np.random.default_rng(3)
    for t in range(30):
        A = sp.random(40, 30, density=0.15, random_state=t, format="csr")
        A = sp.vstack([sp.csr_matrix((2, 30)), A, sp.csr_matrix((3, 30))]).tocsr()
        keep = rng.random(30) < 0.4
        B, C = _keep_columns(A, keep), A[:, keep]
        assert B.shape == C.shape
        assert np.array_equal(B.toarray(), C.toarray())


def _system_sliced(cfg, w):
    """(2)'s matrix and right-hand side as assembled before: each strain's product over every
    row, then scipy's row and column indexing."""
    import coupling.consistency as C
    import coupling.consistency_rows as R

    fe_model, m, s = cfg.fe.model, cfg.mca.model, cfg.mca.state
    alpha, overlap, cells, wp, wi = w.alpha, w.overlap, w.cells, w.wp, w.wi
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    x0 = np.asarray(m.x0)
    dim = x0.shape[1]
    nd = dim + 1
    pairs = C.linked_pairs(m, s)
    i, j, k, _ = pairs
    Pm, _, free = R.slaving_map(space, mesh, x0, overlap, cells, 1.0 / float(m.rad.max()))
    PT = Pm.T.tocsr()
    mu, lam = fe_model.lame()
    scale = m.packing.contact_area * float(m.mat[:, C.P.E].max())
    surface = R.surface_nodes(space, mesh, alpha)
    on_body = R.body_surface(mesh, m, s, pairs) & overlap
    if on_body.any():
        surface[np.unique(space.dofmap.list[cells[on_body]])] = True
    deep_free = np.repeat(R.deep_automata(m, s)[free], nd)
    keep_row = np.concatenate([~np.repeat(surface, dim), deep_free])
    col_p, col_a = overlap[i] | overlap[j], np.flatnonzero(overlap)
    geometry, terms = C.pair_geometry(m, pairs), C._fe_cell_terms(space, mesh, alpha)
    blocks, rhs = [], []
    for g in C._basis(dim):
        Bp, Ba = C.affine_columns(m, pairs, g, geometry)
        Mp = (PT @ Bp).tocsr()[keep_row] / scale
        Ma = (PT @ Ba).tocsr()[keep_row] / scale
        g0 = (np.concatenate([C._fe_forces(space, mesh, alpha, mu, lam, g, terms),
                              np.zeros(free.size * nd)])[keep_row] / scale
              + Mp @ wp[k] + Ma @ wi)
        blocks.append(sp.hstack([Mp[:, col_p], Ma[:, col_a]]).tocsr())
        rhs.append(-g0)
    M = sp.vstack(blocks).tocsr()
    touched = np.diff(M.indptr) > 0
    return M[touched], np.concatenate(rhs)[touched]


def test_system_is_the_sliced_one_bit_for_bit():
    from mca_fem.coupling.layer import compute_weights

    cfg = build("box")
    w = compute_weights(cfg.fe.model, cfg.mca.model, cfg.mca.state, cfg.zone,
                        pair_rule="midpoint")
    system = consistency_system(cfg.fe.model, cfg.mca.model, cfg.mca.state, w.alpha,
                                w.overlap, w.cells, w.wp, w.wi)
    M, r = _system_sliced(cfg, w)
    assert M.shape == system.M.shape and M.shape[0] > 100
    assert np.array_equal(M.toarray(), system.M.toarray())
    assert np.array_equal(r, system.r)


def test_tall_system_stops_early_with_the_same_rows_and_weights():
    """At h = d in 3D (2) has ~3 rows per unknown, beyond MAX_ROW_RATIO: its assembly stops
    after the strains that show it; those rows are the full system's first rows bit for bit,
    and the weights are the estimates, as the full system's (not solvable) gives them."""
    import coupling.consistency as C
    from mca_fem.coupling.layer import compute_weights
    from nonconforming_helpers import build_3d

    cfg = build_3d(r=2.5e-4, h_over_d=1.0, layer_d=2.5)
    w = compute_weights(cfg.fe.model, cfg.mca.model, cfg.mca.state, cfg.zone,
                        pair_rule="midpoint")
    args = (cfg.fe.model, cfg.mca.model, cfg.mca.state, w.alpha, w.overlap, w.cells, w.wp, w.wi)
    full = consistency_system(*args)
    short = consistency_system(*args, max_ratio=C.MAX_ROW_RATIO[3])
    print(f"\nfull {full.M.shape}, stopped {short.M.shape}")
    assert full.complete and not short.complete
    assert full.M.shape[0] > C.MAX_ROW_RATIO[3] * full.M.shape[1]  # too tall: not solved
    n = short.M.shape[0]
    assert C.MAX_ROW_RATIO[3] * full.M.shape[1] < n < full.M.shape[0]
    assert np.array_equal(short.M.toarray(), full.M[:n].toarray())
    assert np.array_equal(short.r, full.r[:n])
    wp, wi, rep = C.consistent_weights(*args)
    assert not rep.applied and rep.rows == n and rep.unknowns == full.M.shape[1]
    assert np.array_equal(wp, w.wp) and np.array_equal(wi, w.wi)
