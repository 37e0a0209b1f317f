"""Plastic flow of the automata under a rigid flat punch against independent references
(issue 18 item 5): ``mca-fem bench indentation [--quick]``.

1. **Prandtl, plane strain (2D hex).** A rough rigid punch of width B (the n top-row automata
   |x| < B/2 under a velocity condition, B = 2 r n) is pressed into an elastic-perfectly
   plastic block W = 5B wide and D = 2.5B deep (bottom row fixed, sides free). Reference: the
   limit pressure (2 + pi) k, k = sigma_y / sqrt(3) (von Mises in plane strain; the rough and
   the smooth punch have the same limit). The sides rest on frictionless rigid walls: with free
   sides a block 5B wide fails by extrusion towards them below Prandtl's value (the FE
   reference gives 0.83 (2 + pi) k; Hill's block needs W/B >= 8.7), while side rollers leave
   Prandtl's mechanism admissible and forbid only weaker ones, so the limit is (2 + pi) k.
   **The width a punch of n automata stands for** is B_eff = 2 r (n + 2), not the nominal
   B = 2 r n: the n driven automata are the rigid punch (a rigid flat body against the top
   row would touch the same n automata for any width from 2r(n - 1) to 2r(n + 1), so the
   geometry alone does not fix the width to better than +-2r), and at its corner the lattice
   carries the velocity jump over one pair: the free neighbour of the edge automaton, linked
   to it, is dragged down with ~0.3 of the punch's depth, so the punch acts on one more
   automaton spacing at each side. The length is a property of the lattice's corner, fixed in
   units of r (the excess over the continuum scales as 1/n: measured 0.029 + 2.0/n), so the
   continuum punch it represents is 2r(n + 2) wide (docs/validation.md, "The corner").
   Both pressures are reported: p = F/B (nominal) and p_eff = F/B_eff.
2. **3D flat punch (simple cubic).** A rough square punch (the m x m top-layer automata,
   B = 2 r m) on a J2 block with linear isotropic hardening; reference: the force against depth of the same
   problem by :func:`mca_fem.fem.plastic_reference.punch_force_depth` (small-strain J2, P2
   tetrahedra, Newton), on two meshes.

Quasi-static loading: the punch moves in equal depth increments (a sin^2 velocity pulse over
four shear-wave transits of the block), each followed by a hold of seven times 1/omega_1
(omega_1 = pi c_s / 2D, the block's lowest shear frequency) while every free automaton is
damped by a dashpot of coefficient 2 omega_1 m (all modes decay at omega_1). Forces are read
at the end of the holds; the kinetic energy there is reported against the plastic work.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

#: elastic constants of the checks [Pa, -, kg/m^3]
E, NU, RHO = 200e9, 0.3, 7800.0


def _staircase(solver: MCASolver, punch: np.ndarray, rest: np.ndarray, depth: float,
               steps: int, height: float, axis: int) -> dict:
    """Press the punch automata ``punch`` (indices) down along ``axis`` by ``depth`` [m] in
    ``steps`` move-and-hold cycles; ``rest``: the free automata (damped). ``height`` [m]: the
    block's height (sets the lowest frequency). Returns depth (K,) [m], force (K,) [N or N/m],
    ke_ratio (K,) kinetic energy over plastic work at the end of each hold, eps_p_max (K,)."""
    m = solver.model
    G = m.mat[0, 3]
    cs = math.sqrt(G / m.mat[0, 2])
    w1 = math.pi * cs / (2.0 * height)
    solver.add_bc(rest, "dashpot", 2.0 * w1 * float(m.mass[rest].mean()))
    t_move, t_hold = 4.0 * height / cs, 7.0 / w1
    period = t_move + t_hold
    peak = 2.0 * depth / steps / t_move  # mean of sin^2 over the move: 1/2

    def history(t: float) -> float:
        tc = t % period
        return math.sin(math.pi * tc / t_move) ** 2 if tc < t_move else 0.0

    vel = np.zeros(m.dim)
    vel[axis] = -peak
    solver.add_bc(punch, "velocity", vel, history=history)
    x0 = m.x0[punch, axis]
    out = {"depth": [], "force": [], "ke_ratio": [], "eps_p_max": []}
    for c in range(steps):
        solver.run((c + 1) * period)
        s = solver.state
        book = solver.energies()
        out["depth"].append(float(-(s.x[punch, axis] - x0).mean()))
        out["force"].append(float(s.f[punch, axis].sum()))
        out["ke_ratio"].append(abs(book["kinetic"]) / book["plastic"] if book["plastic"] > 0 else math.nan)
        out["eps_p_max"].append(float(s.eps_p.max()))
    out = {k: np.array(v) for k, v in out.items()}
    out["steps"] = int(solver.state.step)
    return out


def prandtl_2d(n_punch: int, yield_strain: float = 1e-4, depth_ratio: float = 0.006,
               cycles: int = 30, width: float = 10e-3, keep_state: bool = False,
               surface_strain: str = "fitted") -> dict:
    """Flat rough punch on an elastic-perfectly plastic plane-strain block (2D hex).

    Args:
        n_punch: automata across the punch (even, >= 2): the resolution; r = B / (2 n).
        yield_strain: sigma_y / E [-].
        depth_ratio: final depth over B [-].
        cycles: move-and-hold increments.
        width: punch width B [m].
        surface_strain: the automata's mean strain at the surface (``MCAModel.surface_strain``:
            "fitted", the energy-exact weights, or "plain").
        keep_state: also return "state" (the end of the last hold, for :func:`excess_map` and
            :func:`punch_profile`): x0 (N, 2) [m], sig (N, 4) [Pa] (xx, yy, xy, zz), f (N, 2)
            [N/m], ebar (N,), eps_p (N,), punch (n,) indices, r [m], k [Pa].
    Returns:
        dict: depth_ratio (K,) delta / B, pressure_ratio (K,) p / ((2 + pi) k) with
        p = F / B, pressure_ratio_eff (K,) with the punch's effective width
        B_eff = 2 r (n + 2) (module docstring), ke_ratio (K,), geometry (width, depth, punch
        of the same continuum block [m], punch_eff B_eff [m]), n_automata, steps, seconds,
        plus the inputs.
    """
    if not (isinstance(n_punch, int) and n_punch >= 2 and n_punch % 2 == 0):
        raise ValueError(f"n_punch must be an even integer >= 2, got {n_punch!r}")
    if not (0 < yield_strain < 0.05):
        raise ValueError(f"yield_strain must lie in (0, 0.05), got {yield_strain!r}")
    t0 = time.perf_counter()
    B = float(width)
    r = B / (2 * n_punch)
    sy = yield_strain * E
    mat = Material(E=E, nu=NU, rho=RHO, yield_stress=sy, hardening=0.0)
    ny = int(round(2.5 * B / (math.sqrt(3.0) * r)))
    for _ in range(2):  # the top row must hold n automata symmetric about x = 0
        model = replace(block("hex", (5 * n_punch, ny), r, mat), surface_strain=surface_strain)
        x0 = model.x0
        top = np.flatnonzero(np.isclose(x0[:, 1], x0[:, 1].max()))
        punch = top[np.abs(x0[top, 0]) < (n_punch - 0.5) * r]
        if punch.size == n_punch:
            break
        ny += 1
    bottom = np.isclose(x0[:, 1], x0[:, 1].min())
    rest = np.ones(model.n, bool)
    rest[punch] = False
    rest[bottom] = False
    solver = MCASolver(model, safety=0.9)
    solver.add_bc(bottom, "fixed")
    xmax = float(x0[:, 0].max())
    for side in (-1.0, 1.0):  # frictionless side walls touching the outer automata
        solver.add_wall([side * (xmax + r), 0.0], [-side, 0.0], friction=0.0)
    height = float(x0[:, 1].max() - x0[:, 1].min())
    res = _staircase(solver, punch, rest, depth_ratio * B, cycles, height, 1)
    pref = (2.0 + math.pi) * sy / math.sqrt(3.0)
    b_eff = 2.0 * r * (n_punch + 2)
    geom = {"width": 2.0 * (xmax + r), "depth": height + math.sqrt(3.0) * r, "punch": B,
            "punch_eff": b_eff}
    out = {"n_punch": n_punch, "geometry": geom, "yield_strain": yield_strain, "n_automata": model.n,
           "depth_ratio": res["depth"] / B, "pressure_ratio": res["force"] / B / pref,
           "pressure_ratio_eff": res["force"] / b_eff / pref,
           "ke_ratio": res["ke_ratio"], "eps_p_max": res["eps_p_max"], "steps": res["steps"],
           "seconds": time.perf_counter() - t0}
    if keep_state:
        s = solver.state
        out["state"] = {"x0": x0.copy(), "sig": s.sig[: model.n].copy(),
                        "f": s.f[: model.n].copy(), "ebar": s.ebar[: model.n].copy(),
                        "eps_p": s.eps_p[: model.n].copy(), "punch": punch.copy(), "r": r,
                        "k": sy / math.sqrt(3.0)}
    return out


def punch_profile(run: dict) -> tuple[np.ndarray, np.ndarray]:
    """The punch automata's share of the force of a :func:`prandtl_2d` run (``keep_state``):
    x / r (n,) of the punch automata in order, and the vertical pair force on each over
    2 r (2 + pi) k (1 everywhere for Prandtl's uniform pressure)."""
    st = run["state"]
    punch, r = st["punch"], st["r"]
    order = np.argsort(st["x0"][punch, 0])
    share = st["f"][punch[order], 1] / (2.0 * r * (2.0 + math.pi) * st["k"])
    return st["x0"][punch[order], 0] / r, share


def excess_map(run: dict, fe: dict) -> dict:
    """Where the automata's stress at the end of a :func:`prandtl_2d` run (``keep_state``)
    departs from the FE field of :func:`prandtl_fe` on the same block (interpolated linearly
    from the FE's quadrature points to each automaton's reference centre; x mirrored onto the
    FE's half). Returns per region (name -> dict): count, mean (4,) and rms (4,) of
    (sigma_MCA - sigma_FE) / k for xx, yy, xy, zz, and d_mean, the mean of the mean-stress
    difference over k (negative: the automata more compressed)."""
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    st = run["state"]
    x0, r, k = st["x0"], st["r"], st["k"]
    B = run["geometry"]["punch"]
    ytop = float(x0[:, 1].max())
    pts = np.c_[np.abs(x0[:, 0]), x0[:, 1] - ytop - 0.5 * math.sqrt(3.0) * r]
    flat = fe["stress"].reshape(-1, 9)
    ref = LinearNDInterpolator(fe["points"], flat)(pts)
    miss = np.isnan(ref[:, 0])
    ref[miss] = NearestNDInterpolator(fe["points"], flat)(pts[miss])
    ref = ref.reshape(-1, 3, 3)
    sig = st["sig"]
    sgn = np.where(x0[:, 0] < 0.0, -1.0, 1.0)  # sigma_xy is odd in x
    d = np.c_[sig[:, 0] - ref[:, 0, 0], sig[:, 1] - ref[:, 1, 1],
              sig[:, 2] - sgn * ref[:, 0, 1], sig[:, 3] - ref[:, 2, 2]] / k
    row = np.round((ytop - x0[:, 1]) / (math.sqrt(3.0) * r)).astype(int)
    ax = np.abs(x0[:, 0])
    edge = np.abs(ax - 0.5 * B)
    wall = ax >= ax.max() - 2.0 * r
    regions = {
        "punch automata (top row, |x| < B/2)": (row == 0) & (ax < 0.5 * B),
        "free surface, within 4r of the punch edge": (row == 0) & (ax > 0.5 * B) & (edge < 4 * r),
        "free surface, farther": (row == 0) & (ax > 0.5 * B) & (edge >= 4 * r) & ~wall,
        "rows 1-2 within 3r of the punch edge": (row >= 1) & (row <= 2) & (edge < 3 * r),
        "rows 1-2 under the punch": (row >= 1) & (row <= 2) & (ax < 0.5 * B) & (edge >= 3 * r),
        "rows 1-2 beside the punch": (row >= 1) & (row <= 2) & (ax > 0.5 * B) & (edge >= 3 * r)
        & ~wall,
        "rows >= 3 within B of the punch edge": (row >= 3) & (edge < B) & ~wall,
        "rows >= 3 farther": (row >= 3) & (edge >= B) & ~wall,
        "within 2r of the side walls": wall,
    }
    out = {}
    for name, m in regions.items():
        if m.any():
            dm = d[m]
            out[name] = {"count": int(m.sum()), "mean": dm.mean(axis=0),
                         "rms": np.sqrt((dm * dm).mean(axis=0)),
                         "d_mean": float((dm[:, 0] + dm[:, 1] + dm[:, 3]).mean() / 3.0)}
    return out


def punch_3d_mca(cells: int = 12, punch: int = 5, yield_strain: float = 1e-3,
                 hardening_ratio: float = 0.02, depth_strains: float = 6.0, cycles: int = 12,
                 radius: float = 0.25e-3, keep_state: bool = False) -> dict:
    """Rough square punch on a simple-cubic J2 block (3D).

    Args:
        cells: lattice cells (2r) along x and y; the block is cells x cells x cells/2 cells,
            lattice points on every face.
        punch: automata along each side of the punch (odd): the top-layer automata with
            |x|, |y| < punch r, a square of side B = 2 r punch.
        yield_strain: sigma_y / E; hardening_ratio: H / E (linear isotropic hardening).
        depth_strains: final depth in units of yield_strain * B.
        cycles: move-and-hold increments.
        radius: automaton radius r [m].
        keep_state: also return "punch_x" (m*m, 2) [m] the punch automata's reference centres
            (x, y) and "punch_f" (m*m,) [N] the vertical pair force on each at the end.
    Returns:
        dict: depth (K,) [m], force (K,) [N], geometry (width, depth, punch of the same
        continuum block [m]: each face r beyond the outer automata's centres), ke_ratio (K,),
        n_automata, steps, seconds.
    """
    if not (isinstance(cells, int) and cells % 2 == 0 and isinstance(punch, int)
            and punch % 2 == 1 and 0 < punch < cells):
        raise ValueError(f"cells must be an even and punch an odd integer with 0 < punch < cells, "
                         f"got {cells!r}, {punch!r}")
    t0 = time.perf_counter()
    r = float(radius)
    sy = yield_strain * E
    mat = Material(E=E, nu=NU, rho=RHO, yield_stress=sy, hardening=hardening_ratio * E)
    nz = max(2, cells // 2)
    model = block("sc", (cells, cells, nz), r, mat)
    x0 = model.x0
    top = np.flatnonzero(np.isclose(x0[:, 2], x0[:, 2].max()))
    inside = (np.abs(x0[top, 0]) < punch * r) & (np.abs(x0[top, 1]) < punch * r)
    stamp = top[inside]
    if stamp.size != punch * punch:
        raise RuntimeError(f"punch holds {stamp.size} automata, expected {punch * punch}")
    bottom = np.isclose(x0[:, 2], x0[:, 2].min())
    rest = np.ones(model.n, bool)
    rest[stamp] = False
    rest[bottom] = False
    solver = MCASolver(model, safety=0.9)
    solver.add_bc(bottom, "fixed")
    height = float(x0[:, 2].max() - x0[:, 2].min())
    B = 2.0 * r * punch
    res = _staircase(solver, stamp, rest, depth_strains * yield_strain * B, cycles, height, 2)
    geom = {"width": 2.0 * r * (cells + 1), "depth": 2.0 * r * (nz + 1), "punch": B}
    out = {"depth": res["depth"], "force": res["force"], "geometry": geom,
           "ke_ratio": res["ke_ratio"], "n_automata": model.n, "steps": res["steps"],
           "yield_strain": yield_strain, "hardening_ratio": hardening_ratio,
           "seconds": time.perf_counter() - t0}
    if keep_state:
        out["punch_x"] = x0[stamp, :2].copy()
        out["punch_f"] = solver.state.f[stamp, 2].copy()
    return out


def punch_3d_fe(geometry: dict, depths: np.ndarray, yield_strain: float, hardening_ratio: float,
                n_punch: int) -> dict:
    """The FE reference of :func:`punch_3d_mca`'s problem: same block, punch and material."""
    from mca_fem.fem.plastic_reference import PunchBlock, punch_force_depth

    t0 = time.perf_counter()
    prob = PunchBlock(width=geometry["width"], depth=geometry["depth"], punch=geometry["punch"],
                      E=E, nu=NU, sigma_y=yield_strain * E, hardening=hardening_ratio * E)
    out = punch_force_depth(prob, np.asarray(depths, float), n_punch=n_punch)
    out["seconds"] = time.perf_counter() - t0
    return out


def prandtl_fe(n_cells: int, geometry: dict, yield_strain: float = 1e-4,
               depth_ratio: float = 0.006, steps: int = 15) -> dict:
    """The plane-strain FE reference of :func:`prandtl_2d` (side rollers, rough punch):
    depth_ratio (K,), pressure_ratio (K,) p / ((2 + pi) k), dofs, seconds, and the field at
    the last depth: points (M, 2) [m] (the half x >= 0, top face at y = 0), stress (M, 3, 3)
    [Pa]."""
    from mca_fem.fem.plastic_reference import PunchBlock, punch_force_depth

    t0 = time.perf_counter()
    B = geometry["punch"]
    prob = PunchBlock(width=geometry["width"], depth=geometry["depth"], punch=B, E=E, nu=NU,
                      sigma_y=yield_strain * E, dim=2, sides="roller")
    depths = np.linspace(depth_ratio / steps, depth_ratio, steps) * B
    out = punch_force_depth(prob, depths, n_punch=n_cells, solver="mumps")
    pref = (2.0 + math.pi) * yield_strain * E / math.sqrt(3.0)
    return {"depth_ratio": depths / B, "pressure_ratio": out["force"] / B / pref,
            "dofs": out["dofs"], "seconds": time.perf_counter() - t0,
            "points": out["points"], "stress": out["stress"]}


QUICK = {"prandtl_n": (8,), "prandtl_cycles": 15, "prandtl_fe": (4,),
         "punch_m": ((3, 8),), "punch_cycles": 6, "fe_cells": (2,)}
FULL = {"prandtl_n": (8, 16), "prandtl_cycles": 30, "prandtl_fe": (4, 8),
        "punch_m": ((3, 8), (5, 12), (7, 18)), "punch_cycles": 12, "fe_cells": (2, 3)}


def collect(cfg: dict) -> dict:
    """All runs of one configuration (:data:`QUICK` or :data:`FULL`) as a JSON-ready dict."""
    res: dict = {"prandtl": {}, "prandtl_fe": {}, "punch_3d": {}}
    geom2 = None
    for n in cfg["prandtl_n"]:
        run = prandtl_2d(n, cycles=cfg["prandtl_cycles"])
        geom2 = run["geometry"]
        res["prandtl"][n] = {"pressure_ratio": float(run["pressure_ratio"][-1]),
                             "pressure_ratio_eff": float(run["pressure_ratio_eff"][-1]),
                             "depth_ratio": float(run["depth_ratio"][-1]),
                             "ke_ratio_max": float(np.nanmax(run["ke_ratio"])),
                             "n_automata": run["n_automata"], "seconds": run["seconds"]}
    for n in cfg["prandtl_fe"]:
        fe = prandtl_fe(n, geom2)
        res["prandtl_fe"][n] = {"pressure_ratio": float(fe["pressure_ratio"][-1]),
                                "dofs": fe["dofs"], "seconds": fe["seconds"]}
    for m, cells in cfg["punch_m"]:
        mca = punch_3d_mca(cells=cells, punch=m, cycles=cfg["punch_cycles"])
        B = mca["geometry"]["punch"]
        row = {"n_automata": mca["n_automata"], "seconds": mca["seconds"],
               "ke_ratio_max": float(np.nanmax(mca["ke_ratio"])),
               "depth_over_eyB": (mca["depth"] / (B * mca["yield_strain"])).tolist(),
               "mca_F_over_B2sy": (mca["force"] / (B * B * mca["yield_strain"] * E)).tolist(),
               "fe": {}}
        for n in cfg["fe_cells"]:
            fe = punch_3d_fe(mca["geometry"], mca["depth"], mca["yield_strain"],
                             mca["hardening_ratio"], n_punch=n)
            row["fe"][n] = {"F_over_B2sy": (fe["force"] / (B * B * mca["yield_strain"] * E)).tolist(),
                            "dofs": fe["dofs"], "seconds": fe["seconds"]}
        finest = row["fe"][max(row["fe"])]["F_over_B2sy"]
        row["excess_final"] = row["mca_F_over_B2sy"][-1] / finest[-1] - 1.0
        res["punch_3d"][m] = row
    return res


def print_report(res: dict, out=sys.stdout) -> None:
    """The figures of :func:`collect`, one line each."""
    for n, r in res["prandtl"].items():
        print(f"prandtl 2D  n={n:3d} ({r['n_automata']} automata): p/(2+pi)k = "
              f"{r['pressure_ratio']:.4f} (B = 2rn), {r['pressure_ratio_eff']:.4f} (B_eff = "
              f"2r(n+2)) at delta/B = {r['depth_ratio']:.4f}; KE/plastic max "
              f"{r['ke_ratio_max']:.1e}; {r['seconds']:.0f} s", file=out)
    for n, r in res["prandtl_fe"].items():
        print(f"prandtl FE  {n} cells/half-punch ({r['dofs']} dofs): p/(2+pi)k = "
              f"{r['pressure_ratio']:.4f}; {r['seconds']:.0f} s", file=out)
    for m, r in res["punch_3d"].items():
        fe = "  ".join(f"FE{n} {v['F_over_B2sy'][-1]:.3f} ({v['dofs']} dofs)" for n, v in r["fe"].items())
        print(f"punch 3D    m={m} ({r['n_automata']} automata): F/(B^2 sy) at "
              f"{r['depth_over_eyB'][-1]:.1f} eps_y B: MCA {r['mca_F_over_B2sy'][-1]:.3f}  {fe}  "
              f"MCA/FE - 1 = {r['excess_final']:+.3f}; KE/plastic max {r['ke_ratio_max']:.1e}",
              file=out)


def map_report(n_punch: int = 8, fe_cells: int = 8, out=sys.stdout) -> dict:
    """Run the 2D check at ``n_punch`` automata across the punch and its FE reference on
    ``fe_cells`` cells across the half-punch, and print the punch automata's shares of the
    force (:func:`punch_profile`) and the stress map (:func:`excess_map`); returns both."""
    run = prandtl_2d(n_punch, keep_state=True)
    fe = prandtl_fe(fe_cells, run["geometry"])
    xr, share = punch_profile(run)
    print(f"n = {n_punch}: p/(2+pi)k = {run['pressure_ratio'][-1]:.4f} (FE "
          f"{fe['pressure_ratio'][-1]:.4f}); the punch automata's shares, x/r: share", file=out)
    print("  " + "  ".join(f"{a:+.0f}: {b:.3f}" for a, b in zip(xr, share)), file=out)
    table = excess_map(run, fe)
    print("(MCA - FE)/k per region: count, mean xx yy xy zz, rms xx yy xy zz, mean stress",
          file=out)
    for name, row in table.items():
        mean, rms = (np.array2string(row[c], precision=2, suppress_small=True)
                     for c in ("mean", "rms"))
        print(f"  {name:44s} {row['count']:5d}  {mean}  {rms}  {row['d_mean']:+.2f}", file=out)
    return {"profile": (xr, share), "map": table, "pressure_ratio": run["pressure_ratio"][-1],
            "fe_pressure_ratio": fe["pressure_ratio"][-1]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench indentation``."""
    parser.add_argument("--quick", action="store_true",
                        help="one resolution of each check (about 1 min)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--map", action="store_true",
                        help="only the 2D stress map at n = 8 against the FE field (about 4 min)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem bench indentation``; returns the exit code."""
    import numba

    numba.set_num_threads(1)
    if getattr(args, "map", False):
        map_report()
        return 0
    res = collect(QUICK if args.quick else FULL)
    if args.json:
        print(json.dumps(res, default=float))
    else:
        print_report(res)
    return 0
