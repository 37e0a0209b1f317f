"""The set-up's and the growth rebuild's shortcuts give the model the full computation gives
(issues 14 and 17: the cost of building and rebuilding a coupled scene).

- the located cells kept on a mesh (:func:`mca_fem.coupling.cells.locate_cells`) are those a
  fresh search finds, and a caller's change of the returned array does not reach the next;
- the strain-free pair geometry computed once (:func:`mca_fem.coupling.consistency.
  pair_geometry`) gives the columns of each basis strain bit for bit;
- the Numba facet distance (:mod:`mca_fem.fem.facet_kernels`) against the NumPy rows it
  replaced (written out here): 2D bit for bit, 3D within 1e-12 relative;
- one OpenBLAS thread around the stable step's eigen-solve (:mod:`mca_fem.mca.blas_threads`)
  gives the closed-form limit of a spring chain and puts the thread counts back;
- the FE cell terms computed once give each basis strain's FE forces bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest


def _numpy_facet_distance(p: np.ndarray, xf: np.ndarray) -> np.ndarray:
    """The NumPy rows of the facet distance before the kernels (the reference)."""
    def seg(p, a, b):
        ab = b - a
        s = np.clip(np.einsum("kd,kd->k", p - a, ab) / np.einsum("kd,kd->k", ab, ab), 0.0, 1.0)
        return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)

    if xf.shape[1] == 2:
        return seg(p, xf[:, 0], xf[:, 1])
    a, b, c = xf[:, 0], xf[:, 1], xf[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    h = np.einsum("kd,kd->k", p - a, n)
    q = p - h[:, None] * n
    inside = np.ones(p.shape[0], bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("kd,kd->k", np.cross(v - u, q - u), n) >= 0
    edges = np.minimum.reduce([seg(p, a, b), seg(p, b, c), seg(p, c, a)])
    return np.where(inside, np.abs(h), edges)


@pytest.mark.parametrize("dim", [2, 3])
def test_facet_kernel_against_the_numpy_rows(dim):
    from mca_fem.fem.point_location import facet_distance

    rng = np.random.default_rng(3 + dim)
    k = 20_000
    p = rng.normal(size=(k, dim))
    xf = rng.normal(size=(k, dim, dim))
    xf[: k // 2] = p[: k // 2, None, :] + 0.1 * xf[: k // 2]  # many points inside a triangle
    ref = _numpy_facet_distance(p, xf)
    got = facet_distance(p, xf)
    if dim == 2:
        assert np.array_equal(got, ref)
    else:
        rel = np.abs(got - ref) / ref
        assert rel.max() < 1e-12, rel.max()


def _disc_mesh():
    from mpi4py import MPI

    import dolfinx.mesh as dm

    return dm.create_unit_square(MPI.COMM_SELF, 12, 9, dm.CellType.triangle)


def test_located_cells_kept_on_the_mesh_are_a_fresh_search():
    from mca_fem.coupling import cells as C

    mesh = _disc_mesh()
    rng = np.random.default_rng(5)
    pts = rng.random((500, 2)) * 1.2 - 0.1  # some outside the square
    pts[:12] = np.round(pts[:12] * 12) / 12  # on vertices and edges: the nudge decides
    first, score = C.locate_cells(mesh, pts, with_score=True)
    fresh = C.locate_cells(_disc_mesh(), pts)  # another mesh object: nothing kept
    assert np.array_equal(first, fresh)
    assert (first < 0).any() and (first >= 0).any()
    first[:] = -7  # a caller's change does not reach the kept result
    again, score2 = C.locate_cells(mesh, pts, with_score=True)
    assert np.array_equal(again, fresh) and np.array_equal(score, score2)
    moved = pts + 1e-3
    assert np.array_equal(C.locate_cells(mesh, moved), C.locate_cells(_disc_mesh(), moved))


def test_blas_one_thread_keeps_the_limit_and_the_counts(monkeypatch):
    import scipy.sparse as sp

    from mca_fem.mca import stable_step
    from mca_fem.mca.blas_threads import one_blas_thread
    from mca_fem.mca.stable_step import critical_time_step

    monkeypatch.setattr(stable_step, "ONE_THREAD_DOFS", 1)  # this small chain in one thread

    from mca_fem.mca import blas_threads

    before = [get() for _, get in blas_threads._thread_calls()]
    with one_blas_thread():
        inside = [get() for _, get in blas_threads._thread_calls()]
    assert inside and all(c == 1 for c in inside)
    assert [get() for _, get in blas_threads._thread_calls()] == before
    # a chain of 200 masses and springs fixed at both ends: λ_max = 2k/m (1 − cos(π n/(n+1)))
    n, k, m = 200, 3.0e6, 2.0e-3
    main = np.full(n, 2.0 * k)
    K = sp.diags([main, -k * np.ones(n - 1), -k * np.ones(n - 1)], [0, -1, 1], format="csr")
    lam = 2.0 * k / m * (1.0 - np.cos(np.pi * n / (n + 1)))
    dt = critical_time_step(K, np.full(n, m))
    assert abs(dt - 2.0 / np.sqrt(lam)) / dt < 1e-9


def test_pair_geometry_once_gives_the_same_columns():
    from mca_fem.coupling.consistency import affine_columns, linked_pairs, pair_geometry
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.state import initial_state
    from mca_fem.scene import glass

    lo, hi = [0.0, 0.0], [0.004, 0.002]
    model = build_model(fill_region("hex", 1e-4, box(lo, hi), lo, hi), glass(3e-3))
    pairs = linked_pairs(model, initial_state(model))
    geo = pair_geometry(model, pairs)
    for g in (np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 0.0]])):
        a, b = affine_columns(model, pairs, g), affine_columns(model, pairs, g, geo)
        for x, y in zip(a, b):
            assert (x != y).nnz == 0 and x.shape == y.shape


def test_fe_cell_terms_once_give_the_same_forces():
    import dolfinx.fem as fem

    from mca_fem.coupling import consistency as C

    mesh = _disc_mesh()
    space = fem.functionspace(mesh, ("Lagrange", 1))
    alpha = np.linspace(0.0, 1.0, space.dofmap.index_map.size_local)
    terms = C._fe_cell_terms(space, mesh, alpha)
    for g in C._basis(2):
        a = C._fe_forces(space, mesh, alpha, 3.0e10, 2.0e10, g)
        b = C._fe_forces(space, mesh, alpha, 3.0e10, 2.0e10, g, terms)
        assert np.array_equal(a, b) and np.abs(a).max() > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_simplex_distance_kernel_against_lapack_barycentrics(dim):
    """The Numba simplex distance (Cramer's rule) against the LAPACK barycentric coordinates
    and the NumPy facet rows: 0 inside, the nearest facet's distance outside, within 1e-12 of
    the cell size."""
    from mca_fem.fem.facet_kernels import simplex_distance_rows

    rng = np.random.default_rng(30 + dim)
    n = 5000
    cx = rng.normal(size=(n, dim + 1, dim))
    centre = cx.mean(axis=1)
    points = centre + rng.normal(size=(n, dim)) * 0.6
    J = np.transpose(cx[:, 1:] - cx[:, :1], (0, 2, 1))
    lam = np.linalg.solve(J, (points - cx[:, 0])[..., None])[..., 0]
    bary = np.column_stack([1.0 - lam.sum(axis=1), lam])
    faces = [[i for i in range(dim + 1) if i != k] for k in range(dim + 1)]
    ref = np.minimum.reduce([_numpy_facet_distance(points, cx[:, f]) for f in faces])
    ref[bary.min(axis=1) >= 0.0] = 0.0
    got = simplex_distance_rows(cx, points)
    assert (ref == 0).any() and (ref > 0).any()
    size = np.abs(cx - centre[:, None]).max(axis=(1, 2))
    assert np.all(np.abs(got - ref) <= 1e-12 * size)
