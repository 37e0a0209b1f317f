"""Stress of 3D automata with missing neighbours (mca_fem/mca/surface3d.py, docs/theory-mca.md,
"Surface automata", 3D).

References: an independent NumPy evaluation of the fit (numpy.linalg.eigh), Hooke's law under an
imposed affine strain (any neighbour set), and the closed forms of a spherical cavity in an
infinite body: Lame's (remote all-round tension, tangential stress 1.5 s at the surface) and
Goodier's (remote uniaxial tension; built in mca_fem/bench/cavity_stress.py from
Papkovich--Neuber potentials and checked here against Southwell's equator and pole stresses).

Measured (the figures each test prints; load 12 on 2 cores):
* the fit against NumPy's eigh, 300 random fabrics (full rank, floored, repeated eigenvalues):
  3.8e-15, tolerance 1e-12;
* affine strain at nu = 0 on a block with a cavity, every automaton: FCC (3 to 12 sides)
  6.5e-9 relative (plain sum over V: 0.72), simple cubic (3 to 6 sides) 4.9e-9 (plain 0.50),
  tolerance 1e-7; complete stars bit for bit the kernels' stress;
* the references: Goodier's field traction-free to 1.2e-9 s, Southwell's equator stress and the
  pole stress to 1e-9, tolerance 1e-8;
* Lame, FCC r = 1 mm, cavity 6 mm: rim 0.957 of the continuum (plain 0.859), hemispheres
  0.956 / 0.958 (asymmetry 0.003), L2 away from the surface 0.030; tolerances 8 %, 0.01, 0.05;
* Goodier, FCC r = 0.5 mm (a/r = 12, validation): rim 0.930 / 0.966 at lattice shifts 0 / 0.5
  (plain 0.724 / 0.778), asymmetry 0.011 / 0.029, L2 away from the surface 0.023 / 0.024;
  tolerances 10 %, 0.05, 0.05.
The rim's remaining 3-7 % are the lattice's steps on the sphere (as in 2D, docs/theory-mca.md)
and, at nu = 0.3, 1.3 % the force law's pressure term at the surface (nu = 0: 0.975).
"""

import numpy as np
import pytest

from mca_fem.bench import cavity_stress as C
from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import ball, box, difference, fill_region
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.surface import KAPPA
from mca_fem.mca.surface3d import fabric_stress_3d, invariants, surface_stress_3d

EPS = 1e-7


def _reference_fit(f, m, v):
    """sym(S F) = M in F's eigenframe with NumPy (eigenvalues floored at KAPPA v)."""
    w, q = np.linalg.eigh(f)
    w = np.maximum(w, KAPPA * v)
    b = q.T @ m @ q
    return q @ (2.0 * b / (w[:, None] + w[None, :])) @ q.T


def _voigt(t):
    return np.array([t[0, 0], t[1, 1], t[2, 2], t[1, 2], t[0, 2], t[0, 1]])


def test_fabric_stress_3d_against_numpy():
    """Random fabrics (full rank, and with one or two directions below the floor, and
    degenerate eigenvalues) and sums: the kernel's Jacobi fit against numpy.linalg.eigh; a
    full-rank fabric returns the tensor whose tractions made M."""
    rng = np.random.default_rng(7)
    v = 1.0
    worst = 0.0
    for case in range(300):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        if case % 3 == 0:
            w = rng.uniform(0.3, 1.5, 3)
        elif case % 3 == 1:
            w = np.array([rng.uniform(0.3, 1.5), rng.uniform(0.0, 0.09), rng.uniform(0.0, 0.09)])
        else:
            w = np.array([0.5, 0.5, rng.uniform(0.2, 1.0)])  # a repeated eigenvalue
        f = q @ np.diag(w) @ q.T
        s = rng.standard_normal((3, 3))
        s = s + s.T
        m = 0.5 * (s @ f + f @ s)
        got = np.array(fabric_stress_3d(*_voigt(f), *_voigt(m), v))
        ref = _voigt(_reference_fit(f, m, v))
        worst = max(worst, np.abs(got - ref).max() / np.abs(ref).max())
        if case % 3 != 1:
            assert np.abs(got - _voigt(s)).max() <= 1e-12 * np.abs(s).max()
    print(f"fit against numpy eigh: {worst:.1e}")
    assert worst <= 1e-12


def _holed_block(kind, nu):
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    r = 0.5e-3
    lo, hi = [-4e-3, -3.5e-3, -3e-3], [4e-3, 3.5e-3, 3e-3]
    pk = fill_region(kind, r, difference(box(lo, hi), ball([0.3e-3, 0.2e-3, 0.1e-3], 1.9e-3)),
                     lo, hi)
    return build_model(pk, mat), mat


@pytest.mark.parametrize("kind", ["fcc", "sc"])
def test_fit_3d_exact_for_any_neighbour_set(kind):
    """nu = 0 (no pressure term): every side's traction is Hooke's under an affine strain (with
    its rotation), so the fitted stress is Hooke's for every automaton -- at the cavity, the
    faces, the edges and the corners -- while the plain sum over V is diluted there."""
    model, mat = _holed_block(kind, 0.0)
    eps = EPS * np.array([[1.0, 0.4, -0.2], [0.4, -0.7, 0.3], [-0.2, 0.3, 0.5]])
    skew = EPS * np.array([[0.0, -0.3, 0.2], [0.3, 0.0, -0.1], [-0.2, 0.1, 0.0]])
    z = analysis.affine_dofs(model, eps + skew)
    hooke = 2 * mat.G * _voigt(eps)
    sides = np.bincount(model.bonds.ravel(), minlength=model.n)
    assert sides.min() <= 4 and np.count_nonzero(sides < model.packing.n_c) > 100
    out, plain = [], []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        out.append(surface_stress_3d(solver))
        plain.append(solver.state.sig.copy())
        full = sides == model.packing.n_c
        np.testing.assert_array_equal(out[-1][full], solver.state.sig[full])  # bulk unchanged
    fit, plain = 0.5 * (out[0] - out[1]), 0.5 * (plain[0] - plain[1])
    scale = np.abs(hooke).max()
    err = np.abs(fit - hooke).max() / scale
    perr = np.abs(plain - hooke).max() / scale
    print(f"{kind} affine, nu = 0, sides {sides.min()}-{sides.max()}: fitted {err:.1e}, "
          f"plain {perr:.2f}")
    assert err <= 1e-7


def test_cavity_references():
    """The closed forms the cavity tests compare with: Goodier's field is traction-free on the
    cavity, in equilibrium, uniaxial far away, and gives Southwell's equator stress
    s (27 - 15 nu)/(2 (7 - 5 nu)) and the pole stress -s (3 + 15 nu)/(2 (7 - 5 nu));
    Lame's is traction-free with 1.5 s tangential at the surface."""
    G, nu, a, s = 1e9 / 2.6, 0.3, 6e-3, 1e3
    lam = 2 * G * nu / (1 - 2 * nu)
    K = lam + 2 * G / 3
    rng = np.random.default_rng(5)
    p = rng.standard_normal((40, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    _, _, sig = C.goodier_cavity(a * p, a, s, G, nu)
    trac = np.abs(np.einsum("nij,nj->ni", sig, p)).max() / s
    _, _, sig = C.goodier_cavity(np.array([[a, 0, 0], [0, 0, a], [80 * a, 30 * a, -50 * a]]),
                                 a, s, G, nu)
    eq = sig[0, 2, 2] / s
    pole = sig[1, 0, 0] / s
    far = np.abs(sig[2] / s - np.diag([0.0, 0.0, 1.0])).max()
    h = 1e-6
    y = np.array([[1.3 * a, 0.4 * a, 0.7 * a]])
    div = sum((C.goodier_cavity(y + h * np.eye(3)[j], a, s, G, nu)[2]
               - C.goodier_cavity(y - h * np.eye(3)[j], a, s, G, nu)[2])[0][:, j] / (2 * h)
              for j in range(3))
    _, _, sl = C.lame_cavity(a * p, a, s, G, K)
    ltrac = np.abs(np.einsum("nij,nj->ni", sl, p)).max() / s
    ltan = 0.5 * (np.trace(sl, axis1=1, axis2=2)) / s
    print(f"Goodier: traction {trac:.1e} s, equator {eq:.9f} (Southwell "
          f"{C.southwell_equator(nu):.9f}), pole {pole:.9f}, far {far:.1e}, "
          f"div {np.abs(div).max() * a / s:.1e} s/a; Lame traction {ltrac:.1e}")
    assert trac <= 1e-8 and far <= 1e-5 and np.abs(div).max() * a / s <= 1e-6
    assert abs(eq - C.southwell_equator(nu)) <= 1e-8
    assert abs(pole + (3 + 15 * nu) / (2 * (7 - 5 * nu))) <= 1e-8
    assert ltrac <= 1e-12 and np.abs(ltan - 1.5).max() <= 1e-12


def test_invariants():
    """sigma_m and the von Mises stress of the written tensor: a uniaxial stress gives s/3, s."""
    sm, seq = invariants(np.array([[0.0, 0.0, 2.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0, 0, 0]]))
    np.testing.assert_allclose(sm, [2 / 3, 0.0])
    np.testing.assert_allclose(seq, [2.0, np.sqrt(3.0)])


def _rim_figures(kind, load, radius, shift=0.0, half=C.HALF, method="direct"):
    sol = C.solve_cavity(kind, radius, load, shift, half=half, method=method)
    assert sol["residual"] <= 1e-10
    f, p = C.rim_ratios(sol["sig"], sol), C.rim_ratios(sol["plain"], sol)
    x0 = sol["model"].x0
    interior = sol["solved"] & (np.linalg.norm(x0, axis=1) - C.CAVITY > 5 * radius)
    l2in = C.l2(sol["sig"], sol, interior)
    print(f"{kind} {load} a/r = {C.CAVITY / radius:.0f} shift {shift}: rim {f['all']:.3f} "
          f"({f['count']} automata; north {f['north']:.3f} south {f['south']:.3f}, asymmetry "
          f"{f['asymmetry']:.3f}; quadrants {f['sector_min']:.3f}-{f['sector_max']:.3f}); "
          f"plain {p['all']:.3f} (asymmetry {p['asymmetry']:.3f}); L2 interior {l2in:.3f}")
    return f, p, l2in


def test_cavity_hydrostatic_fcc():
    """FCC automata (r = 1 mm) at a spherical cavity (6 mm) under remote all-round tension:
    the mean tangential stress of the automata within one diameter of the surface against
    Lame's 1.5 s (at the same centres) within 8 % (the plain sum over V: 13 % low), the two
    hemispheres within 1 % of each other, the field away from the surface within 5 %."""
    f, p, l2in = _rim_figures("fcc", "hydrostatic", 1e-3, half=14e-3, method="cg")
    assert abs(f["all"] - 1) <= 0.08 and abs(p["all"] - 1) > 0.08
    assert f["asymmetry"] <= 0.01
    assert l2in <= 0.05


@pytest.mark.validation
@pytest.mark.parametrize("shift", [0.0, 0.5])
def test_cavity_uniaxial_fcc_fine(shift):
    """FCC automata (r = 0.5 mm, a/r = 12) at a spherical cavity under remote uniaxial tension:
    the meridional stress of the automata within one diameter of the surface and of the equator
    plane against Goodier's field (Southwell's 2.045 s at the equator) within 10 % (plain: 28 %
    low), north and south of the equator within 5 % of each other, the field away from the
    surface within 5 %; two lattice shifts."""
    f, p, l2in = _rim_figures("fcc", "uniaxial", 0.5e-3, shift, half=12e-3, method="cg")
    assert abs(f["all"] - 1) <= 0.10 and abs(p["all"] - 1) > 0.10
    assert f["asymmetry"] <= 0.05
    assert l2in <= 0.05


def test_fit_3d_without_rest_lengths():
    """A gathered MPI snapshot holds no r0: the fit then takes a contact's rest length as
    r_i + r_j. With some pairs unlinked into contacts (compressed and open ones) on a lattice,
    whose r0 is 2r, both give the same stress."""
    from types import SimpleNamespace

    from mca_fem.mca import params as P

    model, _ = _holed_block("fcc", 0.3)
    solver = MCASolver(model, dt=1e-12)
    grad = EPS * np.array([[-1.0, 0.2, 0.0], [0.2, 0.5, 0.1], [0.0, 0.1, 0.3]])
    analysis.impose(solver, analysis.affine_dofs(model, grad))
    s = solver.state
    linked = np.flatnonzero(s.st == P.LINKED)
    s.st[linked[::7]] = P.CONTACT  # compressed along x, stretched along y: both kinds
    full = surface_stress_3d(solver)
    view = SimpleNamespace(x=s.x, nbr=s.nbr, st=s.st, sig=s.sig)
    bare = surface_stress_3d(SimpleNamespace(model=model, state=view))
    assert np.count_nonzero(np.any(full != s.sig, axis=1)) > 100
    np.testing.assert_allclose(bare, full, rtol=0, atol=1e-12 * np.abs(full).max())
