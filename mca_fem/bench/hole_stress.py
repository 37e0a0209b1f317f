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
``--surface-fit {both,none,cut}``: the rim as the lattice cuts the plate, with cut cells
(:mod:`mca_fem.mca.cut_cells`: every cell the hole's surface cuts weighted by its part inside),
or both (default). ``--stepped``: the rim at the lattice steps (:func:`stepped_check`: the stepped body that the
packing makes of the plate, refined, against the round hole). ``--cavity [--quick]``: the 3D
counterpart (:mod:`mca_fem.bench.cavity_stress`).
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
    fit: str = "lattice"


def hoop(sig: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Hoop stress (N,) [Pa] about the origin of stresses (N, >=3) (xx, yy, xy) at x (N, 2)."""
    th = np.arctan2(x[:, 1], x[:, 0])
    ct, st = np.cos(th), np.sin(th)
    return sig[:, 0] * st * st + sig[:, 1] * ct * ct - 2 * sig[:, 2] * st * ct


def lattice_origin(radius: float, shift: float, half: float = HALF) -> list[float]:
    """The packing origin [m] of a lattice shift (module docstring)."""
    return [-half + 0.37 * shift * 2 * radius, -half + shift * math.sqrt(3.0) * radius]


def solve_hole(radius: float, shift: float = 0.0, nu: float = 0.3, hole: float = HOLE,
               half: float = HALF, region=None, origin=None, surface_fit: str | None = None
               ) -> dict:
    """The equilibrium of the plate (module docstring) with automata of ``radius`` [m]:
    a dict with the model, the kernels' and the plain stresses (N, 4) [Pa], Kirsch's stress
    (N, 3) [Pa] and the mask (N,) of the solved (not prescribed) automata. ``region``: a
    predicate (points (M, 2) -> (M,) bool) of the body instead of the plate with its round hole
    (:func:`stepped_body`), ``origin`` the packing origin [m] instead of the shift's.
    ``surface_fit="cut"``: the cut-cell rim (:mod:`mca_fem.mca.cut_cells`), solved with the
    kernels' own stiffness (:mod:`mca_fem.mca.kernel_stiffness`); the dict's ``weight`` (N,)
    holds the cell fractions (1 without the fit), ``z`` (ndof,) the solved dofs (linear.py
    order) at the remote tension ``REMOTE``."""
    from mca_fem.materials import Material
    from mca_fem.mca import analysis
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import ball, box, difference, fill_region
    from mca_fem.mca.solver import MCASolver

    mat = Material(E=1e9, nu=nu, rho=1000.0)
    lo, hi = [-half, -half], [half, half]
    if origin is None:
        origin = lattice_origin(radius, shift, half)
    if region is None:
        region = difference(box(lo, hi), ball([0.0, 0.0], hole))
    pk = fill_region("hex", radius, region, lo, hi, origin=origin, surface_fit=surface_fit)
    if surface_fit is None:
        model = build_model(pk, mat, c_moment=0.25)
    else:
        from mca_fem.mca import cut_body

        model = cut_body.cut_model(pk, mat, c_moment=0.25)
    x0 = model.x0
    u, ref = kirsch(x0, hole, REMOTE, mat.G, nu)
    h = 1e-3 * radius  # rotation of the exact field by central differences (exact to h^2)
    du_dx = (kirsch(x0 + [h, 0], hole, REMOTE, mat.G, nu)[0]
             - kirsch(x0 - [h, 0], hole, REMOTE, mat.G, nu)[0]) / (2 * h)
    du_dy = (kirsch(x0 + [0, h], hole, REMOTE, mat.G, nu)[0]
             - kirsch(x0 - [0, h], hole, REMOTE, mat.G, nu)[0]) / (2 * h)
    z_exact = np.concatenate([u.ravel(), 0.5 * (du_dx[:, 1] - du_dy[:, 0])])
    edge = np.max(np.abs(x0), axis=1) > half - 2.5 * 2 * radius
    if surface_fit is None:
        z, res = analysis.solve_equilibrium(model, edge, z_exact)
    else:
        z, res = cut_body.solve_static(model, edge, z_exact)
    kern, plain = [], []
    for sign in (1.0, -1.0):
        if surface_fit is None:
            solver = MCASolver(model, dt=1e-12)
        else:
            solver = cut_body.cut_solver(model, dt=1e-12, dt_crit=1.0)
        analysis.impose(solver, sign * z)
        kern.append(solver.state.sig.copy())
        plain.append(analysis.plain_love_weber_2d(solver))
    weight = np.ones(model.n) if surface_fit is None else np.asarray(model.wi, float)
    return {"model": model, "sig": 0.5 * (kern[0] - kern[1]),
            "plain": 0.5 * (plain[0] - plain[1]), "ref": ref, "solved": ~edge,
            "residual": res, "hole": hole, "weight": weight, "z": z}


def rim_ratio(sig: np.ndarray, sol: dict, side: int, half_angle: float = 10.0) -> float:
    """Mean hoop stress of the rim automata within ``half_angle`` [deg] of theta = side*90 deg
    (side +1 top, -1 bottom) over Kirsch's at the same centres [-]; a cut-cell rim weighs each
    automaton by its cell fraction (its share of the body; ``sol["weight"]``), the centres
    of the cells that reach into the hole included (Kirsch's field continued there)."""
    x0, r = sol["model"].x0, sol["model"].rad[0]
    dist = np.hypot(x0[:, 0], x0[:, 1])
    th = np.degrees(np.arctan2(x0[:, 1], x0[:, 0]))
    sel = (dist - sol["hole"] < 2 * r) & (np.abs(th - side * 90.0) <= half_angle)
    w = sol.get("weight", np.ones(len(x0)))[sel]
    return float((w * hoop(sig, x0)[sel]).sum() / (w * hoop(sol["ref"], x0)[sel]).sum())


def stepped_body(radius: float, shift: float, hole: float = HOLE, half: float = HALF):
    """The body that a packing of ``radius`` [m] and ``shift`` makes of the holed plate: the
    union of the hexagonal (Voronoi) cells of its automata, whose edge steps where the lattice
    cuts the hole. Returns (predicate (points (M, 2) -> (M,) bool), coarse sites (K, 2) [m],
    kept (K,) bool); a point belongs to the body when its nearest site of the lattice is kept."""
    from scipy.spatial import cKDTree

    from mca_fem.mca.packing import box, fill_region

    m = 4 * radius
    lo, hi = [-half - m, -half - m], [half + m, half + m]
    sites = np.asarray(fill_region("hex", radius, box(lo, hi), lo, hi,
                                   origin=lattice_origin(radius, shift, half)).points)
    kept = np.hypot(sites[:, 0], sites[:, 1]) >= hole
    tree = cKDTree(sites)

    def region(p: np.ndarray) -> np.ndarray:
        return kept[tree.query(p)[1]] & np.all(np.abs(p) <= half, axis=1)

    return region, sites, kept


def stepped_check(radius: float, shift: float, refine: int = 3) -> dict:
    """Is the rim's deficit at the lattice steps the steps' (a geometry) or the automata's (a
    measure)? The stepped body of (``radius``, ``shift``) (:func:`stepped_body`) is filled with
    automata ``refine`` times smaller and solved with the same Kirsch boundary; each coarse
    rim automaton's cell is then compared in three ways, as ratios of hoop stress to Kirsch's:
    the coarse automaton (``coarse``), the mean of the fine automata in its cell (``fine``,
    Kirsch averaged over the same fine centres), and the fine automata of the plate with the
    round hole in the same cell (``round``). Returns per-cell arrays over the coarse rim window
    (one diameter, +-10 deg of the net section, both sides) and the window means: ``rim_*``
    the ratio of the means, as :func:`rim_ratio`."""
    from scipy.spatial import cKDTree

    coarse = solve_hole(radius, shift)
    region, _, _ = stepped_body(radius, shift)
    rf = radius / refine
    origin = [-HALF + 0.11 * rf, -HALF + 0.23 * rf]
    fine = solve_hole(rf, region=region, origin=origin)
    smooth = solve_hole(rf, origin=origin)
    xc = coarse["model"].x0
    dist = np.hypot(xc[:, 0], xc[:, 1])
    th = np.degrees(np.arctan2(xc[:, 1], xc[:, 0]))
    win = np.flatnonzero((dist - HOLE < 2 * radius) & (np.abs(np.abs(th) - 90.0) <= 10.0))
    tree = cKDTree(xc)
    out = {"cells": win, "theta": th[win], "depth": (dist[win] - HOLE) / radius,
           "sides": np.bincount(coarse["model"].bonds.ravel(), minlength=len(xc))[win]}
    hc, hk = hoop(coarse["sig"], xc), hoop(coarse["ref"], xc)
    out["coarse"] = hc[win] / hk[win]
    sums = {"coarse": (hc[win].sum(), hk[win].sum())}
    for key, sol in (("fine", fine), ("round", smooth)):
        xf = sol["model"].x0
        owner = tree.query(xf)[1]
        mine, ref = hoop(sol["sig"], xf), hoop(sol["ref"], xf)
        num = np.bincount(owner, mine, minlength=len(xc))[win]
        den = np.bincount(owner, ref, minlength=len(xc))[win]
        cnt = np.bincount(owner, minlength=len(xc))[win]
        # per cell: the mean of its fine automata against Kirsch's at the same centres; a
        # cell-sized ref weight (the coarse centre's Kirsch) makes the window means comparable
        ratio = np.where(cnt > 0, num / np.where(den != 0, den, 1.0), np.nan)
        out[key] = ratio
        ok = cnt > 0
        sums[key] = ((ratio[ok] * hk[win][ok]).sum(), hk[win][ok].sum())
    for key, (a, b) in sums.items():
        out["rim_" + key] = float(a / b)
    return out


def l2(sig: np.ndarray, sol: dict, mask: np.ndarray) -> float:
    """Relative L2 error of the in-plane stress over the automata of ``mask`` [-] (each
    weighted by its cell fraction, ``sol["weight"]``, 1 without a fit)."""
    w = sol.get("weight", np.ones(len(mask)))[mask][:, None]
    e = sig[mask, :3] - sol["ref"][mask]
    return float(np.sqrt((w * e ** 2).sum() / (w * sol["ref"][mask] ** 2).sum()))


def measure(radius: float, shift: float, surface_fit: str | None = None) -> HoleFigures:
    """The figures of one packing (module docstring); ``surface_fit``: fill_region's."""
    t0 = time.perf_counter()
    sol = solve_hole(radius, shift, surface_fit=surface_fit)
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
                       time.perf_counter() - t0, surface_fit or "lattice")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the bench: --quick (r = 0.5 mm only), --json, --stepped, --cavity."""
    parser.add_argument("--quick", action="store_true", help="r = 0.5 mm only")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--stepped", action="store_true",
                        help="the rim at the lattice steps: the stepped body refined 2x "
                             "against the round hole (stepped_check), r = 0.5 mm, shift 0.5")
    parser.add_argument("--surface-fit", choices=("both", "none", "cut"), default="both",
                        help="the rim as the lattice cuts it (none), with cut cells (cut: "
                             "mca_fem.mca.cut_cells), or both (default)")
    parser.add_argument("--cavity", action="store_true",
                        help="3D: FCC and simple cubic automata at a spherical cavity against "
                             "Goodier's and Lame's fields (mca_fem.bench.cavity_stress)")


def _stepped() -> int:
    o = stepped_check(0.5e-3, 0.5, 2)
    print(f"rim (one diameter, +-10 deg, both sides) over Kirsch: coarse {o['rim_coarse']:.3f}, "
          f"stepped body at r/2 {o['rim_fine']:.3f}, round hole at r/2 {o['rim_round']:.3f}")
    print("theta   depth/r sides coarse stepped round")
    for k in np.argsort(o["theta"]):
        print(f"{o['theta'][k]:7.2f} {o['depth'][k]:5.2f}  {o['sides'][k]:3d}  "
              f"{o['coarse'][k]:.3f}  {o['fine'][k]:.3f}  {o['round'][k]:.3f}")
    return 0


def _cavity(quick: bool) -> int:
    from mca_fem.bench import cavity_stress as C

    rows = [C.measure("fcc", "uniaxial"), C.measure("fcc", "hydrostatic")]
    if not quick:
        rows += [C.measure("sc", "uniaxial"),
                 C.measure("fcc", "uniaxial", 0.5e-3, half=12e-3, method="cg"),
                 C.measure("fcc", "uniaxial", 0.5e-3, 0.5, half=12e-3, method="cg"),
                 C.measure("fcc", "hydrostatic", 0.5e-3, half=12e-3, method="cg")]
    print(C.table(rows))
    return 0


def run(args: argparse.Namespace) -> int:
    """Print the table (or JSON rows) of every radius and shift."""
    if getattr(args, "stepped", False):
        return _stepped()
    if getattr(args, "cavity", False):
        return _cavity(args.quick)
    radii = (0.5e-3,) if args.quick else (0.5e-3, 0.25e-3)
    choice = getattr(args, "surface_fit", "both")
    fits = {"both": (None, "cut"), "none": (None,), "cut": ("cut",)}[choice]
    rows = [measure(r, sh, fit) for fit in fits for r in radii
            for sh in (0.0, 0.25, 0.5, 0.75)]
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=1))
        return 0
    print("rim     r [mm] shift  N       top    bottom asym  | plain: top bottom asym | L2    "
          "L2 int plain L2")
    for f in rows:
        print(f"{f.fit:7s} {f.radius * 1e3:5.2f}  {f.shift:4.2f}  {f.automata:6d}  {f.top:.3f}  "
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
