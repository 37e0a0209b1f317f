"""Periodic boundaries of an all-MCA region (:mod:`mca_fem.mca.periodic`), against independent
references:

* a periodic cell under uniform simple shear (2D hex, 3D FCC): the Love--Weber shear stress is
  G gamma (Hooke, the material's G: the patch tests' reference, within their 1e-6), every
  automaton the same (no free surface), and the work of the moving cell equals the stored
  energy (energy book);
* pure shear and tension of the cell (odd part of +/- strain): Hooke within 1e-6;
* J2 elastic--perfectly plastic and linearly hardening material sheared past yield: the closed
  form tau(gamma) = G (sqrt(3) sigma_y + H gamma) / (3G + H) (k = sigma_y / sqrt(3) for H = 0);
* a cell at rest with random velocities and spins: momentum conserved to round-off, the
  energy book closes over 1e4 steps;
* a plane P wave in a long periodic cell travels at c_p = sqrt((lam + 2G) / rho);
* a cell in uniaxial stress with the strain criterion breaks its axial pairs at eps_crit;
* bad input: clear errors.

Measured figures (and the tolerances, about ten times them) are in docs/theory-mca.md,
"Periodic boundaries".
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.periodic import PeriodicMCASolver
from mca_fem.mca.periodic_cell import periodic_block
from mca_fem.mca.response import Fracture

R = 1e-3
MAT = Material(E=2e9, nu=0.25, rho=1500.0)
CELLS = {"hex": (6, 3), "fcc": (3, 3, 3)}
XY = {2: 2, 3: 5}  # the xy component of state.sig


def _cell(kind, material=MAT, cells=None, periodic=None):
    return periodic_block(kind, cells or CELLS[kind], R, material, periodic=periodic)


def sheared(kind: str, gamma: float, steps: int = 200, material: Material = MAT,
            record: int = 1):
    """Simple shear of a periodic cell to ``gamma`` in ``steps`` steps, the automata moving
    with the cell from the start (affine velocity). Returns (solver, [(gamma, tau per
    automaton)] at ``record`` equal stages)."""
    model, per = _cell(kind, material)
    d = model.dim
    probe = PeriodicMCASolver(model, per)
    rate = gamma / (steps * probe.dt)
    L = np.zeros((d, d))
    L[0, 1] = rate
    s = PeriodicMCASolver(model, per, L, dt=probe.dt)
    s.set_affine_velocity()
    out = []
    for _ in range(record):
        s.step(steps // record)
        out.append((rate * s.state.t, s.state.sig[: s.n_own].copy()))
    return s, out


@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_simple_shear_gives_g_gamma_everywhere(kind):
    s, [(g, sig)] = sheared(kind, 5e-4, steps=50)
    n_c = s.model.packing.n_c
    assert np.all(s.state.count[: s.n_own] == n_c)  # no free surface: every automaton full
    tau = sig[:, XY[s.model.dim]]
    err = abs(tau.mean() / (MAT.G * g) - 1.0)
    spread = np.ptp(sig, axis=0).max() / np.abs(tau).max()
    assert err < 1e-6, f"tau / (G gamma) - 1 = {err:.3e}"  # the patch tests' tolerance
    assert spread < 1e-10, f"per-automaton stress spread {spread:.3e} of tau"
    book = s.energies()
    stored = book["elastic"] + book["kinetic"] - book["initial"]
    # the work of the moving cell (booked) against the stored energy G gamma^2 V / 2:
    # measured 4.2e-8, 4.7e-8 (elastic), 3.0e-10, 1.9e-10 (residual)
    assert abs(book["elastic"] / (0.5 * MAT.G * g**2 * s.model.vol[: s.n_own].sum()) - 1) < 5e-7
    assert abs(book["residual"]) < 3e-9 * stored, book


def _odd_stress(kind: str, grad: np.ndarray, rate: str, steps: int = 100):
    """Odd part (sig(+) - sig(-))/2 (N, nsig) of the stress after the cell's deformation
    F = expm(+/- grad) ("true" rate) or I +/- grad ("engineering"), (dim, dim), reached at a
    constant rate in ``steps`` steps; and the largest spread of the per-automaton stress
    over its largest component in the two runs."""
    model, per = _cell(kind)
    probe = PeriodicMCASolver(model, per)
    out, spread = [], 0.0
    for sign in (1.0, -1.0):
        s = PeriodicMCASolver(model, per, sign * grad / (steps * probe.dt), rate=rate,
                              dt=probe.dt)
        s.set_affine_velocity()
        s.step(steps)
        sig = s.state.sig[: s.n_own]
        out.append(sig)
        spread = max(spread, np.ptp(sig, axis=0).max() / np.abs(sig).max())
    return 0.5 * (out[0] - out[1]), spread


def _hooke(eps: np.ndarray) -> np.ndarray:
    tr = np.trace(eps)
    s = MAT.lam * tr * np.eye(eps.shape[0]) + 2 * MAT.G * eps
    if eps.shape[0] == 2:
        return np.array([s[0, 0], s[1, 1], s[0, 1], MAT.lam * tr])
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1]])


@pytest.mark.parametrize("kind", ["hex", "fcc"])
@pytest.mark.parametrize("case", ["pure shear", "tension"])
@pytest.mark.parametrize("rate", ["engineering", "true"])
def test_pure_shear_and_tension_give_hooke(kind, case, rate):
    d = 2 if kind == "hex" else 3
    a = 1e-4
    eps = np.diag([a, -a] + [0.0] * (d - 2)) if case == "pure shear" else np.diag(
        [a] + [0.0] * (d - 1))
    # odd part of the strain: a ("engineering"), sinh(a) = a (1 + 1.7e-9) ("true")
    sig, spread = _odd_stress(kind, eps, rate)
    ref = _hooke(eps)
    err = np.abs(sig - ref).max() / np.abs(ref).max()
    # measured 0.9e-9 .. 3.1e-9 (engineering), 1.4e-8 .. 2.4e-8 (true)
    tol = 3e-8 if rate == "engineering" else 2e-7
    assert err < tol, f"{case}: |sig - Hooke| = {err:.3e} of the largest component"
    if rate == "engineering":  # the affine motion at v = L x0 is force-free: homogeneous
        # (true rate: the flow accelerates, a = L^2 x; measured 4e-8 .. 2.5e-7 there)
        assert spread < 1e-9, f"per-automaton stress spread {spread:.3e}"  # 3.3e-11 .. 8.2e-11


def _j2(H_over_G: float) -> Material:
    sy = 2e-3 * math.sqrt(3.0) * MAT.G  # yield in shear at gamma_y = 2e-3
    return Material(E=MAT.E, nu=MAT.nu, rho=MAT.rho, yield_stress=sy,
                    hardening=H_over_G * MAT.G)


@pytest.mark.parametrize("kind", ["hex", "fcc"])
@pytest.mark.parametrize("h", [0.0, 0.5])
def test_j2_shear_follows_the_closed_form(kind, h):
    mat = _j2(h)
    s, stages = sheared(kind, 1e-2, steps=1000, material=mat, record=10)
    G, H, sy = mat.G, mat.hardening, mat.yield_stress
    worst = 0.0
    for g, sig in stages:
        tau = sig[:, XY[s.model.dim]]
        ref = min(G * g, G * (math.sqrt(3.0) * sy + H * g) / (3 * G + H))
        worst = max(worst, abs(tau.mean() / ref - 1.0))
        assert np.ptp(tau) < 1e-10 * abs(ref)
    assert stages[-1][0] > 4.9 * 2e-3  # well past yield
    assert worst < 3e-4, f"tau vs the J2 closed form: {worst:.3e}"
    assert s.energies()["plastic"] > 0


@pytest.mark.parametrize("kind,periodic", [("hex", (True, False)), ("fcc", None)])
def test_momentum_and_energy_of_a_cell_at_rest(kind, periodic):
    cells = (6, 3) if kind == "hex" else (2, 2, 2)
    model, per = _cell(kind, cells=cells, periodic=periodic)
    s = PeriodicMCASolver(model, per, safety=0.5)
    rng = np.random.default_rng(3)
    n = s.n_own
    # strains ~1e-5 (v / c_p). The residual, 5.4e-6 (hex strip) and 4.0e-6 (FCC) of E0, grows
    # with the amplitude (5.3e-7 at 1e-3 m/s): the law's own finite-rotation error, the same
    # as a block without periodic faces (2.2e-6 hex, 5.7e-6 FCC; docs/theory-mca.md)
    s.state.v[:n] = rng.normal(0.0, 0.01, s.state.v[:n].shape)
    s.state.om[:n] = rng.normal(0.0, 0.01 / R, s.state.om[:n].shape)
    p0 = s.momentum()
    scale = float((model.mass[:, None] * np.abs(s.state.v[:n])).sum())
    s.step(10_000)
    dp = np.abs(s.momentum() - p0).max() / scale
    book = s.energies()
    res = abs(book["residual"]) / book["initial"]
    print(f"momentum change {dp:.3e} of sum m|v|, energy residual {res:.3e} of E0")
    # the momentum error is the round-off of the images' positions x_orig + H s (ulp 1.7e-18 m
    # at |x| = 1e-2 m: a strain error ~1e-15 per pair across a face, whatever the motion's
    # amplitude): 3.2e-9 of sum m|v| measured at 0.01 m/s (3.2e-10 at 0.1 m/s)
    assert dp < 3e-8, f"momentum change {dp:.3e} of sum m|v|"
    assert res < 5e-5, f"energy residual {res:.3e} of E0 after 1e4 steps"
    assert book["elastic"] > 0.1 * book["initial"]  # the energy did go round


@pytest.mark.parametrize("kind,cells", [("hex", (40, 2)), ("fcc", (20, 2, 2))])
def test_plane_p_wave_travels_at_c_p(kind, cells):
    model, per = _cell(kind, cells=cells)
    s = PeriodicMCASolver(model, per)
    n = s.n_own
    lam_w = per[0]
    k = 2 * math.pi / lam_w
    c_p = math.sqrt((MAT.lam + 2 * MAT.G) / MAT.rho)
    amp = 1e-6 * lam_w
    x0 = model.x0[:, 0]
    s.state.x[:n, 0] += amp * np.cos(k * x0)
    s.state.v[:n, 0] = amp * c_p * k * np.sin(k * x0)
    s.compute_forces()

    def phase() -> float:
        u = s.state.x[:n, 0] - model.x0[:, 0]
        return float(np.angle(np.sum(u * np.exp(-1j * k * x0))))

    t_end = 0.5 * lam_w / c_p  # half a period: the phase goes to about -pi/2 .. pi/2 and back
    ph0 = phase()
    s.step(int(round(0.5 * t_end / s.dt)))
    ph1 = phase()
    s.step(int(round(0.5 * t_end / s.dt)))
    ph2 = np.unwrap([ph0, ph1, phase()])
    c = -(ph2[2] - ph2[0]) / (k * s.state.t)
    print(f"{kind}: c / c_p - 1 = {c / c_p - 1:.3e}")
    assert abs(c / c_p - 1) < 1e-2, f"wave speed {c:.6g} m/s, c_p = {c_p:.6g} m/s"


@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_uniaxial_stress_cell_breaks_at_eps_crit(kind):
    """The strain criterion is calibrated so that a bar in uniaxial stress (2D: in-plane,
    plane strain) breaks when its axial strain reaches eps_crit (mca_fem.mca.law): a periodic
    cell stretched along a pair direction (hex: x; FCC: [110]) with the lateral contraction
    of uniaxial stress breaks all its axial pairs, across the faces too, at that strain."""
    eps_crit = 1e-3
    mat = Material(E=MAT.E, nu=MAT.nu, rho=MAT.rho,
                   strength=Fracture("strain", eps_crit=eps_crit))
    cells = (6, 3) if kind == "hex" else (2, 2, 2)
    model, per = _cell(kind, mat, cells=cells)
    if model.dim == 2:
        a, lateral, nu = np.array([1.0, 0.0]), [np.array([0.0, 1.0])], MAT.nu / (1 - MAT.nu)
    else:
        a = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
        lateral, nu = [np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0), np.eye(3)[2]], MAT.nu
    grad = np.outer(a, a) - nu * sum(np.outer(b, b) for b in lateral)
    probe = PeriodicMCASolver(model, per)
    steps = 2000
    rate = 1.5 * eps_crit / (steps * probe.dt)  # 7.5e-7 of strain per step
    s = PeriodicMCASolver(model, per, rate * grad, rate="engineering", dt=probe.dt)
    s.set_affine_velocity()
    n, cap = s.n_own, model.capacity
    for _ in range(steps):
        if s.step(1):
            break
    strain = rate * s.state.t
    broken = s.state.st[: n * cap] == P.CONTACT
    rows = np.repeat(np.arange(n), cap)[broken]
    d = s.state.x[s.state.nbr[: n * cap][broken]] - s.state.x[rows]
    along = np.abs(d @ a) / np.linalg.norm(d, axis=1)
    book = s.energies()
    print(f"{kind}: first break at {strain / eps_crit - 1:.2e} of eps_crit, "
          f"{broken.sum()} sides, residual {book['residual'] / book['boundary']:.2e}")
    assert abs(strain / eps_crit - 1) < 2e-3  # measured 5.0e-4 (step: 7.5e-4)
    assert broken.sum() == 2 * n and np.all(along > 0.999)  # every axial pair, no other
    img, src = s.image_sides
    assert np.array_equal(s.state.st[img], s.state.st[src])  # the images' sides follow
    assert book["broken"] > 0.4 * book["boundary"]
    assert abs(book["residual"]) < 1e-7 * book["boundary"]  # measured 3.4e-12, 1.1e-8


def test_sheared_cell_restarts_bit_for_bit(tmp_path):
    mat = _j2(0.5)
    model, per = _cell("hex", mat)
    L = np.array([[0.0, 50.0], [0.0, 0.0]])
    runs = []
    for restart in (False, True):
        s = PeriodicMCASolver(model, per, L)
        s.set_affine_velocity()
        s.step(40)
        if restart:
            path = s.save(tmp_path / "cell.npz")
            s = PeriodicMCASolver(model, per, L)
            s.restore(path)
        s.step(40)
        runs.append((s.state.x.copy(), s.state.sig.copy(), s.energies()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]
    assert runs[0][2]["plastic"] > 0


# ---------------------------------------------------------------------------------- bad input


def test_cell_deformation_is_the_matrix_exponential():
    from scipy.linalg import expm

    from mca_fem.mca.periodic_cell import PeriodicCell

    rng = np.random.default_rng(5)
    for L in (rng.normal(size=(3, 3)) * 40.0, np.array([[0.0, 3.0], [0.0, 0.0]]),
              np.diag([2.0, -1.0]), rng.normal(size=(2, 2)) * 1e-3):
        cell = PeriodicCell.make(np.ones(L.shape[0]), L)
        ref = expm(0.05 * L)
        assert np.abs(cell.deformation(0.05) - ref).max() < 1e-14 * np.abs(ref).max()


def test_bad_input_is_named():
    model, per = _cell("hex")
    with pytest.raises(ValueError, match="2 x the pair cutoff"):
        m2, p2 = periodic_block("hex", (1, 1), R, MAT)
        PeriodicMCASolver(m2, p2)
    with pytest.raises(ValueError, match="period must have 2 components"):
        PeriodicMCASolver(model, [per[0]])
    with pytest.raises(ValueError, match="no axis is periodic"):
        PeriodicMCASolver(model, [0.0, 0.0])
    with pytest.raises(ValueError, match="span"):
        PeriodicMCASolver(model, [0.5 * per[0], per[1]])
    with pytest.raises(ValueError, match="does not repeat the lattice"):
        PeriodicMCASolver(model, per + np.array([R, 0.0]))  # a gap of 2r - r at the x faces
    odd, _ = periodic_block("hex", (6, 3), R, MAT, periodic=(True, False))  # rows: 7, not 6
    with pytest.raises(ValueError, match="does not repeat the lattice"):
        PeriodicMCASolver(odd, [per[0], odd.x0[:, 1].max() + 1.7320508 * R])
    with pytest.raises(ValueError, match="velocity_gradient"):
        PeriodicMCASolver(model, per, np.eye(3))
    with pytest.raises(ValueError, match="contacts=True"):
        PeriodicMCASolver(model, per, contacts=True)
    healing = Material(E=MAT.E, nu=MAT.nu, rho=MAT.rho, healing_pressure=1e6,
                       strength=Fracture("strain", eps_crit=1e-3))
    with pytest.raises(ValueError, match="must not heal"):
        PeriodicMCASolver(periodic_block("hex", (6, 3), R, healing)[0], per)
    coupled = model.__class__(**{**model.__dict__, "wi": np.full(model.n, 0.5)})
    with pytest.raises(ValueError, match="coupled mode"):
        PeriodicMCASolver(coupled, per)
    s = PeriodicMCASolver(model, per)
    with pytest.raises(ValueError, match="coupled mode"):
        s.set_weights(np.ones(s.model.n), None, s.state.wp)
    x0 = model.x0
    face = x0[:, 0] > x0[:, 0].max() - 1.01 * R
    with pytest.raises(ValueError, match="periodic axis x"):
        s.add_bc(face, "fixed")
    with pytest.raises(ValueError, match="periodic axis y"):
        s.add_bc(np.flatnonzero(x0[:, 1] < x0[:, 1].min() + 0.1 * R), "velocity", [0.0, 1.0])
    with pytest.raises(ValueError, match="periodic axis y"):
        s.add_wall([0.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="originals"):
        s.add_bc(np.array([s.n_own]), "fixed")
    s.add_bc(face, "force", [1.0, 0.0])  # a load is no support: accepted


def test_supports_on_the_faces_of_a_non_periodic_axis():
    # a strip periodic along x, stretched along x, fixed at the bottom, pushed by a wall at
    # the top: the supports sit on the y faces (also where they reach the x seam); the energy
    # book closes with the cell's, the support's and the wall's work together
    model, per = _cell("hex", cells=(8, 4), periodic=(True, False))
    s = PeriodicMCASolver(model, per, np.diag([20.0, 0.0]))
    y = model.x0[:, 1]
    bottom = y < y.min() + 0.1 * R
    assert s.layout.seam[bottom, 0].any() and not s.layout.seam[:, 1].any()
    s.add_bc(bottom, "fixed")
    s.add_wall([0.0, y.max() + R], [0.0, -1.0], velocity=[0.0, -0.5])
    s.step(400)
    assert np.all(s.state.v[: s.n_own][bottom] == 0.0)
    assert s.wall_forces().shape == (s.n_own, 2) and s.wall_forces()[:, 1].sum() < 0
    book = s.energies()
    res = abs(book["residual"]) / book["boundary"]
    print(f"strip: residual {res:.3e} of the boundary work")
    assert res < 1e-4, book
    with pytest.raises(ValueError, match="periodic axis x"):
        s.add_wall([0.0, 0.0], [1.0, 0.0])


def test_mpi_is_refused(monkeypatch):
    comm = types.SimpleNamespace(Get_size=lambda: 2)
    monkeypatch.setitem(sys.modules, "mpi4py.MPI", types.SimpleNamespace(COMM_WORLD=comm))
    model, per = _cell("hex")
    with pytest.raises(ValueError, match="one process only"):
        PeriodicMCASolver(model, per)


_MPI_SCRIPT = textwrap.dedent("""
    from mpi4py import MPI
    from mca_fem.materials import Material
    from mca_fem.mca.periodic import PeriodicMCASolver
    from mca_fem.mca.periodic_cell import periodic_block
    model, per = periodic_block("hex", (6, 3), 1e-3, Material(E=2e9, nu=0.25, rho=1500.0))
    try:
        PeriodicMCASolver(model, per)
        print(f"rank {MPI.COMM_WORLD.rank}: ran", flush=True)
    except ValueError as err:
        print(f"rank {MPI.COMM_WORLD.rank}: refused: {err}", flush=True)
""")


def test_mpiexec_two_ranks_refuses_on_every_rank(tmp_path):
    mpiexec = Path(sys.executable).parent / "mpiexec"
    if not mpiexec.exists():
        pytest.skip("no mpiexec beside the interpreter")
    script = tmp_path / "periodic_mpi.py"
    script.write_text(_MPI_SCRIPT)
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([str(mpiexec), "-n", "2", sys.executable, str(script)], env=env,
                         capture_output=True, text=True, timeout=300, cwd=root)
    # mpiexec forwards the ranks' stdout in chunks that may share a line ("...)rank 0: ..."),
    # so each rank's report is found by its own prefix, not by line
    reports = re.findall(r"rank (\d+): (ran|refused: periodic boundaries run in one process only)",
                         out.stdout)
    assert sorted(rank for rank, _ in reports) == ["0", "1"], out.stdout + out.stderr
    assert all(what != "ran" for _, what in reports), out.stdout
