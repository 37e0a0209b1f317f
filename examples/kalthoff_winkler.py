"""The Kalthoff-Winkler experiment in ``mca`` mode: a notched steel plate struck on its edge
between two notches; the crack leaves the notch tip at about 70 degrees.

**The experiment** (Kalthoff & Winkler 1987; Kalthoff 2000, Int. J. Fract. 101, 1). A plate
200 x 100 mm of maraging steel with two parallel edge notches 50 mm long and 50 mm apart is
struck between the notches by a projectile of the same steel at 33 m/s. The impact loads the
notch tips in mode II. At this speed the plate fails by a brittle crack that leaves each tip at
about 70 degrees to the notch line, away from the struck ligament (simulations report
58-70 degrees; ../shared/design/validation.md).

**The model.** The half plate above the symmetry line between the notches,
``meshes.kalthoff_winkler_half`` without an MCA zone: [0, 100] x [0, 100] mm, the notch on
y = 25 mm from x = 0 to 50 mm, all automata (hexagonal packing; its orientation below).

* Maraging steel: E = 190 GPa, nu = 0.3, rho = 8000 kg/m^3; c_R = 2803 m/s.
* Pairs break by the strain criterion. Its critical strain follows the G_c rule of
  docs/theory-mca.md, eps_crit = C sqrt(G_c / (E r)) with C_hex = 0.93 and G_c = 2.2e4 J/m^2
  (K_Ic = 68 MPa sqrt(m)), so the toughness is the same at every automaton size.
* The struck edge 'impact' (x = 0, y < 25 mm) moves at 16.5 m/s along x, ramped over 1 µs: the
  usual stand-in for the projectile, half its speed for equal impedances.
* The symmetry line y = 0 is a rigid frictionless wall, one radius below the first row. A
  mirror plane needs a roller, u_y = 0 with u_x free, which the supports do not offer yet. The
  wall gives that support while the plate presses on it, but it cannot pull.
* The notch is 1.4 row spacings wide, so it removes at least one lattice row (0.3 mm in the
  experiment; at these automaton sizes a narrower slit could remove none). Its tip is flat.

**The lattice sets the path, so the example averages over it.** A regular lattice cleaves
along its rows. With the rows along the notch the crack runs at 61.5 degrees, right on the
row at 60 degrees; with the lattice turned by 10, 20 and 30 degrees it runs at 70.7, 80.5
and 89.9 degrees, again along a row. From the tip the crack takes the row nearest its own
preferred direction. With the lattice turned by 40 and 50 degrees no row lies near it, and
the crack zigzags at 44.9 and 62.0 degrees. One orientation therefore tells little: the
example runs one period of the hexagonal lattice, turned by 0, 10, ..., 50 degrees about the
plate corner (``packing.fill_region(rotation=)``), and reports the mean direction, like a
polycrystal average.

**What is measured** (from the broken pairs: pairs of the initial packing no longer linked,
each placed at the midpoint of its two automata, and timed at the record, every 10 steps, in
which it broke; ``mca_fem.crack``, the same code as the ``crack`` entry of a scene's
summary.json):

* the crack starts at the notch tip: among the pairs of the first record with a break, one lies
  within 4 r of the tip (50, 25) mm, in every orientation (measured 0.5-3.0 r);
* the crack direction: per orientation, the crack angle of ``mca_fem.crack.crack_report``:
  the straight line fitted to the crack's path within 16 mm of the tip, measured from the
  notch line (+x) [degrees, positive towards +y]. The reference is 60-75 degrees
  (validation.md). The check is the mean over the six orientations (figures in
  docs/examples.md);
* the crack speed: the slope of the distance from the tip of the farthest broken pair against
  time, up to 16 mm. It must stay below c_R = 2803 m/s in every orientation (measured
  1200-1600 m/s, about 0.5 c_R). The first breaks come at 28-32 µs.

``--ci``: r = 0.75 mm (about 5,100 automata per plate, 570 steps each; about 20 s of
stepping for the six). Without it r = 0.5 mm (11,500 automata, 855 steps each; about 2
minutes). Outputs in ``--out``: ``crack.png`` (the broken pairs of every orientation, with
the notch and the 60-75 degree wedge), ``summary.json`` (the figures of every orientation),
and per orientation ``lattice<deg>/``: ``damage.png``, ``crack.csv`` (broken pairs: time,
midpoint), ``energy.csv``/``energy.png``, the automata series and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from mca_fem.crack import BreakTimes
from mca_fem.materials import Material
from mca_fem.mca.response import Fracture

PROGRAM = "examples/kalthoff_winkler.py"
TIP = (0.05, 0.025)  # notch tip [m]
IMPACT_SPEED, RAMP, END_TIME = 16.5, 1e-6, 90e-6  # [m/s], [s], [s]
G_C, C_HEX = 2.2e4, 0.93  # fracture energy [J/m^2], G_c rule constant of the hex packing [-]
#: crack-direction quadrant [deg] (validation.md), distances from the tip [m] for the angle
ANGLE_BAND, ANGLE_FIT = (60.0, 75.0), 16e-3
C_RAYLEIGH = 2803.0  # [m/s] of the steel (validation.md)
START_RADII = 4.0  # the first broken pairs include one within this many radii of the tip
#: lattice orientations [deg]: one period of the hexagonal lattice (its rows repeat every 60°)
ROTATIONS = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)


def steel(radius: float) -> Material:
    """Maraging steel with the strain criterion calibrated to G_c at this automaton radius [m]."""
    e, nu, rho = 190e9, 0.3, 8000.0
    eps_crit = C_HEX * math.sqrt(G_C / (e * radius))
    return Material(E=e, nu=nu, rho=rho, name="maraging steel",
                    strength=Fracture("strain", eps_crit=eps_crit))


def build(radius: float, out: Path, rotation_deg: float = 0.0):
    """Model and solver of the half plate: the geometry from gmsh, the automata of its cell
    group (the lattice turned by ``rotation_deg`` about the lower-left corner), the impact
    support and the symmetry wall. Returns (solver, impact automata)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem import meshes
    from mca_fem.fem.geometry import load
    from mca_fem.mca.geometry_fill import boundary_automata, fill_groups
    from mca_fem.mca.model import build_model
    from mca_fem.mca.solver import MCASolver
    from mca_fem.scene import history_function

    width = 1.4 * math.sqrt(3.0) * radius
    geo = load(meshes.kalthoff_winkler_half(h=2e-3, h_zone=None, notch_width=width, zone=None,
                                            layer=0.0))
    if rotation_deg == 0.0:
        pk, _ = fill_groups(geo, ["domain"], radius, "hex")
    else:
        from mca_fem.mca.geometry_fill import group_predicate
        from mca_fem.mca.packing import fill_region

        pk = fill_region("hex", radius, group_predicate(geo, ["domain"]), [0.0, 0.0],
                         [0.1, 0.1], rotation=math.radians(rotation_deg))
    model = build_model(pk, steel(radius))
    solver = MCASolver(model, checkpoint_dir=out)
    impact = boundary_automata(geo, "impact", model.x0, radius, 1.0)
    solver.add_bc(impact, "velocity", [IMPACT_SPEED, 0.0],
                  history_function([[0.0, 0.0], [RAMP, 1.0]]), name="impact")
    solver.add_wall([0.0, float(model.x0[:, 1].min()) - radius], [0.0, 1.0], friction=0.0)
    return solver, impact


def crack_figures(model, t_break: np.ndarray, radius: float) -> dict:
    """Start, direction and speed of the crack from the broken pairs timed in ``t_break`` (P,)
    [s] (NaN: linked) of ``model.bonds`` (module docstring). The start and the direction are
    those of :func:`mca_fem.crack.crack_report` (of the crack that reaches the notch tip, else
    the largest); the speed is fitted here."""
    from mca_fem.crack import crack_report

    done = ~np.isnan(t_break)
    if not done.any():
        return {"broken_pairs": 0}
    rep = crack_report(model.x0, model.bonds, done, radius, TIP, (1.0, 0.0), t_break=t_break,
                       fit_radii=ANGLE_FIT / radius, start_radii=START_RADII)
    crack = rep["notch_crack"] or rep["main"]
    b = model.bonds[done]
    t, p = t_break[done], 0.5 * (model.x0[b[:, 0]] + model.x0[b[:, 1]])
    dist = np.linalg.norm(p - np.asarray(TIP), axis=1)
    first = t == t.min()
    order = np.argsort(t, kind="stable")
    reach = np.maximum.accumulate(dist[order])  # crack length against time
    near = reach <= ANGLE_FIT
    speed = float("nan")
    if near.sum() >= 2 and np.ptp(t[order][near]) > 0:
        speed = float(np.polyfit(t[order][near], reach[near], 1)[0])
    angle = crack["angle_deg"]
    return {"broken_pairs": int(done.sum()), "t_first_s": float(t.min()),
            "first_pairs": int(first.sum()),
            "first_min_distance_over_r": float(dist[first].min() / radius),
            "first_max_distance_over_r": float(dist[first].max() / radius),
            "from_notch": crack["from_notch"], "angle_fit_points": crack["angle_fit_points"],
            "angle_deg": float("nan") if angle is None else angle,
            "crack_length_m": crack["length_m"],
            "crack_speed_m_per_s": speed, "reach_m": float(dist.max())}


def run_orientation(radius: float, rotation_deg: float, out: Path, frames: int = 9) -> dict:
    """One plate with its lattice turned by ``rotation_deg``: run to the end time, write
    damage.png, crack.csv, energy.csv/png, the automata series and summary.json into ``out``;
    returns the crack figures and the run facts."""
    from mca_fem.io.automata import AutomataSeries
    from mca_fem.io.energy import EnergyLog
    from mca_fem.io.plots import plot_damage, plot_energy

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    solver, impact = build(radius, out, rotation_deg)
    setup = time.perf_counter() - t0
    times = BreakTimes(solver)
    log, series = EnergyLog(out / "energy.csv"), AutomataSeries(out, "automata")
    every = 10
    frame_every = max(1, int(END_TIME / solver.dt / every) // frames)
    checks = [0]

    def record(s) -> None:
        log.record(s)
        times.update(s)
        checks[0] += 1
        if checks[0] % frame_every == 0:
            series.write(s)

    log.record(solver)
    series.write(solver)
    wall0 = time.perf_counter()
    solver.run(END_TIME, check_every=every, on_check=record)
    wall = time.perf_counter() - wall0
    log.write()
    figs = crack_figures(solver.model, times.t_break, radius)
    model, book = solver.model, solver.energies()
    residual = book["residual"] / max(abs(book["boundary"]), 1e-300)
    plot_damage(solver.state.x, solver.damage(), model.rad, out / "damage.png",
                title=f"Kalthoff-Winkler half plate, lattice turned {rotation_deg:g}°: damage at "
                      f"{solver.state.t * 1e6:.0f} µs",
                subtitle=f"{model.n} automata, r = {radius * 1e3:.2f} mm, "
                         f"{figs['broken_pairs']} broken pairs, crack direction "
                         f"{figs.get('angle_deg', float('nan')):.1f}°")
    plot_energy(log.as_arrays(), out / "energy.png", title="Kalthoff-Winkler: energy balance")
    done = ~np.isnan(times.t_break)
    b = model.bonds[done]
    mid = 0.5 * (model.x0[b[:, 0]] + model.x0[b[:, 1]])
    rows = np.column_stack([times.t_break[done], mid])
    np.savetxt(out / "crack.csv", rows[np.argsort(rows[:, 0], kind="stable")], delimiter=",",
               header="t_break_s,x_m,y_m", comments="")
    facts = {"rotation_deg": rotation_deg, "automata": model.n, "steps": solver.state.step,
             "dt_s": solver.dt, "wall_s": wall, "setup_s": setup,
             "impact_automata": int(impact.size), "residual_over_boundary_work": residual, **figs}
    (out / "summary.json").write_text(json.dumps({"program": PROGRAM, **facts,
                                                  "energies_J_per_m": book}, indent=2) + "\n")
    facts["pairs"] = rows
    return facts


def plot_sweep(runs: list[dict], mean: float, path: Path, title: str) -> Path:
    """Broken pairs of every lattice orientation, with the notch and the reference wedge."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=110)
    x0, y0 = TIP[0] * 1e3, TIP[1] * 1e3
    for k, run in enumerate(runs):
        p = run["pairs"]
        ax.scatter(p[:, 1] * 1e3, p[:, 2] * 1e3, s=3, color=f"C{k}",
                   label=f"lattice {run['rotation_deg']:g}°: {run.get('angle_deg', np.nan):.1f}°")
    ax.plot([0, x0], [y0, y0], "k-", lw=2)
    for a in ANGLE_BAND:
        ax.plot([x0, x0 + 45 * math.cos(math.radians(a))],
                [y0, y0 + 45 * math.sin(math.radians(a))], "k--", lw=0.8)
    ax.plot([x0, x0 + 45 * math.cos(math.radians(mean))],
            [y0, y0 + 45 * math.sin(math.radians(mean))], "r-", lw=1.5,
            label=f"mean direction {mean:.1f}°")
    ax.set_xlim(0, 100)
    ax.set_ylim(0, 100)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title, fontsize=9.5)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def prepare_out(out: Path) -> Path:
    """An empty folder, or one holding a previous run of this example (replaced)."""
    from mca_fem.io.folders import prepare_example_out

    return prepare_example_out(out, "summary.json", PROGRAM)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="coarse plates, assert the figures")
    parser.add_argument("--out", type=Path, default=Path("results/examples/kalthoff_winkler"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)
    out = prepare_out(args.out)
    radius = 7.5e-4 if args.ci else 5e-4
    runs = []
    for rot in ROTATIONS:
        runs.append(run_orientation(radius, rot, out / f"lattice{rot:02.0f}"))
        r = runs[-1]
        print(f"lattice turned {rot:4.1f}°: {r['automata']} automata, {r['steps']} steps in "
              f"{r['wall_s']:.1f} s, {r['broken_pairs']} broken pairs, first at "
              f"{r.get('t_first_s', np.nan) * 1e6:.1f} µs "
              f"{r.get('first_min_distance_over_r', np.nan):.1f} r from the tip, direction "
              f"{r.get('angle_deg', np.nan):.1f}°, "
              f"speed {r.get('crack_speed_m_per_s', np.nan):.0f} m/s", flush=True)
    angles = np.array([r.get("angle_deg", np.nan) for r in runs])
    mean = float(np.mean(angles))
    plot_sweep(runs, mean, out / "crack.png",
               f"Kalthoff-Winkler, all automata (r = {radius * 1e3:.2f} mm): broken pairs for "
               f"{len(runs)} lattice orientations;\nmean crack direction {mean:.1f}° "
               f"(reference 60-75°)")
    summary = {"program": PROGRAM, "radius_m": radius, "eps_crit": steel(radius).strength.eps_crit,
               "mean_angle_deg": mean, "angle_spread_deg": float(np.std(angles)),
               "wall_s": float(sum(r["wall_s"] + r["setup_s"] for r in runs)),
               "orientations": [{k: v for k, v in r.items() if k != "pairs"} for r in runs]}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"mean crack direction over the lattice orientations {mean:.1f}° (reference 60-75°), "
          f"spread {np.std(angles):.1f}°; outputs in {out}")
    if args.ci:
        bad = [f"lattice {r['rotation_deg']:g}°: no pair broke" for r in runs
               if r["broken_pairs"] == 0]
        bad += [f"lattice {r['rotation_deg']:g}°: the crack starts "
                f"{r['first_min_distance_over_r']:.1f} r from the tip (need <= {START_RADII})"
                for r in runs if r["broken_pairs"] and
                not r["first_min_distance_over_r"] <= START_RADII]
        bad += [f"lattice {r['rotation_deg']:g}°: crack speed {r['crack_speed_m_per_s']:.0f} "
                f"m/s not below c_R = {C_RAYLEIGH} m/s" for r in runs
                if r["broken_pairs"] and not r["crack_speed_m_per_s"] < C_RAYLEIGH]
        if not ANGLE_BAND[0] <= mean <= ANGLE_BAND[1]:
            bad.append(f"mean crack direction {mean:.1f}° outside {ANGLE_BAND}")
        if bad:
            raise SystemExit("kalthoff_winkler: " + "; ".join(bad))


if __name__ == "__main__":
    main()
