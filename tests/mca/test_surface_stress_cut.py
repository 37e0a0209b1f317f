"""Boundary-fitted rim by cut cells (mca_fem/mca/cut_cells.py and cut_body.py, fill_region(...,
surface_fit="cut"); docs/theory-mca.md, "Cut cells"; issue 18, item 2).

References: Kirsch's solution at the rim of a hole (mca_fem/bench/hole_stress.py), the continuum
uniaxial-stress state of a strip, the lattice fill itself where no cell is cut, the body's area,
and the leapfrog's energy conservation below the stable step (and its loss above it).

Measured (the figures each test prints):
* Kirsch, r = 0.5 mm, rim +-10 deg of the net section, four lattice shifts: 0.991-1.033 of the
  continuum, asymmetry <= 0.025 (the lattice as cut: 0.878-0.998, 0.104); r = 0.25 mm
  (validation): 1.000-1.018, asymmetry <= 0.011; bounds 5 % (the issue's target);
* strip in uniaxial stress, hex, the top face cutting the rows at 0.3 of a row: nu = 0, every
  automaton's stress Hooke's to 1.8e-9 (bound 2e-8); nu = 0.3, the outer rows +4.5 % and +1.7 %
  in sigma_xx, sigma_yy 0.10 sigma_xx at the cut row (the pressure term's per-automaton
  weight, docs), bounds 6 % and 0.15;
* a square-lattice box whose faces run along the cells' faces: no cell cut, the packing and the
  stresses under an affine strain are the lattice fill's bit for bit;
* the body's mass: rho times its area to 2e-4 (bound 2e-3);
* free vibration of a holed plate (nu = 0.3, 197 automata, random velocities), 10^4 steps at
  0.9 of the computed stable step: energy residual 3.3e-7 of E0 (bound 3e-6); at 0.995 stable
  (1.4e-6), at the lattice's step (1.09 of the cut body's) the run goes unstable.
"""

import numpy as np
import pytest

from mca_fem.bench import hole_stress as H
from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import cut_body as CC
from mca_fem.mca.kernel_stiffness import kernel_stiffness
from mca_fem.mca.lattice_limit import lattice_time_step
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import ball, box, difference, fill_region
from mca_fem.mca.energy import UnstableRunError
from mca_fem.mca.solver import MCASolver

R = 0.5e-3


def _rim(radius, shift):
    sol = H.solve_hole(radius, shift, surface_fit="cut")
    top, bot = H.rim_ratio(sol["sig"], sol, 1), H.rim_ratio(sol["sig"], sol, -1)
    asym = abs(top - bot) / (0.5 * (top + bot))
    print(f"r {radius * 1e3} mm shift {shift}: top {top:.3f} bottom {bot:.3f} asym {asym:.3f} "
          f"residual {sol['residual']:.1e}")
    return top, bot, asym


def test_hole_rim_half_row_shift():
    """The half-row shift, where the lattice as cut gives 0.878 / 0.912."""
    top, bot, asym = _rim(R, 0.5)
    assert abs(top - 1.0) < 0.05 and abs(bot - 1.0) < 0.05 and asym < 0.05


@pytest.mark.validation
@pytest.mark.parametrize("radius,shift", [(R, 0.0), (R, 0.25), (R, 0.75), (0.25e-3, 0.0),
                                          (0.25e-3, 0.25), (0.25e-3, 0.5), (0.25e-3, 0.75)])
def test_hole_rim_all_shifts(radius, shift):
    top, bot, asym = _rim(radius, shift)
    assert abs(top - 1.0) < 0.05 and abs(bot - 1.0) < 0.05 and asym < 0.05


def _strip(nu, f=0.3):
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    length, height = 60 * R, (10 + f) * np.sqrt(3.0) * R
    lo, hi = [0.0, 0.0], [length, height]
    pk = fill_region("hex", R, box(lo, hi), lo, hi, origin=[0.3 * R, 0.0], surface_fit="cut")
    model = CC.cut_model(pk, mat)
    k = kernel_stiffness(model, pair_weights=CC.pair_weights(model, CC.cut_state(model).nbr))
    lam, g, e = mat.lam, mat.G, 1e-6
    grad = np.array([[e, 0.0], [0.0, -lam / (lam + 2 * g) * e]])
    z = analysis.affine_dofs(model, grad)
    x0 = model.x0
    edge = (x0[:, 0] < 5 * R) | (x0[:, 0] > length - 5 * R)
    fixed = np.concatenate([np.repeat(edge, 2), edge])
    free = ~fixed
    import scipy.sparse.linalg as spla

    z[free] = spla.spsolve(k[free][:, free].tocsc(), -(k[free][:, fixed] @ z[fixed]))
    sig = []
    for sign in (1.0, -1.0):  # the odd part: the geometry's quadratic terms cancel
        solver = CC.cut_solver(model, dt=1e-12, dt_crit=1.0)
        analysis.impose(solver, sign * z)
        sig.append(solver.state.sig.copy())
    sx = 4 * g * (lam + g) / (lam + 2 * g) * e
    mid = ~edge & (x0[:, 0] > 15 * R) & (x0[:, 0] < length - 15 * R)
    return model, 0.5 * (sig[0] - sig[1]) / sx, mid


def test_strip_exact_without_pressure_term():
    """nu = 0: the cut weights act on the pair forces, which then balance a uniform stress in
    every cut cell: Hooke's stress everywhere, the cut rows included."""
    model, sig, mid = _strip(0.0)
    err = max(np.abs(sig[mid, 0] - 1.0).max(), np.abs(sig[mid, 1:3]).max())
    print(f"nu = 0: max stress error {err:.2e} of sigma_xx; cut cells "
          f"{int((model.wi[mid] < 1).sum())}")
    assert (model.wi[mid] < 1).any() and err < 2e-8


def test_strip_uniaxial_nu03():
    model, sig, mid = _strip(0.3)
    x0 = model.x0
    rows = np.unique(np.round(x0[mid, 1] / R, 3))
    worst_xx = worst_yy = 0.0
    for y in rows:
        m = mid & (np.abs(x0[:, 1] / R - y) < 1e-3)
        worst_xx = max(worst_xx, abs(sig[m, 0].mean() - 1.0))
        worst_yy = max(worst_yy, abs(sig[m, 1].mean()))
    print(f"nu = 0.3: rows' sigma_xx within {worst_xx:.4f}, sigma_yy within {worst_yy:.4f} of "
          "sigma_xx")
    assert worst_xx < 0.06 and worst_yy < 0.15


def test_conforming_box_is_the_lattice():
    """A square-lattice box whose faces lie on the cells' faces: no cell is cut; the packing,
    bonds and the stresses of an affine strain are the lattice fill's, bit for bit."""
    mat = Material(E=1e9, nu=0.3, rho=1000.0)
    lo, hi = [0.0, 0.0], [20 * R, 12 * R]
    plain = fill_region("square", R, box(lo, hi), lo, hi, origin=[R, R])
    cut = fill_region("square", R, box(lo, hi), lo, hi, origin=[R, R], surface_fit="cut")
    assert np.array_equal(plain.points, cut.points)
    assert np.array_equal(plain.bonds(), cut.bonds())
    assert np.all(cut.cell_fraction == 1.0) and np.all(cut.face_fraction == 1.0)
    grad = 1e-6 * np.array([[1.0, 0.3], [-0.1, -0.4]])
    out = []
    for model, make in ((build_model(plain, mat), lambda m: MCASolver(m, dt=1e-12)),
                        (CC.cut_model(cut, mat), lambda m: CC.cut_solver(m, dt=1e-12,
                                                                         dt_crit=1.0))):
        s = make(model)
        analysis.impose(s, analysis.affine_dofs(model, grad))
        out.append((s.state.sig.copy(), s.state.f.copy()))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def _plate():
    reg = difference(box([-8e-3, -6e-3], [8e-3, 6e-3]), ball([0.4e-3, 0.3e-3], 3.3e-3))
    pk = fill_region("hex", R, reg, [-8e-3, -6e-3], [8e-3, 6e-3],
                     origin=[-8e-3 + 0.3 * R, -6e-3 + 0.4 * R], surface_fit="cut")
    return pk, 16e-3 * 12e-3 - np.pi * 3.3e-3 ** 2


def test_mass_is_the_body_area():
    pk, area = _plate()
    model = CC.cut_model(pk, Material(E=1e9, nu=0.3, rho=1000.0))
    mass = float((model.mass * model.wm).sum())
    err = abs(mass / (1000.0 * area) - 1.0)
    print(f"mass / (rho area) - 1 = {err:.1e}; lost {pk.lost_fraction}")
    assert err < 2e-3


def _vibrate(model, dt, dt_crit, steps=10_000):
    s = CC.cut_solver(model, dt=dt, dt_crit=dt_crit, allow_unsafe=dt > dt_crit)
    rng = np.random.default_rng(1)
    s.state.v[:] = rng.normal(size=s.state.v.shape) * 1e-3
    s.state.om[:] = rng.normal(size=s.state.om.shape) * 1e-3 / R
    worst = 0.0
    for _ in range(steps // 100):
        s.step(100)
        b = s.energies()
        rel = abs(b["residual"] / b["initial"])
        worst = max(worst, rel) if np.isfinite(rel) else np.inf
    return worst


def test_energy_at_the_stable_step():
    """Random velocities, 10^4 steps: the book closes at 0.9 x the cut body's own step; the
    lattice's step, longer, is unstable for it (its slivers are lighter than their faces are
    soft)."""
    pk, _ = _plate()
    model = CC.cut_model(pk, Material(E=1e9, nu=0.3, rho=1000.0))
    dtc = CC.cut_time_step(model)
    dtl = lattice_time_step("hex", model.materials, model.c_moment, R)
    worst = _vibrate(model, 0.9 * dtc, dtc)
    print(f"dt_crit {dtc:.4e} s = {dtc / dtl:.3f} x the lattice's; residual {worst:.2e}")
    assert dtc < dtl and worst < 3e-6
    try:
        above = _vibrate(model, 1.09 * dtc, dtc, steps=3000)
    except UnstableRunError:
        above = np.inf
    print(f"at 1.09 x dt_crit: residual {above:.2e}")
    assert not (np.isfinite(above) and above < 1e-3)


def test_kernel_stiffness_is_the_linear_operator():
    """On a lattice fill (no weights) the probed K is mca.linear's operator."""
    from mca_fem.mca.linear import linear_stiffness

    mat = Material(E=1e9, nu=0.3, rho=1000.0)
    reg = difference(box([-4e-3, -3e-3], [4e-3, 3e-3]), ball([0.2e-3, 0.1e-3], 1.6e-3))
    model = build_model(fill_region("hex", R, reg, [-4e-3, -3e-3], [4e-3, 3e-3]), mat)
    k = kernel_stiffness(model)
    ref = linear_stiffness(model.x0, model.bonds, model.packing, mat, model.c_moment).tocsr()
    err = abs(k - ref).max() / abs(ref).max()
    print(f"probed K against linear_stiffness: {err:.1e}")
    assert err < 2e-9
