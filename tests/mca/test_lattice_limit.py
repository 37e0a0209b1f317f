"""The lattice's stable step from a Bloch analysis of one cell (mca/lattice_limit.py) against
independent eigen-solves: of a periodic block (Bloch's theorem, to round-off) and of finite
bodies with free faces, holes, cut pairs and two materials (safe: never above the body's own
limit by more than 1e-3; close: within 5 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.bench.lattice import motion_grows
from mca_fem.materials import Material
from mca_fem.mca import packing as P
from mca_fem.mca.lattice_limit import (bloch_matrices, lattice_max_eigenvalue, lattice_time_step,
                                       periodic_supercell)
from mca_fem.mca.linear import linear_stiffness, lumped_mass
from mca_fem.mca.linear_mixed import mixed_stiffness
from mca_fem.mca.model import build_model
from mca_fem.mca.stable_step import max_eigenvalue
from mca_fem.mca.time_step import (BELOW_EXACT, interface_bonds, lattice_step,
                                   model_critical_time_step)

GLASS = Material(E=70e9, nu=0.22, rho=2500.0)
STEEL = Material(E=210e9, nu=0.3, rho=7800.0)
R = 1e-3


@pytest.mark.parametrize("kind", ["hex", "square", "sc", "fcc", "hcp"])
def test_bloch_blocks_give_the_periodic_blocks_spectrum(kind):
    """Bloch's theorem: the periodic 5^dim block's spectrum top (Lanczos, tol 1e-10) equals
    max λ(D(q)) over its commensurate wave vectors q = k/5 (reciprocal units)."""
    m = 5
    geo = P.lattice_geometry(kind, R)
    pts, pairs, vec, _, _ = periodic_supercell(kind, R, m)
    k = linear_stiffness(pts, pairs, geo, GLASS, 0.25, bond_vectors=vec)
    top = max_eigenvalue(k, lumped_mass(geo, GLASS, pts.shape[0]), tol=1e-10, max_iter=50)
    blocks, offsets, recip = bloch_matrices(kind, GLASS, 0.25, R)
    dim = recip.shape[0]
    frac = np.stack([g.ravel() for g in np.meshgrid(*[np.arange(m) / m] * dim, indexing="ij")],
                    axis=1)
    ph = np.exp(1j * ((frac @ recip) @ offsets.T))
    d = np.einsum("qb,bij->qij", ph, blocks)
    lam = np.linalg.eigvalsh(0.5 * (d + np.conj(np.swapaxes(d, 1, 2))))[:, -1]
    assert lam.max() == pytest.approx(top, rel=1e-9)
    # the supremum over the zone is at least every sample, and scales as 1/r^2
    lim = lattice_max_eigenvalue(kind, GLASS, 0.25, R)
    assert lim >= top * (1 - 1e-12)
    assert lattice_max_eigenvalue(kind, GLASS, 0.25, 2 * R) == pytest.approx(lim / 4, rel=1e-12)


def _body(kind: str, cells: int, hole: bool) -> P.Packing:
    dim = P.KINDS[kind]
    lo, hi = np.zeros(dim), np.full(dim, cells * R)
    pred = P.box(lo, hi)
    if hole:
        pred = P.difference(pred, P.ball(np.full(dim, cells * R / 2), cells * R / 5))
    return P.fill_region(kind, R, pred, lo, hi)


def _ratio(model) -> float:
    return model_critical_time_step(model, "lattice") / model_critical_time_step(model, "eigen")


@pytest.mark.parametrize("kind,cells", [("hex", 40), ("fcc", 14), ("sc", 14)])
@pytest.mark.parametrize("nu", [0.22, 0.45])
@pytest.mark.parametrize("c_moment", [0.0, 0.25])
def test_lattice_step_is_safe_and_close_on_bodies_with_faces_and_holes(kind, cells, nu,
                                                                       c_moment):
    """Measured Δt_lattice / Δt_eigen: 0.967–0.9985 (boxes, boxes with a hole); bounds [0.95, 1.001]."""
    mat = Material(E=70e9, nu=nu, rho=2500.0)
    for hole in (False, True):
        ratio = _ratio(build_model(_body(kind, cells, hole), mat, c_moment=c_moment))
        assert 0.95 <= ratio <= 1.0 + 1e-3, (hole, ratio)


@pytest.mark.parametrize("kind,cells", [("hex", 40), ("fcc", 14)])
def test_lattice_step_with_cut_pairs_and_two_materials(kind, cells):
    """A notch (every pair crossing a half plane cut): measured ratio 0.998 (hex), 0.985 (FCC).
    Two materials with no bond between them (a glass and a steel block side by side, one row
    apart): the law is block-diagonal by material, the lattice's step is that of the faster
    lattice (glass) and lies below both blocks' eigen-solves (measured 0.9985 (hex), 0.990
    (FCC) of the smaller). Bonded (glass below, steel above): the interface's modes can lie
    above both lattices' limits, so the lattice's step is not used (the stepping test below)."""
    from dataclasses import replace

    pk = _body(kind, cells, hole=False)
    x = pk.points
    glass = build_model(pk, GLASS)
    b = glass.bonds
    mid_x = cells * R / 2 + 0.3 * R  # off the lattice planes
    cut = ((x[b[:, 0], 0] - mid_x) * (x[b[:, 1], 0] - mid_x) < 0) & (x[b[:, 0], 1] < mid_x)
    assert cut.sum() > 10
    ratio = _ratio(replace(glass, bonds=b[~cut]))
    assert 0.95 <= ratio <= 1.0 + 1e-3, ratio
    upper = (x[:, 1] > cells * R / 2).astype(np.int32)
    bonded = build_model(pk, [GLASS, STEEL], mid=upper)
    assert interface_bonds(bonded) > 0 and lattice_step(bonded) is None
    with pytest.raises(ValueError, match="between two materials"):
        model_critical_time_step(bonded, "lattice")
    bb = bonded.bonds
    apart = replace(bonded, bonds=bb[upper[bb[:, 0]] == upper[bb[:, 1]]])
    assert interface_bonds(apart) == 0
    # each block alone: its material's law on its own bonds (the other block's automata free)
    def block(k: int, mat: Material):
        own = (upper[bb[:, 0]] == k) & (upper[bb[:, 1]] == k)
        return replace(build_model(pk, mat), bonds=bb[own])

    each = min(model_critical_time_step(block(k, m), "eigen")
               for k, m in enumerate((GLASS, STEEL)))
    assert lattice_step(apart) == lattice_time_step(kind, [GLASS], 0.25, R)
    ratio = lattice_step(apart) / each
    assert 0.95 <= ratio <= 1.0 + 1e-3, ratio
    # the eigen-solve of the unbonded body (its own masses and constants): the smaller block's
    ratio = model_critical_time_step(apart, "eigen") / each
    assert ratio == pytest.approx(1.0 - BELOW_EXACT, rel=1e-6), ratio


def test_mixed_law_of_one_material_is_the_one_material_law():
    """:func:`mixed_stiffness` with every automaton's constants equal is
    :func:`linear_stiffness` (measured 3e-16 of its largest entry, hex and FCC, with and
    without the moment term), dense and matrix-free."""
    for kind, cells in (("hex", 8), ("fcc", 4)):
        pk = _body(kind, cells, hole=False)
        b = pk.bonds()
        for cm in (0.0, 0.25):
            ref = linear_stiffness(pk.points, b, pk, GLASS, cm)
            args = (pk.points, b, pk, np.full(pk.n, GLASS.G), np.full(pk.n, GLASS.lam), cm)
            k = mixed_stiffness(*args)
            assert abs(k - ref).max() <= 1e-14 * abs(ref).max()
            z = np.sin(np.arange(ref.shape[0]) * 0.7)
            op = mixed_stiffness(*args, matrix_free=True)
            assert np.allclose(op @ z, ref @ z, rtol=0, atol=1e-13 * np.abs(ref @ z).max())
    with pytest.raises(ValueError, match="G and lam"):
        mixed_stiffness(pk.points, b, pk, np.ones(3), np.ones(pk.n))


@pytest.mark.parametrize("kind,cells", [("hex", 10), ("fcc", 4)])
def test_mixed_mean_strain_term_is_each_automatons_own(kind, cells):
    """Each automaton's λ on its own mean-strain term, against the energy evaluated directly
    (:func:`mca_fem.mca.linear.elastic_energy`, automaton by automaton, not through K): with
    G = 1 everywhere, ½ zᵀ (K(λ_i) − K(0)) z = Σ_i λ_i ½ dim² V0 ē_i², ē_i² from the energy at
    λ = 1 less that at λ = 0. A body with a hole (automata with missing neighbours), glass's
    λ below, steel's above; measured 0 (hex) and 2e-16 (FCC) relative."""
    from mca_fem.mca.linear import elastic_energy

    pk = _body(kind, cells, hole=True)
    b = pk.bonds()
    lam = np.where(pk.points[:, 1] > cells * R / 2, STEEL.lam, GLASS.lam)
    one = np.ones(pk.n)
    k = (mixed_stiffness(pk.points, b, pk, one, lam, 0.25)
         - mixed_stiffness(pk.points, b, pk, one, 0 * lam, 0.25))
    lam1, lam0 = Material(E=2.5, nu=0.25, rho=1.0), Material(E=2.0, nu=0.0, rho=1.0)
    rng = np.random.default_rng(5)
    for _ in range(3):
        z = rng.standard_normal(k.shape[0]) * R * 1e-3
        ebar2 = elastic_energy(pk.points, b, pk, lam1, z, 0.25) - elastic_energy(
            pk.points, b, pk, lam0, z, 0.25)  # ½ dim² V0 ē_i² per automaton
        ref = float(np.sum(lam * ebar2))
        assert 0.5 * z @ (k @ z) == pytest.approx(ref, rel=1e-12)
    # the matrix-free form of the two-material law is the assembled one
    g = np.where(lam == STEEL.lam, STEEL.G, GLASS.G)
    full = mixed_stiffness(pk.points, b, pk, g, lam, 0.25)
    op = mixed_stiffness(pk.points, b, pk, g, lam, 0.25, matrix_free=True)
    assert np.allclose(op @ z, full @ z, rtol=0, atol=1e-13 * np.abs(full @ z).max())


def test_near_incompressible_bodies_take_the_eigen_solve():
    """At ν = 0.49 the mean-strain term lifts surface modes above the lattice's (hex box: body
    λ_max 1.14 × the lattice's): the lattice's step would be unsafe, so it is not used."""
    mat = Material(E=70e9, nu=0.49, rho=2500.0)
    model = build_model(_body("hex", 30, hole=False), mat)
    assert lattice_step(model) is None
    lam_lattice = lattice_max_eigenvalue("hex", mat, model.c_moment, R)
    lam_body = (2.0 / model_critical_time_step(model, "eigen")) ** 2
    assert lam_body > 1.05 * lam_lattice
    assert model_critical_time_step(model) == model_critical_time_step(model, "eigen")


def test_weighted_models_take_the_eigen_solve_and_bad_input():
    from dataclasses import replace

    model = build_model(_body("hex", 20, hole=False), GLASS)
    assert lattice_step(model) is not None
    w = np.ones(model.n)
    w[:5] = 0.5
    assert lattice_step(replace(model, wi=w)) is None
    with pytest.raises(ValueError, match="method"):
        model_critical_time_step(model, "bloch")
    with pytest.raises(ValueError, match="does not apply"):
        model_critical_time_step(replace(model, wi=w), "lattice")
    with pytest.raises(ValueError, match="radius"):
        lattice_max_eigenvalue("hex", GLASS, 0.25, -1.0)
    with pytest.raises(ValueError, match="kind"):
        periodic_supercell("bcc", R)
    assert math.isfinite(lattice_time_step("fcc", [GLASS, STEEL], 0.25, R))


#: a stiff heavy material and a soft light one of about the same wave speed (G/rho 10.4e6 against
#: 10.4e6 m^2/s^2), and a stiff light one on a soft heavy one (alumina on lead)
SOFT_LIGHT = Material(E=21e9, nu=0.3, rho=780.0)
ALUMINA = Material(E=380e9, nu=0.22, rho=3900.0)
LEAD = Material(E=16e9, nu=0.44, rho=11300.0)


@pytest.mark.parametrize("pair", ["glass/steel", "steel/soft-light", "alumina/lead"])
@pytest.mark.parametrize("kind,cells", [("hex", 30), ("fcc", 10)])
def test_two_material_body_is_stable_at_its_critical_step(kind, cells, pair):
    """The reference is the dynamics itself: a bonded body of two materials (one below, one
    above) with small random velocities, 3,000 steps, stable at dt_crit and unstable 3 % above
    it (measured: stable at 1.0 (energy within 4e-5), blown up at 1.01, every case).

    The pairs between two materials are stiffer than the softer one's own while its automata
    keep their mass, so the interface's modes can lie above both lattices' limits: the body's
    lambda_max over the larger lattice limit, measured (hex, FCC): glass/steel 1.0033, 1.0076;
    steel/soft-light 1.136, 1.260; alumina/lead 0.988, 0.934. Glass/steel is unstable at the
    glass lattice's step (the limit taken before)."""
    a, b = {"glass/steel": (GLASS, STEEL), "steel/soft-light": (STEEL, SOFT_LIGHT),
            "alumina/lead": (ALUMINA, LEAD)}[pair]
    pk = _body(kind, cells, hole=False)
    mixed = build_model(pk, [a, b], mid=(pk.points[:, 1] > cells * R / 2).astype(np.int32))
    dt = model_critical_time_step(mixed)
    assert dt == model_critical_time_step(mixed, "eigen")
    assert not motion_grows(mixed, dt)
    assert motion_grows(mixed, 1.03 * dt)
    if pair == "glass/steel":
        assert motion_grows(mixed, lattice_time_step(kind, [a, b], mixed.c_moment, R))
