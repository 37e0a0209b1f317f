"""Rigid bodies in penalty contact with the FE boundary (mca_fem.fem.rigid_contact).

Reference (closed form, independent of the code): a rigid mass M at v0 hitting the end of a
long bar of impedance Z = rho c A (here a strip with nu = 0, so that plane strain is exactly
uniaxial and c = sqrt(E/rho) without dispersion) feels, until the wave reflected at the far end
comes back at 2 L / c, the force Z v0 exp(-Z t / M), and its velocity is v0 exp(-Z t / M).

Measured (h = 1 mm, W = 4 h, L = 0.1 m, M = half the bar's mass, penalty 1, safety 0.9):
velocity within 1.07 % of v0 at every step; the force, which rings about the closed form at the
end nodes' contact frequency, within 1.5 % of Z v0 in the mean over each tenth of the window.
Halving h halves the error (0.54 %, first order: the penalty depth ~ h/2); penalty 0.25 / 4
gives 2.4 % / 0.91 %. Momentum (rigid + FE, no support) is conserved to round-off; the energy
book (FE + body + contact stored) closes to 2.7e-4 of the input at safety 0.9 and -3.0e-5 at
0.45 on this flat-on-flat impact (the end nodes chatter on and off the face), and to -3.1e-5
on the disc hitting the plate (tests/scenes/test_fem_contact.py). The optional C1 onset ramp
(strain 1e-2) closes it to -5.0e-5 at safety 0.9, its softer contact within 2.4 % of v0.
"""

from __future__ import annotations

import math

import pytest

from fem_helpers import rel  # noqa: F401  (the shared helpers: import before dolfinx)

import numpy as np
from mpi4py import MPI

from mca_fem.materials import Material

MAT = Material(E=200e9, nu=0.0, rho=7800.0, name="bar")
V0 = 10.0


def _bar_impact(h: float, penalty: float = 1.0, safety: float = 0.9, L: float = 0.1,
                onset: float = 0.0):
    """The mass on the bar; returns the histories (t, force on the mass, its velocity) up
    to 0.95 of the return time, the solver, the contact and (Z, M)."""
    from mca_fem.fem import ElasticModel, ExplicitSolver, load
    from mca_fem.fem.rigid_contact import RigidBody, RigidContact
    from mca_fem.meshes import rectangle

    W = 4 * h
    geo = load(rectangle(L, W, h, structured=True), MPI.COMM_SELF)
    model = ElasticModel.create(geo, MAT, plane="strain")
    Z, M = MAT.rho * MAT.c_p * W, 0.5 * MAT.rho * W * L
    body = RigidBody("mass", "plane", [-1e-9, 0.0], [V0, 0.0], normal=[1.0, 0.0], mass=M)
    rc = RigidContact([body], penalty=penalty, onset=onset)
    s = ExplicitSolver(model, [], contacts=[rc], safety=safety)
    n = int(0.95 * 2 * L / MAT.c_p / s.dt)
    hist = np.zeros((n, 3))
    for k in range(n):
        s.step()
        hist[k] = s.state.t, -rc.force[0, 0], rc.velocity[0, 0]
    return hist, s, rc, (Z, M)


def _errors(hist, Z: float, M: float) -> tuple[float, float]:
    """(max velocity error / v0, max over ten windows of the mean force error / Z v0)."""
    t, f, v = hist.T
    tau = M / Z
    v_err = float(np.abs(v - V0 * np.exp(-t / tau)).max() / V0)
    edges = np.linspace(0.0, t[-1], 11)
    f_err = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (t > a) & (t <= b)
        exact = Z * V0 * tau * (math.exp(-a / tau) - math.exp(-b / tau)) / (b - a)
        f_err = max(f_err, abs(f[sel].mean() - exact) / (Z * V0))
    return v_err, f_err


@pytest.fixture(scope="module")
def coarse():
    return _bar_impact(1e-3)


def test_mass_on_bar_follows_the_impedance_law(coarse):
    hist, s, rc, (Z, M) = coarse
    v_err, f_err = _errors(hist, Z, M)
    assert v_err < 0.03, v_err  # measured 0.0107
    assert f_err < 0.05, f_err  # measured 0.015
    assert hist[-1, 2] < 0.1 * V0  # the mass has given up most of its momentum


def test_mass_on_bar_converges_with_mesh_and_penalty(coarse):
    hist, _, _, zm = coarse
    v1, _ = _errors(hist, *zm)
    fine, _, _, zm_f = _bar_impact(5e-4)
    v2, f2 = _errors(fine, *zm_f)
    assert v2 < 0.7 * v1, (v1, v2)  # measured 0.0107 -> 0.0054 (first order)
    assert f2 < 0.03, f2  # measured 0.0081
    soft, _, _, zm_s = _bar_impact(1e-3, penalty=0.25)
    assert _errors(soft, *zm_s)[0] > 1.5 * v1  # measured 0.024 vs 0.0107


def test_momentum_is_exchanged_exactly(coarse):
    _, s, rc, (Z, M) = coarse
    nown = s.model.V.dofmap.index_map.size_local
    m = s.mass.reshape(-1, 2)[:nown]
    v = s.state.v.x.array.reshape(-1, 2)[:nown]
    p = (m * v).sum(axis=0) + rc.momentum()
    assert abs(p[0] / (M * V0) - 1) < 1e-10, p
    assert abs(p[1]) < 1e-10 * M * V0, p


def test_energy_book_closes_and_converges_with_the_step(coarse):
    _, s, rc, (Z, M) = coarse
    e_in = 0.5 * M * V0**2
    r1 = (s.energies.balance - e_in) / e_in
    kin, strain = s.full_step_energies()
    assert kin + strain > 0.9 * e_in  # the energy went into the bar
    assert abs(r1) < 1e-3, r1  # measured 2.7e-4 (flat face: chatter of the end nodes)
    _, s2, _, _ = _bar_impact(1e-3, safety=0.45)
    r2 = (s2.energies.balance - e_in) / e_in
    assert abs(r2) < 0.25 * abs(r1), (r1, r2)  # measured -3.0e-5 (faster than dt^2)


def test_onset_ramp_smooths_the_book(coarse):
    """The C1 onset (stiffness rising over a strain of 1e-2): the end nodes' chatter books
    less error (measured -5.0e-5 against 2.7e-4 linear), the softer contact follows the closed
    form less closely (measured 2.4 % against 1.07 %)."""
    _, s_lin, _, (Z, M) = coarse
    hist, s, rc, _ = _bar_impact(1e-3, onset=1e-2)
    e_in = 0.5 * M * V0**2
    r_lin = (s_lin.energies.balance - e_in) / e_in
    r = (s.energies.balance - e_in) / e_in
    assert abs(r) < 0.5 * abs(r_lin), (r, r_lin)
    assert _errors(hist, Z, M)[0] < 0.05


def test_stable_step_includes_the_contact():
    """The step with the contact is below the bare model's and runs stably at the computed
    limit itself (safety 1)."""
    from mca_fem.fem import ElasticModel, ExplicitSolver, load
    from mca_fem.fem.rigid_contact import RigidBody, RigidContact
    from mca_fem.meshes import rectangle

    h = 1e-3
    geo = load(rectangle(0.02, 4 * h, h, structured=True), MPI.COMM_SELF)
    model = ElasticModel.create(geo, MAT, plane="strain")
    bare = ExplicitSolver(model, [])
    punch = RigidBody("punch", "plane", [-1e-9, 0.0], [V0, 0.0], normal=[1.0, 0.0])
    rc = RigidContact([punch])
    s = ExplicitSolver(model, [], contacts=[rc], safety=1.0)
    omega_k = 2.0 / bare.dt_crit
    assert s.dt_crit == pytest.approx(2.0 / math.sqrt(omega_k**2 + rc.omega2()), rel=1e-9)
    # the largest contact frequency (a corner node on the rigid face) resolved: omega dt <= 1
    nd = rc.nodes
    m = s.mass[nd.dofs[:, 0]]
    assert math.sqrt((nd.k / m).max()) * s.dt_crit <= 1.0 + 1e-12
    assert s.dt_crit < bare.dt_crit
    res = s.run(int(4e-6 / s.dt), check_every=50)  # the punch drives in 40 um: pressed
    assert res.status == "ok", res.message
    assert np.isfinite(s.state.u.x.array).all()
    assert s.energies.impactor_work > 0  # the kinematic punch put work in


def test_bad_bodies_are_refused():
    from mca_fem.fem import ElasticModel, ExplicitSolver, load
    from mca_fem.fem.rigid_contact import RigidBody, RigidContact
    from mca_fem.meshes import rectangle

    with pytest.raises(ValueError, match="radius"):
        RigidBody("b", "ball", [0, 0], [1, 0], radius=0.0)
    with pytest.raises(ValueError, match="normal"):
        RigidBody("p", "plane", [0, 0], [1, 0])
    with pytest.raises(ValueError, match="penalty"):
        RigidContact([RigidBody("b", "ball", [0, 0], [1, 0], radius=1.0)], penalty=-1)
    geo = load(rectangle(0.02, 0.004, 1e-3, structured=True), MPI.COMM_SELF)
    model = ElasticModel.create(geo, MAT, plane="strain")
    inside = RigidBody("ball", "ball", [0.0, 0.002], [1.0, 0.0], radius=1e-3, mass=1.0)
    with pytest.raises(ValueError, match="'ball'.*starts inside the FE body"):
        ExplicitSolver(model, [], contacts=[RigidContact([inside])])
