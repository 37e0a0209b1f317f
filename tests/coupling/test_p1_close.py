"""The Woodbury closing step with G read from the layer's P1 cells
(:func:`mca_fem.coupling.layer_p1.close_step_p1`, issue #17, 3D block).

A layer map built by :func:`mca_fem.coupling.layer.build_layer_map` on a dolfinx mesh (a
unit box of 3 × 3 × 3 × 6 tetrahedra, 60 points at random in it; 2D: a 5 × 5 square of
triangles, 40 points), so N and R are the P1 shape values and half curls of the cells that
hold the points, and the kernel reads them from the cell form. Compared with the dense
projection μ = −S⁻¹ g (numpy.linalg.solve of S = D + G M⁻¹ Gᵀ, an independent factorisation)
and its corrections M⁻¹ Gᵀ μ, the same reference as tests/coupling/test_woodbury_close.py:
relative difference ≤ 5e-14 of each array's scale (measured 5.0e-16–4.3e-15 in 2D and 3D),
the multipliers' work ≤ 1e-14 of Σ |(μ + μ_f,prev)(g − g_f)| (measured 1.6e-16–1.2e-15); the
rows' mismatch after the correction ≤ 2e-15 of the mismatch removed (measured 1.1e-16–1.4e-16).
Against the CSR kernel ``close_step_woodbury`` on the same layer (the same operations summed
in another order): ≤ 5e-15 (measured 5.0e-16 in 3D, 2.9e-16 in 2D). The supernodal sweeps
against a sparse direct solve of K: ≤ 5e-15 (measured 3.5e-16; 105 supernodes on 159 dofs).
Dofs of infinite mass (a few FE dofs with M⁻¹ = 0) are in the rows, as next to a support.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx.fem as dfem
import dolfinx.mesh as dmesh

from mca_fem.coupling import layer_kernels as lk
from mca_fem.coupling import layer_p1
from mca_fem.coupling.constraint import VelocityConstraint
from mca_fem.coupling.layer import LayerMap, build_layer_map, locate_cells


class _P1:
    """The parts of an FE model the layer map reads (a P1 vector space on ``mesh``)."""

    degree = 1

    def __init__(self, mesh):
        self.mesh = mesh
        self.V = dfem.functionspace(mesh, ("Lagrange", 1, (mesh.topology.dim,)))


def _layer(dim: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    if dim == 3:
        mesh = dmesh.create_unit_cube(MPI.COMM_SELF, 3, 3, 3)
        n_auto, L = 80, 60
    else:
        mesh = dmesh.create_unit_square(MPI.COMM_SELF, 5, 5)
        n_auto, L = 60, 40
    nrot = 1 if dim == 2 else 3
    fe = _P1(mesh)
    pts = rng.uniform(0.02, 0.98, (L, dim))
    automata = np.sort(rng.choice(n_auto, L, replace=False))
    cells = locate_cells(mesh, pts)
    assert np.all(cells >= 0)
    layer = build_layer_map(fe, pts, automata, cells)
    ndof = layer.N.shape[1]
    inv_m = 1.0 / rng.uniform(1e-6, 1e-5, L)
    inv_j = 1.0 / rng.uniform(1e-13, 1e-12, L)
    minv = 1.0 / rng.uniform(1e-6, 1e-5, ndof)
    minv[rng.choice(ndof, 6, replace=False)] = 0.0
    c = VelocityConstraint(layer, inv_m, inv_j, minv, dim, factor_form="woodbury")
    a = {"v": rng.normal(size=(n_auto, dim)), "om": rng.normal(size=(n_auto, nrot)) * 10,
         "f": rng.normal(size=(n_auto, dim)) * 1e-2,
         "trq": rng.normal(size=(n_auto, nrot)) * 1e-6,
         "vfe": rng.normal(size=ndof) * (minv > 0), "afe": rng.normal(size=ndof) * 1e6,
         "afine": rng.normal(size=ndof) * 1e6}
    return c, a, rng.normal(size=c.n_rows) * 1e-9


def _reference(c, a, mu_prev, h_m, h_fe, h_fine, fine):
    G = c.Gfe.toarray()
    idx, L = c.layer.automata, c.L
    z = np.concatenate([a["v"][idx].ravel(), a["om"][idx].ravel()])
    F = np.concatenate([a["f"][idx].ravel(), a["trq"][idx].ravel()])
    acc = h_fe * a["afe"] + (h_fine * a["afine"] if fine else 0.0)
    g = z - G @ a["vfe"]
    gf = h_m * c.inv_mca * F - G @ acc
    S = np.diag(c.inv_mca) + G @ np.diag(c.minv_fe) @ G.T
    mu, mu_f = -np.linalg.solve(S, np.column_stack([g, gf])).T
    out = {k: v.copy() for k, v in a.items()}
    dim, nrot = a["v"].shape[1], a["om"].shape[1]
    dz, n = c.inv_mca * mu, dim * L
    out["v"][idx] += dz[:n].reshape(L, dim)
    out["om"][idx] += dz[n:].reshape(L, nrot)
    out["f"][idx] += mu_f[:n].reshape(L, dim) / h_m
    out["trq"][idx] += mu_f[n:].reshape(L, nrot) / h_m
    out["vfe"] -= c.minv_fe * (G.T @ mu)
    out["afe"] -= c.minv_fe * (G.T @ mu_f) / h_fe
    return out, mu, mu_f, float(np.dot(mu + mu_prev, g - gf)), g, gf


def _run(kernel, c, a, mu_prev, h_m, h_fe, h_fine, fine):
    out = {k: v.copy() for k, v in a.items()}
    idx = np.asarray(c.layer.automata, np.int64)
    n = c.n_rows
    rhs, mus = np.empty((n, 2)), np.empty((n, 2))
    afine = out["afine"] if fine else np.zeros(0)
    regions = (idx, out["v"], out["om"], out["f"], out["trq"], out["vfe"], out["afe"], afine)
    arrays = (layer_p1.kernel_arrays(c.layer, c.factor.own_order, c.inv_mca, c.dim)
              if kernel == "p1" else c.woodbury_arrays)
    work = np.empty((arrays[5].size, 5))
    fn = layer_p1.close_step_p1 if kernel == "p1" else lk.close_step_woodbury
    res = fn(*regions, *arrays, h_m, h_fe, h_fine, mu_prev, rhs, work, mus, True)
    return out, mus, res


def _rel(x, ref) -> float:
    return float(np.abs(x - ref).max() / np.abs(ref).max())


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("fine", [False, True])
def test_p1_close_step_is_the_dense_projection(fine, dim):
    c, a, mu_prev = _layer(dim)
    assert (c.p1_arrays is not None) == (dim == 3)  # the coupled step takes it in 3D only
    h_m, h_fe, h_fine = 2e-8, 4e-8, 2e-8
    ref, mu, mu_f, work, g, gf = _reference(c, a, mu_prev, h_m, h_fe, h_fine, fine)
    out, mus, (w, gmax, hmax, after) = _run("p1", c, a, mu_prev, h_m, h_fe, h_fine, fine)
    for k in ("v", "om", "f", "trq", "vfe", "afe"):
        assert _rel(out[k], ref[k]) <= 5e-14, k
    assert _rel(mus[:, 0], mu) <= 5e-14
    assert _rel(mus[:, 1], mu_f) <= 5e-14
    assert abs(w - work) <= 1e-14 * np.abs((mu + mu_prev) * (g - gf)).sum()
    assert gmax == pytest.approx(np.abs(g).max(), rel=1e-13)
    assert hmax == pytest.approx(np.abs(g - gf).max(), rel=1e-13)
    assert after <= 2e-15 * gmax


@pytest.mark.parametrize("dim", [2, 3])
def test_p1_close_step_matches_the_csr_kernel(dim):
    c, a, mu_prev = _layer(dim, seed=3)
    h = 3e-8
    p1, m1, r1 = _run("p1", c, a, mu_prev, h, h, 0.0, False)
    wb, m2, r2 = _run("woodbury", c, a, mu_prev, h, h, 0.0, False)
    for k in ("v", "om", "f", "trq", "vfe", "afe"):
        assert _rel(p1[k], wb[k]) <= 5e-15, k
    assert _rel(m1, m2) <= 5e-15
    assert r1[0] == pytest.approx(r2[0], rel=5e-14)


def test_cell_form_is_refused_where_it_is_not_g():
    """A map whose cell data do not give its matrices (here: shape values changed), or a map
    built from its matrices only, keeps the CSR kernel."""
    c, _, _ = _layer(3)
    lm = c.layer
    bad = LayerMap(lm.automata, lm.N, lm.R, lm.nodes, lm.shape * 1.001, lm.half_grad)
    colpos = c.factor.own_order[4]
    assert layer_p1.cell_form(bad, colpos, 3) is None
    assert layer_p1.cell_form(LayerMap(lm.automata, lm.N, lm.R), colpos, 3) is None
    assert layer_p1.cell_form(lm, colpos, 3) is not None


def test_supernodal_sweeps_solve_k():
    """The supernodal sweeps against a sparse direct solve of K = M + Gᵀ D⁻¹ G (the 3D
    layer's; 105 supernodes on 159 dofs, the largest 38 columns): relative 5e-15 (measured
    3.5e-16)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    c, _, _ = _layer(3, seed=5)
    Lp, Li, Lx, dinv, colpos, cols = c.factor.own_order
    Gf = c.Gfe[:, cols].tocsr()
    K = sp.diags(1.0 / c.minv_fe[cols]) + Gf.T @ sp.diags(1.0 / c.inv_mca) @ Gf
    sn = layer_p1.supernodal(Lp, Li, Lx)
    assert sn[0].size - 1 < cols.size  # some supernodes of several columns
    b = np.random.default_rng(1).normal(size=(cols.size, 2))
    w = np.zeros((cols.size, 5))
    w[:, :2] = b
    layer_p1.sweeps_supernodal(*sn, dinv, w)
    ref = spla.spsolve(K.tocsc(), b)
    assert _rel(w[:, :2], ref) <= 5e-15

