"""Stress of 3D automata at the surface of a spherical cavity against closed forms (issue 18,
item 2, 3D).

A cube ``[-half, half]^3`` of FCC (or simple cubic) automata of radius r with a central
spherical cavity of radius ``cavity`` (centres outside it). The automata within 2.5 diameters
of the cube's faces carry the exact displacement (and rotation) of an infinite body with the
cavity under a remote load; the rest is solved to linear static equilibrium
(:func:`mca_fem.mca.analysis.solve_equilibrium`) and the stresses evaluated by the kernels (odd
part of +-z) and by the surface fit (:func:`mca_fem.mca.surface3d.surface_stress_3d`). The exact
field holds for any outer boundary that carries it, so the continuum reference inside is its
stress at the automaton centres.

Loads and references:
* ``"uniaxial"``: remote tension s along z; Goodier's (1933) field, built here from
  Papkovich--Neuber potentials (:func:`goodier_cavity`; the two coefficients from the traction
  condition, checked against Southwell's equator stress ``s (27 - 15 nu) / (2 (7 - 5 nu))``).
  Rim: the automata within one diameter of the cavity surface and of the equator plane; their
  mean meridional stress (along z at the equator) over the reference's at the same centres, and
  the same above and below the equator plane (north, south: their difference over their mean is
  the asymmetry) and per azimuthal quadrant.
* ``"hydrostatic"``: remote all-round tension s; Lame's field ``sigma_tt = s (1 + a^3/(2 R^3))``
  (1.5 s at the surface). Rim: every automaton within one diameter of the surface, mean
  tangential stress ``(tr sigma - sigma_RR)/2``; north/south the hemispheres z > 0, z < 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

CAVITY = 6e-3  # m
HALF = 16e-3  # m: half width of the cube
RADIUS = 1e-3  # m: automaton radius
REMOTE = 1e3  # Pa: remote tension (strains ~1e-6, linear)


def _sym_stress(grad: np.ndarray, lam: float, G: float) -> np.ndarray:
    """Hooke's stress (N, 3, 3) of displacement gradients (N, 3, 3)."""
    eps = 0.5 * (grad + np.swapaxes(grad, 1, 2))
    tr = np.trace(eps, axis1=1, axis2=2)
    return lam * tr[:, None, None] * np.eye(3) + 2.0 * G * eps


def _gradient(u, x: np.ndarray, h: float) -> np.ndarray:
    """Displacement gradient (N, 3, 3), grad[:, i, j] = d u_i / d x_j, of a field u(x) by
    central differences of step h (exact to h^2)."""
    g = np.empty((x.shape[0], 3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = h
        g[:, :, j] = (u(x + dx) - u(x - dx)) / (2.0 * h)
    return g


def _dev_parts(x: np.ndarray, e: np.ndarray, nu: float) -> tuple[np.ndarray, ...]:
    """Displacements (N, 3) [in units of a] at x (N, 3) [units of a] of the remote deviatoric
    strain e (3, 3): e x, and the two decaying Papkovich--Neuber solutions
    ``A = 4(1 - nu) psi - grad(x.psi)`` (psi = e x / R^3) and ``B = grad(x.e.x / R^5)``."""
    r = np.linalg.norm(x, axis=1)[:, None]
    ex = x @ e.T
    q = np.einsum("ni,ni->n", x, ex)[:, None]
    a = (4.0 * (1.0 - nu) - 2.0) * ex / r ** 3 + 3.0 * q * x / r ** 5
    b = 2.0 * ex / r ** 5 - 5.0 * q * x / r ** 7
    return ex, a, b


def goodier_cavity(x: np.ndarray, a: float, s: float, G: float, nu: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The field of an infinite body with a spherical cavity of radius a [m] at the origin under
    remote uniaxial tension s [Pa] along z, at points x (N, 3) [m] outside it: displacement
    (N, 3) [m], displacement gradient (N, 3, 3) [-] and stress (N, 3, 3) [Pa].

    Hydrostatic part s/3 (Lame) plus the deviatoric part: remote strain
    ``e = s/(6G) diag(-1, -1, 2)`` plus ``alpha A + beta B`` (:func:`_dev_parts`), alpha and beta
    solving the zero-traction condition on the cavity in least squares (residual ~1e-10 s)."""
    lam = 2.0 * G * nu / (1.0 - 2.0 * nu)
    K = lam + 2.0 * G / 3.0
    e = s / (6.0 * G) * np.diag([-1.0, -1.0, 2.0])
    h = 1e-5
    # the traction-free condition on the unit sphere (lengths in units of a)
    rng = np.random.default_rng(0)
    pts = rng.standard_normal((24, 3))
    pts /= np.linalg.norm(pts, axis=1)[:, None]
    cols = []
    for part in range(3):
        grad = _gradient(lambda y, p=part: _dev_parts(y, e, nu)[p], pts, h)
        cols.append(np.einsum("nij,nj->ni", _sym_stress(grad, lam, G), pts).ravel())
    coef, *_ = np.linalg.lstsq(np.column_stack(cols[1:]), -cols[0], rcond=None)

    def u_dev(y):
        ex, pa, pb = _dev_parts(y, e, nu)
        return ex + coef[0] * pa + coef[1] * pb

    xa = np.asarray(x, dtype=np.float64) / a
    u_h, g_h, s_h = lame_cavity(x, a, s / 3.0, G, K)
    g = _gradient(u_dev, xa, h) + g_h
    return a * u_dev(xa) + u_h, g, _sym_stress(g, lam, G)


def lame_cavity(x: np.ndarray, a: float, s: float, G: float, K: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lame's field of a spherical cavity of radius a [m] under remote all-round tension s [Pa]
    at points x (N, 3) [m]: ``u = s/(3K) x + s a^3/(4G) x/R^3``; displacement (N, 3) [m],
    gradient (N, 3, 3) [-], stress (N, 3, 3) [Pa]."""
    x = np.asarray(x, dtype=np.float64)
    r = np.linalg.norm(x, axis=1)
    b = s * a ** 3 / (4.0 * G)
    u = s / (3.0 * K) * x + b * x / r[:, None] ** 3
    g = (s / (3.0 * K) + b / r ** 3)[:, None, None] * np.eye(3) \
        - 3.0 * b * np.einsum("ni,nj->nij", x, x) / r[:, None, None] ** 5
    lam = K - 2.0 * G / 3.0
    return u, g, _sym_stress(g, lam, G)


def southwell_equator(nu: float) -> float:
    """Southwell's stress concentration at the equator of a spherical cavity under uniaxial
    tension [-]: ``(27 - 15 nu) / (2 (7 - 5 nu))``."""
    return (27.0 - 15.0 * nu) / (2.0 * (7.0 - 5.0 * nu))


def _voigt(t: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 6) in the kernels' order xx, yy, zz, yz, xz, xy."""
    return np.column_stack([t[:, 0, 0], t[:, 1, 1], t[:, 2, 2], t[:, 1, 2], t[:, 0, 2],
                            t[:, 0, 1]])


def _tensor(v: np.ndarray) -> np.ndarray:
    """(N, 6) kernels' order -> (N, 3, 3)."""
    t = np.empty((v.shape[0], 3, 3))
    for c, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))):
        t[:, i, j] = t[:, j, i] = v[:, c]
    return t


def solve_cavity(kind: str = "fcc", radius: float = RADIUS, load: str = "uniaxial",
                 shift: float = 0.0, nu: float = 0.3, cavity: float = CAVITY,
                 half: float = HALF, method: str = "direct") -> dict:
    """The equilibrium of the cube (module docstring): a dict with the model, the fitted and the
    kernels' (plain) stresses (N, 6) [Pa], the reference (N, 6) [Pa], the mask (N,) of the
    solved automata, the solve's relative residual and the cavity radius. ``method``: that of
    :func:`mca_fem.mca.analysis.solve_equilibrium`."""
    from mca_fem.materials import Material
    from mca_fem.mca import analysis
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import ball, box, difference, fill_region
    from mca_fem.mca.solver import MCASolver
    from mca_fem.mca.surface3d import surface_stress_3d

    if load not in ("uniaxial", "hydrostatic"):
        raise ValueError(f"load must be 'uniaxial' or 'hydrostatic', got {load!r}")
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    lo, hi = [-half] * 3, [half] * 3
    origin = np.array([-half] * 3) + radius * shift * np.array([0.37, 0.61, 1.0])
    pk = fill_region(kind, radius, difference(box(lo, hi), ball([0.0, 0.0, 0.0], cavity)),
                     lo, hi, origin=origin)
    model = build_model(pk, mat, c_moment=0.25)
    x0 = model.x0
    if load == "uniaxial":
        u, g, ref = goodier_cavity(x0, cavity, REMOTE, mat.G, nu)
    else:
        u, g, ref = lame_cavity(x0, cavity, REMOTE, mat.G, mat.lam + 2.0 * mat.G / 3.0)
    w = 0.5 * (g - np.swapaxes(g, 1, 2))
    theta = np.column_stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]])
    z_exact = np.concatenate([u.ravel(), theta.ravel()])
    edge = np.max(np.abs(x0), axis=1) > half - 2.5 * 2 * radius
    z, res = analysis.solve_equilibrium(model, edge, z_exact, method=method)
    fit, plain = [], []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        plain.append(solver.state.sig.copy())
        fit.append(surface_stress_3d(solver))
    return {"model": model, "sig": 0.5 * (fit[0] - fit[1]), "plain": 0.5 * (plain[0] - plain[1]),
            "ref": _voigt(ref), "solved": ~edge, "residual": res, "cavity": cavity,
            "load": load}


def rim_values(sig: np.ndarray, sol: dict) -> tuple[np.ndarray, ...]:
    """The rim automata (module docstring) of a stress field (N, 6) [Pa]: their stress measure
    (M,) [Pa], the reference's at the same centres (M,) [Pa], their azimuthal quadrant (M,) int
    (0..3 from +x) and their side of the equator plane (M,) int (+1 above, -1 below, 0 on it)."""
    x0, r = sol["model"].x0, sol["model"].rad[0]
    dist = np.linalg.norm(x0, axis=1)
    rim = sol["solved"] & (dist - sol["cavity"] < 2.0 * r)
    nrm = x0 / dist[:, None]
    t, tr = _tensor(sig), _tensor(sol["ref"])
    if sol["load"] == "uniaxial":
        rim &= np.abs(x0[:, 2]) <= 2.0 * r * (1.0 + 1e-9)  # the layers 2r off the plane too
        rho = np.maximum(np.hypot(nrm[:, 0], nrm[:, 1]), 1e-300)
        e = np.column_stack([-nrm[:, 2] * nrm[:, 0] / rho, -nrm[:, 2] * nrm[:, 1] / rho, rho])
        mine = np.einsum("ni,nij,nj->n", e, t, e)
        ref = np.einsum("ni,nij,nj->n", e, tr, e)
    else:
        mine = 0.5 * (np.trace(t, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", nrm, t, nrm))
        ref = 0.5 * (np.trace(tr, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", nrm, tr, nrm))
    quad = np.floor(np.arctan2(x0[:, 1], x0[:, 0]) / (0.5 * np.pi)).astype(int) % 4
    side = np.where(x0[:, 2] > 1e-9 * r, 1, np.where(x0[:, 2] < -1e-9 * r, -1, 0))
    return mine[rim], ref[rim], quad[rim], side[rim]


def rim_ratios(sig: np.ndarray, sol: dict) -> dict[str, float]:
    """Rim ratios [-] (mean stress measure of the rim automata over the reference's at the same
    centres): ``all``; ``north``/``south`` above and below the equator plane (automata on it in
    neither) and their ``asymmetry`` |N - S| over their mean; the smallest and largest of the
    four azimuthal quadrants ``sector_min``/``sector_max``; ``count`` the rim automata."""
    mine, ref, quad, side = rim_values(sig, sol)

    def ratio(sel):
        return float(mine[sel].mean() / ref[sel].mean())

    sec = [ratio(quad == k) for k in range(4) if np.any(quad == k)]
    north, south = ratio(side > 0), ratio(side < 0)
    return {"all": ratio(np.ones(len(mine), bool)), "north": north, "south": south,
            "asymmetry": abs(north - south) / (0.5 * (north + south)),
            "sector_min": min(sec), "sector_max": max(sec), "count": len(mine)}


def l2(sig: np.ndarray, sol: dict, mask: np.ndarray) -> float:
    """Relative L2 error of the stress (6 components, shears counted twice) over ``mask``."""
    w = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    e = sig[mask] - sol["ref"][mask]
    return float(np.sqrt((w * e ** 2).sum() / (w * sol["ref"][mask] ** 2).sum()))


@dataclass
class CavityFigures:
    """Rim and field figures of one packing (module docstring, :func:`rim_ratios`); ratios to
    the reference [-]."""

    kind: str
    load: str
    radius: float
    shift: float
    automata: int
    rim_automata: int
    rim: float
    north: float
    south: float
    asymmetry: float
    sector_min: float
    sector_max: float
    plain_rim: float
    plain_asymmetry: float
    plain_sector_min: float
    plain_sector_max: float
    l2: float
    l2_interior: float
    plain_l2: float
    residual: float
    seconds: float


def measure(kind: str = "fcc", load: str = "uniaxial", radius: float = RADIUS,
            shift: float = 0.0, half: float = HALF, method: str = "direct") -> CavityFigures:
    """The figures of one packing (module docstring; ``half`` [m] and ``method`` as
    :func:`solve_cavity`)."""
    t0 = time.perf_counter()
    sol = solve_cavity(kind, radius, load, shift, half=half, method=method)
    x0 = sol["model"].x0
    interior = sol["solved"] & (np.linalg.norm(x0, axis=1) - sol["cavity"] > 5 * radius)
    f, p = rim_ratios(sol["sig"], sol), rim_ratios(sol["plain"], sol)
    return CavityFigures(kind, load, radius, shift, sol["model"].n, f["count"], f["all"],
                         f["north"], f["south"], f["asymmetry"], f["sector_min"],
                         f["sector_max"], p["all"], p["asymmetry"], p["sector_min"],
                         p["sector_max"], l2(sol["sig"], sol, sol["solved"]),
                         l2(sol["sig"], sol, interior), l2(sol["plain"], sol, sol["solved"]),
                         sol["residual"], time.perf_counter() - t0)


def table(rows: list[CavityFigures]) -> str:
    """The figures as a text table."""
    out = ["kind load        r [mm] shift N     rim: n  all   N/S          asym  sectors     "
           "| plain: all  asym  sectors     | L2    L2 int plain"]
    for f in rows:
        out.append(f"{f.kind:4s} {f.load:11s} {f.radius * 1e3:5.2f}  {f.shift:4.2f} "
                   f"{f.automata:6d} {f.rim_automata:4d} {f.rim:.3f} {f.north:.3f}/{f.south:.3f}"
                   f"  {f.asymmetry:.3f} {f.sector_min:.3f}-{f.sector_max:.3f} | "
                   f"{f.plain_rim:.3f} {f.plain_asymmetry:.3f} "
                   f"{f.plain_sector_min:.3f}-{f.plain_sector_max:.3f} | "
                   f"{f.l2:.3f} {f.l2_interior:.3f}  {f.plain_l2:.3f}")
    return "\n".join(out)


if __name__ == "__main__":
    print(table([measure("fcc", "uniaxial"), measure("fcc", "hydrostatic")]))
