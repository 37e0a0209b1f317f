"""The rows of the consistency system (2) counted without its products
(:func:`coupling.consistency.count_rows`, :mod:`coupling.consistency_rows`) against the rows of
the assembled system (:func:`coupling.consistency.consistency_system`, every strain, its
rows counted from its matrix): equal on the box and hole layers (gmsh, h = 2.5 d; (2) is
solved there) and on the main job's first layer (h ≈ d; too tall, never assembled now).
B_auto's own-row sums without scipy's matrix are its entries bit for bit; the weights and the
report of a layer too tall are those of the assembled system."""

import warnings

import numpy as np
import pytest

import coupling.consistency as C
from coupling.consistency_rows import auto_diagonal, pair_ends, touched_rows
from nonconforming_helpers import build


def _layer(kind):
    from mca_fem.coupling.layer import compute_weights

    cfg = build(kind)
    w = compute_weights(cfg.fe.model, cfg.mca.model, cfg.mca.state, cfg.zone,
                        pair_rule="midpoint")
    return (cfg.fe.model, cfg.mca.model, cfg.mca.state, w.alpha, w.overlap, w.cells, w.wp, w.wi)


def _main_job_layer(tmp_path):
    """The main job's first layer (mca_fem.demo's impact scene, 80 x 40 mm, r = 0.15 mm) and
    its midpoint weights."""
    from mca_fem.coupled_run import build_coupled
    from mca_fem.coupling.layer import compute_weights
    from mca_fem.demo import impact_scene
    from mca_fem.fem.geometry import load

    sc = impact_scene(quick=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    fe, mca = cs.coupler.fe, cs.coupler.mca
    w = compute_weights(fe.model, mca.model, mca.state, cs.zone, pair_rule="midpoint")
    return (fe.model, mca.model, mca.state, w.alpha, w.overlap, w.cells, w.wp, w.wi)


def _check_count(args):
    full = C.consistency_system(*args)  # every strain, no stop
    layout = C.system_layout(*args[:6])
    rows, values = C.count_rows(layout, args[1])
    assert len(values) == len(C._basis(layout.geometry.dim)) and full.complete
    assert rows == full.M.shape[0] and layout.unknowns == full.M.shape[1]
    return rows, layout.unknowns


@pytest.mark.parametrize("kind", ["box", "hole"])
def test_counted_rows_are_the_assembled_rows(kind):
    rows, unknowns = _check_count(_layer(kind))
    print(f"\n{kind}: {rows} rows, {unknowns} unknowns")
    assert 100 < rows <= C.MAX_ROW_RATIO[2] * unknowns  # solved there


@pytest.mark.validation
def test_counted_rows_of_the_main_job_layer(tmp_path):
    """The main job's first layer: its rows counted and assembled agree, the system is too
    tall (never assembled by consistent_weights now), and the weights and the report are those
    the assembly stopped after the strains that show it gives (rows, unknowns; the ghost over
    the same rows, from the force vectors, to 1e-13)."""
    args = _main_job_layer(tmp_path)
    rows, unknowns = _check_count(args)
    print(f"\nmain job: {rows} rows, {unknowns} unknowns")
    assert rows > C.MAX_ROW_RATIO[2] * unknowns
    # the assembly that stops after the strains whose rows exceed the ratio (as before)
    short = C.consistency_system(*args, max_ratio=C.MAX_ROW_RATIO[2])
    ghost = max(float(np.abs(short.r).max()), short.untouched)
    wp, wi, rep = C.consistent_weights(*args, tall_ghost=True)
    print(f"stopped after {len(short.r) and short.M.shape[0]} rows; ghost {ghost:.6g}, "
          f"from the forces {rep.ghost_before:.6g}")
    assert not rep.applied and (rep.rows, rep.unknowns) == short.M.shape
    assert rep.ghost_before == pytest.approx(ghost, rel=1e-13)  # measured ≤ 4e-15
    assert np.array_equal(wp, args[6]) and np.array_equal(wi, args[7])


@pytest.mark.parametrize("kind", ["box", "hole"])
def test_own_row_sums_are_scipys(kind):
    """B_auto's entries on an automaton's own rows summed by auto_diagonal are scipy's (its COO
    -> CSR sums them) bit for bit, every basis strain; the count from scipy's B_auto (the 3D
    path) is the count from them."""
    args = _layer(kind)
    m = args[1]
    layout = C.system_layout(*args[:6])
    pg = layout.geometry
    ends = pair_ends(layout.pairs[0], layout.pairs[1], pg.n_a)
    kept = np.flatnonzero(layout.keep_row)
    own = np.repeat(np.arange(m.n), 2) * pg.nd + np.tile(np.arange(2), m.n)
    for g in C._basis(2):
        data, fi, fj, Ba = C._column_values(m, layout.pairs, g, pg)
        diag = auto_diagonal(ends[0], ends[1], ends[2], fi, fj, pg.nd)
        ref = np.asarray(Ba[own, np.repeat(np.arange(m.n), 2)]).reshape(m.n, 2)
        assert np.array_equal(diag[:, :2], ref) and not diag[:, 2:].any()
        a = touched_rows(layout.PT, kept, pg.nd, layout.pairs, ends, layout.col_p, data, fi, fj,
                         layout.keep_a)
        b = touched_rows(layout.PT, kept, pg.nd, layout.pairs, ends, layout.col_p, data, fi, fj,
                         layout.keep_a, Ba)
        assert np.array_equal(a, b) and a.any() and not a.all()


def test_touched_rows_is_the_product_on_random_matrices():
    """touched_rows against scipy's product on random layouts with exact zeros (entries 0, ±1,
    sparse rows): the same rows, where rows that the structure alone reaches are 0.0 (the
    premise: a count of the structure would differ)."""
    import scipy.sparse as sp

    rng = np.random.default_rng(5)
    vals = np.array([-1.0, 1.0, 0.0])
    structural_only = 0
    for t in range(40):
        n_a, nd, dim = 12, 3, 2
        pi = np.repeat(np.arange(n_a), 3)  # distinct pairs to the next 3: ≤ 6 per automaton
        pj = pi + np.tile(np.arange(1, 4), n_a)
        ok = (pj < n_a) & (rng.random(pi.size) < 0.8)
        pi, pj = pi[ok], pj[ok]
        npair = pi.size
        data = rng.choice(vals, (npair, 2, nd))
        fi, fj = rng.choice(vals, (npair, dim)), rng.choice(vals, (npair, dim))
        PT = sp.random(9, n_a * nd, density=0.08, random_state=t, format="csr")
        PT.data = rng.choice(vals[:2], PT.data.size)
        PT = PT.T.tocsr().T.tocsr()  # sorted indices, as a transposed CSR
        keep_p, keep_a = rng.random(npair) < 0.7, rng.random(n_a) < 0.6
        idx = (np.stack([pi, pj], axis=1)[:, :, None] * nd + np.arange(nd)).ravel()
        Bp = sp.csc_matrix((data.ravel(), idx, np.arange(0, 2 * nd * npair + 1, 2 * nd)),
                           shape=(n_a * nd, npair)).tocsr()
        rows_, cols_, v_ = [], [], []
        for c in range(dim):
            rows_ += [pi * nd + c, pj * nd + c, pj * nd + c, pi * nd + c]
            cols_ += [pi, pi, pj, pj]
            v_ += [fi[:, c], -fi[:, c], -fj[:, c], fj[:, c]]
        Ba = sp.csr_matrix((np.concatenate(v_), (np.concatenate(rows_), np.concatenate(cols_))),
                           shape=(n_a * nd, n_a))
        prod = sp.hstack([(PT @ Bp).tocsr()[:, keep_p], (PT @ Ba).tocsr()[:, keep_a]]).tocsr()
        ref = np.diff(prod.indptr) > 0
        got = touched_rows(PT, np.arange(9), nd, (pi, pj), pair_ends(pi, pj, n_a), keep_p,
                           data, fi, fj, keep_a)
        assert np.array_equal(got, ref)
        Bs, As = Bp.copy(), Ba.copy()
        Bs.data[:], As.data[:] = 1.0, 1.0
        reach = sp.hstack([(abs(PT) @ Bs).tocsr()[:, keep_p], (abs(PT) @ As).tocsr()[:, keep_a]])
        structural_only += int(((np.diff(reach.tocsr().indptr) > 0) & ~ref).sum())
    assert structural_only > 0
