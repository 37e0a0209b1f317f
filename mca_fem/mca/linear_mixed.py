"""The linearised elastic MCA law of a body of several materials (the stiffness whose
eigen-solve gives such a body's stable step).

Each term of :mod:`mca_fem.mca.linear` takes the constants the kernels
(:mod:`mca_fem.mca.kernels2d`, :mod:`mca_fem.mca.kernels3d`) give a pair of automata of materials
a and b (equal radii, so each side's arm is r):

* normal pair term: each side's stress 2 G e, the pair force the mean of the two sides, so
  G_n = (G_a + G_b) / 2;
* shear (slip) term: the sides' traction per unit slip 2 G_a G_b / ((r0 − q0) G_a + q0 G_b)
  with q0 = r0 / 2 (two springs in series), so G_t = 2 G_a G_b / (G_a + G_b);
* moment term: each side's k_m = c_moment G r, the pair moment the mean of the two sides, so
  G_m = (G_a + G_b) / 2;
* mean-strain term: ½ dim² λ_i V0 ē_i² with the automaton's own λ.

The pair terms are assembled here; the mean-strain term is taken from
:mod:`mca_fem.mca.linear` itself (its ē_i, whatever weights it gives an automaton's pairs),
material by material: the automata of material a with their whole stars, each pair to
another material ending at a copy of its far automaton (a "ghost" with that one pair, whose
own term, (e_p / N_c)², is taken off again), the difference of the law at λ = 1 and λ = 0
(G = 1 both). For one material every constant is that material's, so the stiffness equals
:func:`mca_fem.mca.linear.linear_stiffness` (to round-off).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mca_fem.materials import Material
from mca_fem.mca.linear import linear_stiffness, n_rot, stiffness_operator
from mca_fem.mca.packing import Packing, PackingGeometry

__all__ = ["mixed_stiffness", "pair_constants"]

_LAM1 = Material(E=2.5, nu=0.25, rho=1.0)  # G = 1 Pa, lambda = 1 Pa
_LAM0 = Material(E=2.0, nu=0.0, rho=1.0)  # G = 1 Pa, lambda = 0


def _coo(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape) -> sp.csr_matrix:
    return sp.csr_matrix((np.ravel(vals), (np.ravel(rows), np.ravel(cols))), shape=shape)


def _operators(x: np.ndarray, pr: np.ndarray, geo: PackingGeometry):
    """The strain operators (each (rows, ndof) CSR) of the three pair terms, in the dof ordering
    of :mod:`mca_fem.mca.linear`: pair strains e_p = n·(u_j − u_i)/r0 (P rows), slips l_t (P
    rows in 2D, 3P in 3D), relative rotations θ_j − θ_i (n_rot·P rows)."""
    n, dim = x.shape
    nr, p = n_rot(dim), pr.shape[0]
    ndof = n * (dim + nr)
    r, r0 = geo.radius, 2.0 * geo.radius
    d = x[pr[:, 1]] - x[pr[:, 0]]
    dist = np.linalg.norm(d, axis=1)
    bad = np.flatnonzero(np.abs(dist - r0) > 1e-6 * r0)
    if bad.size:
        raise ValueError(f"pairs must be nearest neighbours at distance 2r = {r0:g} m; pair "
                         f"{int(bad[0])} is {dist[bad[0]]:g} m apart")
    nv = d / dist[:, None]
    ui = pr[:, :1] * dim + np.arange(dim)  # (P, dim) translation dofs
    uj = pr[:, 1:] * dim + np.arange(dim)
    ti = n * dim + pr[:, :1] * nr + np.arange(nr)  # (P, nr) rotation dofs
    tj = n * dim + pr[:, 1:] * nr + np.arange(nr)
    row = np.arange(p)[:, None]
    strain = _coo(np.hstack([row] * (2 * dim)), np.hstack([ui, uj]),
                  np.hstack([-nv / r0, nv / r0]), (p, ndof))
    if dim == 2:
        t = np.stack([-nv[:, 1], nv[:, 0]], axis=1)
        slip = _coo(np.hstack([row] * 6), np.hstack([ui, uj, ti, tj]),
                    np.hstack([-t, t, np.full((p, 1), -r), np.full((p, 1), -r)]), (p, ndof))
    else:
        ptan = np.eye(3)[None] - nv[:, :, None] * nv[:, None, :]  # (P, 3, 3)
        cross = np.zeros((p, 3, 3))  # [n]x: -r (theta x n) = r [n]x theta
        cross[:, 0, 1], cross[:, 0, 2] = -nv[:, 2], nv[:, 1]
        cross[:, 1, 0], cross[:, 1, 2] = nv[:, 2], -nv[:, 0]
        cross[:, 2, 0], cross[:, 2, 1] = -nv[:, 1], nv[:, 0]
        rows3 = np.broadcast_to((3 * row)[:, :, None] + np.arange(3)[None, :, None], (p, 3, 3))
        blocks = [(ui, -ptan), (uj, ptan), (ti, r * cross), (tj, r * cross)]
        slip = sum(_coo(rows3, np.broadcast_to(c[:, None, :], (p, 3, 3)), v, (3 * p, ndof))
                   for c, v in blocks)
    rrow = nr * row + np.arange(nr)
    rel = _coo(np.hstack([rrow, rrow]), np.hstack([ti, tj]),
               np.hstack([-np.ones((p, nr)), np.ones((p, nr))]), (nr * p, ndof))
    return strain, slip, rel, ndof


def _mean_term(x: np.ndarray, pr: np.ndarray, geo: PackingGeometry, lam: np.ndarray,
               matrix_free: bool):
    """Σ_i dim² λ_i V0 ∇ē_i ∇ē_iᵀ (ndof, ndof): the mean-strain term with each automaton's λ,
    ē_i as :mod:`mca_fem.mca.linear` defines it (module docstring); a CSR matrix or a
    LinearOperator."""
    n, dim = x.shape
    nd = dim + n_rot(dim)
    build = stiffness_operator if matrix_free else linear_stiffness
    parts = []
    for value in np.unique(lam):
        if value == 0.0:
            continue
        inside = lam == value
        touch = inside[pr[:, 0]] | inside[pr[:, 1]]
        sub = pr[touch].copy()
        out = ~inside[sub]  # the pair ends in another material: each to its own ghost
        far = sub[out]
        ghosts = n + np.arange(far.size)
        sub[out] = ghosts
        pts = np.vstack([x, x[far]])
        m = n + far.size
        of = np.concatenate([np.arange(n), far])  # the automaton each one stands for
        cols = np.concatenate([of[:, None] * dim + np.arange(dim),
                               n * dim + of[:, None] * n_rot(dim) + np.arange(n_rot(dim))],
                              axis=None)
        rows = np.concatenate([np.arange(m * dim), m * dim + np.arange(m * n_rot(dim))])
        lift = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(m * nd, n * nd))
        k1, k0 = (build(pts, sub, geo, mat, 0.0) for mat in (_LAM1, _LAM0))
        gp = sub[out.any(axis=1)]  # the ghosts' own pairs: their term (e_p / N_c)^2 taken off
        strain = _operators(pts, gp, geo)[0] if gp.size else None
        w_g = geo.dim**2 * geo.cell_volume / geo.n_c**2
        parts.append((float(value), lift, k1, k0, strain, w_g))
    if matrix_free:
        def matvec(v: np.ndarray) -> np.ndarray:
            v = np.ravel(v)
            acc = np.zeros(n * nd)
            for value, lift, k1, k0, strain, w_g in parts:
                z = lift @ v
                y = k1 @ z - k0 @ z
                if strain is not None:
                    y = y - w_g * (strain.T @ (strain @ z))
                acc += value * (lift.T @ y)
            return acc

        return spla.LinearOperator((n * nd, n * nd), matvec=matvec, rmatvec=matvec,
                                   dtype=np.float64)
    total = sp.csr_matrix((n * nd, n * nd))
    for value, lift, k1, k0, strain, w_g in parts:
        d = k1 - k0
        if strain is not None:
            d = d - w_g * (strain.T @ strain)
        total = total + value * (lift.T @ d @ lift)
    return total


def pair_constants(g_i: np.ndarray, g_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pair's normal (and moment) shear modulus (G_i + G_j)/2 and its slip modulus
    2 G_i G_j / (G_i + G_j), both (P,) [Pa], from the two sides' G (P,) [Pa]."""
    g_i = np.asarray(g_i, dtype=np.float64)
    g_j = np.asarray(g_j, dtype=np.float64)
    return 0.5 * (g_i + g_j), 2.0 * g_i * g_j / (g_i + g_j)


def mixed_stiffness(points: np.ndarray, pairs: np.ndarray,
                    packing_geometry: PackingGeometry | Packing | tuple, G: np.ndarray,
                    lam: np.ndarray, c_moment: float = 0.0, *, matrix_free: bool = False
                    ) -> sp.csr_matrix | spla.LinearOperator:
    """The stiffness of the linearised law with each automaton's own material.

    Args:
        points (N, dim) [m], pairs (P, 2) int (nearest neighbours at 2r, each once),
        packing_geometry: as in :func:`mca_fem.mca.linear.linear_stiffness`.
        G (N,) [Pa], lam (N,) [Pa]: each automaton's shear modulus and 3D Lamé λ (> 0, >= 0).
        c_moment: moment coefficient (k_m = c_moment G r per unit contact area), >= 0.
        matrix_free: return a LinearOperator (K z = Σ B_kᵀ W_k B_k z) instead of the CSR matrix.

    Returns:
        K (ndof, ndof), symmetric, the dof ordering of :mod:`mca_fem.mca.linear`.
    """
    pr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    n = np.asarray(points).shape[0]
    g = np.asarray(G, dtype=np.float64)
    lm = np.asarray(lam, dtype=np.float64)
    if g.shape != (n,) or lm.shape != (n,):
        raise ValueError(f"G and lam must have shape ({n},) (one value per automaton), "
                         f"got {g.shape} and {lm.shape}")
    if not (np.all(np.isfinite(g) & (g > 0)) and np.all(np.isfinite(lm) & (lm >= 0))):
        raise ValueError("G must be finite and > 0, lam finite and >= 0 on every automaton")
    geo = packing_geometry.geometry if isinstance(packing_geometry, Packing) else \
        PackingGeometry(*packing_geometry)
    if not (np.isfinite(c_moment) and c_moment >= 0):
        raise ValueError(f"c_moment must be a finite number >= 0, got {c_moment!r}")
    x = np.asarray(points, dtype=np.float64)
    strain, slip, rel, ndof = _operators(x, pr, geo)
    a, r, r0 = geo.contact_area, geo.radius, 2.0 * geo.radius
    g_n, g_t = pair_constants(g[pr[:, 0]], g[pr[:, 1]])
    weighted = [(strain, 2.0 * a * r0 * g_n),  # A r0 G_n e_p^2
                (slip, 2.0 * a / r0 * (g_t if x.shape[1] == 2 else np.repeat(g_t, 3)))]
    if c_moment > 0:  # 1/2 A c_moment G_m r |theta_j - theta_i|^2
        weighted.append((rel, a * c_moment * r * np.repeat(g_n, n_rot(x.shape[1]))))
    mean = _mean_term(x, pr, geo, lm, matrix_free)
    if matrix_free:
        ops = [(b.T.tocsr(), w, b) for b, w in weighted]

        def matvec(v: np.ndarray) -> np.ndarray:
            v = np.ravel(v)
            return sum(bt @ (w * (b @ v)) for bt, w, b in ops) + mean @ v

        return spla.LinearOperator((ndof, ndof), matvec=matvec, rmatvec=matvec,
                                   dtype=np.float64)
    k = sum(b.T @ sp.diags(w) @ b for b, w in weighted) + mean
    k = sp.csr_matrix(0.5 * (k + k.T))
    k.sum_duplicates()
    k.sort_indices()
    return k
