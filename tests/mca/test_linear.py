"""The linearised elastic many-body law (reference stiffness) and the stable time step."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mca_fem.materials import Material
from mca_fem.mca import packing as pk
from mca_fem.mca.linear import (
    affine_displacement,
    elastic_energy,
    linear_stiffness,
    lumped_mass,
    n_rot,
    rigid_modes,
    stiffness_operator,
)
from mca_fem.mca.stable_step import critical_time_step, gershgorin_time_step
from mca_fem.mca.topology import periodic_pairs

R = 1.0e-3  # automaton radius [m]
E, RHO = 70e9, 2700.0
CELL = {
    "square": (2 * R, 2 * R),
    "hex": (2 * R, 2 * math.sqrt(3) * R),
    "sc": (2 * R,) * 3,
    "fcc": (2 * math.sqrt(2) * R,) * 3,
    "hcp": (2 * R, 2 * math.sqrt(3) * R, 4 * math.sqrt(2 / 3) * R),
}  # periodic cell edges


def _body(kind: str, cells) -> tuple[pk.Packing, np.ndarray]:
    """A free block of the lattice ``cells`` periodic cells big (upper faces open)."""
    dim = pk.KINDS[kind]
    edge = np.array(CELL[kind]) * np.broadcast_to(cells, (dim,)) * (1 - 1e-9)
    p = pk.fill_region(kind, R, pk.box(np.zeros(dim), edge), np.zeros(dim), edge)
    return p, p.bonds()


def _periodic(kind: str, cells) -> tuple[pk.Packing, np.ndarray, np.ndarray]:
    """The same block made periodic: (packing, pairs, minimum-image bond vectors)."""
    p, _ = _body(kind, cells)
    period = np.array(CELL[kind]) * np.broadcast_to(cells, (p.dim,))
    pairs, vec = periodic_pairs(p.points, 2 * R * 1.001, period)
    return p, pairs, vec


def _deep(p: pk.Packing, pairs: np.ndarray) -> np.ndarray:
    """Automata that are not surface and have no surface neighbour (their rows of K u involve
    complete mean strains only)."""
    near = np.array(p.surface)
    near[pairs[:, 0][p.surface[pairs[:, 1]]]] = True
    near[pairs[:, 1][p.surface[pairs[:, 0]]]] = True
    return np.flatnonzero(~near)


def _zero_modes(k: sp.spmatrix) -> int:
    ev = np.linalg.eigvalsh(k.toarray())
    return int(np.sum(ev < 1e-10 * ev[-1]))


def _mat(nu: float) -> Material:
    return Material(E=E, nu=nu, rho=RHO)


BODIES = [("square", 6), ("hex", 6), ("sc", 4), ("fcc", 3), ("hcp", 3)]


@pytest.mark.parametrize("kind, cells", BODIES)
def test_symmetric_hessian_of_the_energy_with_rigid_null_space(kind, cells):
    """K is symmetric (1e-14 relative), is the Hessian of the directly evaluated energy W
    (½ zᵀKz = Σ w_i to 1e-12 for random z, with and without moments) and annihilates the rigid
    translations and linearised rotations u = ω × x, θ = ω (‖Kz‖ ≤ 1e-12 ‖K‖‖z‖)."""
    p, pairs = _body(kind, cells)
    rng = np.random.default_rng(1)
    for nu, cm in [(0.25, 0.0), (0.45, 0.3)]:
        k = linear_stiffness(p.points, pairs, p, _mat(nu), c_moment=cm)
        kmax = abs(k).max()
        assert abs(k - k.T).max() <= 1e-14 * kmax
        z = rng.standard_normal(k.shape[0]) * R
        w = elastic_energy(p.points, pairs, p, _mat(nu), z, c_moment=cm)
        assert 0.5 * z @ (k @ z) == pytest.approx(w.sum(), rel=1e-12)
        modes = rigid_modes(p.points)
        assert modes.shape[1] == (3 if p.dim == 2 else 6)
        for m in modes.T:
            assert np.linalg.norm(k @ m) <= 1e-12 * kmax * np.linalg.norm(m)


@pytest.mark.parametrize("kind, cells", [("hex", 10), ("fcc", 4)])
@pytest.mark.parametrize("nu", [0.0, 0.25, 0.4, 0.49])
def test_affine_strain_gives_hooke_energy_and_no_interior_force(kind, cells, nu):
    """Under an affine displacement u = H x with θ = the rotation part of H (H random, general:
    strain + rotation), rows of K z for automata two layers deep vanish (≤ 1e-12 of ‖K‖·max|z|),
    and the energy of every non-surface automaton is Hooke's V0 (½ λ (tr ε)² + G ε:ε) to 1e-12."""
    p, pairs = _body(kind, cells)
    mat = _mat(nu)
    k = linear_stiffness(p.points, pairs, p, mat)
    h = np.random.default_rng(2).standard_normal((p.dim, p.dim)) * 1e-4
    z = affine_displacement(p.points, h)
    f = k @ z
    deep = _deep(p, pairs)
    assert deep.size > 0
    nu_, nr = p.dim, n_rot(p.dim)
    rows = np.concatenate(
        [
            (deep[:, None] * nu_ + np.arange(nu_)).ravel(),
            p.n * nu_ + (deep[:, None] * nr + np.arange(nr)).ravel(),
        ]
    )
    assert np.abs(f[rows]).max() <= 1e-12 * abs(k).max() * np.abs(z).max()
    eps = 0.5 * (h + h.T)
    hooke = p.cell_volume * (0.5 * mat.lam * np.trace(eps) ** 2 + mat.G * np.sum(eps * eps))
    w = elastic_energy(p.points, pairs, p, mat, z)
    assert np.allclose(w[~p.surface], hooke, rtol=1e-12)


def test_affine_strain_in_a_rotated_hex_lattice():
    """Hooke's energy per interior automaton (1e-12) also for a hex lattice rotated by 0.4 rad in
    a disc (a second lattice orientation), ν = 0.3."""
    p = pk.fill_region(
        "hex", R, pk.disc([0, 0], 8 * R), [-8 * R] * 2, [8 * R] * 2, origin=[0, 0], rotation=0.4
    )
    pairs = p.bonds()
    mat = _mat(0.3)
    h = np.array([[2.0, -0.7], [1.3, -0.4]]) * 1e-4
    eps = 0.5 * (h + h.T)
    hooke = p.cell_volume * (0.5 * mat.lam * np.trace(eps) ** 2 + mat.G * np.sum(eps * eps))
    w = elastic_energy(p.points, pairs, p, mat, affine_displacement(p.points, h))
    assert np.allclose(w[~p.surface], hooke, rtol=1e-12)


@pytest.mark.parametrize("kind, cells", [("hex", 5), ("fcc", 2)])
@pytest.mark.parametrize("nu", [-0.5, 0.25, 0.49])
def test_positive_semidefinite_with_only_rigid_zero_modes(kind, cells, nu):
    """Free hex and FCC bodies: eigenvalues ≥ −1e-10 λ_max, and exactly the 3 (2D) / 6 (3D) rigid
    modes have eigenvalues below 1e-10 λ_max (no spurious mechanism, c_moment = 0)."""
    p, pairs = _body(kind, cells)
    k = linear_stiffness(p.points, pairs, p, _mat(nu))
    ev = np.linalg.eigvalsh(k.toarray())
    assert ev[0] >= -1e-10 * ev[-1]
    assert int(np.sum(ev < 1e-10 * ev[-1])) == (3 if p.dim == 2 else 6)


def test_checkerboard_rotation_mode_of_bipartite_packings():
    """Square packing, c_moment = 0: θ_i = ±1 alternating with u = 0 has K z = 0 (1e-12, since
    l_t = −q(θ_i + θ_j) = 0) and the zero modes are the 3 rigid ones + 1. With c_moment = 0.5 the
    mode costs zᵀKz = Σ_pairs A k_m |2|² (1e-12) and only the rigid modes remain. Simple cubic
    has more: θ = (−1)^(y+z) f(x) x̂ for any f along each x-line, i.e. 6 + 3L zero modes for an
    L³ block (exact count); moments remove them all."""
    p, pairs = _body("square", 6)
    mat = _mat(0.25)
    k0 = linear_stiffness(p.points, pairs, p, mat)
    parity = np.rint(p.points.sum(axis=1) / (2 * R)).astype(int) % 2
    z = np.concatenate([np.zeros(2 * p.n), 1.0 - 2.0 * parity])
    assert np.linalg.norm(k0 @ z) <= 1e-12 * abs(k0).max() * np.linalg.norm(z)
    assert _zero_modes(k0) == 4
    cm = 0.5
    k1 = linear_stiffness(p.points, pairs, p, mat, c_moment=cm)
    expect = pairs.shape[0] * p.contact_area * cm * mat.G * R * 4.0
    assert z @ (k1 @ z) == pytest.approx(expect, rel=1e-12)
    assert _zero_modes(k1) == 3
    sc, sc_pairs = _body("sc", 4)  # 4 x 4 x 4 sites
    assert _zero_modes(linear_stiffness(sc.points, sc_pairs, sc, mat)) == 6 + 3 * 4
    assert _zero_modes(linear_stiffness(sc.points, sc_pairs, sc, mat, c_moment=cm)) == 6


@pytest.mark.parametrize("kind, cells", [("hex", (24, 2)), ("fcc", (17, 2, 2))])
@pytest.mark.parametrize("nu", [0.0, 0.3, 0.49])
def test_long_wave_speeds(kind, cells, nu):
    """K with the lumped mass: the Rayleigh quotient of a periodic plane wave along x of
    wavelength λ ≈ 24 d gives ω/k = c_p (longitudinal; an exact Bloch mode by symmetry) and c_s
    (transverse, θ = ½ curl u: an upper bound) within 1 % (reference: the continuum speeds
    sqrt((λ+2G)/ρ), sqrt(G/ρ); validation.md asks ≤ 2 % at λ = 20 d)."""
    p, pairs, vec = _periodic(kind, cells)
    mat = _mat(nu)
    k = linear_stiffness(p.points, pairs, p, mat, bond_vectors=vec)
    m = lumped_mass(p, mat)
    wavenumber = 2 * math.pi / (CELL[kind][0] * cells[0])
    x = p.points[:, 0]
    for pol, c in [(0, mat.c_p), (1, mat.c_s)]:
        u = np.zeros((p.n, p.dim))
        u[:, pol] = np.sin(wavenumber * x)
        th = np.zeros((p.n, n_rot(p.dim)))
        if pol == 1:
            th[:, -1] = 0.5 * wavenumber * np.cos(wavenumber * x)
        z = np.concatenate([u.ravel(), th.ravel()])
        speed = math.sqrt(z @ (k @ z) / (z @ (m * z))) / wavenumber
        assert speed == pytest.approx(c, rel=1e-2)


def test_lumped_mass_values():
    """m = ρ V0 per automaton on translations, J = ½ m r² (2D) / ⅖ m r² (3D) on rotations
    (exact), in the dof order of K; the total translational mass of a closed square block of
    n² automata is ρ n² (2r)² (exact)."""
    for kind, jfac in [("hex", 0.5), ("fcc", 0.4)]:
        p, _ = _body(kind, 3)
        mass = lumped_mass(p, _mat(0.3))
        mi = RHO * p.cell_volume
        assert np.all(mass[: p.n * p.dim] == mi)
        assert np.allclose(mass[p.n * p.dim :], jfac * mi * R**2, rtol=1e-15)
        assert mass.size == p.n * (p.dim + n_rot(p.dim))
    sq = pk.fill_region("square", R, pk.box([0, 0], [18 * R] * 2), [0, 0], [18 * R] * 2)
    assert lumped_mass(sq, _mat(0.3))[: 2 * sq.n].sum() / 2 == pytest.approx(RHO * 100 * 4 * R**2)


# --------------------------------------------------------------------------- stable step

TABLE = {  # Δt_crit / (r / c_p), formulation §6 (c_moment = 0)
    "hex": {-0.9: 0.82, 0.0: 1.00, 0.25: 1.22, 0.3: 1.32, 0.4: 1.73, 0.49: 3.37},
    "fcc": {-0.9: 0.74, 0.0: 0.89, 0.25: 1.10, 0.3: 1.18, 0.4: 1.55, 0.49: 2.77},
}


@pytest.mark.parametrize("kind, cells", [("hex", (12, 6)), ("fcc", (4, 4, 4))])
def test_critical_step_of_the_bulk_matches_the_table(kind, cells):
    """Δt_crit / (r/c_p) of a periodic (bulk) body equals the formulation's table within 1 % for
    every ν (the table has 2-3 digits; measured agreement ≤ 0.5 %). For ν ≤ 0.4 the top mode is
    the uniform rotation, Δt = r/(√2 c_s) (2D, J = ½mr²) and 2r/(√10 c_s) (3D, J = ⅖mr²): checked
    to 1e-6. The Gershgorin step is a safe bound (< Δt_crit)."""
    p, pairs, vec = _periodic(kind, cells)
    rotation_mode = (1 / math.sqrt(2)) if p.dim == 2 else (2 / math.sqrt(10))
    for nu, ref in TABLE[kind].items():
        mat = _mat(nu)
        k = linear_stiffness(p.points, pairs, p, mat, bond_vectors=vec)
        mass = lumped_mass(p, mat)
        dt = critical_time_step(k, mass)
        assert dt / (R / mat.c_p) == pytest.approx(ref, rel=1e-2)
        if nu <= 0.4:
            assert dt == pytest.approx(rotation_mode * R / mat.c_s, rel=1e-6)
        assert gershgorin_time_step(k, mass) < dt


@pytest.mark.parametrize("kind, cells", [("hex", (8, 4)), ("fcc", (2, 2, 2))])
def test_critical_step_equals_dense_eigen_solve(kind, cells):
    """critical_time_step, from the assembled K and from the matrix-free operator, equals
    2/sqrt(λ_max(M⁻¹K)) of a dense symmetric eigen-solve to 1e-8 (free bodies, ν ∈ {0.25, 0.49},
    c_moment ∈ {0, 0.3})."""
    p, pairs = _body(kind, cells)
    for nu, cm in [(0.25, 0.0), (0.49, 0.0), (0.25, 0.3)]:
        mat = _mat(nu)
        k = linear_stiffness(p.points, pairs, p, mat, c_moment=cm)
        mass = lumped_mass(p, mat)
        s = sp.diags(mass**-0.5)
        lam = np.linalg.eigvalsh((s @ k @ s).toarray())[-1]
        assert critical_time_step(k, mass) == pytest.approx(2 / math.sqrt(lam), rel=1e-8)
        op = stiffness_operator(p.points, pairs, p, mat, c_moment=cm)
        assert critical_time_step(op, mass) == pytest.approx(2 / math.sqrt(lam), rel=1e-8)


@pytest.mark.parametrize("kind, cells", [("hex", (20, 10)), ("fcc", (6, 6, 6))])
def test_critical_step_of_free_bodies_and_the_surface_mode(kind, cells):
    """Free bodies (20x20 hex, 6³ FCC cells, upper faces open). At ν = 0.25 the step lies within
    2 % above the bulk table (the surfaces soften the top rotation mode). At ν = 0.49 a
    translational mode localised on the free surface (> 50 % of its amplitude on surface
    automata, < 1 % in rotations) lies above the bulk band: the step is 3-10 % below the bulk
    table (measured 3.153 vs 3.364 in 2D, 2.684 vs 2.775 in 3D), so the table is not a safe
    limit for free bodies near incompressibility: compute it from the model."""
    p, pairs = _body(kind, cells)
    for nu, lo_, hi_ in [(0.25, 1.0, 1.02), (0.49, 0.90, 0.97)]:
        mat = _mat(nu)
        k = linear_stiffness(p.points, pairs, p, mat)
        mass = lumped_mass(p, mat)
        dt = critical_time_step(k, mass)
        assert lo_ <= dt / (R / mat.c_p) / TABLE[kind][nu] <= hi_
        if nu == 0.49:
            s = sp.diags(mass**-0.5)
            top = spla.eigsh(s @ k @ s, k=1, which="LA")[1][:, 0]
            nt = p.n * p.dim
            amp = np.sum(top[:nt].reshape(p.n, p.dim) ** 2, axis=1)
            amp += np.sum(top[nt:].reshape(p.n, -1) ** 2, axis=1)
            assert amp[p.surface].sum() > 0.5 * amp.sum()
            assert np.sum(top[nt:] ** 2) < 0.01


def test_stable_step_rejects_bad_mass():
    """A zero or negative mass, or a mass of the wrong shape, raises ValueError naming mass."""
    k = sp.identity(4, format="csr")
    with pytest.raises(ValueError, match="mass must be finite and > 0"):
        critical_time_step(k, np.array([1.0, 0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"mass must have shape \(4,\)"):
        critical_time_step(k, np.ones(3))
