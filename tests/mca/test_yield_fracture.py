"""The strain criterion of yielding automata: a uniaxial bar breaks at its total strain.

A bar in uniaxial stress (3D; in-plane uniaxial stress under plane strain in 2D) is stretched
homogeneously: every automaton follows x = F x0 with F = diag(1 + eps, 1 + eps_l, (1 + eps_l)),
the axial strain eps = (end displacement) / length and the lateral strain eps_l found at each
load step (secant iteration) so that the lateral stress of an interior automaton vanishes. The
outer two layers are an unbreakable copy of the material (surface automata, with missing
slots counted as 0 in the mean strain, unlink early: tests/mca/test_switching.py).

References (closed forms, docs/theory-mca.md "Strain criterion"):
- total measure (the default): the equivalent strain of the axial pair is c E_n + P_n (elastic
  part calibrated by c(nu), isochoric plastic part by c(1/2) = 1), which is the axial strain
  for any hardening in 3D, so the bar breaks at eps = eps_crit. In 2D the elastic part's
  out-of-plane stress moves from nu sigma towards sigma/2 as the bar yields, and c E_n falls
  short of the elastic axial strain by up to 0.047 sigma/E (sigma/E <= 3.5e-4 here: < 0.9 % of
  eps_crit, the bar breaks that much later). Tolerance 2 % (the brief's; measured 3D 1.000 at
  the load-step resolution of 1e-3, 2D 1.003 / 1.004 / 1.008 for H/E = 0 / 0.01 / 0.1).
- an FCC bar loaded along [100] has no pair along the axis; its pairs at 45 degrees reach
  sqrt(10)/4 of the axial-pair value for any axisymmetric deviatoric strain, elastic or plastic
  alike, so it breaks at eps = 4/sqrt(10) eps_crit = 1.265 eps_crit (the same as an elastic
  FCC bar, test_switching); with the elastic measure its yielding pairs keep only the capped
  elastic shear and have not broken at twice that strain (the issue-18 cube that never broke).
- elastic material: both measures are the same function of the state (the plastic terms are
  exact zeros), so the break strains are equal bit for bit, and equal to eps_crit (within the
  load-step resolution).
- the plastic shear strain gpl (per slot, new state) turns with a rigid rotation like tau, and
  a checkpoint of a yielded 3D block restarts bit for bit (one written before gpl existed
  loads with gpl = 0); the measure is checked on input and round-trips through a case file.
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

E, NU, RHO = 200e9, 0.3, 7800.0
SY = 1e-4 * E  # yield strain 1e-4
EPS_CRIT = 2e-3
STEP = 0.01  # load step / eps_crit: the break strain is located to STEP * eps_crit / REFINE
REFINE = 10
TOL = 0.02


def make(kind, cells, hardening, measure, yield_stress=SY):
    mat = Material(E=E, nu=NU, rho=RHO, yield_stress=yield_stress,
                   hardening=hardening if yield_stress else 0.0,
                   strength=Fracture("strain", eps_crit=EPS_CRIT, measure=measure))
    probe = block(kind, cells, 1e-3, mat, c_moment=0.25)
    layer = analysis.surface_layers(probe, 2)
    model = build_model(probe.packing, [mat, mat.with_(strength=None)],
                        mid=(layer > 0).astype(np.int32), c_moment=0.25)
    solver = MCASolver(model, dt=1e-12)
    return solver, int(np.flatnonzero(layer == 0)[0])


def stretch(solver, c, ex, el):
    """Deform affinely to axial ex, lateral el and evaluate forces (breaks included)."""
    s, m = solver.state, solver.model
    dim = m.dim
    grad = np.diag([ex] + [el] * (dim - 1))
    s.rot_prev[:] = s.rot
    s.x[:] = m.x0 + m.x0 @ grad.T
    solver._forces()
    return s.sig[c, 1]  # lateral stress yy (2D and 3D)


def uniaxial_step(solver, c, ex, guess):
    """The state at axial strain ex with zero lateral stress (from the state before)."""
    saved = solver.state.copy()

    def lateral_stress(el):
        solver.state = saved.copy()
        return stretch(solver, c, ex, el)

    a, b = guess, guess * (1 + 1e-3) - 1e-9
    fa, fb = lateral_stress(a), lateral_stress(b)
    for _ in range(40):
        if abs(fb) < 1e-5 * SY or fb == fa:
            break
        a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
        fb = lateral_stress(b)
    return b


def broken(solver):
    return bool((solver.state.st == P.CONTACT).any())


def break_strain(solver, c, eps_max):
    """Axial strain of the first break along the uniaxial path (bracketed, then refined)."""
    el, ex = 0.0, 0.0
    de = STEP * EPS_CRIT
    while ex < eps_max:
        before, el_before = solver.state.copy(), el
        el = uniaxial_step(solver, c, ex + de, el - NU * de)
        if broken(solver):
            solver.state, el = before, el_before
            for k in range(1, REFINE + 1):
                el = uniaxial_step(solver, c, ex + k * de / REFINE, el)
                if broken(solver):
                    return ex + k * de / REFINE
            return ex + de
        ex += de
    return None


CASES_3D = [("sc", (5, 5, 5))]
CASES_2D = [("hex", (10, 10))]


@pytest.mark.parametrize("kind,cells", CASES_3D + CASES_2D)
@pytest.mark.parametrize("hardening", [0.0, 0.01 * E, 0.1 * E])
def test_yielding_bar_breaks_at_its_total_strain(kind, cells, hardening):
    solver, c = make(kind, cells, hardening, "total")
    e = break_strain(solver, c, 1.5 * EPS_CRIT)
    s = solver.state
    sig = s.sig[c, 0]
    print(f"{kind} H/E = {hardening / E:.2f}: breaks at eps = {e / EPS_CRIT:.4f} eps_crit; "
          f"sigma = {sig / SY:.2f} sigma_y, eps_p = {s.eps_p[c] / EPS_CRIT:.3f} eps_crit")
    assert e is not None, "the yielding bar did not break"
    assert s.eps_p[c] > 0.5 * EPS_CRIT, "the bar should be well into its plastic range"
    assert e == pytest.approx(EPS_CRIT, rel=TOL)


def test_elastic_measure_lags_on_a_yielding_fcc_bar():
    """FCC along [100] (pairs at 45 degrees): total measure at 4/sqrt(10) eps_crit; the elastic
    one has not broken at twice that strain."""
    expect = 4.0 / np.sqrt(10.0) * EPS_CRIT
    solver, c = make("fcc", (3, 3, 3), 0.01 * E, "total")
    e = break_strain(solver, c, 1.5 * expect)
    solver_el, c_el = make("fcc", (3, 3, 3), 0.01 * E, "elastic")
    e_el = break_strain(solver_el, c_el, 2.0 * expect)
    print(f"fcc [100] H/E = 0.01: total breaks at {e / EPS_CRIT:.4f} eps_crit (closed form "
          f"{expect / EPS_CRIT:.4f}); elastic: {e_el}")
    assert e == pytest.approx(expect, rel=TOL)
    assert e_el is None


@pytest.mark.parametrize("kind,cells", CASES_3D + CASES_2D)
def test_elastic_material_both_measures_agree(kind, cells):
    strains = []
    for measure in ("total", "elastic"):
        solver, c = make(kind, cells, 0.0, measure, yield_stress=None)
        strains.append(break_strain(solver, c, 1.5 * EPS_CRIT))
        assert not solver.state.gpl.any() and not solver.state.epl.any()
    print(f"{kind} elastic: breaks at {strains[0] / EPS_CRIT:.4f} (total), "
          f"{strains[1] / EPS_CRIT:.4f} (elastic measure) eps_crit")
    assert strains[0] == strains[1]
    assert strains[0] == pytest.approx(EPS_CRIT, rel=TOL)


def _quat(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * a]


def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def yielded_fcc_block():
    """A 3D block sheared affinely past yield (plastic shear in most sides), no fracture."""
    mat = Material(E=E, nu=NU, rho=RHO, yield_stress=SY, hardening=0.01 * E)
    solver = MCASolver(block("fcc", (3, 3, 3), 1e-3, mat, c_moment=0.25), dt=1e-12)
    s, m = solver.state, solver.model
    for g in np.linspace(0, 10 * SY / E, 11)[1:]:
        s.rot_prev[:] = s.rot
        s.x[:] = m.x0 + m.x0 @ np.array([[0, g, 0], [g, 0, 0], [0, 0, 0]]).T
        solver._forces()
    return solver


def test_plastic_shear_turns_with_a_rigid_rotation():
    """gpl is carried like tau: a yielded block turned rigidly by 90 degrees (in 90 steps) keeps
    R gpl to round-off: within 1e-11 of its largest entry (measured 2.7e-13), tau within
    3e-10 (measured 2.5e-11). Sides of interior automata, after three force passes at rest:
    a surface automaton (incomplete neighbourhood) flows a little further at every pass even at
    rest (its pair-level return is not the tensor return there), and the first pass after the
    load moves the interior by 5e-10 of eps_p."""
    solver = yielded_fcc_block()
    s, m = solver.state, solver.model
    for _ in range(3):
        s.rot_prev[:] = s.rot
        solver._forces()
    inner = np.repeat(analysis.surface_layers(m, 1) == 0, m.capacity)
    g0, t0, x_def = s.gpl.copy(), s.tau.copy(), s.x.copy()
    assert np.abs(g0[inner]).max() > 0.5 * SY / E, "the block should have yielded in shear"
    axis, n = (1.0, 2.0, 2.0), 90
    for k in range(1, n + 1):
        angle = 0.5 * np.pi * k / n
        s.rot_prev[:] = s.rot
        s.rot[:] = _quat(axis, angle)
        s.x[:] = x_def @ _rotation(axis, angle).T
        solver._forces()
    R = _rotation(axis, 0.5 * np.pi)
    err_g = np.abs(s.gpl - g0 @ R.T)[inner].max() / np.abs(g0[inner]).max()
    err_t = np.abs(s.tau - t0 @ R.T)[inner].max() / np.abs(t0[inner]).max()
    print(f"after 90 deg: |gpl - R gpl0| = {err_g:.1e}, |tau - R tau0| = {err_t:.1e} (relative)")
    assert err_g <= 1e-11 and err_t <= 3e-10


def test_restart_of_a_yielded_3d_block_is_bit_identical(tmp_path):
    def make3d():
        mat = Material(E=1e9, nu=0.25, rho=1000.0, yield_stress=2e6, hardening=1e8,
                       strength=Fracture("strain", eps_crit=6e-3))
        solver = MCASolver(block("fcc", (3, 3, 3), 1e-3, mat), safety=0.8)
        z = solver.model.x0[:, 2]
        solver.add_bc(z > z.max() - 1e-3, "velocity", [3.0, 0.0, 3.0])
        solver.add_bc(z < z.min() + 1e-3, "fixed")
        return solver

    whole = make3d()
    whole.step(300)
    first = make3d()
    first.step(180)
    assert np.abs(first.state.gpl).max() > 0, "the block should have yielded by the checkpoint"
    path = first.save(tmp_path / "ckpt.npz")
    second = make3d()
    second.restore(path)
    second.step(120)
    for name, a in whole.state.arrays().items():
        b = second.state.arrays()[name]
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
    assert (whole.state.st == P.CONTACT).any(), "the block should break by the end"


def test_measure_input_and_case_round_trip():
    from mca_fem.case import CaseError, dump_case, parse_case
    from mca_fem.scene import bar_in_tension

    assert Fracture("strain", eps_crit=1e-3).code == P.CRIT_STRAIN
    assert Fracture("strain", eps_crit=1e-3, measure="elastic").code == P.CRIT_STRAIN_ELASTIC
    with pytest.raises(ValueError, match="measure must be one of"):
        Fracture("strain", eps_crit=1e-3, measure="plastic")
    with pytest.raises(ValueError, match="kind 'strain' only"):
        Fracture("stress", sigma_crit=1e6, measure="elastic")
    for measure in ("total", "elastic"):
        mat = Material(E=70e9, nu=0.22, rho=2500.0,
                       strength=Fracture("strain", eps_crit=1e-3, measure=measure))
        scene = bar_in_tension(material=mat)
        text = dump_case(scene)
        assert f'"measure" = "{measure}"' in text
        assert parse_case(text) == scene
    bad = dump_case(scene).replace('"measure" = "elastic"', '"measure" = "both"')
    with pytest.raises(CaseError, match="measure"):
        parse_case(bad, "case.toml")


def test_checkpoint_without_gpl_loads_with_zero_plastic_shear(tmp_path):
    """A checkpoint written before gpl existed (no such array) loads with gpl = 0, shaped
    like tau; every other array as saved."""
    from mca_fem.mca.state import load_state, save_state

    solver = yielded_fcc_block()
    path = save_state(solver.state, tmp_path / "new.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "gpl"}
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    state, _ = load_state(old)
    assert state.gpl.shape == solver.state.tau.shape and not state.gpl.any()
    assert np.array_equal(state.tau, solver.state.tau) and np.array_equal(state.x, solver.state.x)
