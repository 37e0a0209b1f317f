"""The 3D closing step in one pass per side (:func:`mca_fem.coupling.layer_p1_3d.close_step_3d`,
issue #17): the same floating-point operations as ``layer_p1.close_step_p1``, so every array
and every returned figure equal to it bit for bit (exact equality), on the random 3D layer of
tests/coupling/test_p1_close.py (60 automata in a unit box of tetrahedra, 6 FE dofs of
infinite mass among the rows, so the extra work-array rows of dofs outside K are exercised),
with and without the fine group's acceleration and with the mismatch record. That kernel is
checked against the dense projection there (≤ 5e-14), so this one is too. Also: the coupled
step takes it in 3D, and a coupled 3D block stepped through it equals the same block stepped
through ``close_step_p1`` bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.coupling import layer_p1, layer_p1_3d
from test_p1_close import _layer


def _both(c, a, mu_prev, h_m, h_fe, h_fine, fine):
    idx = np.asarray(c.layer.automata, np.int64)
    n = c.n_rows
    p1 = layer_p1.kernel_arrays(c.layer, c.factor.own_order, c.inv_mca, c.dim)
    outs = []
    for kernel in ("p1", "3d"):
        o = {k: v.copy() for k, v in a.items()}
        afine = o["afine"] if fine else np.zeros(0)
        regions = (idx, o["v"], o["om"], o["f"], o["trq"], o["vfe"], o["afe"], afine)
        rhs = np.empty((n, 2))
        if kernel == "p1":
            mus = np.empty((n, 2))
            res = layer_p1.close_step_p1(*regions, *p1, h_m, h_fe, h_fine, mu_prev, rhs,
                                         np.empty((p1[5].size, 5)), mus, True)
            mu_f = mus[:, 1].copy()
        else:
            p3 = layer_p1_3d.arrays_3d(p1, c.L)
            mu_f = mu_prev.copy()  # replaced in place
            res = layer_p1_3d.close_step_3d(*regions, *p3, h_m, h_fe, h_fine, mu_f, rhs,
                                            np.empty((p3[5].size, 5)), True)
        outs.append((o, mu_f, res, rhs))
    return outs


@pytest.mark.parametrize("fine", [False, True])
@pytest.mark.parametrize("seed", [0, 3])
def test_3d_kernel_is_the_p1_kernel_bit_for_bit(fine, seed):
    c, a, mu_prev = _layer(3, seed)
    assert c.p1_3d_arrays is not None  # the coupled step's kernel in 3D
    p3 = c.p1_3d_arrays
    assert p3[5].size > p3[6]  # dofs of infinite mass in the cells: rows after K's
    (o1, m1, r1, rhs1), (o2, m2, r2, rhs2) = _both(c, a, mu_prev, 2e-8, 4e-8, 2e-8, fine)
    for k in ("v", "om", "f", "trq", "vfe", "afe"):
        assert np.array_equal(o1[k], o2[k]), k
    assert np.array_equal(m1, m2)
    assert np.array_equal(rhs1, rhs2)
    assert r1 == r2  # work, max |g|, max |g - g_f|, max |g_after|
    assert r1[3] > 0.0 and r1[3] <= 2e-15 * r1[1]


def test_2d_layer_has_no_3d_arrays():
    c, _, _ = _layer(2)
    assert c.p1_3d_arrays is None


def test_coupled_block_steps_the_same_through_both_kernels(monkeypatch):
    """The quick 3D block of ``bench coupling`` (sphere over a glass block, coupled), 6 FE
    steps through each kernel: positions, velocities and the FE state equal bit for bit."""
    import tempfile
    import warnings
    from pathlib import Path

    from mca_fem.bench.coupling3d import sphere_block
    from mca_fem.coupled_run import build_coupled
    from mca_fem.coupling.constraint import VelocityConstraint
    from mca_fem.fem.geometry import load

    def run():
        sc = sphere_block("quick")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cs = build_coupled(sc, load(sc.geometry), Path(tempfile.mkdtemp(prefix="p3d-")))
        co = cs.coupler.coupled
        rng = np.random.default_rng(7)  # a moving layer: velocities at random, then projected
        co.mca.state.v[:] += rng.normal(scale=0.1, size=co.mca.state.v.shape)
        co.fe.state.v.x.array[:] += rng.normal(scale=0.1, size=co.fe.state.v.x.array.shape)
        cs.coupler.initialise()
        cs.coupler.step(6)
        return (co.mca.state.x.copy(), co.mca.state.v.copy(), co.mca.state.om.copy(),
                co.fe.state.u.x.array.copy(), co.fe.state.v.x.array.copy())

    new = run()
    monkeypatch.setattr(VelocityConstraint, "p1_3d_arrays", property(lambda self: None))
    old = run()
    for a, b in zip(new, old):
        assert np.array_equal(a, b)
    assert np.abs(new[1]).max() > 0.0
