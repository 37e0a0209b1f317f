"""The vectorised side rows of the 3D side pass (kernels3d._fast_row) against the general rows.

1. Forces after one increment from the unstressed FCC block with small rotations (1e-4 rad, the
   fast rows' range) against the independent NumPy law of test_kernel_reference: within 5e-13
   of the largest force and torque (round-off; measured 5.5e-14, 6.6e-14).
2. On a stressed cube (20 excited steps) with one automaton turned by 0.05 rad (its row and its
   neighbours' leave the series' range): the side pass with the fast rows against the same pass
   forced through the general rows (a yield stress never reached sends every row there): both
   kinds of row occur, the tractions, moments and directions are the same bits, the stress the
   same to round-off.
3. The side pass's vectorised slot geometry (one task of CHUNK rows, surface rows with free
   slots) against NumPy's n = d/r, r, e and against the scalar geometry of a wider stride: the
   same bits; its ebar that of mean_strain, bit for bit.
"""

import importlib.util
from pathlib import Path

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca import kernels3d as K
from mca_fem.mca import params as P
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

_spec = importlib.util.spec_from_file_location(
    "kernel_reference", Path(__file__).with_name("test_kernel_reference.py"))
REF = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(REF)


def test_fast_rows_match_numpy_reference():
    model = block("fcc", (3, 3, 3), 1e-3, REF.MAT, c_moment=REF.C_MOMENT)
    rng = np.random.default_rng(11)
    u = 1e-3 * model.packing.radius * rng.standard_normal((model.n, 3))
    th = 1e-4 * rng.standard_normal((model.n, 3))
    f_ref, t_ref = REF.reference_forces(model, model.x0 + u, th)
    f, t = REF.kernel_forces(model, np.concatenate([u.ravel(), th.ravel()]))
    f_err = np.abs(f - f_ref).max() / np.abs(f_ref).max()
    t_err = np.abs(t - t_ref).max() / np.abs(t_ref).max()
    print(f"force error {f_err:.1e}, torque error {t_err:.1e}")
    assert f_err <= 5e-13  # measured 5.5e-14
    assert t_err <= 5e-13  # measured 6.6e-14


def _side_args(solver, mat, epl, gpl, dq):
    s, m = solver.state, solver.model
    return (s.x, s.rot, s.rot_prev, m.rad, m.vol, m.mid, mat, s.nbr, s.st, s.r0, epl, gpl, s.tau,
            s.mom, s.nprev, m.capacity, m.packing.contact_area, m.packing.n_c, s.ebar, s.back,
            s.eps_p, s.sig, s.sig_m, s.sig_eq, s.w_plastic, s.w_friction, dq, False)


def _fast_rows(solver, dq) -> np.ndarray:
    """Which rows _fast_row takes (on a copy of the slot state: a taken row writes it)."""
    s, m = solver.state, solver.model
    cap, n = m.capacity, m.n
    K._dq_rows(s.rot, s.rot_prev, dq, 0, n)
    geo = np.empty((8, n * cap + K.SIMD_SLOTS))  # one task of all rows: the scalar geometry
    ebar = np.empty(n)
    K._geometry_rows(0, n, s.x, s.nbr, s.st, s.r0, cap, m.packing.n_c, ebar, geo)
    tau, mom, nprev = s.tau.copy(), s.mom.copy(), s.nprev.copy()
    sig, sig_m, sig_eq = s.sig.copy(), s.sig_m.copy(), s.sig_eq.copy()
    buf = np.empty(K._NF * K.SIMD_SLOTS)
    return np.array([_one(i, solver, geo, dq, tau, mom, nprev, sig, sig_m, sig_eq, ebar, buf)
                     for i in range(n)])


def _one(i, solver, geo, dq, tau, mom, nprev, sig, sig_m, sig_eq, ebar, buf) -> bool:
    s, m = solver.state, solver.model
    return K._fast_row(i, m.rad, m.vol, m.mid, m.mat, s.nbr, s.st, s.r0, s.epl, tau, mom, nprev,
                       m.capacity, m.packing.contact_area, ebar, sig, sig_m, sig_eq, dq, geo,
                       i * m.capacity, buf)


def test_fast_rows_equal_general_rows():
    model = block("fcc", (4, 4, 4), 1e-3, Material(E=190e9, nu=0.3, rho=8000.0))
    solver = MCASolver(model)
    rng = np.random.default_rng(3)
    c_p = model.materials[0].c_p
    solver.state.v[:] = 1e-5 * c_p * rng.standard_normal(solver.state.v.shape)
    solver.state.om[:] = 1e-5 * c_p / 1e-3 * rng.standard_normal(solver.state.om.shape)
    solver.step(20)
    s, n, cap = solver.state, model.n, model.capacity
    turned = int(np.argmin(np.linalg.norm(model.x0 - model.x0.mean(0), axis=1)))  # interior
    s.rot_prev[:] = s.rot
    h = 0.5 * 0.05  # half angle of a 0.05 rad turn about z
    qw, qz = np.cos(h), np.sin(h)
    w, x, y, z = s.rot[turned].copy()
    s.rot[turned] = [qw * w - qz * z, qw * x - qz * y, qw * y + qz * x, qw * z + qz * w]
    dq = np.zeros((n, K.DQ_FIELDS))
    fast = _fast_rows(solver, dq)
    print(f"fast rows {fast.sum()} of {n}")
    assert not fast[turned]
    assert 0.5 * n < fast.sum() < n
    keep = {k: getattr(s, k).copy() for k in ("tau", "mom", "nprev", "sig", "ebar")}
    K.update_sides(*_side_args(solver, model.mat, s.epl, s.gpl, dq))
    got = {k: getattr(s, k).copy() for k in keep}
    for k, v in keep.items():
        getattr(s, k)[:] = v
    mat = model.mat.copy()
    mat[:, P.YIELD] = 1e300  # never reached: every row through _update_row, no plastic strain
    K.update_sides(*_side_args(solver, mat, np.zeros(n * cap), np.zeros((n * cap, 3)), dq))
    for k in ("tau", "mom", "nprev", "ebar"):
        assert np.array_equal(got[k], getattr(s, k)), k
    sig_err = np.abs(got["sig"] - s.sig).max() / np.abs(s.sig).max()
    print(f"stress difference {sig_err:.1e}")
    assert sig_err <= 1.5e-17  # measured 1.5e-18 (an FMA more or less per summand)


def test_vector_geometry_equals_numpy_and_scalar():
    model = block("fcc", (5, 5, 5), 1e-3, Material(E=190e9, nu=0.3, rho=8000.0))
    solver = MCASolver(model)
    rng = np.random.default_rng(5)
    solver.state.v[:] = 1e-5 * model.materials[0].c_p * rng.standard_normal(solver.state.v.shape)
    solver.step(10)
    s, n, cap = solver.state, model.n, model.capacity
    assert cap <= K.SIMD_SLOTS and n > 2 * K.CHUNK
    i0, i1 = K.CHUNK, 2 * K.CHUNK  # a task in the middle
    ebar_ref = np.empty(n)
    K.mean_strain(s.x, s.nbr, s.st, s.r0, cap, model.packing.n_c, ebar_ref)
    geos = []
    for stride in (K.GEO_STRIDE, K.GEO_STRIDE + 8):  # the vector loop, the scalar one
        geo = np.full((8, stride), np.nan)
        ebar = np.zeros(n)
        K._geometry_rows(i0, i1, s.x, s.nbr, s.st, s.r0, cap, model.packing.n_c, ebar, geo)
        assert np.array_equal(ebar[i0:i1], ebar_ref[i0:i1])
        geos.append(geo)
    k = np.arange(i0 * cap, i1 * cap)
    used = s.st[k] != P.FREE
    assert 0 < (~used).sum()  # surface rows: free slots among the task's
    rows = k // cap
    d = s.x[s.nbr[k[used]]] - s.x[rows[used]]
    r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    ref = np.vstack([d[:, 0] / r, d[:, 1] / r, d[:, 2] / r, r, (r - s.r0[k[used]]) / s.r0[k[used]]])
    c = (k - i0 * cap)[used]
    for geo in geos:
        assert np.array_equal(geo[:5, c], ref)
