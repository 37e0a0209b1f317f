"""The cheaper pieces of the consistency system (2) give the arrays of their former forms bit
for bit, on gmsh layers (:mod:`coupling.consistency`): B_pair built in CSC against scipy's
COO -> CSR of the same entries, the FE forces by bincount against ``np.add.at``, the body
surface with the bonds of incomplete automata only against every bond; and the P1 gradients
without point values against :func:`coupling.cells.barycentric` and a linear field."""

import numpy as np
import scipy.sparse as sp

import coupling.consistency as C
import coupling.consistency_rows as R
from coupling.cells import barycentric, p1_gradients
from nonconforming_helpers import build


def _same_csr(a: sp.csr_matrix, b: sp.csr_matrix) -> bool:
    return (a.shape == b.shape and np.array_equal(a.indptr, b.indptr)
            and np.array_equal(a.indices, b.indices) and np.array_equal(a.data, b.data))


def _b_pair_coo(m, pairs, grad, pg):
    """B_pair as assembled before: the entries in COO, scipy's COO -> CSR."""
    i, j = pairs[0], pairs[1]
    dim, nrot, nd, n, r0, qi = pg.dim, pg.nrot, pg.nd, pg.n, pg.r0, pg.qi
    area = m.packing.contact_area
    gn = n @ grad.T
    e = (n * gn).sum(axis=1)
    tau = pg.kt_r0[:, None] * (gn - e[:, None] * n)
    force = area * (pg.g_sum * e)[:, None] * n + area * tau
    arm = C._cross(n, area * tau).reshape(len(i), nrot) * (1.0 / float(m.rad.max()))
    cols = np.arange(len(i))
    rows, cols_, vals = [], [], []
    for c in range(dim):
        rows += [i * nd + c, j * nd + c]
        vals += [force[:, c], -force[:, c]]
        cols_ += [cols, cols]
    for c in range(nrot):
        rows += [i * nd + dim + c, j * nd + dim + c]
        vals += [qi * arm[:, c], (r0 - qi) * arm[:, c]]
        cols_ += [cols, cols]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_))),
                         shape=(pg.n_a * nd, len(i)))


def test_pieces_are_their_former_forms_bit_for_bit():
    from mca_fem.coupling.layer import compute_weights

    cfg = build("box")
    m, s, fe_model = cfg.mca.model, cfg.mca.state, cfg.fe.model
    w = compute_weights(fe_model, m, s, cfg.zone, pair_rule="midpoint")
    space, mesh = fe_model.alpha.function_space, fe_model.mesh
    pairs = C.linked_pairs(m, s)
    pg = C.pair_geometry(m, pairs)
    mu, lam = fe_model.lame()
    terms = C._fe_cell_terms(space, mesh, w.alpha)
    _, grads, dofs = terms
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    for g in C._basis(2):
        Bp, _ = C.affine_columns(m, pairs, g, pg)
        assert _same_csr(Bp, _b_pair_coo(m, pairs, g, pg))
        sig = 2.0 * mu * g + lam * np.trace(g) * np.eye(2)
        f = -(terms[0][:, None, None] * (grads @ sig.T))
        ref = np.zeros((nnode, 2))
        for c in range(2):
            np.add.at(ref[:, c], dofs.ravel(), f[:, :, c].ravel())
        assert np.array_equal(C._fe_forces(space, mesh, w.alpha, mu, lam, g, terms),
                              ref.ravel())
    # the body surface (the hole's edge): the same automata as with every bond matched
    cfg = build("hole")
    m, s, mesh = cfg.mca.model, cfg.mca.state, cfg.fe.model.mesh
    pairs = C.linked_pairs(m, s)
    surface = R.body_surface(mesh, m, s, pairs)
    assert surface.any() and not surface.all()
    assert np.array_equal(surface, _body_surface_every_bond(mesh, m, s, pairs))
    print(f"\n{int(surface.sum())} automata on the body's surface of {m.n}")


def _body_surface_every_bond(mesh, m, s, pairs):
    """The body surface as found before: every bond's nearest lattice direction."""
    from coupling.cells import locate_cells

    i, j = pairs[0], pairs[1]
    x0 = np.asarray(m.x0)
    n_a, dim = x0.shape
    st = s.st.reshape(n_a, m.capacity)
    incomplete = np.flatnonzero((st == C.P.LINKED).sum(axis=1) < m.packing.n_c)
    bond = x0[j] - x0[i]
    length = float(np.median(np.linalg.norm(bond, axis=1)))
    unit = bond / np.linalg.norm(bond, axis=1)[:, None]
    both = np.vstack([unit, -unit])
    key = np.round(both * 8.0).astype(np.int64) + 8
    dirs = both[np.unique(key, axis=0, return_index=True)[1]]
    own = np.zeros((n_a, len(dirs)), bool)
    for side, sign in ((i, 1.0), (j, -1.0)):
        hit = np.argmax((sign * unit) @ dirs.T, axis=1)
        ok = ((sign * unit) * dirs[hit]).sum(axis=1) > np.cos(np.radians(10.0))
        own[side[ok], hit[ok]] = True
    a_idx, d_idx = np.nonzero(~own[incomplete])
    out = np.zeros(n_a, bool)
    a_idx = incomplete[a_idx]
    outside = locate_cells(mesh, x0[a_idx] + length * dirs[d_idx]) < 0
    out[a_idx[outside]] = True
    return out

def test_p1_gradients_are_barycentric_ones_and_a_linear_fields():
    cfg = build("box")
    mesh = cfg.fe.model.mesh
    ncell = mesh.topology.index_map(2).size_local
    cells = np.arange(ncell, dtype=np.int32)
    grads = p1_gradients(mesh, cells)
    x = mesh.geometry.x[:, :2][mesh.geometry.dofmaps[0][cells]]
    _, ref = barycentric(mesh, cells, x.mean(axis=1))
    assert np.array_equal(grads, ref)
    a = np.array([0.7, -1.3])  # f = a·x + 2: every cell's gradient is a
    fv = x @ a + 2.0
    got = np.einsum("cv,cvd->cd", fv, grads)
    err = float(np.abs(got - a).max())
    print(f"\nlinear field's gradient: max error {err:.1e} over {ncell} cells")
    assert err < 1e-11  # measured 6.4e-13
