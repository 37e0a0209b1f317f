"""``mca-fem bench chart``: speed against accuracy of the three modes on reference problems.

Each reference problem runs as pure FEM (where it applies), pure MCA and coupled, at several
resolutions (and, coupled, two MCA-zone sizes), in one process, one after the other, on one
Numba thread. Each run's cost is its wall time (set-up + stepping, from its ``summary.json``);
its error is measured against the problem's trusted answer:

* ``elastic`` -- a 24 x 8 mm glass bar pulled slowly (ramp over 12 P-wave transits, 24 transits;
  :func:`mca_fem.scene.bar_in_tension`). Error: the relative L2 difference over time of the
  reaction on 'right' from that of the finest pure-FEM run (the same dynamic problem, so that
  the error measures discretisation only). The CSV also lists the stiffness against the closed
  form E' A / L (E' = E / (1 − ν²), plane strain, in-plane uniaxial stress); that measurement
  has a dynamic floor of about 0.7 % (P1 elements are exact for this state). The coupled runs
  put a square MCA zone in the middle of the bar (in its interior the automata see a uniform
  strain, which the MCA reproduces exactly), the FE graded from one automaton diameter at the
  layer to H / 2; the all-MCA bar is softer by its free surfaces (converging with r / H).
* ``fracture`` -- the disc impact on a glass plate (:func:`mca_fem.scene.plate_impact`,
  20 m/s): the disc's rebound velocity and the crack surface (broken pairs times the pair's
  contact area S0: a length per unit thickness in 2D) against the finest all-MCA run; error =
  the larger of the two relative errors. (The damaged area, the area of automata with a broken
  bond, is listed too but does not converge: a crack of length ℓ damages an area ∝ ℓ r.) The pair strength is calibrated to one fracture
  energy at every automaton size: the critical pair strain scales as ε_c(r) = ε_ref √(r_ref / r)
  (a pair of size r that stores A r0 E ε_c² / 2 must carry the energy G_c A; MCA has no length
  scale of its own), so that the quantities converge with r (the chart's CSV shows it).

Output (``--out DIR``, default results/bench/chart): ``chart.csv`` (one row per run), ``chart.png``
(log–log error against wall time, a marker per mode, one panel per problem), the printed
table, and with ``--json`` one JSON object; ``--docs`` copies the full run's figure and CSV
into docs/figures. The machine and core count are recorded. ``--quick`` (CI) is the reduced
suite (under two minutes); the full suite takes about 15 minutes on one core.

The targets (issue #7) are reported as measured ratios, never asserted: on the fracture problem
the time the coupled mode needs to reach the all-MCA error, and on the elastic problem the
coupled time against pure FEM at equal error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

from mca_fem.bench import _output as O

DEFAULT_OUT = "results/bench/chart"
MODES = ("fem", "mca", "coupled")


@dataclass(frozen=True)
class Plan:
    """Resolutions of one suite.

    Attributes:
        bar_radii: automaton radii of the bar [m] (FE size: 2 r, FE runs at the same sizes).
        bar_zones: coupled MCA-zone lengths along the bar [m].
        plate_radii: automaton radii of the impact runs [m]; the reference is ``plate_ref``.
        plate_zones: coupled (zone width, zone height) [m].
    """

    bar_radii: tuple[float, ...]
    bar_zones: tuple[float, ...]
    plate_radii: tuple[float, ...]
    plate_ref: float
    plate_zones: tuple[tuple[float, float], ...]


QUICK = Plan(bar_radii=(4e-4, 2e-4, 1e-4), bar_zones=(4e-3,),
             plate_radii=(5e-4, 3.5e-4), plate_ref=2.5e-4, plate_zones=((0.02, 0.01),))
FULL = Plan(bar_radii=(4e-4, 2.8e-4, 2e-4, 1.4e-4, 1e-4, 7e-5), bar_zones=(4e-3, 8e-3),
            plate_radii=(5e-4, 3.5e-4, 2.5e-4, 1.8e-4), plate_ref=1.25e-4,
            plate_zones=((0.02, 0.01), (0.03, 0.015)))

#: the fracture strain at the reference size, and that size [m]
EPS_REF, R_REF = 1e-3, 2.5e-4


def calibrated_eps(radius: float) -> float:
    """ε_c(r) = ε_ref √(r_ref / r): one fracture energy at every automaton size."""
    return EPS_REF * math.sqrt(R_REF / radius)


# --------------------------------------------------------------------------- scenes


BAR_L, BAR_H = 0.024, 0.008


def bar_scene(radius: float, zone: float | None):
    """The bar of the elastic problem; with ``zone`` the coupled layout (a zone x zone square
    [m] in the middle of the bar, a layer of four automaton diameters around it)."""
    from mca_fem.scene import MeshBuilder, bar_in_tension

    L, H = BAR_L, BAR_H
    sc = bar_in_tension(L=L, H=H, radius=radius, transits=24, ramp_transits=12, frames=1,
                        energy_every=50, progress=False)
    if zone is None:
        args = {"L": L, "H": H, "h": 2 * radius}
        return replace(sc, geometry=MeshBuilder("rectangle", args))
    layer = 8 * radius
    x0, y0 = 0.5 * (L - zone), 0.5 * (H - zone)
    args = {"L": L, "H": H, "h": H / 2, "zone": [x0, y0, x0 + zone, y0 + zone],
            "layer": layer, "h_zone": 2 * radius}
    mat = sc.materials["domain"]
    return replace(sc, geometry=MeshBuilder("rectangle", args),
                   materials={"domain": mat, "handshake": mat, "mca_zone": mat},
                   mca=replace(sc.mca, zone="mca_zone"))


def plate_scene(radius: float, zone: tuple[float, float] | None):
    from mca_fem.scene import plate_impact

    kw = {} if zone is None else {"zone_w": zone[0], "zone_h": zone[1]}
    return plate_impact(radius=radius, eps_crit=calibrated_eps(radius), speed=20.0, frames=1,
                        energy_every=50, progress=False, **kw)


# --------------------------------------------------------------------------- runs


def _run(scene, mode: str, tmp: Path) -> dict:
    from mca_fem.run import run

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(scene, mode, tmp / f"run{len(list(tmp.iterdir()))}", progress=False)
    s = res.summary
    s["_loads"] = res.loads
    return s


def bar_stiffness(summary: dict, scene) -> float:
    """Stiffness over the closed form (as examples/bar_tension.py): the slope of the reaction
    on 'right' against its mean displacement over the second half of the pull, over
    E' A / L_free (A = H per unit thickness, L_free = L less the held rows' offset r in MCA)."""
    import numpy as np

    loads = summary["_loads"]
    d = loads["right_disp_x"]
    f = -loads["right_force_x"] if "right_force_x" in loads else -loads["right@fe_force_x"]
    late = d > 0.5 * d.max()
    slope = np.polyfit(d[late], f[late], 1)[0]
    mat = scene.materials["domain"]
    L, H = BAR_L, BAR_H
    r = scene.mca.radius
    if summary["mode"] == "mca":  # the discrete bar: rows of sqrt(3) r, held centres r in
        rows = math.floor(H / (math.sqrt(3) * r) + 1e-9) + 1
        A, L_free = rows * math.sqrt(3) * r, L - r
    else:
        A, L_free = H, L
    return float(slope / (mat.E / (1 - mat.nu**2) * A / L_free))


def reaction_history(summary: dict) -> tuple:
    """(time [s], reaction on 'right' along x [N/m]) of a bar run (FE or automata side)."""
    loads = summary["_loads"]
    f = loads["right_force_x"] if "right_force_x" in loads else loads["right@fe_force_x"]
    return loads["time"], f


def history_error(run: dict, ref: dict) -> float:
    """Relative L2 difference over time of the reaction histories (on ref's time grid)."""
    import numpy as np

    t_ref, f_ref = reaction_history(ref)
    t, f = reaction_history(run)
    g = np.interp(t_ref, t, f)
    return float(np.sqrt(np.trapezoid((g - f_ref) ** 2, t_ref) / np.trapezoid(f_ref**2, t_ref)))


def run_elastic(plan: Plan, tmp: Path, log) -> list[dict]:
    r_ref = min(plan.bar_radii)
    sc_ref = bar_scene(r_ref, None)
    ref = _run(sc_ref, "fem", tmp)
    rows = [_row("elastic", "fem", r_ref, None, ref, 0.0,
                 stiffness_ratio=bar_stiffness(ref, sc_ref), reference=True)]
    log(rows[-1])
    for r in plan.bar_radii:
        for mode, zone in [("fem", None), ("mca", None)] + [("coupled", z) for z in
                                                            plan.bar_zones]:
            if mode == "fem" and r == r_ref:
                continue
            sc = bar_scene(r, zone if mode == "coupled" else None)
            s = _run(sc, mode, tmp)
            rows.append(_row("elastic", mode, r, zone, s, history_error(s, ref),
                             stiffness_ratio=bar_stiffness(s, sc)))
            log(rows[-1])
    return rows


def run_fracture(plan: Plan, tmp: Path, log) -> list[dict]:
    ref = _run(plate_scene(plan.plate_ref, None), "mca", tmp)
    v_ref, a_ref = _rebound(ref), ref["crack_surface"]
    rows = [_row("fracture", "mca", plan.plate_ref, None, ref, 0.0, rebound=v_ref,
                 damaged_area=ref["damaged_area"], crack_surface=a_ref, reference=True)]
    log(rows[-1])
    for r in plan.plate_radii:
        for mode, zone in [("mca", None)] + [("coupled", z) for z in plan.plate_zones]:
            s = _run(plate_scene(r, zone), mode, tmp)
            err = max(abs(_rebound(s) / v_ref - 1.0), abs(s["crack_surface"] / a_ref - 1.0))
            rows.append(_row("fracture", mode, r, zone, s, err, rebound=_rebound(s),
                             damaged_area=s["damaged_area"], crack_surface=s["crack_surface"]))
            log(rows[-1])
    return rows


def _rebound(s: dict) -> float:
    return s["projectiles"]["disc"]["residual_velocity"][1]


def _row(problem, mode, radius, zone, s, error, **extra) -> dict:
    zone_s = "" if zone is None else (f"{zone * 1e3:g} mm" if isinstance(zone, float) else
                                      f"{zone[0] * 1e3:g}x{zone[1] * 1e3:g} mm")
    extra = {"stiffness_ratio": None, "rebound": None, "damaged_area": None,
             "crack_surface": None, **extra}
    row = {"problem": problem, "mode": mode, "radius_mm": radius * 1e3, "zone": zone_s,
           "automata": int(s.get("automata", 0) or 0), "dofs": int(s.get("dofs", 0) or 0),
           "steps": int(s["steps"]), "setup_s": float(s["setup_s"]),
           "wall_s": float(s["setup_s"] + s["wall_s"]), "error": float(error),
           "energy_residual": float(s["residual_over_input"]), "status": s["status"],
           "reference": False}
    row.update(extra)
    return row


# --------------------------------------------------------------------------- summary


def gains(rows: list[dict]) -> dict[str, float | None]:
    """The issue's ratios, from the measured points:

    * ``fracture_coupled_speedup``: wall time of the all-MCA run with the smallest error (the
      reference excluded) over that of the fastest coupled run with an error no larger;
    * ``elastic_coupled_over_fem``: wall time of the fastest coupled run over that of the
      fastest FE run with an error no larger than it (≤ 1.5 is the target)."""
    def pick(problem, mode):
        return [r for r in rows if r["problem"] == problem and r["mode"] == mode
                and not r["reference"] and r["status"] == "completed"]

    out: dict[str, float | None] = {"fracture_coupled_speedup": None,
                                    "elastic_coupled_over_fem": None}
    mca, cpl = pick("fracture", "mca"), pick("fracture", "coupled")
    if mca and cpl:
        best = min(mca, key=lambda r: r["error"])
        ok = [r for r in cpl if r["error"] <= best["error"]]
        if ok:
            out["fracture_coupled_speedup"] = best["wall_s"] / min(r["wall_s"] for r in ok)
    fem, cpl = pick("elastic", "fem"), pick("elastic", "coupled")
    if fem and cpl:
        c = min(cpl, key=lambda r: r["wall_s"])
        ok = [r for r in fem if r["error"] <= c["error"]]
        if ok:
            out["elastic_coupled_over_fem"] = c["wall_s"] / min(r["wall_s"] for r in ok)
    return out


def plot(rows: list[dict], path: Path, machine: str) -> Path:
    from mca_fem.io.plots import _pyplot, _save

    plt = _pyplot()
    problems = [p for p in ("elastic", "fracture") if any(r["problem"] == p for r in rows)]
    fig, axes = plt.subplots(1, len(problems), figsize=(6.2 * len(problems), 4.8), dpi=130,
                             squeeze=False)
    style = {"fem": ("s", "C0"), "mca": ("o", "C3"), "coupled": ("^", "C2")}
    titles = {"elastic": "elastic bar: reaction history vs finest FEM",
              "fracture": "disc impact: rebound + crack surface vs finest all-MCA"}
    for ax, prob in zip(axes[0], problems):
        for mode in MODES:
            pts = [r for r in rows if r["problem"] == prob and r["mode"] == mode
                   and not r["reference"] and r["error"] > 0]
            zones = sorted({r["zone"] for r in pts})
            for k, z in enumerate(zones):
                sel = sorted((r for r in pts if r["zone"] == z), key=lambda r: r["wall_s"])
                m, c = style[mode]
                label = mode + (f" (zone {z})" if z else "")
                ax.loglog([r["wall_s"] for r in sel], [r["error"] for r in sel], marker=m,
                          color=c, ls="-" if k == 0 else "--", label=label)
        from matplotlib.ticker import NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time (set-up + run) [s]")
        ax.set_ylabel("error [-]")
        ax.set_title(titles[prob], fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"Speed against accuracy ({machine})", fontsize=10)
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def machine() -> str:
    return f"{platform.node()}, {platform.processor() or platform.machine()}, " \
           f"{os.cpu_count()} cores, 1 Numba thread"


def collect(plan: Plan, quiet: bool = False) -> dict:
    import numba

    numba.set_num_threads(1)
    t0 = time.perf_counter()
    rows: list[dict] = []

    def log(r):
        if not quiet:
            print(f"  {r['problem']:8s} {r['mode']:7s} r={r['radius_mm']:.3g} mm {r['zone']:>10s}"
                  f"  {r['wall_s']:7.2f} s  error {r['error']:.3e}", file=sys.stderr)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # warm the kernels and FE forms so the first measured run pays no JIT
        _run(bar_scene(4e-4, None), "fem", tmp)
        _run(bar_scene(4e-4, None), "mca", tmp)
        rows += run_elastic(plan, tmp, log)
        rows += run_fracture(plan, tmp, log)
    return {"machine": machine(), "cores": os.cpu_count(), "runs": rows,
            "gains": gains(rows), "total_s": time.perf_counter() - t0}


def print_table(res: dict) -> None:
    print(f"Speed against accuracy on {res['machine']} ({res['total_s']:.0f} s)")
    print(f"{'problem':9s}{'mode':8s}{'r [mm]':>8s}{'zone':>12s}{'automata':>9s}{'dofs':>7s}"
          f"{'wall [s]':>10s}{'error':>11s}{'energy res':>11s}")
    for r in res["runs"]:
        ref = " (reference)" if r["reference"] else ""
        print(f"{r['problem']:9s}{r['mode']:8s}{r['radius_mm']:8.3g}{r['zone']:>12s}"
              f"{r['automata']:9d}{r['dofs']:7d}{r['wall_s']:10.2f}{r['error']:11.3e}"
              f"{r['energy_residual']:+11.2e}{ref}")
    g = res["gains"]

    def show(v):
        return "n/a (no coupled run reached that error)" if v is None else f"{v:.2f}"

    print(f"fracture: all-MCA time / coupled time at equal error = "
          f"{show(g['fracture_coupled_speedup'])} (target >= 5)")
    print(f"elastic: coupled time / FEM time at equal error = "
          f"{show(g['elastic_coupled_over_fem'])} (target <= 1.5)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench chart``."""
    parser.add_argument("--quick", action="store_true", help="the reduced suite (CI, < 2 min)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                        help=f"folder of chart.csv/.png (default {DEFAULT_OUT})")
    parser.add_argument("--docs", action="store_true",
                        help="also copy the figure and the CSV to docs/figures (full runs only)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem bench chart``; returns the exit code."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    O.check_docs_option(args.quick, args.docs)
    out = O.out_dir(args.out)
    res = collect(QUICK if args.quick else FULL, quiet=args.json)
    csv = O.write_csv(res["runs"], out / "chart.csv")
    png = plot(res["runs"], out / "chart.png", res["machine"])
    res["csv"], res["png"] = str(csv), str(png)
    if args.docs:
        res["docs"] = [str(p) for p in O.copy_to_docs({"chart.png": png, "chart.csv": csv})]
    if args.json:
        print(json.dumps(O.json_safe(res)))
    else:
        print_table(res)
        print(f"chart: {png}; data: {csv}")
    return 0
