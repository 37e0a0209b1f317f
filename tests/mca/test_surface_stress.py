"""Stress of automata with missing neighbours (mca_fem/mca/surface.py, docs/theory-mca.md,
"Surface automata").

References: Hooke's law under an imposed affine strain (any neighbour set), the continuum
uniaxial-stress state parallel to a flat free face, Kirsch's solution at the rim of a hole
(mca_fem/bench/hole_stress.py) and the J2 yield condition. The plain Love--Weber average that the
kernels used before (:func:`mca_fem.mca.analysis.plain_love_weber_2d`) is printed beside the
fitted stress: it is 15 % low at a flat face and 17-25 % low at the rim of a hole.

Measured (the figures each test prints):
* affine strain at nu = 0 on a holed plate, every automaton (2 to 6 sides): 7.6e-9 relative
  (plain average: 0.64), tolerance 1e-7;
* uniaxial stress parallel to a close-packed face, nu = 0.3: outer row sigma_xx +2.2 %,
  sigma_zz +3.4 % (plain -14.9 %, +7.2 %), tolerance 5 %; the zigzag face (lattice turned by
  90 deg): outer row mean -6.8 % (plain -32 %), tolerance 10 %;
* Kirsch, r = 0.5 mm, hole 30 mm: rim within +-10 deg of the net section 0.998 / 0.991 of the
  continuum (top / bottom) with the lattice as filled, 0.878 / 0.912 with it shifted by half a
  row (plain: 0.830 / 0.824, 0.745 / 0.775), tolerances 5 % and 15 %; r = 0.25 mm, four shifts
  (validation): 0.932-0.967, asymmetry <= 0.019, tolerances 10 % and 5 %;
* J2 at 1.1 times the yield strain: every solved automaton yields, the outer row included
  (plain average: the outer row, at 0.916 sigma_y, stays elastic: 856 of 914 yield), and sits
  on the yield surface to 1e-12.
"""

import numpy as np
import pytest

from mca_fem.bench import hole_stress as H
from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import ball, box, difference, fill_region
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

EPS = 1e-7


def _odd(model, z, what="sig"):
    out = []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        out.append(solver.state.sig.copy() if what == "sig"
                   else analysis.plain_love_weber_2d(solver))
    return 0.5 * (out[0] - out[1])


def test_fit_exact_for_any_neighbour_set():
    """nu = 0 (no pressure term): every side's traction is Hooke's under an affine strain, so
    the fitted stress is Hooke's for any set of sides, at the hole, the faces and the corners."""
    mat = Material(E=1e9, nu=0.0, rho=1000.0)
    r = 0.5e-3
    pk = fill_region("hex", r, difference(box([-8e-3, -6e-3], [8e-3, 6e-3]),
                                          ball([0.4e-3, 0.3e-3], 3.3e-3)),
                     [-8e-3, -6e-3], [8e-3, 6e-3])
    model = build_model(pk, mat)
    eps = EPS * np.array([[1.0, 0.4], [0.4, -0.7]])
    grad = eps + EPS * np.array([[0.0, -0.3], [0.3, 0.0]])  # with a rotation
    z = analysis.affine_dofs(model, grad)
    hooke = 2 * mat.G * np.array([eps[0, 0], eps[1, 1], eps[0, 1], 0.0])
    sides = np.bincount(model.bonds.ravel(), minlength=model.n)
    assert sides.min() <= 3 and np.count_nonzero(sides < 6) > 50
    scale = np.abs(hooke).max()
    err = np.abs(_odd(model, z) - hooke).max() / scale
    plain = np.abs(_odd(model, z, "plain") - hooke).max() / scale
    print(f"affine, nu = 0, sides {sides.min()}-{sides.max()}: fitted {err:.1e}, plain {plain:.2f}")
    assert err <= 1e-7


def _uniaxial_strip(nu, rotation, material=None, scale=1.0):
    mat = material or Material(E=1e9, nu=nu, rho=1000.0)
    model = block("hex", (34, 30), 1e-3, mat, c_moment=0.25, rotation=rotation)
    x0 = model.x0
    grad = scale * np.diag([EPS, -nu / (1 - nu) * EPS])
    lo, hi = x0.min(axis=0), x0.max(axis=0)
    ends = np.minimum(x0[:, 0] - lo[0], hi[0] - x0[:, 0])
    z, res = analysis.solve_equilibrium(model, ends < 5e-3, analysis.affine_dofs(model, grad))
    assert res <= 1e-10
    # the outer row: a close-packed face's automata; a zigzag face's tips and valleys (1 r apart)
    outer = (ends > 10e-3) & (np.minimum(x0[:, 1] - lo[1], hi[1] - x0[:, 1]) < 1.5e-3)
    return model, z, outer, mat.E * scale * EPS / (1 - nu ** 2)


@pytest.mark.parametrize("rotation,tol", [(0.0, 0.05), (np.pi / 2, 0.10)])
def test_flat_free_face_outer_row(rotation, tol):
    """Uniaxial plane-strain stress parallel to a free face: the outer row against the
    continuum (sigma_xx = E eps/(1 - nu^2), sigma_zz = nu sigma_xx), away from the loaded ends;
    close-packed face (each automaton: 4 sides) automaton by automaton, zigzag face (3 and 5
    sides alternating: the protruding ones carry less, as a stepped surface does) on the mean."""
    nu = 0.3
    model, z, outer, sxx = _uniaxial_strip(nu, rotation)
    sig, plain = _odd(model, z), _odd(model, z, "plain")
    if rotation == 0.0:
        ex = np.abs(sig[outer, 0] / sxx - 1).max()
        ez = np.abs(sig[outer, 3] / (nu * sxx) - 1).max()
        print(f"close-packed face: outer row sxx {ex:+.3f}, szz {ez:+.3f}; plain sxx "
              f"{np.abs(plain[outer, 0] / sxx - 1).max():.3f}")
        assert ex <= tol and ez <= tol
    else:
        ex = abs(sig[outer, 0].mean() / sxx - 1)
        print(f"zigzag face: outer row mean sxx {ex:.3f} off; plain "
              f"{abs(plain[outer, 0].mean() / sxx - 1):.3f}")
        assert ex <= tol


@pytest.mark.parametrize("shift,tol", [(0.0, 0.05), (0.5, 0.15)])
def test_hole_rim_against_kirsch(shift, tol):
    """Mean hoop stress of the automata within one diameter of the hole edge, +-10 deg of the
    net section, against Kirsch at the same centres (r = 0.5 mm, hole 30 mm)."""
    sol = H.solve_hole(0.5e-3, shift)
    assert sol["residual"] <= 1e-10
    top, bot = H.rim_ratio(sol["sig"], sol, 1), H.rim_ratio(sol["sig"], sol, -1)
    ptop, pbot = H.rim_ratio(sol["plain"], sol, 1), H.rim_ratio(sol["plain"], sol, -1)
    x0 = sol["model"].x0
    interior = sol["solved"] & (np.hypot(x0[:, 0], x0[:, 1]) - H.HOLE > 5 * 0.5e-3)
    l2in = H.l2(sol["sig"], sol, interior)
    print(f"shift {shift}: rim top {top:.3f} bottom {bot:.3f} (plain {ptop:.3f} {pbot:.3f}); "
          f"L2 all {H.l2(sol['sig'], sol, sol['solved']):.3f} interior {l2in:.3f}")
    assert abs(top - 1) <= tol and abs(bot - 1) <= tol
    assert l2in <= 0.05  # measured 0.015-0.020


@pytest.mark.validation
def test_hole_rim_fine_all_shifts():
    """r = 0.25 mm, the lattice shifted by 0, 1/4, 1/2, 3/4 of a row: rim within 10 %, top and
    bottom within 5 % of each other."""
    for shift in (0.0, 0.25, 0.5, 0.75):
        f = H.measure(0.25e-3, shift)
        print(f"r 0.25 mm shift {shift}: top {f.top:.3f} bottom {f.bottom:.3f} asymmetry "
              f"{f.asymmetry:.3f} (plain {f.plain_top:.3f} {f.plain_bottom:.3f})")
        assert abs(f.top - 1) <= 0.10 and abs(f.bottom - 1) <= 0.10
        assert f.asymmetry <= 0.05


def test_yield_of_the_outer_row():
    """J2 (perfectly plastic) strip pulled parallel to a close-packed face to 1.1 times the
    strain at which the continuum yields: every solved automaton yields (the continuum does),
    the outer row included, and its stress lies on the yield surface."""
    nu = 0.3
    sxx_unit = 1e9 * EPS / (1 - nu ** 2)
    seq_unit = sxx_unit * np.sqrt(1 - nu + nu * nu)  # plane strain: szz = nu sxx
    mat = Material(E=1e9, nu=nu, rho=1000.0, yield_stress=seq_unit / 1.1)
    model, z, outer, _ = _uniaxial_strip(nu, 0.0, material=mat)
    solver = MCASolver(model, dt=1e-12)
    analysis.impose(solver, z)
    s = solver.state
    x0 = model.x0
    ends = np.minimum(x0[:, 0] - x0[:, 0].min(), x0[:, 0].max() - x0[:, 0])
    solved = ends > 5e-3
    print(f"yielded {np.count_nonzero(s.eps_p[solved] > 0)} of {solved.sum()}; outer row "
          f"sigma_eq / sigma_y {s.sig_eq[outer].min() / mat.yield_stress:.12f} .. "
          f"{s.sig_eq[outer].max() / mat.yield_stress:.12f}")
    assert np.all(s.eps_p[solved] > 0)
    assert np.abs(s.sig_eq[outer] / mat.yield_stress - 1).max() <= 1e-12


@pytest.mark.validation
def test_rim_deficit_is_the_steps():
    """The rim's deficit at the lattice steps (r = 0.5 mm, half a row's shift) is the stepped
    body's, not the stress measure's: the same stepped body (the union of the automata's cells)
    filled with automata half the size carries the same rim hoop stress as the coarse automata
    (measured 0.861 against 0.894, bound 0.1) and the terrace ends (3 sides) even less than the
    coarse ones (0.27-0.39 against 0.46-0.49), while the round hole at the fine size carries
    0.953 (at least 0.05 above the stepped body: measured 0.092)."""
    o = H.stepped_check(0.5e-3, 0.5, 2)
    ends = o["sides"] == 3
    print(f"rim: coarse {o['rim_coarse']:.3f}, stepped body at r/2 {o['rim_fine']:.3f}, round "
          f"hole at r/2 {o['rim_round']:.3f}; terrace ends coarse {o['coarse'][ends].min():.2f}-"
          f"{o['coarse'][ends].max():.2f}, stepped {o['fine'][ends].min():.2f}-"
          f"{o['fine'][ends].max():.2f}")
    assert abs(o["rim_fine"] - o["rim_coarse"]) <= 0.1
    assert o["rim_round"] - o["rim_fine"] >= 0.05
    assert ends.sum() >= 4 and np.all(o["fine"][ends] <= o["coarse"][ends] + 0.05)
