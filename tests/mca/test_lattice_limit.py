"""The lattice's stable step from a Bloch analysis of one cell (mca/lattice_limit.py) against
independent eigen-solves: of a periodic block (Bloch's theorem, to round-off) and of finite
bodies with free faces, holes, cut pairs and two materials (safe: never above the body's own
limit by more than 1e-3; close: within 5 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import packing as P
from mca_fem.mca.lattice_limit import (bloch_matrices, lattice_max_eigenvalue, lattice_time_step,
                                       periodic_supercell)
from mca_fem.mca.linear import linear_stiffness, lumped_mass
from mca_fem.mca.model import build_model
from mca_fem.mca.stable_step import max_eigenvalue
from mca_fem.mca.time_step import lattice_step, model_critical_time_step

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
    Two materials (glass below, steel above): the lattice's step against the smaller of the two
    bodies' eigen-solves, measured 0.9985 (hex), 0.990 (FCC); that is not the two-material
    body's own limit (the stepping test below: an open defect). (The eigen-solve
    of a mixed model takes the larger-c_p material for all: steel, whose G/rho is 10 % below
    glass's, so its step is 5 % above the glass body's own limit.)"""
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
    mixed = build_model(pk, [GLASS, STEEL], mid=(x[:, 1] > cells * R / 2).astype(np.int32))
    each = min(model_critical_time_step(build_model(pk, m), "eigen") for m in (GLASS, STEEL))
    ratio = model_critical_time_step(mixed, "lattice") / each
    assert 0.95 <= ratio <= 1.0 + 1e-3, ratio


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


def _grows(model, dt: float, steps: int = 3000) -> bool:
    """True when small random motion of ``model`` stepped at ``dt`` [s] grows (unstable)."""
    from mca_fem.bench.lattice import excite
    from mca_fem.mca.solver import MCASolver

    s = MCASolver(model, dt=dt, allow_unsafe=True, contacts=False)
    excite(s, 1)
    s.step(20)
    e0 = s.energies()["kinetic"] + s.energies()["elastic"]
    s.step(steps)
    e1 = s.energies()["kinetic"] + s.energies()["elastic"]
    return not (np.isfinite(e1) and e1 < 1.01 * e0)


@pytest.mark.xfail(strict=True, reason="open: a body of two materials is unstable at the "
                   "lattice's step of its fastest material (hex stable at 0.995, FCC at 0.99 of "
                   "it); a margin of 0.98 moved two growth/convergence tests, not applied yet "
                   "(docs/theory-mca.md, 'Several materials')")
@pytest.mark.parametrize("kind,cells", [("hex", 30), ("fcc", 10)])
def test_two_material_body_is_stable_at_its_critical_step(kind, cells):
    """The reference is the dynamics itself: a glass/steel body with small random velocities,
    3,000 steps. The interface's pairs are stiffer than glass's while the glass automata keep
    their mass, so the lattice's own limit is not a bound there (measured: unstable at 1.0 x
    the glass lattice's step, stable at 0.995 (hex) and 0.99 (FCC)). Passes once the body is
    stable at dt_crit and unstable 3 % above it (the limit stays sharp)."""
    pk = _body(kind, cells, hole=False)
    mixed = build_model(pk, [GLASS, STEEL], mid=(pk.points[:, 1] > cells * R / 2).astype(np.int32))
    dt = model_critical_time_step(mixed)
    assert not _grows(mixed, dt)
    assert _grows(mixed, 1.03 * dt)
