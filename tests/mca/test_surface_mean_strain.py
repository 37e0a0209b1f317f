"""The mean strain of 2D automata with missing neighbours (issue 18 item 5).

References: (1) closed forms of an affine strain: an isochoric strain diag(g, -g) and a simple
shear have zero trace, so the mean strain (half the trace of the strain an automaton's pairs
see) is 0 at a free surface as in the bulk, and eps I gives eps; the plain mean (1/N_c) sum e
gives g/6 on the top row of a hex block. (2) The forces are the gradient of the stored energy:
central differences of ``stored_energy`` (exact up to O(h^2)) against the kernels' forces on
a block with free surfaces and broken pairs (so stars of 2 to 6 pairs). (3) The independent
NumPy weights of ``mca/linear.py`` against the kernels' (one formula, two codes), and the
linearised operator with them against the kernel forces. (4) The default ("plain") keeps the
plain mean (1/N_c) sum e bit for bit. ``MCAModel.surface_strain = "fitted"``.
"""

from dataclasses import replace

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import kernels2d as k2
from mca_fem.mca import params as P
from mca_fem.mca.linear import mean_strain_weights
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

MAT = Material(E=2e9, nu=0.3, rho=1500.0)


def _fitted(*args, **kw):
    return replace(block(*args, **kw), surface_strain="fitted")


def _ebar(solver, x):
    s, m = solver.state, solver.model
    eb = np.empty(m.n)
    aw = np.empty(s.st.shape[0])
    k2.mean_strain(x, solver._weight_points, s.nbr, s.st, s.r0, m.capacity, m.packing.n_c, eb, aw)
    return eb, aw


def test_affine_strains_give_the_continuum_mean_strain_at_the_surface():
    model = _fitted("hex", (12, 8), 1e-3, MAT)
    solver = MCASolver(model)
    s = solver.state
    n_c = model.packing.n_c
    linked = (s.st == P.LINKED).reshape(model.n, -1).sum(axis=1)
    full = linked >= n_c
    _, aw0 = _ebar(solver, model.x0)
    # corners of two pairs (two directions: no fitted trace) keep the plain weights
    plain_rows = ~full & np.all(aw0.reshape(model.n, -1) == 1.0, axis=1)
    assert plain_rows.sum() <= 4 and np.all(linked[plain_rows] == 2)
    surf = ~full & ~plain_rows
    g = 1e-7
    worst = {}
    # the surface weights' scale s = 1/sqrt(2) (balanced pressure shares): eps I gives eps s
    for name, eps, expect, bulk in [("pure shear", np.diag([g, -g]), 0.0, 0.0),
                                    ("simple shear", np.array([[0.0, g], [g, 0.0]]), 0.0, 0.0),
                                    ("isotropic", g * np.eye(2), g / np.sqrt(2), g)]:
        eb, aw = _ebar(solver, model.x0 @ (np.eye(2) + eps).T)
        # second order of the finite pair geometry: |e - n.eps.n| <= g^2
        worst[name] = np.abs(eb[surf] - expect).max() / g
        assert np.abs(eb[full] - bulk).max() <= 1e-5 * g
        assert worst[name] <= 1e-5
    print(f"surface automata {surf.sum()} (2-5 pairs): |ebar - tr/2| / g", worst)
    # the plain mean on the top row, the defect this removes: g/6 under pure shear
    top = np.isclose(model.x0[:, 1], model.x0[:, 1].max()) & (linked == 4)
    x = model.x0 @ (np.eye(2) + np.diag([g, -g])).T
    e = np.zeros(s.st.shape[0])
    lk = s.st == P.LINKED
    nb = s.nbr.astype(np.int64)
    rows = np.repeat(np.arange(model.n), model.capacity)
    e[lk] = (np.linalg.norm(x[nb[lk]] - x[rows[lk]], axis=1) - s.r0[lk]) / s.r0[lk]
    plain = e.reshape(model.n, -1).sum(axis=1) / n_c
    assert np.allclose(plain[top], g / 6, rtol=1e-5)
    eb, aw = _ebar(solver, model.x0)
    assert np.all(aw.reshape(model.n, -1)[full] == 1.0)  # complete stars: the plain weights


def _broken_block():
    """A hex block with free faces and a few broken pairs (stars of 2 to 6 linked pairs)."""
    model = _fitted("hex", (10, 8), 1e-3, MAT, c_moment=0.25)
    solver = MCASolver(model, contacts=True)
    s = solver.state
    rng = np.random.default_rng(5)
    cand = np.flatnonzero(s.st == P.LINKED)
    cut = rng.choice(cand, 12, replace=False)
    s.st[cut] = P.CONTACT
    s.st[s.mir[cut]] = P.CONTACT
    s.r0[cut] = 2 * model.packing.radius
    s.r0[s.mir[cut]] = 2 * model.packing.radius
    solver._has_contacts = True
    return model, solver


def test_forces_are_the_gradient_of_the_stored_energy():
    model, solver = _broken_block()
    s = solver.state
    rng = np.random.default_rng(9)
    r = model.packing.radius
    s.x[:] = model.x0 + 2e-4 * r * rng.standard_normal(s.x.shape)
    x_ref = s.x.copy()
    # the normal law only: tau and mom are history variables, not functions of x
    s.tau[:] = 0.0
    s.mom[:] = 0.0
    eb, aw = _ebar(solver, x_ref)
    s.ebar[:] = eb
    m = model
    f = np.zeros_like(s.x)
    k2.pair_forces(s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, s.st, s.r0, s.epl, s.gpl, s.tau,
                   s.mom, s.wp, m.capacity, m.packing.contact_area, s.ebar, s.sig_m, s.sig_eq, f,
                   s.trq, s.fclip, False, s.heal, 0.0, aw)
    linked = (s.st == P.LINKED).reshape(model.n, -1).sum(axis=1)
    assert linked.min() <= 3 and np.any(aw.reshape(model.n, -1).max(axis=1) > 1)

    def energy(x):
        s.x[:] = x
        eb, _ = _ebar(solver, x)
        s.ebar[:] = eb
        return solver.stored_energy()

    h = 1e-7 * r
    probe = np.flatnonzero(linked < model.packing.n_c)[::3]
    errs = []
    for i in probe:
        for d in range(2):
            xp = x_ref.copy()
            xm = x_ref.copy()
            xp[i, d] += h
            xm[i, d] -= h
            g = (energy(xp) - energy(xm)) / (2 * h)
            errs.append(abs(g + f[i, d]))
    err = max(errs) / np.abs(f).max()
    print(f"{probe.size} surface automata: |dW/dx + f| / max|f| = {err:.1e}")
    assert err <= 3e-8  # measured 2.6e-9 (central differences, h = 1e-7 r)


def test_linear_weights_match_the_kernels():
    model = _fitted("hex", (9, 7), 1e-3, MAT)
    solver = MCASolver(model)
    s = solver.state
    _, aw = _ebar(solver, model.x0)
    b = model.bonds
    ends = np.r_[b[:, 0], b[:, 1]]
    d = model.x0[b[:, 1]] - model.x0[b[:, 0]]
    nv = d / np.linalg.norm(d, axis=1)[:, None]
    a = mean_strain_weights(model.n, ends, np.r_[nv, -nv], model.packing.n_c)
    # the kernels' weight of each bond end, from its slot
    cap = model.capacity
    slot = {}
    for k in np.flatnonzero(s.st == P.LINKED):
        slot[(k // cap, int(s.nbr[k]))] = k
    got = np.array([aw[slot[(int(i), int(j))]] for i, j in zip(ends, np.r_[b[:, 1], b[:, 0]])])
    assert np.allclose(got / model.packing.n_c, a, rtol=0, atol=1e-14)
    assert np.any(np.abs(a - 1 / 6) > 0.05)
    sums = np.bincount(ends, a, minlength=model.n)
    count = np.bincount(ends, minlength=model.n)
    two = count == 2  # corners: two directions, the plain weights
    # any other star of the hex lattice: the fitted trace's weights (sum 1) times s = 1/sqrt(2)
    assert np.allclose(sums[~two & (count < model.packing.n_c)], 1 / np.sqrt(2))
    assert np.allclose(sums[two], 2 / model.packing.n_c) and two.sum() <= 4


def test_linear_operator_with_the_weights_matches_the_kernels():
    """At displacement amplitude 1e-8 r the kernel forces equal -K z of the linearised law
    with the same weights (the neglected geometric terms are O(1e-8)); K is the Hessian of
    its direct energy."""
    from mca_fem.mca import analysis
    from mca_fem.mca.linear import elastic_energy, linear_stiffness

    model = _fitted("hex", (12, 12), 1e-3, MAT, c_moment=0.4)
    rng = np.random.default_rng(3)
    z = 1e-8 * rng.standard_normal(model.n * 3)
    z[: 2 * model.n] *= model.packing.radius
    k = linear_stiffness(model.x0, model.bonds, model.packing, MAT, 0.4, surface_strain="fitted")
    solver = MCASolver(model, dt=1e-12)
    analysis.impose(solver, z)
    f = solver.state.f.ravel()
    f_lin = -(k @ z)[: 2 * model.n]
    err = np.abs(f - f_lin).max() / np.abs(f_lin).max()
    plain = linear_stiffness(model.x0, model.bonds, model.packing, MAT, 0.4)
    err_plain = np.abs(f + (plain @ z)[: 2 * model.n]).max() / np.abs(f_lin).max()
    w = elastic_energy(model.x0, model.bonds, model.packing, MAT, z, 0.4, surface_strain="fitted")
    print(f"|f + K z| / max: {err:.1e} (against the plain operator {err_plain:.1e})")
    assert err <= 1e-6
    assert err_plain > 1e-3  # the weights are seen
    assert 0.5 * z @ (k @ z) == pytest.approx(w.sum(), rel=1e-12)


def test_energy_is_conserved_with_the_weights():
    """Velocity Verlet's half-step energy of a free hex block with random velocities (strain
    ~1e-4, dt = 0.5 dt_crit, 5,000 steps) stays within 5e-5 of E0 (measured 4.7e-6 over
    10,000 steps; the plain law 5.0e-6; the non-energy-exact h10 form drifted 1.7e-1)."""
    model = _fitted("hex", (20, 20), 1e-3, Material(E=1e9, nu=0.3, rho=1000.0), c_moment=0.25)
    solver = MCASolver(model, safety=0.5)
    rng = np.random.default_rng(11)
    s = solver.state
    c, r = MAT.c_p, model.packing.radius
    s.v[:] = 1e-4 * c * rng.standard_normal(s.v.shape) / np.sqrt(2)
    s.om[:] = 1e-4 * c / r * rng.standard_normal(s.om.shape)
    en = []
    for _ in range(50):
        solver.step(100)
        en.append(solver.total_energy())
    dev = np.abs(np.array(en) - solver.e0).max() / solver.e0
    print(f"fitted: max |E - E0| / E0 = {dev:.1e}")
    assert dev <= 5e-5


def test_energy_book_closes_through_breaks_with_the_weights():
    """Random velocities break about a quarter of the sides (strain criterion, 2,000 steps):
    the book (kinetic + stored + released + dissipated) closes to 1e-2 of E0 (measured
    1.1e-3; the plain law 1.0e-3 on the same run; each break recomputes the weights and the
    mean strain of the new linked set, apply_breaks)."""
    from mca_fem.mca.response import Fracture

    mat = Material(E=1e9, nu=0.3, rho=1000.0, strength=Fracture("strain", eps_crit=3e-4))
    model = _fitted("hex", (16, 16), 1e-3, mat, c_moment=0.25)
    solver = MCASolver(model, safety=0.5)
    rng = np.random.default_rng(4)
    s = solver.state
    s.v[:] = 4e-4 * mat.c_p * rng.standard_normal(s.v.shape) / np.sqrt(2)
    solver.step(2000)
    book = solver.energies()
    broken = int((s.st == P.CONTACT).sum())
    print(f"fitted: {broken} sides broken, residual {book['residual'] / solver.e0:.1e} of E0")
    assert broken > 500
    assert abs(book["residual"]) <= 1e-2 * solver.e0


def test_plain_default_keeps_the_plain_mean():
    model = block("hex", (8, 6), 1e-3, MAT)
    solver = MCASolver(model)
    s = solver.state
    rng = np.random.default_rng(2)
    x = model.x0 + 1e-4 * model.packing.radius * rng.standard_normal(s.x.shape)
    eb, aw = _ebar(solver, x)
    lk = s.st == P.LINKED
    nb = s.nbr.astype(np.int64)
    rows = np.repeat(np.arange(model.n), model.capacity)
    e = np.zeros(s.st.shape[0])
    e[lk] = (np.linalg.norm(x[nb[lk]] - x[rows[lk]], axis=1) - s.r0[lk]) / s.r0[lk]
    assert np.all(aw == 1.0)
    assert np.allclose(eb, e.reshape(model.n, -1).sum(axis=1) / model.packing.n_c, rtol=1e-12)


if __name__ == "__main__":
    pytest.main([__file__, "-q", "-s"])
