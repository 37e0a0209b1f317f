"""The 2D Woodbury closing step by automata (:func:`mca_fem.coupling.layer_rows2d.close_step_2d`)
against the CSR kernel it replaces (:func:`mca_fem.coupling.layer_kernels.close_step_woodbury`)
and the dense projection.

A synthetic 2D layer of the P1 triangle's pattern (40 overlap automata of 60, each in a
triangle of three distinct nodes of 75: rows x, y of 3 entries and a rotation row of 6, as
:func:`mca_fem.coupling.layer.build_layer_map` makes them; 10 FE dofs of infinite mass, some
inside the layer's triangles), glass-layer masses. The new kernel's arrays (velocities, spins,
forces, torques, FE velocity and acceleration, μ and μ_f) and its four returned figures must
equal the CSR kernel's bit for bit (the same sums in the same order), with and without a fine
group's acceleration and with the record pass; against μ = −S⁻¹ g solved densely
(numpy.linalg.solve of S = D + G M⁻¹ Gᵀ) ≤ 2e-12 of each array's scale (the Woodbury test's
bound, S's condition; measured 2.9e-14 to 2.1e-13 here), the work ≤ 2e-14 of
Σ |(μ + μ_f,prev)(g − g_f)| (measured 3.6e-15), the mismatch left ≤ 2e-15 of the one removed
(measured 1.2e-16). A G of another pattern gives no arrays (the CSR kernel stays).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mca_fem.coupling import layer_kernels as lk
from mca_fem.coupling.constraint import VelocityConstraint
from mca_fem.coupling.layer import LayerMap
from mca_fem.coupling.layer_rows2d import arrays_2d, close_step_2d

N_AUTO, L, NODES = 60, 40, 75
NDOF = 2 * NODES


def _p1_layer(seed: int = 0) -> tuple[VelocityConstraint, dict, np.ndarray]:
    """A 2D VelocityConstraint with the P1 triangle's rows, Woodbury form, and the arrays."""
    rng = np.random.default_rng(seed)
    automata = np.sort(rng.choice(N_AUTO, L, replace=False))
    nodes = np.stack([rng.choice(NODES, 3, replace=False) for _ in range(L)])
    shape = rng.dirichlet(np.ones(3), L)
    half_grad = rng.uniform(-3e3, 3e3, (L, 3, 2))
    rows = np.repeat(np.arange(L), 3)
    ni = np.concatenate([rows * 2, rows * 2 + 1])
    nj = np.concatenate([nodes.ravel() * 2, nodes.ravel() * 2 + 1])
    N = sp.csr_matrix((np.tile(shape.ravel(), 2), (ni, nj)), shape=(2 * L, NDOF))
    R = sp.csr_matrix((np.concatenate([half_grad[:, :, 0].ravel(), -half_grad[:, :, 1].ravel()]),
                       (np.concatenate([rows, rows]),
                        np.concatenate([nodes.ravel() * 2 + 1, nodes.ravel() * 2]))),
                      shape=(L, NDOF))
    layer = LayerMap(automata, N, R, nodes, shape, half_grad)
    minv = 1.0 / rng.uniform(1e-6, 1e-5, NDOF)
    minv[rng.choice(NDOF, 10, replace=False)] = 0.0
    c = VelocityConstraint(layer, 1.0 / rng.uniform(1e-6, 1e-5, L),
                           1.0 / rng.uniform(1e-13, 1e-12, L), minv, 2, factor_form="woodbury")
    arrays = {"v": rng.normal(size=(N_AUTO, 2)), "om": rng.normal(size=(N_AUTO, 1)) * 1e3,
              "f": rng.normal(size=(N_AUTO, 2)) * 1e-2, "trq": rng.normal(size=(N_AUTO, 1)) * 1e-6,
              "vfe": rng.normal(size=NDOF), "afe": rng.normal(size=NDOF) * 1e6,
              "afine": rng.normal(size=NDOF) * 1e6}
    return c, arrays, rng.normal(size=c.n_rows) * 1e-9


def _run(kernel, c, a, mu_prev, h, fine):
    out = {k: v.copy() for k, v in a.items()}
    idx = np.asarray(c.layer.automata, np.int64)
    rhs, mus = np.empty((c.n_rows, 2)), np.empty((c.n_rows, 2))
    afine = out["afine"] if fine else np.zeros(0)
    regions = (idx, out["v"], out["om"], out["f"], out["trq"], out["vfe"], out["afe"], afine)
    arrays = c.rows2d_arrays if kernel is close_step_2d else c.woodbury_arrays
    res = kernel(*regions, *arrays, h[0], h[1], h[2], mu_prev, rhs,
                 np.empty((c.factor.own_order[5].size, 5)), mus, True)
    out["mu"], out["mu_f"] = mus[:, 0], mus[:, 1]
    return out, res


@pytest.mark.parametrize("fine", [False, True])
def test_rows2d_close_step_is_the_csr_kernel_bit_for_bit(fine):
    c, a, mu_prev = _p1_layer()
    assert c.factor.kind == "woodbury" and c.rows2d_arrays is not None
    assert (c.rows2d_arrays[0] < 0).any()  # dofs of infinite mass inside the layer's cells
    h = (2e-8, 4e-8, 2e-8)
    new, res_new = _run(close_step_2d, c, a, mu_prev, h, fine)
    old, res_old = _run(lk.close_step_woodbury, c, a, mu_prev, h, fine)
    for k in ("v", "om", "f", "trq", "vfe", "afe", "mu", "mu_f"):
        assert np.array_equal(new[k], old[k]), k
    assert res_new == res_old


@pytest.mark.parametrize("fine", [False, True])
def test_rows2d_close_step_is_the_dense_projection(fine):
    c, a, mu_prev = _p1_layer(seed=5)
    h_m, h_fe, h_fine = 2e-8, 4e-8, 2e-8
    G, idx = c.Gfe.toarray(), c.layer.automata
    z = np.concatenate([a["v"][idx].ravel(), a["om"][idx].ravel()])
    F = np.concatenate([a["f"][idx].ravel(), a["trq"][idx].ravel()])
    g = z - G @ a["vfe"]
    gf = h_m * c.inv_mca * F - G @ (h_fe * a["afe"] + (h_fine * a["afine"] if fine else 0.0))
    S = np.diag(c.inv_mca) + G @ np.diag(c.minv_fe) @ G.T
    mu, mu_f = -np.linalg.solve(S, np.column_stack([g, gf])).T
    ref = {"v": a["v"].copy(), "om": a["om"].copy(), "vfe": a["vfe"] - c.minv_fe * (G.T @ mu),
           "afe": a["afe"] - c.minv_fe * (G.T @ mu_f) / h_fe, "mu": mu, "mu_f": mu_f}
    dz = c.inv_mca * mu
    ref["v"][idx] += dz[:2 * L].reshape(L, 2)
    ref["om"][idx] += dz[2 * L:].reshape(L, 1)
    out, (work, gmax, _, after) = _run(close_step_2d, c, a, mu_prev, (h_m, h_fe, h_fine), fine)
    for k, r in ref.items():
        assert np.abs(out[k] - r).max() <= 2e-12 * np.abs(r).max(), k
    assert work == pytest.approx(float(np.dot(mu + mu_prev, g - gf)),
                                 abs=2e-14 * np.abs((mu + mu_prev) * (g - gf)).sum())
    assert after <= 2e-15 * gmax


def test_other_patterns_keep_the_csr_kernel():
    """Rows that are not one triangle's (random columns, as test_woodbury_close's layer; a 3D
    layer): no arrays."""
    c, _, _ = _p1_layer()
    G = sp.csr_matrix(c.Gfe)
    colpos = c.factor.own_order[4]
    assert arrays_2d(G.indptr, G.indices, G.data, colpos, L) is not None
    shuffled = G.indices.copy()
    shuffled[0], shuffled[1] = shuffled[1], shuffled[0]  # a row no longer sorted
    assert arrays_2d(G.indptr, shuffled, G.data, colpos, L) is None
    assert arrays_2d(G.indptr[: 2 * L + 1], G.indices, G.data, colpos, L) is None
