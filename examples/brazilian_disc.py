"""The Brazilian test in ``mca`` mode: a disc split between two flat platens, its splitting
strength 2P / (pi D t) against the tensile strength of the same automata pulled apart.

**The test.** A disc of diameter D and thickness t, squeezed along a diameter by two forces P,
is in tension across that diameter: on the loaded diameter the elastic solution (Hertz 1883;
Timoshenko & Goodier, Theory of Elasticity, the disc under diametral compression) gives

    sigma_xx = 2P / (pi D t)                 (uniform along the loaded diameter),
    sigma_yy = -(2P / (pi D t)) (4 D^2 / (D^2 - 4 y^2) - 1)   (-3 sigma_xx at the centre).

The disc splits along the loaded diameter, starting at the centre, when sigma_xx reaches the
tensile strength, so sigma_t = 2P / (pi D t) with P the peak load. In 2D plane strain per metre
t = 1 m and P is in N/m.

**The specimen.** A flattened disc (Wang et al., Int. J. Rock Mech. Min. Sci. 41 (2004) 245): two
flats of loading angle 2 alpha, about 18 degrees here, carry the platens. A point contact would
crush the rim and the platen could not start in contact with a lattice row. The flats lie on
lattice rows (``meshes.disc(..., flat=)``, and D/2 a whole number of radii so that the lattice is
symmetric about the loaded diameter). Each platen is a frictionless ``FlatPunch`` that starts in
contact with its row, one radius from the centres, and moves towards the centre at v = 0.05 m/s.
Spreading the load over the flats lowers the centre tension to k 2P / (pi D t) with
k = (sin 2 alpha - alpha) / alpha (Hondros, Aust. J. Appl. Sci. 10 (1959) 243), 0.966 here.

**The material and its criterion.** Rock-like: E = 40 GPa, nu = 0.2, rho = 2600 kg/m^3, pairs
breaking by the Drucker-Prager criterion with sigma_t = 10 MPa and sigma_c = 60 MPa
(a = sigma_c / sigma_t = 6). A Drucker-Prager criterion is not a tension cut-off: at the centre
of the disc the compression sigma_yy = -3 sigma_xx and sigma_zz = -2 nu sigma_xx (plane strain)
change both invariants. Writing the criterion (a+1)/2 sigma_eq + 3 (a-1)/2 sigma_m = sigma_c for
the centre state sigma = s (1, -3, -2 nu) and for plane-strain uniaxial tension
sigma = S (1, 0, nu) gives the continuum ratio

    rho = s / S = [(a+1)/2 sqrt(1 - nu + nu^2) + (a-1)(1+nu)/2]
                  / [(a+1)/2 sqrt(13 - 4 nu + 4 nu^2) - (a-1)(1+nu)],

which is 0.985 for a = 6 and nu = 0.2; together with k the disc should read
2P / (pi D) = (rho / k) S = 1.02 S. For rock-like a = 10-20, rho would be 1.22-1.49: the
criterion, not the test, would then make the disc stronger than the bar. The choice a = 6 keeps
the criterion close to a tension cut-off at the centre.

**Calibration: sigma_t of the same automata.** A bar of the same automata (same radius, packing
and criterion), 60 x 12 hexagonal cells, is pulled apart without grips. Each half carries a
uniform body force away from the other, ramped over 30 P-wave transits. The tension is then
largest at the middle section, F_half / A with A = rows sqrt(3) r, and the lateral faces are
free all along. Gripped ends (``scene.bar_in_tension``) would hold the lateral contraction and
break the bar next to the grips, 5 % early (8.75 MPa). The calibrated sigma_t is F_half / A at
the first pair break: 9.246 MPa, with the first breaks across the middle section (within one
radius of x = 0, all rows at once). The continuum onset of the criterion in plane-strain
uniaxial tension is S = 9.665 MPa: the discrete bar is 4 % weaker.

**Quasi-static loading.** The peak comes after about 50 P-wave transits of the disc. At the peak
the two platen forces agree within 0.2 %, and the kinetic energy is 1.7 % of the stored energy
(the ringing of the start at constant platen speed). Doubling the speed lowers P by 0.4 %.

**The checks** (``--ci``: D = 20 mm, r = 0.2 mm, 2,269 automata):

* sigma_split / sigma_t,cal = (2P / (pi D)) / sigma_t,cal = 1 within 10 %: measured 1.041
  (P = 302.3 kN/m, 2P / (pi D) = 9.62 MPa). The continuum prediction rho / k of the criterion
  is 1.019 against S; against the discrete bar's 4 % lower strength it becomes 1.06;
* the crack starts at the centre: the first picture with damage is taken at more than 90 % of
  the peak load (measured: at the peak), and at least 60 % of its damaged automata lie within
  D/4 of the centre (measured 83 %);
* near equilibrium at the peak: platen forces within 2 %, kinetic over stored energy below 3 %.

The pictures are 2 µs apart (150 over the run). The crack then runs across most of the loaded
diameter within one or two pictures: sigma_xx is nearly uniform along it.

Run ``python examples/brazilian_disc.py [--ci] [--out DIR]`` (``--ci``: 20-30 s on one
thread). Without ``--ci``: D = 50 mm, r = 0.25 mm, 9,062 automata, about 2 minutes. There the
ratio is 1.054, but with 100 pictures 7.5 µs apart the first damaged picture already shows the
split across the whole diameter, so it cannot place the start. At the peak the platen forces
agree to 1e-10 and kinetic over stored energy is 3.2 %. Outputs in ``--out``: ``calibration/``
(the bar: ``damage.png``, ``energy.csv``, ``summary.json``), ``disc/`` (the ``mca-fem run``
outputs of the disc: automata series, ``loads.csv``, ``energy.png``, ``damage.png`` at the end,
``load_displacement.png``, ``summary.json``), and at the top ``split.png`` (damage just after the
peak), ``load.png`` (platen force against time, with the calibrated peak) and
``brazilian.json`` (the figures). The case file ``examples/cases/brazilian_disc.toml`` is the
``--ci`` disc for ``mca-fem run``.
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
from mca_fem.scene import FlatPunch, MCASettings, MeshBuilder, Output, Scene

PROGRAM = "examples/brazilian_disc.py"
#: rock-like, Drucker-Prager pairs with sigma_c / sigma_t = 6 (SI units)
ROCK = Material(E=40e9, nu=0.2, rho=2600.0, name="rock", friction=0.3,
                strength=Fracture("drucker_prager", sigma_t=10e6, sigma_c=60e6))
#: the check: splitting strength over calibrated tensile strength, reference 1, tolerance 10 %
#: (validation.md); measured 1.037 with --ci
RATIO_BAND = 0.10
#: crack start: damaged automata of the first damaged picture within D/4 of the centre, and
#: the load then at least this fraction of the peak
CENTRAL_FRACTION, ONSET_LOAD = 0.6, 0.9
#: equilibrium at the peak: platen forces [-], kinetic over stored energy [-]
FORCE_BALANCE, KINETIC_OVER_STORED = 0.02, 0.03


# --------------------------------------------------------------------------- closed forms


def hondros_factor(alpha: float) -> float:
    """Centre tension over 2P / (pi D t) for a load spread over arcs of half-angle alpha
    [rad] (Hondros 1959): (sin 2 alpha - alpha) / alpha, 1 for a line load."""
    return (math.sin(2 * alpha) - alpha) / alpha if alpha > 0 else 1.0


def drucker_prager_ratio(a: float, nu: float) -> float:
    """Continuum Drucker-Prager onset of the disc centre, s, over that of plane-strain uniaxial
    tension, S (module docstring), for a = sigma_c / sigma_t and Poisson's ratio nu."""
    uni = 0.5 * (a + 1) * math.sqrt(1 - nu + nu * nu) + 0.5 * (a - 1) * (1 + nu)
    centre = 0.5 * (a + 1) * math.sqrt(13 - 4 * nu + 4 * nu * nu) - (a - 1) * (1 + nu)
    if centre <= 0:
        raise ValueError(f"the criterion never fails at the disc centre for a = {a}, nu = {nu}")
    return uni / centre


# --------------------------------------------------------------------------- the disc


def flattened_disc(radius: float, half_diameter: int, alpha_min_deg: float = 8.0) -> dict:
    """Geometry of a flattened disc whose flats lie on rows of the hexagonal lattice.

    The disc has D = 2 half_diameter r (a whole number of radii: the lattice, which starts at
    x = -D/2, is then symmetric about x = 0). The lattice rows start at the lower flat,
    y = -y_f, and lie sqrt(3) r apart; the upper flat is the row n with the smallest loading
    angle of at least ``alpha_min_deg``.

    Returns: D [m], flat (width [m]), y_flat (distance of the flats from the centre [m]), alpha
    (half loading angle [rad]), rows n."""
    if not (isinstance(half_diameter, int) and half_diameter >= 10):
        raise ValueError(f"half_diameter must be an integer >= 10 [radii], got {half_diameter!r}")
    R = half_diameter * radius
    row = math.sqrt(3.0) * radius
    n = math.floor(2 * R * math.cos(math.radians(alpha_min_deg)) / row)
    y_flat = 0.5 * n * row
    b = math.sqrt(R * R - y_flat * y_flat)
    return {"D": 2 * R, "flat": 2 * b, "y_flat": y_flat, "alpha": math.asin(b / R), "rows": n}


def disc_scene(radius: float, half_diameter: int, speed: float, end_time: float,
               material: Material = ROCK, frames: int = 150) -> tuple[Scene, dict]:
    """The Brazilian test as a :class:`Scene`: the flattened disc between two frictionless
    platens moving towards each other at ``speed`` [m/s] each, for ``end_time`` [s]."""
    geo = flattened_disc(radius, half_diameter)
    gap = radius * (1 + 1e-9)  # the platens start touching the flat rows
    scene = Scene(
        MeshBuilder("disc", {"D": geo["D"], "h": geo["D"] / 20, "flat": geo["flat"]}),
        {"domain": material}, MCASettings(radius=radius, packing="hex"), end_time=end_time,
        impactors=[FlatPunch([0.0, geo["y_flat"] + gap], [0.0, -1.0], [0.0, -speed], name="top"),
                   FlatPunch([0.0, -geo["y_flat"] - gap], [0.0, 1.0], [0.0, speed],
                             name="bottom")],
        output=Output(frames=frames, energy_every=20), name="Brazilian disc")
    return scene, geo


# --------------------------------------------------------------------------- calibration


def calibrate(radius: float, material: Material, out: Path, cells: tuple[int, int] = (60, 12),
              transits: float = 30.0) -> dict:
    """Tensile strength of the automata: a bar pulled apart by body forces (module docstring).

    Each automaton of the right half (x > 0) carries the force +f x s(t), each of the left half
    -f x s(t), with s(t) = t / T rising to 1.5 sigma_t [Pa] of the criterion at T = ``transits``
    P-wave transits of the bar. The nominal tension of the middle section is F_half s(t) / A.
    The run stops at the first pair break; the bar is then run 2 transits more for the
    picture. Returns the strength [Pa], the time [s] and the positions (M, 2) [m] of the
    automata of the first breaks."""
    from mca_fem.io.energy import EnergyLog
    from mca_fem.io.plots import plot_damage
    from mca_fem.mca.scenes import block
    from mca_fem.mca.solver import MCASolver

    model = block("hex", cells, radius, material)
    x0 = model.x0
    rows = np.unique(np.round(x0[:, 1] / (math.sqrt(3.0) * radius))).size
    area = rows * math.sqrt(3.0) * radius  # per metre of thickness
    right, left = x0[:, 0] > 1e-9 * radius, x0[:, 0] < -1e-9 * radius
    transit = float(np.ptp(x0[:, 0])) / material.c_p
    ramp = transits * transit
    top = 1.5 * material.strength.sigma_t * area  # the force on each half at t = ramp [N/m]
    f = top / right.sum()
    solver = MCASolver(model, checkpoint_dir=out)
    solver.add_bc(right, "force", [f, 0.0], lambda t: t / ramp, name="right half")
    solver.add_bc(left, "force", [-f, 0.0], lambda t: t / ramp, name="left half")
    log = EnergyLog(out / "energy.csv")
    log.record(solver)
    wall0 = time.perf_counter()
    while solver.state.t < ramp:
        if solver.step(1):  # sides that switched in this step
            break
        if solver.state.step % 20 == 0:
            log.record(solver)
    else:
        raise RuntimeError(f"the calibration bar did not break below 1.5 sigma_t = "
                           f"{1.5 * material.strength.sigma_t:.4g} Pa")
    t_break = solver.state.t
    strength = top * (t_break - 0.5 * solver.dt) / ramp / area  # the break is mid-step
    first = x0[solver.damage() > 0]
    solver.run(t_break + 2 * transit, check_every=20, on_check=log.record)
    wall = time.perf_counter() - wall0
    log.write()
    plot_damage(solver.state.x, solver.damage(), model.rad, out / "damage.png",
                title=f"calibration bar pulled apart by body forces: first break at "
                      f"{strength / 1e6:.3f} MPa",
                subtitle=f"{model.n} automata, t = {solver.state.t * 1e6:.1f} µs")
    facts = {"program": PROGRAM, "automata": model.n, "rows": rows, "area_m2_per_m": area,
             "strength_Pa": strength, "t_break_s": t_break, "steps": solver.state.step,
             "wall_s": wall, "first_break_x_range_m": [float(first[:, 0].min()),
                                                      float(first[:, 0].max())],
             "first_break_automata": int(first.shape[0]), "energies_J_per_m": solver.energies()}
    (out / "summary.json").write_text(json.dumps(facts, indent=2) + "\n")
    return facts


# --------------------------------------------------------------------------- figures


def splitting_figures(res, geo: dict) -> dict:
    """Peak load and equilibrium at the peak from the run's loads.csv and energy.csv."""
    from mca_fem.io.energy import read_energy_csv

    loads = res.loads
    t, top, bottom = loads["time"], loads["top_force_y"], -loads["bottom_force_y"]
    k = int(np.argmax(top))
    energy = read_energy_csv(res.out / "energy.csv")
    j = int(np.argmin(np.abs(energy["time"] - t[k])))
    peak = float(top[k])
    return {"peak_load_N_per_m": peak, "t_peak_s": float(t[k]),
            "platen_travel_at_peak_m": float(2 * abs(loads["top_disp_y"][k])),
            "bottom_over_top_at_peak": float(bottom[k] / peak),
            "kinetic_over_stored_at_peak": float(energy["kinetic"][j] / energy["elastic"][j]),
            "final_over_peak": float(top[-1] / peak),
            "sigma_split_Pa": 2 * peak / (math.pi * geo["D"])}


def crack_start(res, geo: dict) -> dict:
    """Where damage first appears: the first automata picture with a broken pair, the load
    then over the peak, and the fraction of its damaged automata within D/4 of the centre."""
    from mca_fem.io.automata import read_pvd, read_vtu

    loads, peak = res.loads, float(res.loads["top_force_y"].max())
    for t, path in read_pvd(res.out / "automata.pvd"):
        points, data = read_vtu(path)
        hit = data["damage"] > 0
        if hit.any():
            dist = np.linalg.norm(points[hit, :2], axis=1)
            return {"t_s": t, "load_over_peak": float(np.interp(t, loads["time"],
                                                                 loads["top_force_y"]) / peak),
                    "damaged_automata": int(hit.sum()),
                    "central_fraction": float(np.mean(dist < geo["D"] / 4)), "picture": path}
    raise RuntimeError("no broken pair in any picture: the disc did not crack")


def plot_split(res, start: dict, path: Path) -> Path:
    """Damage of the first picture after the peak in which the crack crosses the centre."""
    from mca_fem.io.automata import read_pvd, read_vtu
    from mca_fem.io.plots import plot_damage

    t_peak = float(res.loads["time"][np.argmax(res.loads["top_force_y"])])
    frames = [(t, f) for t, f in read_pvd(res.out / "automata.pvd") if t >= t_peak]
    for t, frame in frames:
        points, data = read_vtu(frame)
        if (data["damage"] > 0).sum() > 2 * start["damaged_automata"]:
            break
    return plot_damage(points, data["damage"], data["radius"], path,
                       title=f"Brazilian disc: damage at t = {t * 1e6:.1f} µs, just after the "
                             f"peak load ({t_peak * 1e6:.1f} µs)",
                       subtitle=f"first damage at {start['load_over_peak']:.3f} of the peak, "
                                f"{100 * start['central_fraction']:.0f} % of it within D/4 of "
                                "the centre")


def plot_load(res, sigma_cal: float, geo: dict, path: Path) -> Path:
    """Platen forces against time, with the load 2P/(pi D) = sigma_t,cal would need."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    t = res.loads["time"] * 1e6
    fig, ax = plt.subplots(figsize=(7.0, 4.6), dpi=110)
    ax.plot(t, res.loads["top_force_y"] / 1e3, label="top platen")
    ax.plot(t, -res.loads["bottom_force_y"] / 1e3, "--", label="bottom platen")
    ax.axhline(math.pi * geo["D"] * sigma_cal / 2 / 1e3, color="k", lw=0.8,
               label=r"$P = \pi D \sigma_{t,cal} / 2$ (calibrated bar)")
    ax.set_xlabel("time [µs]")
    ax.set_ylabel("platen force [kN per m of thickness]")
    ax.set_title(f"Brazilian disc D = {geo['D'] * 1e3:.1f} mm: platen forces")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def prepare_out(out: Path) -> Path:
    """An empty folder, or one holding a previous run of this example (replaced)."""
    from mca_fem.io.folders import prepare_example_out

    out = prepare_example_out(out, "brazilian.json", PROGRAM)
    (out / "calibration").mkdir()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="small disc, assert the figures")
    parser.add_argument("--out", type=Path, default=Path("results/examples/brazilian_disc"))
    args = parser.parse_args()

    import numba

    from mca_fem import run

    numba.set_num_threads(1)  # small scenes: one thread is fastest on a shared machine
    out = prepare_out(args.out)
    radius, half = (2e-4, 50) if args.ci else (2.5e-4, 100)
    speed, mat = 0.05, ROCK
    cal = calibrate(radius, mat, out / "calibration")
    sigma_cal = cal["strength_Pa"]
    # the peak comes at a platen travel of about 5 D sigma / E (measured); run 1.3 times that
    geo = flattened_disc(radius, half)
    end = 1.3 * 5.0 * geo["D"] * sigma_cal / mat.E / (2 * speed)
    scene, geo = disc_scene(radius, half, speed, end, mat, frames=150 if args.ci else 100)
    res = run(scene, out=out / "disc", overwrite=True, progress=not args.ci)
    figs = splitting_figures(res, geo)
    start = crack_start(res, geo)
    ratio = figs["sigma_split_Pa"] / sigma_cal
    a = mat.strength.sigma_c / mat.strength.sigma_t
    predicted = drucker_prager_ratio(a, mat.nu) / hondros_factor(geo["alpha"])
    plot_split(res, start, out / "split.png")
    plot_load(res, sigma_cal, geo, out / "load.png")
    s = res.summary
    report = {"program": PROGRAM, "D_m": geo["D"], "flat_m": geo["flat"],
              "loading_angle_deg": math.degrees(2 * geo["alpha"]),
              "hondros_factor": hondros_factor(geo["alpha"]), "radius_m": radius,
              "automata": s["automata"], "steps": s["steps"], "disc_wall_s": s["wall_s"],
              "calibration_wall_s": cal["wall_s"], "platen_speed_m_per_s": speed,
              "sigma_t_calibrated_Pa": sigma_cal, **figs, "ratio": ratio,
              "continuum_prediction": predicted,
              "crack_start": {k: (str(v) if isinstance(v, Path) else v) for k, v in start.items()},
              "residual_over_input": s["residual_over_input"]}
    (out / "brazilian.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"calibration bar: sigma_t = {sigma_cal / 1e6:.3f} MPa ({cal['automata']} automata, "
          f"{cal['wall_s']:.1f} s); disc D = {geo['D'] * 1e3:.1f} mm, {s['automata']} automata, "
          f"{s['steps']} steps in {s['wall_s']:.1f} s: P = {figs['peak_load_N_per_m'] / 1e3:.1f} "
          f"kN/m, 2P/(pi D) = {figs['sigma_split_Pa'] / 1e6:.3f} MPa -> ratio {ratio:.4f} "
          f"(continuum {predicted:.3f}); first damage at {start['load_over_peak']:.3f} P, "
          f"{100 * start['central_fraction']:.0f} % within D/4; at the peak bottom/top "
          f"{figs['bottom_over_top_at_peak']:.4f}, kinetic/stored "
          f"{figs['kinetic_over_stored_at_peak']:.4f}; outputs in {out}")
    if figs["final_over_peak"] > 0.5:
        raise SystemExit(f"brazilian_disc: the load is still {figs['final_over_peak']:.2f} of "
                         "its peak at the end: the disc has not split; run longer")
    if args.ci:
        bad = []
        if not abs(ratio - 1) <= RATIO_BAND:
            bad.append(f"ratio {ratio:.4f} not in 1 ± {RATIO_BAND}")
        if not (start["central_fraction"] >= CENTRAL_FRACTION
                and start["load_over_peak"] >= ONSET_LOAD):
            bad.append(f"crack start: {start['central_fraction']:.2f} of the first damage within "
                       f"D/4 (need {CENTRAL_FRACTION}) at {start['load_over_peak']:.3f} of the "
                       f"peak (need {ONSET_LOAD})")
        if not (abs(figs["bottom_over_top_at_peak"] - 1) <= FORCE_BALANCE
                and figs["kinetic_over_stored_at_peak"] <= KINETIC_OVER_STORED):
            bad.append("not near equilibrium at the peak")
        if res.status != "completed":
            bad.append(f"run {res.status}: {s['message']}")
        if bad:
            raise SystemExit("brazilian_disc: " + "; ".join(bad))


if __name__ == "__main__":
    main()
