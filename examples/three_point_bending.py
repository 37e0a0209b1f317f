"""Three-point bending of a concrete beam with an offset edge notch (John & Shah) in ``mca``
mode: where the crack starts, at the notch or at mid-span, as the notch moves away from
mid-span.

**The experiment** (validation.md). Concrete beams 228 x 76.2 mm on a span S = 203.2 mm,
loaded at mid-span at 0.06 m/s, with an edge notch about 0.25 H deep (H = 76.2 mm) at the
offset gamma S/2 from mid-span. Close to mid-span (gamma = 0.6) the crack starts at the notch
tip and runs towards the load point; far from it (gamma = 0.82) the notch section carries too
small a moment and the beam breaks at mid-span under the load, as if unnotched. The
transition was found at gamma = 0.77. E = 31.37 GPa, nu = 0.2, rho = 2400 kg/m^3,
G_c = 31.1 J/m^2.

**The model** (2D plane strain per metre of thickness, all automata, hexagonal packing with
horizontal rows, ``meshes.notched_beam``):

* The depth holds a whole number ``rows`` of row spacings, H = rows sqrt(3) r = 76.2 mm, so
  the top and bottom rows lie on the faces. ``rows`` = 4k + 2 puts the notch end midway
  between two rows at exactly a = 0.25 H (k + 1/2 row spacings): a depth that falls on a row
  would leave it to round-off whether that row is cut.
* The notch is a slot 3 r wide (its edges midway between lattice columns): every row it cuts
  loses one or two automata and no bond spans it. Its centre is the lattice column nearest
  gamma S/2 from mid-span on which the last cut row has an automaton (the sharpest end the
  lattice allows); such columns are 2r apart, so the offset is gamma within r / (S/2) (the
  actual ratio is reported). The scene's ``Notch`` is the slot's end (x_n, a), pointing up.
* Supports and loading nose are rigid frictionless discs of radius 6 mm (``RigidBall``),
  centred under / over a column of the bottom / top row and touching it: rollers, which take
  neither tension nor moment. A scene cannot hold a ball at rest, so the beam is loaded in
  the frame of its centre of mass: the nose moves down at v/2, the supports up at v/2, and the
  load point closes on the supports at v = 0.06 m/s. The span is the column distance nearest
  S (205.3 mm at r = 2.44 mm).
* Pairs break by the strain criterion, eps_crit = C_hex sqrt(G_c / (E r)) with C_hex = 0.93
  (the G_c rule of docs/theory-mca.md): at r = 2.44 mm eps_crit = 5.92e-4, the strength of a
  smooth face E' eps_crit = 19.4 MPa (E' = E / (1 - nu^2)).

**Quasi-static.** The beams break after 1.5-2.6 ms, 30-50 transits of a P wave across the span
(S / c_p = 54 µs, c_p = 3811 m/s), at a load-point speed 6e4 times below c_p, so the real
speed is kept. At the first break the two support forces add up to the nose force within 4 %.

**Where it starts is an elastic question.** Until the first pair breaks the beam is linear
elastic and loaded proportionally, so the first break is where the pair strain first reaches
eps_crit. Scaling eps_crit (or E, or G_c) changes when, not where: the site depends on the
geometry, the lattice and nu only. Two loads compete. The notch starts a crack at a load set by
G_c (the G_c rule makes it nearly independent of r: 268 kN/m at r = 0.96 mm, 280 kN/m at
2.44 mm for gamma = 0.6). The smooth bottom face at mid-span breaks at the beam-theory load
P_bt = (2/3) E' eps_crit H_eff^3 / (S H), the load at which the bottom row reaches eps_crit
(H_eff = H + sqrt(3) r, the depth of the rows: the row on the face lies half a row inside the
material). P_bt grows as r^(-1/2) with the pair strength: the model's transition therefore
moves towards gamma = 1 as r falls, and it matches the experiment's 0.77 only on the coarsest
lattices (docs/examples.md).

**What is measured** (``mca_fem.crack``: broken pairs timed every 5 steps by ``BreakTimes``,
``crack_summary`` with the scene's notch):

* the initiation site: the first broken pair (of the first record with a break, the widest
  open at the end) is at the notch if within 4 r of its end, at mid-span if within S/20 of the
  load line in the lower third of the beam; and where the main crack (the largest connected
  set of broken pairs) started;
* the crack angle from the notch line (vertical; positive counter-clockwise, i.e. towards the
  load point for a notch right of mid-span), fitted over 30 r from the start;
* the nose load at the first break against P_bt.

``--ci``: rows = 18 (r = 2.44 mm, 886 automata; the coarsest of the 4k + 2 lattices whose
notch is more than 2.5 times deeper than wide), gamma = 0.6 and 0.82 (offsets 0.619 and 0.810).
It checks that the first break and the main crack are at the notch for gamma = 0.6 and at
mid-span for gamma = 0.82, and that the gamma = 0.82 beam breaks within 5 % of P_bt
(measured: notch, 43.5 degrees; mid-span at 0.991 P_bt). Without ``--ci``: rows = 46
(r = 0.956 mm, 5,599 automata) for both gamma, where both cracks start at the notch, and the
sweep of every notch column from gamma = 0.65 to 0.92 at rows = 18, which brackets that
lattice's transition (between 0.762 and 0.810). Outputs in ``--out``: per beam
``gamma<..>/`` (``summary.json`` with the timed and the untimed crack report, ``loads.csv``,
``damage.png``, ``scene.toml`` for ``mca-fem run``; the sweep in ``sweep/``), and at the top
``crack.png`` (the broken pairs, main crack path and first break of both beams) and
``bending.json``. ``examples/cases/three_point_bending.toml`` is the ``--ci`` beam at
gamma = 0.82.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.response import Fracture
from mca_fem.scene import MCASettings, MeshBuilder, Notch, Output, RigidBall, Scene

PROGRAM = "examples/three_point_bending.py"
L_BEAM, DEPTH, SPAN = 0.228, 0.0762, 0.2032  # [m] (validation.md)
E, NU, RHO, G_C, C_HEX = 31.37e9, 0.2, 2400.0, 31.1, 0.93  # [Pa], [-], [kg/m^3], [J/m^2], [-]
SPEED = 0.06  # load point against the supports [m/s]
ROLLER = 6e-3  # radius of the supports and the nose [m]
NOTCH_WIDTH = 3.0  # [radii]
GAMMAS = (0.6, 0.82)
START_RADII = 4.0  # a first break within this many radii of the notch end is "at the notch"
ROWS_CI, ROWS_FULL = 18, 46
SWEEP = (0.65, 0.92)  # the full run sweeps the notch columns in this range of gamma at ROWS_CI
LOAD_BAND = 0.05  # gamma = 0.82: first-break load within 5 % of the beam-theory load
EVERY = 5  # steps between records


def concrete(radius: float) -> Material:
    """The beam's concrete with the strain criterion of the G_c rule at radius r [m]."""
    return Material(E=E, nu=NU, rho=RHO, name="concrete",
                    strength=Fracture("strain", eps_crit=C_HEX * math.sqrt(G_C / (E * radius))))


def _column(x: float, row: int, r: float) -> float:
    """The lattice column nearest x [m] in row ``row`` (odd rows are offset by r)."""
    off = r * (row % 2)
    return off + round((x - off) / (2 * r)) * 2 * r


def beam_geometry(rows: int, gamma: float) -> dict:
    """Radius, depth, span, load line, notch centre/end and depth of the model beam (module
    docstring); lengths [m]."""
    if rows % 4 != 2:
        raise ValueError(f"rows = {rows} must be 4k + 2 (the notch end midway between rows)")
    r = DEPTH / (math.sqrt(3.0) * rows)
    row = math.sqrt(3.0) * r
    cut = rows // 4  # the last row the notch cuts: a = (cut + 1/2) row spacings = H / 4
    x_load = _column(L_BEAM / 2, rows, r)
    half = _column(x_load + SPAN / 2, 0, r) - x_load
    x_notch = _column(x_load + gamma * half, cut, r)
    return {"radius": r, "H": rows * row, "half_span": half, "x_load": x_load,
            "x_notch": x_notch, "depth": (cut + 0.5) * row,
            "offset_ratio": (x_notch - x_load) / half}


def beam_theory_load(g: dict) -> float:
    """P_bt [N/m]: the nose load at which the bottom row reaches eps_crit at mid-span
    (Euler-Bernoulli, rows' depth H_eff = H + sqrt(3) r)."""
    r, h = g["radius"], g["H"]
    eps = concrete(r).strength.eps_crit
    h_eff = h + math.sqrt(3.0) * r
    return 2.0 / 3.0 * E / (1 - NU**2) * eps * h_eff**3 / (2 * g["half_span"] * h)


def failure_time(g: dict) -> float:
    """Time [s] for the load point to reach P_bt on a Timoshenko beam (bending and shear
    compliance, shear factor 5/6) at SPEED."""
    s, h = 2 * g["half_span"], g["H"] + math.sqrt(3.0) * g["radius"]
    e_ps, shear = E / (1 - NU**2), E / (2 * (1 + NU))
    compliance = s**3 / (48 * e_ps * h**3 / 12) + s / (4 * 5 / 6 * shear * h)
    return beam_theory_load(g) * compliance / SPEED


def beam_scene(rows: int, gamma: float) -> tuple[Scene, dict]:
    """The scene of one beam (module docstring) and its geometry (:func:`beam_geometry`)."""
    g = beam_geometry(rows, gamma)
    r, h, xl, half = g["radius"], g["H"], g["x_load"], g["half_span"]
    touch = (ROLLER + r) * (1 + 1e-9)  # centre distance of a roller touching its automaton
    rollers = [RigidBall([xl - half, -touch], ROLLER, [0.0, SPEED / 2], "left"),
               RigidBall([xl + half, -touch], ROLLER, [0.0, SPEED / 2], "right"),
               RigidBall([xl, h + touch], ROLLER, [0.0, -SPEED / 2], "nose")]
    geometry = MeshBuilder("notched_beam", {
        "L": L_BEAM, "H": h, "h": 4e-3, "notch_x": g["x_notch"], "notch_depth": g["depth"],
        "notch_width": NOTCH_WIDTH * r, "bottom_points": [xl - half, xl + half],
        "top_points": [xl]})
    scene = Scene(geometry, {"domain": concrete(r)}, MCASettings(radius=r),
                  end_time=2.5 * failure_time(g), impactors=rollers,
                  output=Output(frames=20, energy_every=EVERY, progress=False),
                  name=f"three-point bending, gamma = {gamma:g}",
                  notch=Notch("notch", [g["x_notch"], g["depth"]], [0.0, 1.0]))
    return scene, g


def sweep_gammas(rows: int) -> list[float]:
    """gamma of every notch column of a ``rows`` beam in the SWEEP range (one per column)."""
    g = beam_geometry(rows, SWEEP[0])
    step = 2 * g["radius"] / g["half_span"]
    first = g["offset_ratio"] if g["offset_ratio"] >= SWEEP[0] else g["offset_ratio"] + step
    return [round(float(x), 4) for x in np.arange(first, SWEEP[1], step)]


def initiation_site(point, g: dict) -> str:
    """'notch', 'mid-span' or 'elsewhere' for a break at ``point`` (2,) [m]."""
    p = np.asarray(point)
    if np.linalg.norm(p - [g["x_notch"], g["depth"]]) <= START_RADII * g["radius"]:
        return "notch"
    if abs(p[0] - g["x_load"]) <= 0.1 * g["half_span"] and p[1] <= g["H"] / 3:
        return "mid-span"
    return "elsewhere"


def run_beam(rows: int, gamma: float, out: Path) -> dict:
    """Run one beam until its load falls below 30 % of its peak after 30 breaks (or 2.5 times
    the beam-theory failure time); write its outputs into ``out``; return its figures."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.case import dump_case
    from mca_fem.crack import BreakTimes, crack_summary
    from mca_fem.fem.geometry import load
    from mca_fem.io.plots import plot_damage
    from mca_fem.runner.automata_setup import build_mca

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene, g = beam_scene(rows, gamma)
    geo = load(scene.geometry)
    scene.check(geo)
    solver, _, _, _ = build_mca(scene, geo, checkpoint_dir=out)
    setup = time.perf_counter() - t0
    times, rows_log = BreakTimes(solver), []
    wall0 = time.perf_counter()
    while solver.state.t < scene.end_time:
        solver.step(EVERY)
        solver.check_stability()
        times.update(solver)
        forces = [solver.ball_force(k) for k in range(3)]
        rows_log.append([solver.state.t, forces[2][1], -forces[0][1], -forces[1][1]])
        broken = int(np.isfinite(times.t_break).sum())
        peak = max(row[1] for row in rows_log)
        if broken >= 30 and rows_log[-1][1] < 0.3 * peak:
            break
    wall = time.perf_counter() - wall0
    log = np.array(rows_log)
    report = crack_summary(scene, solver, t_break=times.t_break)
    untimed = crack_summary(scene, solver)
    figs = _figures(report, untimed, log, g)
    plot_damage(solver.state.x, solver.damage(), solver.model.rad, out / "damage.png",
                title=f"three-point bending, gamma = {figs['offset_ratio']:.3f}: damage at "
                      f"{solver.state.t * 1e3:.2f} ms",
                subtitle=f"{solver.model.n} automata, r = {g['radius'] * 1e3:.2f} mm, first "
                         f"break at the {figs['first_break_site']}")
    np.savetxt(out / "loads.csv", log, delimiter=",", comments="",
               header="time_s,nose_force_N_per_m,left_force_N_per_m,right_force_N_per_m")
    (out / "scene.toml").write_text(dump_case(scene))
    facts = {"gamma": gamma, "rows": rows, "radius_m": g["radius"], "automata": solver.model.n,
             "steps": solver.state.step, "dt_s": solver.dt, "wall_s": wall, "setup_s": setup,
             **figs}
    (out / "summary.json").write_text(json.dumps(
        {"program": PROGRAM, **facts, "crack": report, "crack_untimed": untimed},
        indent=2) + "\n")
    b = solver.model.bonds[np.isfinite(times.t_break)]
    facts["report"] = report
    facts["pairs"] = 0.5 * (solver.model.x0[b[:, 0]] + solver.model.x0[b[:, 1]])
    return facts


def _figures(report: dict, untimed: dict, log: np.ndarray, g: dict) -> dict:
    """The figures of one beam from its timed and untimed crack reports and its load log
    (rows: time [s], nose force, left and right roller forces [N/m])."""
    p_bt = beam_theory_load(g)
    out = {"offset_ratio": g["offset_ratio"], "notch_tip_m": [g["x_notch"], g["depth"]],
           "x_load_m": g["x_load"], "span_m": 2 * g["half_span"],
           "beam_theory_load_N_per_m": p_bt,
           "peak_load_N_per_m": float(log[:, 1].max()), "first_break_site": "none",
           "broken_pairs": report["broken_pairs"]}
    if report["first_break_s"] is None:
        return out
    p1 = float(np.interp(report["first_break_s"], log[:, 0], log[:, 1]))
    main = report["main"]
    out.update(first_break_m=report["first_break_m"], first_break_s=report["first_break_s"],
               first_break_site=initiation_site(report["first_break_m"], g),
               load_at_first_break_N_per_m=p1, load_over_beam_theory=p1 / p_bt,
               main_crack_site=initiation_site(main["start_m"], g),
               main_crack_from_notch=main["from_notch"], main_crack_start_m=main["start_m"],
               main_crack_angle_deg=main["angle_deg"], main_crack_length_m=main["length_m"],
               untimed_initiation=untimed["initiation"],
               supports_over_nose_at_first_break=float(np.interp(
                   report["first_break_s"], log[:, 0], log[:, 2] + log[:, 3]) / p1))
    return out


def plot_beams(runs: list[dict], path: Path) -> Path:
    """Broken pairs, main crack path and start, and first break of the beams, one panel
    each."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(runs), 1, figsize=(7.0, 2.9 * len(runs)), dpi=110,
                             squeeze=False)
    for ax, run in zip(axes[:, 0], runs):
        rep, g = run["report"], beam_geometry(run["rows"], run["gamma"])
        h, r = g["H"] * 1e3, g["radius"] * 1e3
        ax.plot([0, L_BEAM * 1e3, L_BEAM * 1e3, 0, 0], [0, 0, h, h, 0], "k-", lw=0.8)
        xn, a, w = g["x_notch"] * 1e3, g["depth"] * 1e3, NOTCH_WIDTH * r / 2
        ax.fill([xn - w, xn + w, xn + w, xn - w], [0, 0, a, a], color="0.6")
        for x, y in ((g["x_load"] - g["half_span"], 0), (g["x_load"] + g["half_span"], 0),
                     (g["x_load"], g["H"])):
            ax.plot(x * 1e3, y * 1e3, "k^" if y == 0 else "kv", ms=7)
        if run["pairs"].size:
            ax.scatter(run["pairs"][:, 0] * 1e3, run["pairs"][:, 1] * 1e3, s=2, color="0.4",
                       label="broken pairs")
        if rep["main"] is not None:
            path_m = np.array(rep["main"]["path_m"]) * 1e3
            ax.plot(path_m[:, 0], path_m[:, 1], "r-", lw=1.5, label="main crack path")
            ax.plot(*np.array(rep["main"]["start_m"]) * 1e3, "ro", ms=7, mfc="none",
                    label="its start")
        if rep["first_break_m"] is not None:
            ax.plot(*np.array(rep["first_break_m"]) * 1e3, "b*", ms=10, label="first break")
        ax.set_aspect("equal")
        ax.set_xlim(-2, L_BEAM * 1e3 + 2)
        ax.set_title(f"gamma = {run['offset_ratio']:.3f} (r = {r:.2f} mm): first break at the "
                     f"{run['first_break_site']}, load {run.get('load_over_beam_theory', 0):.3f}"
                     f" P_bt", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def prepare_out(out: Path) -> Path:
    """An empty folder, or one holding a previous run of this example (replaced)."""
    from mca_fem.io.folders import prepare_example_out

    return prepare_example_out(out, "bending.json", PROGRAM)


def _line(run: dict) -> str:
    angle = run.get("main_crack_angle_deg")
    return (f"gamma {run['gamma']:g} (offset {run['offset_ratio']:.3f} S/2, r = "
            f"{run['radius_m'] * 1e3:.2f} mm, {run['automata']} automata, {run['steps']} steps "
            f"in {run['wall_s']:.1f} s): first break at the {run['first_break_site']} "
            f"{np.round(np.array(run.get('first_break_m', [np.nan] * 2)) * 1e3, 1).tolist()} mm"
            f" at {run.get('first_break_s', np.nan) * 1e3:.3f} ms, load "
            f"{run.get('load_at_first_break_N_per_m', np.nan) / 1e3:.1f} kN/m = "
            f"{run.get('load_over_beam_theory', np.nan):.3f} P_bt; main crack from the "
            f"{run.get('main_crack_site', '-')}, angle "
            f"{np.nan if angle is None else angle:.1f} deg, "
            f"{run.get('main_crack_length_m', np.nan) * 1e3:.0f} mm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="coarse beams, assert the figures")
    parser.add_argument("--out", type=Path, default=Path("results/examples/three_point_bending"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)
    out = prepare_out(args.out)
    rows = ROWS_CI if args.ci else ROWS_FULL
    runs = []
    for gamma in GAMMAS:
        runs.append(run_beam(rows, gamma, out / f"gamma{gamma:.2f}".replace(".", "")))
        print(_line(runs[-1]), flush=True)
    sweep = []
    if not args.ci:
        for gamma in sweep_gammas(ROWS_CI):
            run = run_beam(ROWS_CI, gamma, out / "sweep" / f"gamma{gamma:.3f}".replace(".", ""))
            sweep.append({k: v for k, v in run.items() if k not in ("report", "pairs")})
            print("sweep: " + _line(run), flush=True)
    plot_beams(runs, out / "crack.png")
    summary = {"program": PROGRAM, "rows": rows,
               "beams": [{k: v for k, v in r.items() if k not in ("report", "pairs")}
                         for r in runs],
               "sweep": sweep}
    (out / "bending.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"outputs in {out}")
    if args.ci:
        bad = []
        for run, site in zip(runs, ("notch", "mid-span")):
            if not (run["first_break_site"] == site and run.get("main_crack_site") == site):
                bad.append(f"gamma {run['gamma']}: first break at the "
                           f"{run['first_break_site']}, main crack from the "
                           f"{run.get('main_crack_site')} (need the {site})")
        ratio = runs[1].get("load_over_beam_theory", np.nan)
        if not abs(ratio - 1.0) <= LOAD_BAND:
            bad.append(f"gamma {runs[1]['gamma']}: load at the first break {ratio:.3f} P_bt, "
                       f"not within {LOAD_BAND:.0%} of the beam-theory load")
        if bad:
            raise SystemExit("three_point_bending: " + "; ".join(bad))


if __name__ == "__main__":
    main()
