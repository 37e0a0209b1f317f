"""Independent NumPy/SciPy reference of the linearised elastic many-body MCA law.

About an unstressed reference state with equal radii r and one material, the elastic energy is
(pairs counted once, ``A = S0``, ``r0 = 2r``, ``q = r``, ``n`` the unit vector from i to j)::

    W = Σ_pairs A r0 [G e_p² + τ_p²/(4G)]  +  Σ_i ½ dim² λ V0 ē_i²  +  Σ_pairs ½ A k_m |θ_j − θ_i|²

    e_p  = n·(u_j − u_i) / r0                     pair strain
    ē_i  = (1/N_c) Σ_j e_ij                       over the automaton's pairs (missing slots = 0;
                                                   2D, fewer than N_c pairs: Σ_j a_ij e_ij,
                                                   :func:`mean_strain_weights`)
    τ_p  = 2G l_t / r0                            shear traction, so the term is A G |l_t|² / r0
    l_t  = P_t (u_j − u_i) − q (θ_i + θ_j) × n    3D, P_t = I − n⊗n
    l_t  = t·(u_j − u_i) − q (θ_i + θ_j)          2D, t = ẑ × n
    k_m  = c_moment · G · r                        moment stiffness per unit area (bending and,
                                                   in 3D, twist alike)

with λ the 3D Lamé constant (2D is plane strain) and G the shear modulus. Under an affine
displacement this is ``V0 (½ λ (tr ε)² + G ε:ε)`` per bulk automaton.

Degree-of-freedom ordering (``ndof = N·dim + N·n_rot``, ``n_rot`` = 1 in 2D, 3 in 3D)::

    z = [u_0x, u_0y(, u_0z), u_1x, ...,   θ_0(x, θ_0y, θ_0z), θ_1..., ...]
         translations, interleaved per automaton     then rotations, interleaved per automaton

so ``u = z[:N*dim].reshape(N, dim)`` and ``θ = z[N*dim:].reshape(N, n_rot)`` (2D: ``(N, 1)``).
Units: u [m], θ [rad], K [N/m per unit thickness in 2D, N/m in 3D; N·m/rad on rotations].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mca_fem.materials import Material
from mca_fem.mca.packing import Packing, PackingGeometry

__all__ = [
    "n_rot",
    "linear_stiffness",
    "stiffness_operator",
    "lumped_mass",
    "elastic_energy",
    "affine_displacement",
    "rigid_modes",
]

_DIST_TOL = 1e-6  # pairs must be nearest neighbours: | |x_j - x_i| - 2r | <= tol * 2r


def n_rot(dim: int) -> int:
    """Rotational dofs per automaton: 1 in 2D, 3 in 3D."""
    return 1 if dim == 2 else 3


# --------------------------------------------------------------------------- input handling


def _geometry(packing_geometry: Any) -> PackingGeometry:
    if isinstance(packing_geometry, Packing):
        return packing_geometry.geometry
    try:
        g = PackingGeometry(*packing_geometry)
    except TypeError:
        raise ValueError(
            "packing_geometry must be a Packing or a (dim, n_c, V0, S0, radius) tuple"
        ) from None
    if g.dim not in (2, 3) or not g.n_c >= 1 or min(g.cell_volume, g.contact_area, g.radius) <= 0:
        raise ValueError(
            f"packing_geometry needs dim in {{2, 3}}, n_c >= 1, V0, S0, r > 0; got {g}"
        )
    return g


class _Pairs:
    """Unit vectors and dof indices of the pairs (vectorised set-up)."""

    def __init__(
        self,
        points: np.ndarray,
        pairs: np.ndarray,
        geo: PackingGeometry,
        bond_vectors: np.ndarray | None = None,
    ):
        x = np.asarray(points, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != geo.dim:
            raise ValueError(f"points must have shape (N, {geo.dim}), got {x.shape}")
        pr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if pr.size and (pr.min() < 0 or pr.max() >= x.shape[0] or np.any(pr[:, 0] == pr[:, 1])):
            raise ValueError(f"pairs must join two different automata in [0, {x.shape[0] - 1}]")
        if bond_vectors is None:
            d = x[pr[:, 1]] - x[pr[:, 0]]
        else:
            d = np.asarray(bond_vectors, dtype=np.float64)
            if d.shape != (pr.shape[0], geo.dim):
                raise ValueError(
                    f"bond_vectors must have shape ({pr.shape[0]}, {geo.dim}), got {d.shape}"
                )
        dist = np.linalg.norm(d, axis=1)
        r0 = 2.0 * geo.radius
        bad = np.flatnonzero(np.abs(dist - r0) > _DIST_TOL * r0)
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"pairs must be nearest neighbours at distance 2r = {r0:g} m (±{_DIST_TOL:g}); "
                f"pair {k} {tuple(pr[k])} is {dist[k]:g} m apart"
            )
        self.n, self.dim, self.nr = x.shape[0], geo.dim, n_rot(geo.dim)
        self.ndof = self.n * (self.dim + self.nr)
        self.i, self.j = pr[:, 0], pr[:, 1]
        self.nvec = d / dist[:, None] if pr.size else np.zeros((0, geo.dim))
        self.p = pr.shape[0]

    def udof(self, a: np.ndarray) -> np.ndarray:
        """(P, dim) translation dofs of automata a."""
        return a[:, None] * self.dim + np.arange(self.dim)

    def tdof(self, a: np.ndarray) -> np.ndarray:
        """(P, n_rot) rotation dofs of automata a."""
        return self.n * self.dim + a[:, None] * self.nr + np.arange(self.nr)


def _csr(rows, cols, vals, shape) -> sp.csr_matrix:
    return sp.csr_matrix(
        (
            np.concatenate([np.ravel(v) for v in vals]),
            (
                np.concatenate([np.ravel(r) for r in rows]),
                np.concatenate([np.ravel(c) for c in cols]),
            ),
        ),
        shape=shape,
    )


# --------------------------------------------------------------------------- strain operators


def _strain_operator(pp: _Pairs, r0: float) -> sp.csr_matrix:
    """(P, ndof): the pair strains e_p = n·(u_j − u_i)/r0."""
    rows = np.repeat(np.arange(pp.p), pp.dim)[:, None]
    return _csr(
        [rows, rows],
        [pp.udof(pp.i), pp.udof(pp.j)],
        [-pp.nvec / r0, pp.nvec / r0],
        (pp.p, pp.ndof),
    )


def _cross_matrices(nvec: np.ndarray) -> np.ndarray:
    """(P, 3, 3) matrices [n]× with [n]× v = n × v."""
    c = np.zeros((nvec.shape[0], 3, 3))
    c[:, 0, 1], c[:, 0, 2] = -nvec[:, 2], nvec[:, 1]
    c[:, 1, 0], c[:, 1, 2] = nvec[:, 2], -nvec[:, 0]
    c[:, 2, 0], c[:, 2, 1] = -nvec[:, 1], nvec[:, 0]
    return c


def _slip_operator(pp: _Pairs, q: float) -> sp.csr_matrix:
    """(P·n_rot, ndof): relative tangential displacement l_t of the contact points."""
    ui, uj, ti, tj = pp.udof(pp.i), pp.udof(pp.j), pp.tdof(pp.i), pp.tdof(pp.j)
    if pp.dim == 2:
        t = np.stack([-pp.nvec[:, 1], pp.nvec[:, 0]], axis=1)
        rows = np.arange(pp.p)[:, None]
        ones = np.ones((pp.p, 1))
        return _csr(
            [np.repeat(rows, 2, 1), np.repeat(rows, 2, 1), rows, rows],
            [ui, uj, ti, tj],
            [-t, t, -q * ones, -q * ones],
            (pp.p, pp.ndof),
        )
    ptan = np.eye(3)[None] - pp.nvec[:, :, None] * pp.nvec[:, None, :]  # (P, 3, 3)
    rot = q * _cross_matrices(pp.nvec)  # −q (θ × n) = q [n]× θ
    rows = np.broadcast_to(
        (3 * np.arange(pp.p))[:, None, None] + np.arange(3)[None, :, None], (pp.p, 3, 3)
    )

    def cols(d: np.ndarray) -> np.ndarray:
        return np.broadcast_to(d[:, None, :], (pp.p, 3, 3))

    return _csr(
        [rows] * 4,
        [cols(ui), cols(uj), cols(ti), cols(tj)],
        [-ptan, ptan, rot, rot],
        (3 * pp.p, pp.ndof),
    )


def _relative_rotation_operator(pp: _Pairs) -> sp.csr_matrix:
    """(P·n_rot, ndof): θ_j − θ_i."""
    rows = (pp.nr * np.arange(pp.p))[:, None] + np.arange(pp.nr)
    ones = np.ones((pp.p, pp.nr))
    return _csr(
        [rows, rows], [pp.tdof(pp.i), pp.tdof(pp.j)], [-ones, ones], (pp.nr * pp.p, pp.ndof)
    )


# a star's fabric is singular below this (det M / (tr M / 3)^3): plain weights 1/N_c
_WEIGHT_DET_MIN = 1e-6


def mean_strain_weights(n: int, ends: np.ndarray, nvec: np.ndarray, n_c: int) -> np.ndarray:
    """2D weights a (2P,) of the pair ends in the mean strain, ē_i = Σ a e over the pairs of i.

    ``ends`` (2P,) the automaton of each pair end, ``nvec`` (2P, 2) its unit direction. An
    automaton with N_c or more pairs: a = 1/N_c. Fewer: a = s b, where Σ b e is half the trace
    of the strain tensor fitted in least squares to its pair strains e = n·ε·n (so an
    isochoric strain gives ē = 0), b_k = c·M⁻¹ v_k with v = (n_x², n_y², 2 n_x n_y),
    M = Σ v vᵀ, c = (½, ½, 0); the scale s balances the automaton's pressure shares N_c a_k s
    against uniform ones on its sides in least squares, s² = (Σ n)·(Σ b n) / (N_c |Σ b n|²)
    (Σ b / (N_c Σ b²) where Σ b n vanishes or s² leaves (0, 1]). A singular M (a chain, two
    directions) keeps 1/N_c. (docs/theory-mca.md, "Plasticity of automata with missing
    neighbours"; the kernels' form: :func:`mca_fem.mca.surface.star_weights_2d`.)"""
    v = np.stack([nvec[:, 0] ** 2, nvec[:, 1] ** 2, 2.0 * nvec[:, 0] * nvec[:, 1]], axis=1)
    count = np.bincount(ends, minlength=n)
    m = np.zeros((n, 3, 3))
    np.add.at(m, ends, v[:, :, None] * v[:, None, :])
    a = np.full(ends.shape[0], 1.0 / n_c)
    tr = np.trace(m, axis1=1, axis2=2) / 3.0
    fit = (count < n_c) & (np.linalg.det(m) > _WEIGHT_DET_MIN * tr**3)
    if np.any(fit):
        y = np.zeros((n, 3))
        c = np.broadcast_to([0.5, 0.5, 0.0], (int(fit.sum()), 3))[..., None]
        y[fit] = np.linalg.solve(m[fit], c)[..., 0]
        sel = fit[ends]
        e = ends[sel]
        b = np.einsum("kc,kc->k", y[e], v[sel])
        s1 = np.zeros((n, 2))
        s2 = np.zeros((n, 2))
        np.add.at(s1, e, nvec[sel])
        np.add.at(s2, e, b[:, None] * nvec[sel])
        sb = np.bincount(e, b, minlength=n)
        sb2 = np.bincount(e, b * b, minlength=n)
        q = (s2 * s2).sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.where(q > 1e-6 * sb * sb, (s1 * s2).sum(axis=1) / (n_c * q), 0.0)
            sq = np.where((sq > 0.0) & (sq <= 1.0), sq, sb / (n_c * sb2))
        a[sel] = np.sqrt(sq[e]) * b
    return a


def _mean_strain_operator(pp: _Pairs, strain: sp.csr_matrix, n_c: int,
                          fitted: bool) -> sp.csr_matrix:
    """(N, ndof): ē_i = Σ_j a_ij e_ij, the many-body mean strain (a = 1/N_c; ``fitted``, 2D:
    the weights of :func:`mean_strain_weights`, 1/N_c in a complete star)."""
    k = np.arange(pp.p)
    if fitted:
        ends = np.r_[pp.i, pp.j]
        a = mean_strain_weights(pp.n, ends, np.r_[pp.nvec, -pp.nvec], n_c)
        incidence = _csr([pp.i, pp.j], [k, k], [a[: pp.p], a[pp.p:]], (pp.n, pp.p))
        return incidence @ strain
    incidence = _csr([pp.i, pp.j], [k, k], [np.ones(pp.p), np.ones(pp.p)], (pp.n, pp.p))
    return (incidence @ strain) / float(n_c)


def _check_c_moment(c_moment: float) -> float:
    c = float(c_moment)
    if not (math.isfinite(c) and c >= 0):
        raise ValueError(f"c_moment must be a finite number >= 0, got {c_moment!r}")
    return c


# --------------------------------------------------------------------------- public


def _fitted(surface_strain: str, dim: int) -> bool:
    if surface_strain not in ("plain", "fitted"):
        raise ValueError(f"surface_strain must be 'plain' or 'fitted', got {surface_strain!r}")
    if surface_strain == "fitted" and dim != 2:
        raise ValueError("surface_strain='fitted' is 2D only")
    return surface_strain == "fitted"


def _factors(points, pairs, packing_geometry, material, c_moment, bond_vectors,
             surface_strain="plain"):
    """K = Σ_k w_k B_kᵀ B_k: the strain operators B_k and their weights w_k."""
    geo = _geometry(packing_geometry)
    fitted = _fitted(surface_strain, geo.dim)
    cm = _check_c_moment(c_moment)
    pp = _Pairs(points, pairs, geo, bond_vectors)
    r, a = geo.radius, geo.contact_area
    r0, g, lam = 2.0 * r, material.G, material.lam
    strain = _strain_operator(pp, r0)
    factors = [
        (strain, 2.0 * a * g * r0),  # A r0 G e_p²
        (_slip_operator(pp, r), 2.0 * a * g / r0),  # A G |l_t|² / r0
        (_mean_strain_operator(pp, strain, geo.n_c, fitted),
         geo.dim**2 * lam * geo.cell_volume),
    ]
    if cm > 0:  # ½ A k_m |θ_j − θ_i|²
        factors.append((_relative_rotation_operator(pp), a * cm * g * r))
    return factors, pp.ndof


def linear_stiffness(
    points: np.ndarray,
    pairs: np.ndarray,
    packing_geometry: PackingGeometry | Packing | tuple,
    material: Material,
    c_moment: float = 0.0,
    *,
    bond_vectors: np.ndarray | None = None,
    surface_strain: str = "plain",
) -> sp.csr_matrix:
    """Assembled stiffness of the linearised elastic many-body law (the Hessian of W above).

    Parameters
    ----------
    points : (N, dim) float64 [m]
        Reference centres.
    pairs : (P, 2) int
        Bonded nearest-neighbour pairs (centre distance 2r), each once.
    packing_geometry : Packing or (dim, n_c, V0, S0, radius)
        Packing geometry (see :class:`~mca_fem.mca.packing.PackingGeometry`).
    material : Material
        Uses G and the 3D Lamé λ.
    c_moment : float, >= 0
        Moment coefficient: k_m = c_moment · G · r per unit contact area.
    bond_vectors : (P, dim) float64 [m], optional
        ``x_j − x_i`` of each pair, default from ``points``; pass minimum-image vectors for a
        periodic body.
    surface_strain : "plain" or "fitted"
        The mean strain of automata with fewer than N_c pairs (``MCAModel.surface_strain``;
        "fitted": 2D, :func:`mean_strain_weights`).

    Returns
    -------
    K : (ndof, ndof) scipy.sparse.csr_matrix, symmetric
        Dof ordering as in the module docstring. The mean-strain term couples all neighbours of
        an automaton, so K has second-neighbour blocks (3D FCC: ≈ 1,500 entries per automaton;
        use :func:`stiffness_operator` for large models).
    """
    factors, _ = _factors(points, pairs, packing_geometry, material, c_moment, bond_vectors,
                          surface_strain)
    k = sum(w * (b.T @ b) for b, w in factors)
    k = 0.5 * (k + k.T)  # exact symmetry (the products are symmetric up to summation order)
    k = sp.csr_matrix(k)
    k.sum_duplicates()
    k.sort_indices()
    return k


def stiffness_operator(
    points: np.ndarray,
    pairs: np.ndarray,
    packing_geometry: PackingGeometry | Packing | tuple,
    material: Material,
    c_moment: float = 0.0,
    *,
    bond_vectors: np.ndarray | None = None,
    surface_strain: str = "plain",
) -> spla.LinearOperator:
    """The same K as :func:`linear_stiffness`, matrix-free: ``K z = Σ_k w_k B_kᵀ (B_k z)``.

    Same parameters; a product costs O(P) instead of O(nnz(K)) and nothing of size nnz(K) is
    built (FCC: about 20x less memory and set-up time). Accepted by
    :func:`mca_fem.mca.stable_step.critical_time_step`.
    """
    factors, ndof = _factors(points, pairs, packing_geometry, material, c_moment, bond_vectors,
                             surface_strain)
    pairs_t = [(b.T.tocsr(), w, b) for b, w in factors]

    def matvec(v: np.ndarray) -> np.ndarray:
        v = np.ravel(v)
        return sum(bt @ (w * (b @ v)) for bt, w, b in pairs_t)

    return spla.LinearOperator((ndof, ndof), matvec=matvec, rmatvec=matvec, dtype=np.float64)


def elastic_energy(
    points: np.ndarray,
    pairs: np.ndarray,
    packing_geometry: PackingGeometry | Packing | tuple,
    material: Material,
    z: np.ndarray,
    c_moment: float = 0.0,
    surface_strain: str = "plain",
) -> np.ndarray:
    """Elastic energy W(z) of the linearised law, evaluated directly (not through K).

    Parameters
    ----------
    points, pairs, packing_geometry, material, c_moment, surface_strain
        As in :func:`linear_stiffness`.
    z : (ndof,) float64
        Displacements [m] and rotations [rad], dof ordering as in the module docstring.

    Returns
    -------
    w : (N,) float64 [J per unit thickness in 2D, J in 3D]
        Energy booked per automaton: half of each pair term to each side, the mean-strain term to
        its automaton. ``w.sum() == ½ zᵀ K z``.
    """
    geo = _geometry(packing_geometry)
    cm = _check_c_moment(c_moment)
    pp = _Pairs(points, pairs, geo)
    z = np.asarray(z, dtype=np.float64)
    if z.shape != (pp.ndof,):
        raise ValueError(f"z must have shape ({pp.ndof},), got {z.shape}")
    r, a, g, lam = geo.radius, geo.contact_area, material.G, material.lam
    r0 = 2.0 * r
    u = z[: pp.n * pp.dim].reshape(pp.n, pp.dim)
    th = z[pp.n * pp.dim :].reshape(pp.n, pp.nr)
    du = u[pp.j] - u[pp.i]
    e = np.einsum("pk,pk->p", pp.nvec, du) / r0
    if pp.dim == 2:
        t = np.stack([-pp.nvec[:, 1], pp.nvec[:, 0]], axis=1)
        lt2 = (np.einsum("pk,pk->p", t, du) - r * (th[pp.i, 0] + th[pp.j, 0])) ** 2
    else:
        slip = du - e[:, None] * r0 * pp.nvec - r * np.cross(th[pp.i] + th[pp.j], pp.nvec)
        lt2 = np.einsum("pk,pk->p", slip, slip)
    w_pair = a * r0 * g * e**2 + a * g * lt2 / r0
    w_pair = w_pair + 0.5 * a * cm * g * r * np.sum((th[pp.j] - th[pp.i]) ** 2, axis=1)
    if _fitted(surface_strain, pp.dim):  # the surface weights (1/N_c in a complete star)
        a = mean_strain_weights(pp.n, np.r_[pp.i, pp.j], np.r_[pp.nvec, -pp.nvec], geo.n_c)
        ebar = (np.bincount(pp.i, a[: pp.p] * e, pp.n) + np.bincount(pp.j, a[pp.p:] * e, pp.n))
    else:
        ebar = (np.bincount(pp.i, e, pp.n) + np.bincount(pp.j, e, pp.n)) / geo.n_c
    w = 0.5 * geo.dim**2 * lam * geo.cell_volume * ebar**2
    return w + 0.5 * (np.bincount(pp.i, w_pair, pp.n) + np.bincount(pp.j, w_pair, pp.n))


def lumped_mass(
    packing: Packing | PackingGeometry | tuple, material: Material, n: int | None = None
) -> np.ndarray:
    """Diagonal mass of the automata, in the dof ordering of :func:`linear_stiffness`.

    m = ρ V0 on translations [kg per unit thickness in 2D, kg in 3D]; on rotations
    J = ½ m r² (2D disc) or ⅖ m r² (3D ball) [kg m²].

    Parameters
    ----------
    packing : Packing, or a packing geometry together with ``n``
    material : Material
    n : int, optional
        Number of automata (needed only when ``packing`` is a geometry).

    Returns
    -------
    mass : (ndof,) float64
    """
    if isinstance(packing, Packing):
        n = packing.n
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1 when packing is a geometry, got {n!r}")
    geo = _geometry(packing)
    m = material.rho * geo.cell_volume
    j = (0.5 if geo.dim == 2 else 0.4) * m * geo.radius**2
    return np.concatenate([np.full(n * geo.dim, m), np.full(n * n_rot(geo.dim), j)])


def affine_displacement(points: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """Dof vector of the affine field u = H x with the rotations of its skew part.

    Parameters
    ----------
    points : (N, dim) float64 [m]
    grad : (dim, dim) float64
        Displacement gradient H = ∂u/∂x [-].

    Returns
    -------
    z : (ndof,) float64
        u_i = H x_i; θ = ½(H₂₁ − H₁₂) in 2D, θ = axial vector of ½(H − Hᵀ) in 3D.
    """
    x = np.asarray(points, dtype=np.float64)
    h = np.asarray(grad, dtype=np.float64)
    dim = x.shape[1]
    if h.shape != (dim, dim):
        raise ValueError(f"grad must have shape ({dim}, {dim}), got {h.shape}")
    w = 0.5 * (h - h.T)
    theta = np.array([w[1, 0]]) if dim == 2 else np.array([w[2, 1], w[0, 2], w[1, 0]])
    return np.concatenate([(x @ h.T).ravel(), np.tile(theta, x.shape[0])])


def rigid_modes(points: np.ndarray) -> np.ndarray:
    """(ndof, 3) in 2D or (ndof, 6) in 3D: rigid translations, then linearised rigid rotations
    (u = ω × x, θ = ω) about the origin, one column per mode."""
    x = np.asarray(points, dtype=np.float64)
    n, dim = x.shape
    modes = []
    for k in range(dim):
        m = np.zeros(n * (dim + n_rot(dim)))
        m[k : n * dim : dim] = 1.0
        modes.append(m)
    axes = (
        [np.array([[0.0, -1.0], [1.0, 0.0]])]
        if dim == 2
        else [
            np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], float),
            np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]], float),
            np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]], float),
        ]
    )
    modes += [affine_displacement(x, w) for w in axes]
    return np.stack(modes, axis=1)
