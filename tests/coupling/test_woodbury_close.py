"""The closing constraint step in the Woodbury form (issue #17,
:func:`mca_fem.coupling.layer_kernels.close_step_woodbury`) against a dense NumPy projection.

On a synthetic 3D layer (40 automata of 60, 240 rows, 150 FE dofs of which 10 have infinite
mass, a few G entries per row, masses of a glass layer's scale) and a 2D one (120 rows: the
kernel is the 2D layer's too where it is the cheaper, 2026-12-25b) the kernel's velocities,
forces, FE velocities and accelerations, multipliers and multiplier work are compared with
μ = −S⁻¹ g solved densely (numpy.linalg.solve of S = D + G M⁻¹ Gᵀ, an independent
factorisation) and the corrections M⁻¹ Gᵀ μ: relative difference ≤ 2e-12 of each array's
scale (measured 3D 9.8e-14, 2.0e-13 with a fine group's acceleration; 2D 4.8e-13, 4.1e-13:
S's condition), the work ≤ 2e-14 of Σ |(μ + μ_f,prev)(g − g_f)| (measured 1.0e-15–1.9e-15).
The projection is exact: the rows' mismatch after the correction ≤ 2e-15 of the mismatch
removed (measured 1.3e-16–1.6e-16; the corrected automata velocities are G of the corrected
FE velocities by construction, whatever the solve's round-off). Both with and without a fine
group's acceleration (element groups). Against the direct kernel ``close_step`` with the
factor of S on the same layer: ≤ 3e-14 (measured 3.1e-15 in 3D, 1.5e-15 in 2D).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mca_fem.coupling import layer_kernels as lk
from mca_fem.coupling.constraint import VelocityConstraint
from mca_fem.coupling.layer import LayerMap

N_AUTO, L, NDOF = 60, 40, 150


def _layer(seed: int = 0, dim: int = 3):
    """A VelocityConstraint on a random layer (``dim`` 3: 3 translation rows of 4 entries
    and 3 rotation rows of 8 per automaton, the P1 tetrahedron's; 2: 2 of 3 and 1 of 6, the
    triangle's) in the Woodbury form, and the regions' arrays."""
    rng = np.random.default_rng(seed)
    nrot = 1 if dim == 2 else 3
    automata = np.sort(rng.choice(N_AUTO, L, replace=False))

    def rows(n_rows: int, per: int) -> sp.csr_matrix:
        r = np.repeat(np.arange(n_rows), per)
        return sp.csr_matrix((rng.uniform(-1, 1, r.size), (r, rng.integers(0, NDOF, r.size))),
                             shape=(n_rows, NDOF))

    layer = LayerMap(automata, rows(dim * L, dim + 1), rows(nrot * L, 2 * (dim + 1)) * 3e3)
    inv_m = 1.0 / rng.uniform(1e-6, 1e-5, L)
    inv_j = 1.0 / rng.uniform(1e-13, 1e-12, L)
    minv = 1.0 / rng.uniform(1e-6, 1e-5, NDOF)
    minv[rng.choice(NDOF, 10, replace=False)] = 0.0
    c = VelocityConstraint(layer, inv_m, inv_j, minv, dim, factor_form="woodbury")
    arrays = {"v": rng.normal(size=(N_AUTO, dim)), "om": rng.normal(size=(N_AUTO, nrot)) * 1e3,
              "f": rng.normal(size=(N_AUTO, dim)) * 1e-2,
              "trq": rng.normal(size=(N_AUTO, nrot)) * 1e-6,
              "vfe": rng.normal(size=NDOF) * (minv > 0), "afe": rng.normal(size=NDOF) * 1e6,
              "afine": rng.normal(size=NDOF) * 1e6}
    return c, arrays, rng.normal(size=c.n_rows) * 1e-9


def _reference(c: VelocityConstraint, a: dict, mu_prev, h_m, h_fe, h_fine, fine: bool):
    """The dense projection: (new arrays, μ, μ_f, work, g, g_f)."""
    G = c.Gfe.toarray()
    idx = c.layer.automata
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


def _run(kernel: str, c: VelocityConstraint, a: dict, mu_prev, h_m, h_fe, h_fine, fine):
    out = {k: v.copy() for k, v in a.items()}
    idx = np.asarray(c.layer.automata, np.int64)
    n = c.n_rows
    rhs, y, mus = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    afine = out["afine"] if fine else np.zeros(0)
    regions = (idx, out["v"], out["om"], out["f"], out["trq"], out["vfe"], out["afe"], afine)
    if kernel == "woodbury":
        wb = c.woodbury_arrays
        res = lk.close_step_woodbury(*regions, *wb, h_m, h_fe, h_fine, mu_prev, rhs,
                                     np.empty((wb[5].size, 5)), mus, True)
    else:
        res = lk.close_step(*regions, *c.kernel_arrays, h_m, h_fe, h_fine, mu_prev,
                            *c.factor.arrays, rhs, y, mus, True)
    return out, mus, res


def _rel(x, ref) -> float:
    return float(np.abs(x - ref).max() / np.abs(ref).max())


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("fine", [False, True])
def test_woodbury_close_step_is_the_dense_projection(fine, dim):
    c, a, mu_prev = _layer(dim=dim)
    assert c.factor.kind == "woodbury"
    h_m, h_fe, h_fine = 2e-8, 4e-8, 2e-8
    ref, mu, mu_f, work, g, gf = _reference(c, a, mu_prev, h_m, h_fe, h_fine, fine)
    out, mus, (w, gmax, hmax, after) = _run("woodbury", c, a, mu_prev, h_m, h_fe, h_fine, fine)
    for k in ("v", "om", "f", "trq", "vfe", "afe"):
        assert _rel(out[k], ref[k]) <= 2e-12, k
    assert _rel(mus[:, 0], mu) <= 2e-12
    assert _rel(mus[:, 1], mu_f) <= 2e-12
    assert abs(w - work) <= 2e-14 * np.abs((mu + mu_prev) * (g - gf)).sum()
    assert gmax == pytest.approx(np.abs(g).max(), rel=1e-14)
    assert hmax == pytest.approx(np.abs(g - gf).max(), rel=1e-14)
    assert after <= 2e-15 * gmax


@pytest.mark.parametrize("dim", [2, 3])
def test_woodbury_close_step_matches_the_direct_kernel(dim):
    c, a, mu_prev = _layer(seed=3, dim=dim)
    h = 3e-8
    wood, mw, rw = _run("woodbury", c, a, mu_prev, h, h, 0.0, False)
    d = VelocityConstraint(c.layer, c.inv_mca[:dim * L:dim],
                           c.inv_mca[dim * L::a["om"].shape[1]], c.minv_fe, dim,
                           factor_form="direct")
    assert d.factor.kind == "direct"
    base, mb, rb = _run("direct", d, a, mu_prev, h, h, 0.0, False)
    for k in ("v", "om", "f", "trq", "vfe", "afe"):
        assert _rel(wood[k], base[k]) <= 3e-14, k
    assert _rel(mw, mb) <= 3e-14
    assert rw[0] == pytest.approx(rb[0], rel=3e-14)


def test_direct_factor_has_no_woodbury_arrays():
    """A row of infinite mass (an automaton under a kinematic condition): no Woodbury form,
    the coupled step keeps the direct kernel."""
    c, _, _ = _layer()
    inv_m = 1.0 / np.full(L, 1e-5)
    inv_m[0] = 0.0
    d = VelocityConstraint(c.layer, inv_m, np.full(L, 1e12), c.minv_fe, 3)
    assert d.factor.kind == "direct" and d.woodbury_arrays is None
