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
  strain, which the MCA reproduces exactly), the FE graded from 1.5 automaton diameters in zone
  and layer (a layer of 3 d, :func:`mca_fem.bench.kalthoff.chart_layout`) to H / 2; the all-MCA
  bar is softer by its free surfaces (converging with r / H).
* ``fracture`` -- the disc impact on a glass plate (:func:`mca_fem.scene.plate_impact`,
  20 m/s): the disc's rebound velocity and the crack surface (broken pairs times the pair's
  contact area S0: a length per unit thickness in 2D) against the finest all-MCA run; error =
  the larger of the two relative errors. (The damaged area, the area of automata with a broken
  bond, is listed too but does not converge: a crack of length ℓ damages an area ∝ ℓ r.)
  The pair strength is calibrated to one fracture energy at every automaton size: the
  critical pair strain scales as ε_c(r) = ε_ref √(r_ref / r) (a pair of size r that stores
  A r0 E ε_c² / 2 must carry the energy G_c A; MCA has no length scale of its own), so that
  the quantities converge with r (the chart's CSV shows it).
* ``kalthoff`` -- the Kalthoff–Winkler edge-notched plate impact (:mod:`mca_fem.bench.kalthoff`):
  the crack angle to the notch line, the mean over lattice orientations, all-MCA and coupled
  (a box zone of 20 or 30 % of the plate around the notch tip and the crack path). Error: the
  relative difference of that mean angle from the finest all-MCA run's (same orientations);
  the CSV also lists the spread over the orientations, the per-orientation angles, the mean
  per-orientation difference from the reference and the difference from the experiment's 70°.

Output (``--out DIR``, default results/bench/chart): ``chart.csv`` (one row per run), ``chart.png``
(log–log error against wall time, a marker per mode, one panel per problem), the printed
table, and with ``--json`` one JSON object; ``--docs`` copies the full run's figure and CSV
into docs/figures. The machine and core count are recorded. ``--quick`` (CI) is the reduced
suite (under two minutes; one Kalthoff–Winkler orientation at r = 1 and 0.75 mm); the full
suite takes about 12–15 minutes on one core (8 of them Kalthoff–Winkler).

The targets (issue #7) are reported as measured ratios, never asserted: on the fracture and
Kalthoff–Winkler problems the time the coupled mode needs to reach the all-MCA error (and, for
Kalthoff–Winkler, the all-MCA over coupled time at each resolution), and on the elastic problem
the coupled time against pure FEM at equal error.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

from mca_fem.bench import output as O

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
        bar_ref: radius of the reference FE bar [m] (default: the smallest of ``bar_radii``;
            it then runs in the other modes too).
        kw_radii: automaton radii of the Kalthoff–Winkler runs [m] (all-MCA and coupled at
            each); the reference is the all-MCA run at ``kw_ref``.
        kw_zones: coupled zones, names of :data:`mca_fem.bench.kalthoff.ZONES`.
        kw_rotations: lattice orientations [deg] each configuration is averaged over.
    """

    bar_radii: tuple[float, ...]
    bar_zones: tuple[float, ...]
    plate_radii: tuple[float, ...]
    plate_ref: float
    plate_zones: tuple[tuple[float, float], ...]
    bar_ref: float | None = None
    kw_radii: tuple[float, ...] = ()
    kw_ref: float | None = None
    kw_zones: tuple[str, ...] = ()
    kw_rotations: tuple[float, ...] = (0.0,)


QUICK = Plan(bar_radii=(4e-4, 2e-4), bar_ref=1e-4, bar_zones=(4e-3,),
             plate_radii=(5e-4, 3.5e-4), plate_ref=2.5e-4, plate_zones=((0.02, 0.01),),
             kw_radii=(1e-3,), kw_ref=7.5e-4, kw_zones=("30%",), kw_rotations=(0.0,))
FULL = Plan(bar_radii=(4e-4, 2.8e-4, 2e-4, 1.4e-4, 1e-4, 7e-5), bar_zones=(4e-3, 8e-3),
            plate_radii=(5e-4, 3.5e-4, 2.5e-4, 1.8e-4), plate_ref=1.25e-4,
            plate_zones=((0.02, 0.01), (0.03, 0.015)),
            kw_radii=(1e-3, 8e-4, 6.5e-4, 5e-4), kw_ref=3.5e-4, kw_zones=("20%", "30%"),
            kw_rotations=(0.0, 15.0, 30.0, 45.0))

#: the fracture strain at the reference size, and that size [m]
EPS_REF, R_REF = 1e-3, 2.5e-4


def calibrated_eps(radius: float) -> float:
    """ε_c(r) = ε_ref √(r_ref / r): one fracture energy at every automaton size."""
    return EPS_REF * math.sqrt(R_REF / radius)


# --------------------------------------------------------------------------- scenes


BAR_L, BAR_H = 0.024, 0.008


def bar_scene(radius: float, zone: float | None):
    """The bar of the elastic problem; with ``zone`` the coupled layout (a zone x zone square
    [m] in the middle of the bar) of :func:`mca_fem.bench.kalthoff.chart_layout`: FE size
    1.5 d in zone and layer, a layer of 3 d (before issue #17: h = d and 4 d; at h = d a 2 d
    layer, and at 1.5 d a 2.1 d one, has a sliver at r = 0.4 mm that shortens the FE step)."""
    from mca_fem.scene import MeshBuilder, bar_in_tension

    L, H = BAR_L, BAR_H
    sc = bar_in_tension(L=L, H=H, radius=radius, transits=24, ramp_transits=12, frames=1,
                        energy_every=50, progress=False)
    if zone is None:
        args = {"L": L, "H": H, "h": 2 * radius}
        return replace(sc, geometry=MeshBuilder("rectangle", args))
    from mca_fem.bench.kalthoff import chart_layout

    lay = chart_layout(radius, layer_d=3.0)
    h_zone, layer = lay["h_over_d"] * 2 * radius, lay["layer"]
    x0, y0 = 0.5 * (L - zone), 0.5 * (H - zone)
    args = {"L": L, "H": H, "h": H / 2, "zone": [x0, y0, x0 + zone, y0 + zone],
            "layer": layer, "h_zone": h_zone}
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
    from mca_fem.runner.api import run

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
    r_ref = plan.bar_ref or min(plan.bar_radii)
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


def run_kalthoff(plan: Plan, tmp: Path, log) -> list[dict]:
    """The Kalthoff–Winkler rows: the all-MCA reference at ``kw_ref``, then all-MCA and each
    coupled zone at every radius, each averaged over ``kw_rotations``."""
    import numpy as np

    from mca_fem.bench import kalthoff as K

    def row(r, zone, ref=None):
        c = K.run_config(r, None if zone is None else K.ZONES[zone], plan.kw_rotations, tmp)
        s = {"automata": c["automata"], "dofs": c["dofs"], "steps": c["steps"],
             "setup_s": c["setup_s"], "wall_s": c["wall_s"] - c["setup_s"],
             "residual_over_input": c["energy_residual"], "status": c["status"]}
        ang = c["angle_deg"]
        angles = [o["angle_deg"] for o in c["runs"]]
        err, per = 0.0, 0.0
        if ref is not None:
            err = abs(ang / ref["angle_deg"] - 1.0)
            per = float(np.nanmean(np.abs(np.subtract(angles, ref["angles"]))))
        label = None if zone is None else f"{zone} " + "x".join(
            f"{(b - a) * 1e3:g}" for a, b in zip(K.ZONES[zone][:2], K.ZONES[zone][2:])) + " mm"
        out = _row("kalthoff", "mca" if zone is None else "coupled", r, label, s, err,
                   angle_deg=ang, angle_spread_deg=c["angle_spread_deg"],
                   angles_deg="/".join(f"{a:.1f}" for a in angles),
                   orientation_error_deg=per,
                   error_vs_experiment=abs(ang / K.EXPERIMENT_DEG - 1.0),
                   layer_broken_pairs=c["layer_broken_pairs"], cpu_s=c["cpu_s"],
                   reference=ref is None)
        out["angles"] = angles
        log(out)
        return out

    ref = row(plan.kw_ref, None)
    rows = [ref]
    for r in plan.kw_radii:
        for zone in (None, *plan.kw_zones):
            rows.append(row(r, zone, ref))
    for r in rows:
        r.pop("angles")
    return rows


def _rebound(s: dict) -> float:
    return s["projectiles"]["disc"]["residual_velocity"][1]


def _row(problem, mode, radius, zone, s, error, **extra) -> dict:
    zone_s = "" if zone is None else (zone if isinstance(zone, str) else
                                      f"{zone * 1e3:g} mm" if isinstance(zone, float) else
                                      f"{zone[0] * 1e3:g}x{zone[1] * 1e3:g} mm")
    extra = {"stiffness_ratio": None, "rebound": None, "damaged_area": None,
             "crack_surface": None, "angle_deg": None, "angle_spread_deg": None,
             "angles_deg": None, "orientation_error_deg": None, "error_vs_experiment": None,
             "layer_broken_pairs": None, "cpu_s": None, **extra}
    row = {"problem": problem, "mode": mode, "radius_mm": radius * 1e3, "zone": zone_s,
           "automata": int(s.get("automata", 0) or 0), "dofs": int(s.get("dofs", 0) or 0),
           "steps": int(s["steps"]), "setup_s": float(s["setup_s"]),
           "wall_s": float(s["setup_s"] + s["wall_s"]), "error": float(error),
           "energy_residual": float(s["residual_over_input"]), "status": s["status"],
           "reference": False}
    row.update(extra)
    return row


# --------------------------------------------------------------------------- summary


def gains(rows: list[dict]) -> dict:
    """The issue's ratios, from the measured points:

    * ``fracture_coupled_speedup`` (and ``kalthoff_coupled_speedup``): wall time of the
      all-MCA run with the smallest error (the reference excluded) over that of the fastest
      coupled run with an error no larger;
    * ``kalthoff_time_ratio_by_r`` (``kalthoff_cpu_ratio_by_r``): per coupled zone and radius
      [mm], all-MCA over coupled wall time (process CPU time of the whole runs, outputs
      included) at the same resolution;
    * ``elastic_coupled_over_fem``: wall time of the fastest coupled run over that of the
      fastest FE run with an error no larger than it (≤ 1.5 is the target)."""
    def pick(problem, mode):
        return [r for r in rows if r["problem"] == problem and r["mode"] == mode
                and not r["reference"] and r["status"] == "completed"]

    def speedup(problem):
        mca, cpl = pick(problem, "mca"), pick(problem, "coupled")
        if not (mca and cpl):
            return None
        best = min(mca, key=lambda r: r["error"])
        ok = [r for r in cpl if r["error"] <= best["error"]]
        return best["wall_s"] / min(r["wall_s"] for r in ok) if ok else None

    out: dict = {"fracture_coupled_speedup": speedup("fracture"),
                 "kalthoff_coupled_speedup": speedup("kalthoff"),
                 "kalthoff_time_ratio_by_r": {}, "kalthoff_cpu_ratio_by_r": {},
                 "elastic_coupled_over_fem": None}
    mca = {r["radius_mm"]: r for r in pick("kalthoff", "mca")}
    for r in pick("kalthoff", "coupled"):
        if r["radius_mm"] in mca:
            for key, col in (("kalthoff_time_ratio_by_r", "wall_s"),
                             ("kalthoff_cpu_ratio_by_r", "cpu_s")):
                out[key].setdefault(r["zone"], {})[f"{r['radius_mm']:g}"] = \
                    mca[r["radius_mm"]][col] / r[col]
    fem, cpl = pick("elastic", "fem"), pick("elastic", "coupled")
    if fem and cpl:
        c = min(cpl, key=lambda r: r["wall_s"])
        ok = [r for r in fem if r["error"] <= c["error"]]
        if ok:
            out["elastic_coupled_over_fem"] = c["wall_s"] / min(r["wall_s"] for r in ok)
    return out


def plot(rows: list[dict], path: Path, machine: str) -> Path:
    """One log-log panel per problem of ``rows``: error [-] against wall time (set-up + run)
    [s], per mode and zone; written as PNG to ``path`` (returned). ``machine``: the title's
    description of the computer."""
    from mca_fem.io.plots import pyplot, save_figure

    plt = pyplot()
    problems = [p for p in ("elastic", "fracture", "kalthoff")
                if any(r["problem"] == p for r in rows)]
    fig, axes = plt.subplots(1, len(problems), figsize=(6.2 * len(problems), 4.8), dpi=130,
                             squeeze=False)
    style = {"fem": ("s", "C0"), "mca": ("o", "C3"), "coupled": ("^", "C2")}
    titles = {"elastic": "elastic bar: reaction history vs finest FEM",
              "fracture": "disc impact: rebound + crack surface vs finest all-MCA",
              "kalthoff": _kalthoff_title(rows)}
    for ax, prob in zip(axes[0], problems):
        mine = [r for r in rows if r["problem"] == prob and not r["reference"]]
        positive = [r["error"] for r in mine if r["error"] > 0]
        floor = min(positive) / 3 if positive else 1e-4  # where an error of 0 is drawn
        for mode in MODES:
            pts = [r for r in mine if r["mode"] == mode and r["error"] >= 0]
            zones = sorted({r["zone"] for r in pts})
            for k, z in enumerate(zones):
                sel = sorted((r for r in pts if r["zone"] == z), key=lambda r: r["wall_s"])
                m, c = style[mode]
                label = mode + (f" (zone {z})" if z else "")
                ax.loglog([r["wall_s"] for r in sel], [max(r["error"], floor) for r in sel],
                          marker=m, color=c, ls="-" if k == 0 else "--", label=label)
        if any(r["error"] == 0 for r in mine):
            ax.axhline(floor, color="0.6", lw=0.6, ls=":")
            ax.text(0.01, 0.01, f"error 0 drawn at {floor:.1e}", transform=ax.transAxes,
                    fontsize=7, color="0.4")
        from matplotlib.ticker import NullFormatter

        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            if hi > 10 * lo:  # within one decade the minor labels are the only ones
                axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time (set-up + run) [s]")
        ax.set_ylabel("error [-]")
        ax.set_title(titles[prob], fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"Speed against accuracy ({machine})", fontsize=10)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def _kalthoff_title(rows: list[dict]) -> str:
    ref = next((r for r in rows if r["problem"] == "kalthoff" and r["reference"]), None)
    if ref is None:
        return "Kalthoff-Winkler"
    n = len(ref["angles_deg"].split("/"))
    return (f"Kalthoff-Winkler: crack angle (mean of {n} lattice orientation"
            f"{'s' if n > 1 else ''})\nvs finest all-MCA (r = {ref['radius_mm']:g} mm: "
            f"{ref['angle_deg']:.1f}°, spread {ref['angle_spread_deg']:.1f}°)")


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
        if plan.kw_radii:
            rows += run_kalthoff(plan, tmp, log)
    return {"machine": machine(), "cores": os.cpu_count(), "runs": rows,
            "gains": gains(rows), "total_s": time.perf_counter() - t0}


def print_table(res: dict) -> None:
    print(f"Speed against accuracy on {res['machine']} ({res['total_s']:.0f} s)")
    print(f"{'problem':9s}{'mode':8s}{'r [mm]':>8s}{'zone':>16s}{'automata':>9s}{'dofs':>7s}"
          f"{'wall [s]':>10s}{'error':>11s}{'energy res':>11s}")
    for r in res["runs"]:
        ref = " (reference)" if r["reference"] else ""
        print(f"{r['problem']:9s}{r['mode']:8s}{r['radius_mm']:8.3g}{r['zone']:>16s}"
              f"{r['automata']:9d}{r['dofs']:7d}{r['wall_s']:10.2f}{r['error']:11.3e}"
              f"{r['energy_residual']:+11.2e}{ref}")
    g = res["gains"]

    def show(v):
        return "n/a (no coupled run reached that error)" if v is None else f"{v:.2f}"

    print(f"fracture: all-MCA time / coupled time at equal error = "
          f"{show(g['fracture_coupled_speedup'])} (target >= 5)")
    kw = [r for r in res["runs"] if r["problem"] == "kalthoff"]
    if kw:
        print("Kalthoff-Winkler crack angle [deg] (mean over the lattice orientations, spread; "
              "per orientation; experiment ~70):")
        for r in kw:
            print(f"  {r['mode']:8s}{r['radius_mm']:6.3g} mm {r['zone']:>18s}  "
                  f"{r['angle_deg']:6.1f} ± {r['angle_spread_deg']:4.1f}  ({r['angles_deg']})"
                  + ("  reference" if r["reference"] else
                     f"  per-orientation |Δ| {r['orientation_error_deg']:.1f}"))
        print(f"kalthoff: all-MCA time / coupled time at equal error = "
              f"{show(g['kalthoff_coupled_speedup'])} (cap ~3 for a 20-30 % zone); at equal "
              "resolution (wall; CPU): " + "; ".join(
                  f"{z}: " + ", ".join(
                      f"r = {k} mm {v:.2f}; {g['kalthoff_cpu_ratio_by_r'][z][k]:.2f}"
                      for k, v in d.items())
                  for z, d in g["kalthoff_time_ratio_by_r"].items()))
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
    return O.finish(res, args, csv, png, print_table)
