"""Bulk plastic flow of the automata in the states of Prandtl's field (issue 18 item 5), on
periodic cells (:mod:`mca_fem.mca.periodic`: no free surface, every automaton full), against
an independent reference: a small-strain J2 material point (radial return, written here, one
strain increment per automaton step along the same strain path).

* plane-strain pure shear (2D hex) under a superposed pressure p = 0, 1.5k, 3k (Prandtl's fan
  has p up to (1 + pi) k, k = sigma_y / sqrt(3)): the shear stress at yield is k independent
  of p, sigma_zz joins the in-plane mean stress in plastic flow, p stays;
* pure shear with the principal axes at 0, 15, 30 and 45 degrees to the lattice, to +60 and
  back to -60 yield strains (load reversal): every stress component along the whole path;
* 3D simple cubic and FCC: the same under p = 3k at two orientations of the shear plane.

The cell follows a piecewise path of engineering-rate segments (``_PathCell``: F = (I + t L_k)
F_k, the automata given the segment's affine velocity at its start, so the flow stays
homogeneous). sigma_y / E = 1e-5, so that 120 yield strains are still small strains (the
reference is small-strain; the pair strains' finite-strain terms are 1e-2 k or less there).
Measured figures (and the tolerances, about ten times them) in docs/validation.md, "Plastic
flow under a punch", "Bulk flow in periodic cells".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.periodic import PeriodicMCASolver
from mca_fem.mca.periodic_cell import periodic_block

R = 1e-3
EY = 1e-5  # sigma_y / E
MAT = Material(E=200e9, nu=0.3, rho=7800.0, yield_stress=EY * 200e9)
K_SHEAR = MAT.yield_stress / math.sqrt(3.0)
K_BULK = MAT.lam + 2.0 * MAT.G / 3.0
# tolerances over k, about ten times the largest measured (docs/validation.md): deviator
# against the J2 point 3.5e-4, mean stress after the lattice's geometric term 2.0e-4, mean
# stress itself (that term: 6.8e-3 at 60 yield strains, 1.2e-2 at 80) 1.2e-2
DEV_TOL, MEAN_TOL, GEO_TOL = 4e-3, 2e-3, 0.12
CELLS = {"hex": (6, 3), "sc": (4, 4, 4), "fcc": (3, 3, 3)}


class _PathCell:
    """A periodic cell's motion along segments (steps, L (dim, dim) [1/s]) of the engineering
    rate: F(t) = (I + (t - t_k) L_k) F_k in segment k; the attributes and methods
    :class:`~mca_fem.mca.periodic.PeriodicMCASolver` reads from its ``cell``."""

    rate = "engineering"
    deforming = True

    def __init__(self, period: np.ndarray, segments: list, dt: float):
        self.period = period
        self.dim = period.size
        self.segments = segments
        self.t0, self.f0 = [], []
        F, t = np.eye(self.dim), 0.0
        for n, L in segments:
            self.t0.append(t)
            self.f0.append(F)
            F = (np.eye(self.dim) + n * dt * L) @ F
            t += n * dt
        self.dt = dt
        self.velocity_gradient = segments[0][1]

    @property
    def periodic(self) -> np.ndarray:
        return self.period > 0

    def _segment(self, t: float) -> int:
        k = int(np.searchsorted(self.t0, t - 1e-6 * self.dt, side="right")) - 1
        return min(max(k, 0), len(self.segments) - 1)

    def deformation(self, t: float) -> np.ndarray:
        k = self._segment(t)
        return (np.eye(self.dim) + (t - self.t0[k]) * self.segments[k][1]) @ self.f0[k]

    def offsets(self, shifts: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        k = self._segment(t)
        L = self.segments[k][1]
        h0 = shifts * self.period
        return h0 @ self.deformation(t).T, h0 @ (L @ self.f0[k]).T


def _tensor(sig: np.ndarray, dim: int) -> np.ndarray:
    """3 x 3 stress from the state's row: 2D (xx, yy, xy, zz), 3D (xx, yy, zz, yz, xz, xy)."""
    if dim == 2:
        xx, yy, xy, zz = sig
        return np.array([[xx, xy, 0.0], [xy, yy, 0.0], [0.0, 0.0, zz]])
    xx, yy, zz, yz, xz, xy = sig
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def run_path(kind: str, path: list, record: int = 50, material: Material = MAT):
    """The periodic cell of ``kind`` along ``path``: segments (steps, D), D (dim, dim) the
    displacement gradient added over the segment. Returns (solver, stages): per recorded stage
    (every ``record`` steps and at each segment's end) the mean 3 x 3 stress [Pa] of the
    automata, the largest per-automaton spread [Pa] and the step index."""
    model, per = periodic_block(kind, CELLS[kind], R, material)
    dt = PeriodicMCASolver(model, per).dt
    segments = [(n, np.asarray(D, float) / (n * dt)) for n, D in path]
    s = PeriodicMCASolver(model, per, segments[0][1], rate="engineering", dt=dt)
    s.cell = _PathCell(per, segments, dt)
    n, dim, st = s.n_own, model.dim, s.state
    assert np.all(st.count[:n] == model.packing.n_c)  # no free surface
    stages, done = [], 0
    for steps, L in segments:
        st.v[:n] = st.x[:n] @ L.T  # the segment's homogeneous flow (force-free)
        w = 0.5 * (L - L.T)
        st.om[:n] = w[1, 0] if dim == 2 else np.array([w[2, 1], w[0, 2], w[1, 0]])
        left = steps
        while left:
            m = min(record, left)
            s.step(m)
            left -= m
            done += m
            sig = st.sig[:n]
            stages.append((_tensor(sig.mean(axis=0), dim), float(np.ptp(sig, axis=0).max()),
                           done))
    return s, stages


def cell_strains(solver: PeriodicMCASolver, steps: int) -> list:
    """The small strains sym(F - I) (dim, dim) of the cell's deformation after each of its
    first ``steps`` steps (the reference's strain path: F itself, not the sum of the
    segments' gradients, which differs from it at second order)."""
    dt, eye = solver.dt, np.eye(solver.model.dim)
    out = []
    for i in range(1, steps + 1):
        F = solver.cell.deformation(i * dt)
        out.append(0.5 * (F + F.T) - eye)
    return out


def j2_point(strains: list, dim: int, material: Material = MAT) -> list:
    """Small-strain J2 (perfectly plastic, or linear isotropic hardening H) by radial return
    along ``strains`` (total strains (dim, dim), one increment each; plane strain in 2D); the
    3 x 3 stress [Pa] after each."""
    lam, G, H = material.lam, material.G, material.hardening
    sy = material.yield_stress
    eps, ep, alpha, out = np.zeros((3, 3)), np.zeros((3, 3)), 0.0, []
    for e in strains:
        eps[:dim, :dim] = e
        ee = eps - ep
        sig = lam * np.trace(ee) * np.eye(3) + 2 * G * ee
        dev = sig - np.trace(sig) / 3 * np.eye(3)
        q = math.sqrt(1.5 * np.sum(dev * dev))
        f = q - (sy + H * alpha)
        if f > 0:
            dl = f / (3 * G + H)
            ep = ep + dl * 1.5 * dev / q
            alpha += dl
            sig = sig - 3 * G * dl * dev / q
        out.append(sig)
    return out


def _rot2(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _rot3(axis, theta: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * k @ k


def _pure_shear(dim: int, gamma: float, rot: np.ndarray) -> np.ndarray:
    """Displacement gradient of a pure shear of engineering shear strain gamma whose principal
    axes are the columns 0, 1 of ``rot`` (dim, dim)."""
    d = np.zeros((dim, dim))
    d[0, 0], d[1, 1] = 0.5 * gamma, -0.5 * gamma
    return rot @ d @ rot.T


def geometric_mean_stress(solver: PeriodicMCASolver, F: np.ndarray) -> float:
    """The lattice's finite-strain mean stress [Pa] under the cell's deformation F (dim, dim):
    K dim (e_bar - tr(sym(F) - I) / dim), e_bar the mean pair strain |F b| / |b| - 1 over the
    cell's pairs b (closed form, second order in the strain; the small-strain reference has
    none)."""
    b = solver.layout.bond_vectors
    dim = solver.model.dim
    e_bar = np.mean(np.linalg.norm(b @ F.T, axis=1) / np.linalg.norm(b, axis=1) - 1.0)
    return K_BULK * dim * (e_bar - (np.trace(F) - dim) / dim)


def _worst(solver, stages, ref) -> tuple[float, float, float]:
    """Over the stages, over k: the largest deviatoric |dev(sigma - sigma_ref)| component, the
    largest mean-stress error, and the largest mean-stress error left after the lattice's
    geometric term (:func:`geometric_mean_stress`)."""
    dev = mean = rest = 0.0
    for sig, _, i in stages:
        d = sig - ref[i - 1]
        m = np.trace(d) / 3.0
        dev = max(dev, float(np.abs(d - m * np.eye(3)).max()))
        mean = max(mean, abs(m))
        rest = max(rest, abs(m - geometric_mean_stress(solver, solver.cell.deformation(
            i * solver.dt))))
    return dev / K_SHEAR, mean / K_SHEAR, rest / K_SHEAR


def _fmt(dev: float, mean: float, rest: float) -> str:
    return (f"vs the J2 point: deviator {dev:.2e} k, mean {mean:.2e} k ({rest:.2e} k after the "
            f"geometric term)")


def _shear_in(sig: np.ndarray, rot3: np.ndarray) -> float:
    """Shear stress (s_11 - s_22)/2 in the principal frame of the pure shear."""
    s = rot3.T @ sig @ rot3
    return 0.5 * (s[0, 0] - s[1, 1])


@pytest.mark.parametrize("p_over_k", [0.0, 1.5, 3.0])
def test_plane_strain_shear_under_pressure_yields_at_k(p_over_k):
    e0 = -p_over_k * K_SHEAR / (2.0 * K_BULK)  # in-plane compression: p = 2 K |e0|
    gamma = 80 * EY
    path = [(200, np.diag([e0, e0])), (800, _pure_shear(2, gamma, np.eye(2)))]
    s, stages = run_path("hex", path, record=50)
    ref = j2_point(cell_strains(s, stages[-1][2]), 2)
    sig = stages[-1][0]
    tau = _shear_in(sig, np.eye(3)) / K_SHEAR
    p = -np.trace(sig) / 3.0 / K_SHEAR
    zz = (sig[2, 2] - 0.5 * (sig[0, 0] + sig[1, 1])) / K_SHEAR
    dev, mean, rest = _worst(s, stages, ref)
    spread = max(sp for _, sp, _ in stages) / K_SHEAR
    print(f"p/k {p_over_k}: tau/k - 1 {tau - 1:.2e}, p/k - p0/k {p - p_over_k:.2e}, "
          f"(szz - in-plane mean)/k {zz:.2e}, {_fmt(dev, mean, rest)}, "
          f"spread {spread:.1e}")
    # measured: tau/k - 1 -3.0e-8, (szz - in-plane mean)/k -4.3e-4, p drift -1.2e-2 (the
    # lattice's geometric term), per-automaton spread 1.3e-9 k
    assert abs(tau - 1.0) < 5e-7
    assert abs(zz) < 5e-3
    assert abs(p - p_over_k) < 0.12
    assert dev < DEV_TOL and rest < MEAN_TOL and mean < GEO_TOL
    assert spread < 1e-8
    assert s.energies()["plastic"] > 0


@pytest.mark.parametrize("deg", [0.0, 15.0, 30.0, 45.0])
def test_pure_shear_at_angles_with_reversal(deg):
    rot = _rot2(math.radians(deg))
    path = [(600, _pure_shear(2, 60 * EY, rot)), (1200, _pure_shear(2, -120 * EY, rot))]
    s, stages = run_path("hex", path, record=50)
    ref = j2_point(cell_strains(s, stages[-1][2]), 2)
    r3 = np.eye(3)
    r3[:2, :2] = rot
    dev, mean, rest = _worst(s, stages, ref)
    taus = [_shear_in(sig, r3) / K_SHEAR for sig, _, _ in stages]
    at_top, at_end = taus[len(taus) // 3 - 1], taus[-1]
    print(f"{deg} deg: {_fmt(dev, mean, rest)}, tau/k - 1 at +60 ey {at_top - 1:.2e}, "
          f"tau/k + 1 at -60 ey {at_end + 1:.2e}")
    assert dev < DEV_TOL and rest < MEAN_TOL and mean < GEO_TOL
    # measured: 1.5e-8 and 2.5e-12 at every angle (dev 2.0e-4, mean after the term 1.1e-4)
    assert abs(at_top - 1.0) < 2e-7 and abs(at_end + 1.0) < 2e-7


@pytest.mark.parametrize("kind", ["sc", "fcc"])
@pytest.mark.parametrize("orient", ["lattice", "oblique"])
def test_3d_shear_under_pressure_with_reversal(kind, orient):
    rot = np.eye(3) if orient == "lattice" else _rot3((1.0, 2.0, 3.0), math.radians(30.0))
    e0 = -3.0 * K_SHEAR / (3.0 * K_BULK)  # hydrostatic: p = 3 K |e0| = 3k
    path = [(100, np.eye(3) * e0), (400, _pure_shear(3, 50 * EY, rot)),
            (800, _pure_shear(3, -100 * EY, rot))]
    s, stages = run_path(kind, path, record=50)
    ref = j2_point(cell_strains(s, stages[-1][2]), 3)
    dev, mean, rest = _worst(s, stages, ref)
    taus = [_shear_in(sig, rot) / K_SHEAR for sig, _, _ in stages]
    sig = stages[-1][0]
    p = -np.trace(sig) / 3.0 / K_SHEAR
    print(f"{kind} {orient}: {_fmt(dev, mean, rest)}, tau/k - 1 at +50 ey "
          f"{taus[9] - 1:.2e}, tau/k + 1 at -50 ey {taus[-1] + 1:.2e}, p/k {p:.4f}")
    assert dev < DEV_TOL and rest < MEAN_TOL and mean < GEO_TOL
    # measured: |tau/k -+ 1| <= 6.2e-8 (sc oblique), dev <= 3.5e-4, mean after the term
    # <= 2.0e-4 (sc lattice)
    assert abs(taus[9] - 1.0) < 6e-7 and abs(taus[-1] + 1.0) < 6e-7
    assert abs(p - 3.0) < 0.4  # measured +0.03..+0.036 (finite hydrostatic strain)
