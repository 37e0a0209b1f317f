"""Stress of the automata at the rim of a hole against Kirsch's solution (issue 18, item 2).

A plane-strain square plate ``[-half, half]^2`` with a central hole of radius ``hole`` is filled
with a hexagonal packing of radius r (centres outside the hole). The two outermost layers of
automata carry Kirsch's displacement of an infinite plate under remote uniaxial tension s along
x (plane strain, kappa = 3 - 4 nu), with their rotations; the rest is solved to linear static
equilibrium (:func:`mca_fem.mca.analysis.solve_equilibrium`) and the stresses evaluated by the
kernels (odd part of +-z). Since Kirsch's field is exact for any outer boundary carrying it, the
continuum reference inside is Kirsch's stress at the automaton centres.

Figures per packing (r, lattice shift):
* ``top``, ``bottom``: mean hoop stress of the automata within one diameter of the hole edge
  (centre distance from the hole centre < hole + 2r) and within +-10 deg of the net section
  (theta = +-90 deg), over Kirsch's mean hoop stress at the same centres;
* ``asymmetry``: |top - bottom| / ((top + bottom)/2);
* ``l2``: relative L2 error of the in-plane stress (xx, yy, xy) over all solved automata;
  ``l2_interior`` over those more than 5 r from the hole edge;
* the same rim figures of the plain Love--Weber average (``plain_*``,
  :func:`mca_fem.mca.analysis.plain_love_weber_2d`), which the kernels used before the surface
  fit.

The lattice shift moves the packing origin by ``shift`` of a row (and 0.37 shift of a spacing
along x), i.e. changes where the lattice cuts the hole. ``python -m mca_fem.bench.hole_stress
[--quick] [--json]``: radii 0.5 and 0.25 mm (quick: 0.5 mm), shifts 0, 0.25, 0.5, 0.75.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass

import numpy as np

HOLE = 30e-3  # m
HALF = 45e-3  # m: half width of the plate
REMOTE = 1e3  # Pa: remote tension (strains ~1e-6, linear)


def kirsch(x: np.ndarray, a: float, s: float, G: float, nu: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Kirsch's plane-strain field of an infinite plate with a hole of radius a [m] under remote
    tension s [Pa] along x, at points x (N, 2) [m]: displacement (N, 2) [m] and stress (N, 3)
    [Pa] (xx, yy, xy)."""
    r = np.hypot(x[:, 0], x[:, 1])
    th = np.arctan2(x[:, 1], x[:, 0])
    kap = 3.0 - 4.0 * nu
    c2, s2 = np.cos(2 * th), np.sin(2 * th)
    q2, q4 = a * a / (r * r), a ** 4 / r ** 4
    ur = s / (4 * G) * (r * (kap - 1) / 2 + a * a / r + (r + a * a * (kap + 1) / r
                                                          - a ** 4 / r ** 3) * c2)
    ut = -s / (4 * G) * (r + a * a * (kap - 1) / r + a ** 4 / r ** 3) * s2
    srr = s / 2 * (1 - q2) + s / 2 * (1 - 4 * q2 + 3 * q4) * c2
    stt = s / 2 * (1 + q2) - s / 2 * (1 + 3 * q4) * c2
    srt = -s / 2 * (1 + 2 * q2 - 3 * q4) * s2
    ct, st = np.cos(th), np.sin(th)
    u = np.column_stack([ur * ct - ut * st, ur * st + ut * ct])
    sig = np.column_stack([srr * ct * ct + stt * st * st - 2 * srt * st * ct,
                           srr * st * st + stt * ct * ct + 2 * srt * st * ct,
                           (srr - stt) * st * ct + srt * (ct * ct - st * st)])
    return u, sig


@dataclass
class HoleFigures:
    """Rim and field figures of one packing (module docstring); ratios to Kirsch [-]."""

    radius: float
    shift: float
    automata: int
    top: float
    bottom: float
    asymmetry: float
    plain_top: float
    plain_bottom: float
    plain_asymmetry: float
    l2: float
    l2_interior: float
    plain_l2: float
    seconds: float


def hoop(sig: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Hoop stress (N,) [Pa] about the origin of stresses (N, >=3) (xx, yy, xy) at x (N, 2)."""
    th = np.arctan2(x[:, 1], x[:, 0])
    ct, st = np.cos(th), np.sin(th)
    return sig[:, 0] * st * st + sig[:, 1] * ct * ct - 2 * sig[:, 2] * st * ct


def solve_hole(radius: float, shift: float = 0.0, nu: float = 0.3, hole: float = HOLE,
               half: float = HALF) -> dict:
    """The equilibrium of the plate (module docstring) with automata of ``radius`` [m]:
    a dict with the model, the kernels' and the plain stresses (N, 4) [Pa], Kirsch's stress
    (N, 3) [Pa] and the mask (N,) of the solved (not prescribed) automata."""
    from mca_fem.materials import Material
    from mca_fem.mca import analysis
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import ball, box, difference, fill_region
    from mca_fem.mca.solver import MCASolver

    mat = Material(E=1e9, nu=nu, rho=1000.0)
    lo, hi = [-half, -half], [half, half]
    origin = [-half + 0.37 * shift * 2 * radius, -half + shift * math.sqrt(3.0) * radius]
    pk = fill_region("hex", radius, difference(box(lo, hi), ball([0.0, 0.0], hole)), lo, hi,
                     origin=origin)
    model = build_model(pk, mat, c_moment=0.25)
    x0 = model.x0
    u, ref = kirsch(x0, hole, REMOTE, mat.G, nu)
    h = 1e-3 * radius  # rotation of the exact field by central differences (exact to h^2)
    du_dx = (kirsch(x0 + [h, 0], hole, REMOTE, mat.G, nu)[0]
             - kirsch(x0 - [h, 0], hole, REMOTE, mat.G, nu)[0]) / (2 * h)
    du_dy = (kirsch(x0 + [0, h], hole, REMOTE, mat.G, nu)[0]
             - kirsch(x0 - [0, h], hole, REMOTE, mat.G, nu)[0]) / (2 * h)
    z_exact = np.concatenate([u.ravel(), 0.5 * (du_dx[:, 1] - du_dy[:, 0])])
    edge = np.max(np.abs(x0), axis=1) > half - 2.5 * 2 * radius
    z, res = analysis.solve_equilibrium(model, edge, z_exact)
    kern, plain = [], []
    for sign in (1.0, -1.0):
        solver = MCASolver(model, dt=1e-12)
        analysis.impose(solver, sign * z)
        kern.append(solver.state.sig.copy())
        plain.append(analysis.plain_love_weber_2d(solver))
    return {"model": model, "sig": 0.5 * (kern[0] - kern[1]),
            "plain": 0.5 * (plain[0] - plain[1]), "ref": ref, "solved": ~edge,
            "residual": res, "hole": hole}


def rim_ratio(sig: np.ndarray, sol: dict, side: int, half_angle: float = 10.0) -> float:
    """Mean hoop stress of the rim automata within ``half_angle`` [deg] of theta = side*90 deg
    (side +1 top, -1 bottom) over Kirsch's at the same centres [-]."""
    x0, r = sol["model"].x0, sol["model"].rad[0]
    dist = np.hypot(x0[:, 0], x0[:, 1])
    th = np.degrees(np.arctan2(x0[:, 1], x0[:, 0]))
    sel = (dist - sol["hole"] < 2 * r) & (np.abs(th - side * 90.0) <= half_angle)
    return float(hoop(sig, x0)[sel].mean() / hoop(sol["ref"], x0)[sel].mean())


def l2(sig: np.ndarray, sol: dict, mask: np.ndarray) -> float:
    """Relative L2 error of the in-plane stress over the automata of ``mask`` [-]."""
    e = sig[mask, :3] - sol["ref"][mask]
    return float(np.sqrt((e ** 2).sum() / (sol["ref"][mask] ** 2).sum()))


def measure(radius: float, shift: float) -> HoleFigures:
    """The figures of one packing (module docstring)."""
    t0 = time.perf_counter()
    sol = solve_hole(radius, shift)
    x0 = sol["model"].x0
    interior = sol["solved"] & (np.hypot(x0[:, 0], x0[:, 1]) - sol["hole"] > 5 * radius)
    out = {}
    for key, sig in (("", sol["sig"]), ("plain_", sol["plain"])):
        top, bot = rim_ratio(sig, sol, 1), rim_ratio(sig, sol, -1)
        out[key + "top"], out[key + "bottom"] = top, bot
        out[key + "asymmetry"] = abs(top - bot) / (0.5 * (top + bot))
    return HoleFigures(radius, shift, sol["model"].n, out["top"], out["bottom"],
                       out["asymmetry"], out["plain_top"], out["plain_bottom"],
                       out["plain_asymmetry"], l2(sol["sig"], sol, sol["solved"]),
                       l2(sol["sig"], sol, interior), l2(sol["plain"], sol, sol["solved"]),
                       time.perf_counter() - t0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the bench: --quick (r = 0.5 mm only), --json."""
    parser.add_argument("--quick", action="store_true", help="r = 0.5 mm only")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def run(args: argparse.Namespace) -> int:
    """Print the table (or JSON rows) of every radius and shift."""
    radii = (0.5e-3,) if args.quick else (0.5e-3, 0.25e-3)
    rows = [measure(r, sh) for r in radii for sh in (0.0, 0.25, 0.5, 0.75)]
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=1))
        return 0
    print("r [mm] shift  N       top    bottom asym  | plain: top bottom asym | L2    L2 int"
          " plain L2")
    for f in rows:
        print(f"{f.radius * 1e3:5.2f}  {f.shift:4.2f}  {f.automata:6d}  {f.top:.3f}  "
              f"{f.bottom:.3f}  {f.asymmetry:.3f} | {f.plain_top:.3f} {f.plain_bottom:.3f} "
              f"{f.plain_asymmetry:.3f} | {f.l2:.3f} {f.l2_interior:.3f} {f.plain_l2:.3f}")
    return 0


def main(argv: list[str] | argparse.Namespace | None = None) -> int:
    """``python -m mca_fem.bench.hole_stress [--quick] [--json]``, or ``mca-fem bench
    hole-stress`` (the command line hands over its parsed namespace)."""
    if isinstance(argv, argparse.Namespace):
        return run(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
