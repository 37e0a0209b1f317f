"""Unlinked contacts and breaks conserve energy and momentum.

References:
- the contact law is the gradient of its energy (finite differences, 1e-6 relative) and is C1
  at the contact onset (stress and stiffness vanish at e = 0);
- a confined rubble of fully broken automata, rattling frictionlessly between rigid walls, keeps
  its energy (no dissipation is left in it): the balance residual stays within 3 % of the
  initial energy over 2000 steps at 0.9 Δt_crit. Counting the compressed contacts in the
  automaton's mean strain (the first formulation) made the pressure force jump on at contact
  and gave +113 % over the same run; a linear contact (onset 0) +24 % (docs/theory-mca.md);
- a pair between a breakable and an unbreakable automaton unlinks on both sides the same step
  (no half-linked pair: momentum kept to round-off).
"""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.law import contact_energy, contact_stress
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.solver import MCASolver

M, ES = 100e9, 2e-3


@pytest.mark.parametrize("e", [-0.1 * ES, -0.7 * ES, -ES, -1.3 * ES, -5 * ES])
def test_contact_law_is_the_gradient_of_its_energy(e):
    h = 1e-7 * ES
    # the pair energy per unit area and reference length is twice the side energy
    d_energy = 2 * (contact_energy(M, e + h, ES) - contact_energy(M, e - h, ES)) / (2 * h)
    assert d_energy == pytest.approx(contact_stress(M, e, ES), rel=1e-6)


def test_contact_onset_is_c1_and_reaches_the_p_wave_modulus():
    tiny = 1e-9 * ES
    assert abs(contact_stress(M, -tiny, ES)) < 1e-12 * M  # no stress at touch
    slope0 = (contact_stress(M, -2 * tiny, ES) - contact_stress(M, -tiny, ES)) / tiny
    assert abs(slope0) < 1e-6 * M  # and no stiffness
    slope = (contact_stress(M, -3 * ES, ES) - contact_stress(M, -3 * ES - 1e-9, ES)) / 1e-9
    assert slope == pytest.approx(M, rel=1e-6)
    # onset 0: the linear law
    assert contact_stress(M, -1e-3, 0.0) == pytest.approx(-1e-3 * M)
    assert contact_energy(M, -1e-3, 0.0) == pytest.approx(0.25 * M * 1e-6)


def _rubble(friction: float, onset: float, safety: float = 0.9):
    r = 2.5e-4
    L = 40 * r
    pk = fill_region("hex", r, box([0, 0], [L, L]), [0, 0], [L, L])
    mat = Material(E=70e9, nu=0.22, rho=2500.0, friction=friction, contact_onset=onset,
                   strength=Fracture("strain", eps_crit=1e-12))  # every bond breaks at once
    solver = MCASolver(build_model(pk, mat), safety=safety)
    rng = np.random.default_rng(0)
    solver.state.v[:] = rng.normal(0.0, 10.0, solver.state.v.shape)
    x = pk.points
    for p, n in (([x[:, 0].min() - r, 0], [1, 0]), ([x[:, 0].max() + r, 0], [-1, 0]),
                 ([0, x[:, 1].min() - r], [0, 1]), ([0, x[:, 1].max() + r], [0, -1])):
        solver.add_wall(p, n, 0.0)
    return solver


def test_confined_rubble_keeps_its_energy():
    solver = _rubble(friction=0.0, onset=2e-3)
    solver.step(200)  # a pair breaks once it is stretched: all are broken by now
    assert not np.any(solver.state.st == P.LINKED)  # a rubble of contacts
    e_start = solver.energies()
    solver.step(1800)
    book = solver.energies()
    assert abs(book["residual"]) <= 0.03 * book["initial"], book
    assert book["friction"] == 0.0 and book["clipped"] == pytest.approx(0.0, abs=1e-12)
    # the energy left after the breaks stays in motion and contact storage (no drift out)
    assert book["kinetic"] + book["elastic"] == pytest.approx(
        e_start["kinetic"] + e_start["elastic"], rel=0.05)


def _bimaterial_pair():
    r = 5e-4
    pk = fill_region("hex", r, box([0, 0], [2.1 * r, 0.5 * r]), [0, 0], [2.1 * r, 0.5 * r])
    assert pk.n == 2
    tough = Material(E=70e9, nu=0.22, rho=2500.0)
    brittle = tough.with_(strength=Fracture("strain", eps_crit=1e-4))
    solver = MCASolver(build_model(pk, [tough, brittle], mid=np.array([0, 1])))
    solver.state.v[0] = [-2.0, 0.0]
    solver.state.v[1] = [2.0, 0.0]
    return solver


def test_a_breakable_unbreakable_pair_unlinks_on_both_sides():
    solver = _bimaterial_pair()
    m = solver.model.mass
    p0 = (m[:, None] * solver.state.v).sum(axis=0)
    solver.step(400)
    st = solver.state.st
    used = st != P.FREE
    assert not np.any(st[used] == P.LINKED), "the pair must unlink on both sides"
    assert np.all(st[used] == P.CONTACT)
    p1 = (m[:, None] * solver.state.v).sum(axis=0)
    assert np.allclose(p1, p0, atol=1e-12 * np.abs(m[:, None] * 2.0).sum())
    book = solver.energies()
    assert abs(book["residual"]) <= 1e-3 * book["initial"], book
    # the two automata fly apart at a speed set by the energy left after the break
    assert solver.state.v[1, 0] > 0 > solver.state.v[0, 0]
