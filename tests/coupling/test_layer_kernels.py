"""The constraint step's kernels (issue #17, :mod:`mca_fem.coupling.layer_kernels`).

* :class:`LayerFactor` against SciPy's sparse direct solve (an independent factorisation) on a
  layer-shaped system S = D + G M⁻¹ Gᵀ, both forms (S factorised; the Woodbury form on the FE
  side, 2D and 3D), one and two right-hand sides: relative difference ≤ 1e-14 (measured 1.2e-15
  direct, 6.4e-16 Woodbury).
* The fused closing step of :class:`mca_fem.coupling.CoupledSolver` against its NumPy/SciPy path
  from the same state on the conforming strip: the same velocities, forces and accelerations to
  5e-15 of their scale (measured ≤ 4.6e-16), and the projection exact: the constraint residual
  after the correction ≤ 5e-15 of the mismatch it removed (measured 4.9e-16).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mca_fem.coupling.layer_kernels import LayerFactor


def _layer_system(dim: int, rows: int = 240, cols: int = 150, seed: int = 0):
    """D (rows,), G (rows, cols) with a few entries per row, M⁻¹ (cols,) with some zeros
    (constrained dofs): masses of a steel layer's scale."""
    rng = np.random.default_rng(seed)
    inv_rows = rng.uniform(1e5, 1e6, rows)
    r = np.repeat(np.arange(rows), 3)
    c = rng.integers(0, cols, r.size)
    G = sp.csr_matrix((rng.uniform(-1, 1, r.size), (r, c)), shape=(rows, cols))
    minv = rng.uniform(1e4, 1e5, cols)
    minv[rng.choice(cols, 10, replace=False)] = 0.0
    return inv_rows, G, minv


@pytest.mark.parametrize("dim, kind", [(2, "direct"), (2, "woodbury"), (3, "woodbury")])
def test_layer_factor_matches_a_sparse_direct_solve(dim, kind):
    inv_rows, G, minv = _layer_system(dim)
    F = LayerFactor.for_layer(inv_rows, G, minv, dim, form=kind)
    assert F.kind == kind
    S = (sp.diags(inv_rows) + G @ sp.diags(minv) @ G.T).tocsc()
    b = np.random.default_rng(1).normal(size=(S.shape[0], 2))
    ref = spla.spsolve(S, b)
    for rhs, want in ((b, ref), (b[:, 0], ref[:, 0])):
        x = F.solve(rhs)
        assert x.shape == rhs.shape
        assert np.abs(x - want).max() <= 1e-14 * np.abs(want).max()


@pytest.mark.parametrize("per_col", [0.5, 8.0])
def test_2d_form_is_the_cheaper_by_the_rule(per_col):
    """2D "auto": the Woodbury form where nnz(K's factor) + WOODBURY_G_COST · nnz(G) is below
    nnz(S's factor), else S's, on two layers: few rows per FE column (S sparse, the conforming
    strip's case) and many (S dense: the Kalthoff–Winkler layer's)."""
    from mca_fem.coupling.layer_kernels import WOODBURY_G_COST

    cols = 150
    inv_rows, G, minv = _layer_system(2, rows=int(per_col * cols), cols=cols)
    d = LayerFactor.for_layer(inv_rows, G, minv, 2, form="direct")
    w = LayerFactor.for_layer(inv_rows, G, minv, 2, form="woodbury")
    want = "woodbury" if w.nnz + WOODBURY_G_COST * G.nnz < d.nnz else "direct"
    assert want == ("direct" if per_col < 1 else "woodbury")  # the two cases are covered
    assert LayerFactor.for_layer(inv_rows, G, minv, 2).kind == want
    with pytest.raises(ValueError, match="form"):
        LayerFactor.for_layer(inv_rows, G, minv, 2, form="dense")


def test_kinematic_rows_use_the_direct_factor():
    """A row of infinite mass (an automaton under a kinematic condition) has no D⁻¹: the
    Woodbury form is not used, and the direct factor still solves S."""
    inv_rows, G, minv = _layer_system(3)
    inv_rows[:6] = 0.0
    F = LayerFactor.for_layer(inv_rows, G, minv, 3)
    assert F.kind == "direct"
    S = (sp.diags(inv_rows) + G @ sp.diags(minv) @ G.T).tocsc()
    b = np.random.default_rng(2).normal(size=S.shape[0])
    ref = spla.spsolve(S, b)
    assert np.abs(F.solve(b) - ref).max() <= 1e-14 * np.abs(ref).max()


def test_layer_factor_refuses_bad_input():
    with pytest.raises(ValueError, match="square"):
        LayerFactor(sp.eye(3, 4))
    with pytest.raises(RuntimeError, match="positive definite|pivoted"):
        LayerFactor(sp.diags([1.0, -1.0, 2.0]))
    F = LayerFactor(sp.eye(4))
    with pytest.raises(ValueError, match="b must have shape"):
        F.solve(np.zeros(5))


def test_fused_constraint_step_equals_the_numpy_path():
    from mca_fem.coupling.scenes import StripLayout

    from coupled_helpers import coupled_strip

    layout = StripLayout(radius=5e-4, rows=6, fe_left=4, layer=4, mca=4, fe_right=4)
    states = []
    for fused in (True, False):
        cs = coupled_strip(layout)
        assert cs.fused()
        if not fused:
            cs.fused = lambda: False
        x0 = np.asarray(cs.mca.model.x0)
        cs.mca.state.v[:, 0] = 0.3 * np.sin(x0[:, 0] / (layout.radius * 7))
        cs.mca.state.v[:, 1] = 0.2 * np.cos(x0[:, 0] / (layout.radius * 5))
        cs.initialise()
        cs.fe.step(1)
        cs.mca.step(1)
        rec = cs.constrain()
        s = cs.mca.state
        states.append((s.v.copy(), s.om.copy(), s.f.copy(), s.trq.copy(),
                       cs.fe.state.v.x.array.copy(), cs.fe.state.a.x.array.copy(), rec))
    (a, b) = states
    for x, y in zip(a[:6], b[:6]):
        assert np.abs(x - y).max() <= 5e-15 * np.abs(y).max()
    ra, rb = a[6], b[6]
    assert ra.predicted > 0
    assert abs(ra.predicted - rb.predicted) <= 5e-15 * rb.predicted
    assert ra.after <= 5e-15 * ra.predicted
