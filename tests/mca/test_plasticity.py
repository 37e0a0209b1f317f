"""J2 plasticity of the automata, driven by affine kinematics (a material-point test of the law).

The kernels use exact finite-deformation pair geometry while the references are small-strain
models, so the yield strain is set to 1e-7: the geometric terms are then O(1e-6) of sigma_y (at
eps_y = 2e-3 they reach 2e-2 in plane strain and make a kinematic loop ratchet by 2e-3 sigma_y
per cycle -- measured).

All automata follow an affine deformation; the interior automata (complete neighbourhoods) then
share one stress state, which must follow the continuum J2 model with linear hardening:
- 3D uniaxial stress (lateral stresses held at zero by a secant iteration on the lateral
  strain): the bilinear law sigma = E eps, then sigma_y + E_t (eps - eps_y) with
  E_t = E H / (E + H), within 2e-6 sigma_y (measured 1.7e-7: the secant iteration stops at
  1e-7 sigma_y of lateral stress); unloading slope E within 1e-5 (measured 1e-6).
- 2D plane strain (eps_zz = 0) along an in-plane path: against a NumPy material-point radial
  return map of the same model, all four stress components within 1e-5 of sigma_y (measured
  9.6e-7).
- Linear kinematic hardening under strain cycles +-3 eps_y (3D uniaxial stress): the loop closes
  after the first cycle (cycles 2 and 3 coincide within 2e-6 sigma_y, measured 1.9e-7) and the
  loop width at zero stress matches the closed form of the bilinear kinematic model within
  1e-6 (measured 7e-8).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

E, NU, SY, H = 2e11, 0.3, 2e4, 2e10  # eps_y = 1e-7: geometric non-linearity stays < 1e-6


def interior_index(model):
    return int(np.flatnonzero(analysis.surface_layers(model, 2) == 0)[0])


def make(kind, cells, kinematic=False):
    mat = Material(E=E, nu=NU, rho=7800.0, yield_stress=SY, hardening=H, kinematic=kinematic)
    model = block(kind, cells, 1e-3, mat, c_moment=0.25)
    return MCASolver(model, dt=1e-12), interior_index(model)


def deform(solver, grad):
    s, m = solver.state, solver.model
    s.rot_prev[:] = s.rot
    s.x[:] = m.x0 + m.x0 @ np.asarray(grad).T
    solver._forces()


def uniaxial_stress_path(solver, c, strains):
    """Axial stress at each axial strain of the path, lateral stresses held at zero."""
    lateral = -NU * strains[0] if len(strains) else 0.0
    out = []
    for ex in strains:
        saved = solver.state.copy()
        trial = []

        def lateral_stress(el):
            solver.state = saved.copy()
            deform(solver, np.diag([ex, el, el]))
            return solver.state.sig[c, 1]

        a, b = lateral, lateral * (1 + 1e-3) - 1e-12
        fa, fb = lateral_stress(a), lateral_stress(b)
        for _ in range(30):
            if abs(fb) < 1e-7 * SY or fb == fa:
                break
            a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
            fb = lateral_stress(b)
        lateral = b
        out.append(solver.state.sig[c, 0])
        del trial
    return np.array(out)


def bilinear(eps):
    ey = SY / E
    et = E * H / (E + H)
    return np.where(np.abs(eps) <= ey, E * eps, np.sign(eps) * (SY + et * (np.abs(eps) - ey)))


def test_uniaxial_tension_3d_follows_bilinear_law():
    solver, c = make("fcc", (3, 3, 3))
    ey = SY / E
    load = np.linspace(0, 3 * ey, 31)[1:]
    unload = 3 * ey - np.linspace(0, 0.5 * ey, 6)[1:]
    sig = uniaxial_stress_path(solver, c, np.r_[load, unload])
    err = np.abs(sig[: load.size] - bilinear(load)).max() / SY
    slope = (sig[-1] - sig[load.size - 1]) / (unload[-1] - load[-1])
    print(f"3D uniaxial: max |sigma - bilinear| = {err:.1e} sigma_y, unloading slope "
          f"{slope / E - 1:.1e} E off E")
    assert err <= 2e-6
    assert slope == pytest.approx(E, rel=1e-5)


def plane_strain_return_map(path):
    """NumPy J2 (isotropic linear hardening) material point, eps_zz = 0: stresses (n, 4)."""
    G = E / (2 * (1 + NU))
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    eps_p = np.zeros((3, 3))
    acc = 0.0
    out = []
    for exx, eyy, exy in path:
        eps = np.array([[exx, exy, 0], [exy, eyy, 0], [0, 0, 0]])
        ee = eps - eps_p
        sig = lam * np.trace(ee) * np.eye(3) + 2 * G * ee
        dev = sig - np.trace(sig) / 3 * np.eye(3)
        seq = np.sqrt(1.5 * (dev * dev).sum())
        f = seq - (SY + H * acc)
        if f > 0:
            dp = f / (3 * G + H)
            nflow = 1.5 * dev / seq
            eps_p = eps_p + dp * nflow
            acc += dp
            sig = sig - 2 * G * dp * nflow
        out.append([sig[0, 0], sig[1, 1], sig[0, 1], sig[2, 2]])
    return np.array(out)


def test_plane_strain_matches_return_map():
    solver, c = make("hex", (10, 10))
    ey = SY / E
    t = np.linspace(0, 1, 61)[1:]
    path = np.column_stack([4 * ey * t, -1.5 * ey * t, 2 * ey * np.sin(3 * t)])
    got = []
    for exx, eyy, exy in path:
        deform(solver, np.array([[exx, exy], [exy, eyy]]))
        got.append(solver.state.sig[c].copy())
    ref = plane_strain_return_map(path)
    err = np.abs(np.array(got) - ref).max() / SY
    print(f"2D plane strain vs return map: {err:.1e} sigma_y; final eps_p {solver.state.eps_p[c]:.3e}")
    assert solver.state.eps_p[c] > ey
    assert err <= 1e-5


def test_kinematic_hardening_loop_closes():
    solver, c = make("fcc", (3, 3, 3), kinematic=True)
    ey = SY / E
    amp = 3 * ey
    quarter = np.linspace(0, amp, 16)[1:]
    cycle = np.r_[amp - np.linspace(0, 2 * amp, 31)[1:], -amp + np.linspace(0, 2 * amp, 31)[1:]]
    sig = uniaxial_stress_path(solver, c, np.r_[quarter, cycle, cycle, cycle])
    n = quarter.size
    c1, c2, c3 = (sig[n + k * cycle.size: n + (k + 1) * cycle.size] for k in range(3))
    closure = np.abs(c3 - c2).max() / SY
    smax = sig[n - 1]
    eps_cycle = cycle
    k = np.flatnonzero(np.diff(np.sign(c2)) != 0)
    zeros = eps_cycle[k] - c2[k] * (eps_cycle[k + 1] - eps_cycle[k]) / (c2[k + 1] - c2[k])
    width = abs(zeros[0] - zeros[-1])
    # bilinear kinematic loop between +-amp: the zero-stress strains are at +-(amp - smax/E)
    # when smax < 2 sy (elastic unloading branch), else at +-(amp - 2 sy/E - (smax - 2 sy)/E_t)
    et = E * H / (E + H)
    if smax < 2 * SY:
        eps_zero = amp - smax / E
    else:
        eps_zero = amp - 2 * SY / E - (smax - 2 * SY) / et
    width_closed = 2 * eps_zero
    print(f"kinematic: loop closure {closure:.1e} sigma_y, width {width:.6e} vs closed form "
          f"{width_closed:.6e} (rel {width / width_closed - 1:.1e}), sigma_max {smax / SY:.4f} "
          "sigma_y")
    assert closure <= 2e-6
    assert width == pytest.approx(width_closed, rel=1e-6)
