"""The main job: ``mca-fem demo --out DIR``.

By default (``--scene impact``) it runs the coupled FEM + MCA scene
:func:`mca_fem.scene.plate_impact`: a steel disc hits a glass plate at 20 m/s; automata fill
the zone under the impact point and its handshake layer, the FE continuum carries the rest of
the plate; the Hertzian cone crack grows, and the zone of automata grows with it. DIR then holds what ``mca-fem run`` writes
in coupled mode (``damage.png``: FE stress and automata damage in one picture, ``energy.png``,
``load_displacement.png`` when a support moves, ``energy.csv``, ``loads.csv``, the automata VTU
series, the FE fields ``fields.bp``, ``summary.json`` with the JIT and set-up times).

``--scene notched`` runs the MCA-only notched plate below instead, and leaves in DIR:

* ``damage.png`` -- the automata coloured by damage: the crack;
* ``energy.png``, ``energy.csv`` -- the energy history and balance residual;
* ``automata.pvd`` + ``automata_*.vtu`` -- the point-cloud series for ParaView;
* ``summary.json`` -- end time, steps, wall and JIT times, energies, broken pairs, fragments
  (written last: a folder with it holds a complete demo output).

Scene (SI units): a glass-like plate W x H (40 x 20 mm) of hexagonally packed automata
(r = 0.2 mm), an edge notch along the mid-height line y = H/2 from x = 0 to ``notch_length``;
the top and bottom ``grip_rows`` rows of automata move apart at ``pull_speed`` each (prescribed
velocity, ramped over ``ramp_time``). The strain criterion ``Fracture("strain", eps_crit)`` breaks
the pairs at the notch tip first and the crack runs across the plate along y = H/2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from mca_fem.materials import Material
from mca_fem.runner.records import broken_pairs, relative_residual
from mca_fem.runner.steppers import MCAStepper

__all__ = ["DemoParams", "glass", "notched_plate", "check_output_folder",
           "run_demo", "add_arguments", "main"]

SUMMARY = "summary.json"
PROGRAM = "mca-fem demo"
_OUTPUT_GLOBS = ("damage.png", "energy.png", "energy.csv", "automata.pvd", "automata_*.vtu",
                 SUMMARY)


def glass(eps_crit: float = 1.0e-3) -> Material:
    """Soda-lime-glass-like brittle material: E = 70 GPa, nu = 0.22, rho = 2500 kg/m^3, breaking
    at the equivalent pair strain ``eps_crit`` [-] (uniaxial failure strain, ~ sigma_t / E)."""
    from mca_fem.mca.response import Fracture

    return Material(E=70e9, nu=0.22, rho=2500.0, name="glass",
                    strength=Fracture("strain", eps_crit=eps_crit))


@dataclass(frozen=True)
class DemoParams:
    """The notched-plate scene and its run settings (SI units).

    Attributes:
        width, height: plate size W (x) and H (y) [m].
        radius: automaton radius r [m].
        notch_length: notch depth from the left edge along y = H/2 [m].
        notch_half_width: automata with |y - H/2| <= this (and x <= notch_length) are removed [m].
        eps_crit: fracture strain of the glass [-].
        pull_speed: speed of each grip (top up, bottom down) [m/s].
        ramp_time: linear ramp of the grip speed from 0 [s].
        grip_rows: rows of automata held by each grip.
        t_end: simulated time [s].
        frames: number of VTU outputs after the initial one.
        energy_every: steps between energy records.
    """

    width: float = 40e-3
    height: float = 20e-3
    radius: float = 0.2e-3
    notch_length: float = 8e-3
    notch_half_width: float = 0.26e-3
    eps_crit: float = 1.0e-3
    pull_speed: float = 0.15
    ramp_time: float = 2e-6
    grip_rows: int = 2
    t_end: float = 50e-6
    frames: int = 40
    energy_every: int = 20

    def __post_init__(self) -> None:
        for name in ("width", "height", "radius", "notch_length", "notch_half_width", "eps_crit",
                     "pull_speed", "ramp_time", "t_end"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"DemoParams.{name} must be a finite number > 0, got {v!r}")
        for name in ("grip_rows", "frames", "energy_every"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"DemoParams.{name} must be an integer >= 1, got {v!r}")
        if self.notch_length >= self.width:
            raise ValueError(f"DemoParams.notch_length ({self.notch_length} m) must be < width "
                             f"({self.width} m)")
        if self.radius * 20 > min(self.width, self.height):
            raise ValueError(f"DemoParams.radius ({self.radius} m) is too large for the plate: "
                             "need at least 10 automata across")

    @classmethod
    def quick(cls) -> "DemoParams":
        """A half-size plate (20 x 10 mm, notch 4 mm) for tests and CI: a few seconds."""
        return cls(width=20e-3, height=10e-3, notch_length=4e-3, t_end=20e-6, frames=10,
                   energy_every=10, pull_speed=0.25, ramp_time=1e-6)

    @property
    def notch_tip(self) -> tuple[float, float]:
        """(x, y) of the notch tip [m]."""
        return (self.notch_length, 0.5 * self.height)


def notched_plate(p: DemoParams, checkpoint_dir: str | Path | None = None):
    """Build the scene: the solver with the grips applied, and the grip masks.

    Args:
        p: the scene.
        checkpoint_dir: where an unstable run saves its state (default: current folder).

    Returns:
        (solver, info): an :class:`~mca_fem.mca.solver.MCASolver` at t = 0, and a dict with
        ``grips`` (N,) bool (the automata with prescribed velocity) and ``setup_s`` (model and
        stable-step set-up wall time [s]).
    """
    from mca_fem.mca import packing as pk
    from mca_fem.mca.model import build_model
    from mca_fem.mca.solver import MCASolver

    t0 = time.perf_counter()
    lo, hi = [0.0, 0.0], [p.width, p.height]
    yc = 0.5 * p.height
    notch = pk.box([-1.0, yc - p.notch_half_width], [p.notch_length, yc + p.notch_half_width])
    plate = pk.fill_region("hex", p.radius, pk.difference(pk.box(lo, hi), notch), lo, hi)
    solver = MCASolver(build_model(plate, glass(p.eps_crit)), checkpoint_dir=checkpoint_dir)
    y = plate.points[:, 1]
    band = (p.grip_rows - 0.5) * math.sqrt(3.0) * p.radius  # hex rows are sqrt(3) r apart
    top, bottom = y >= y.max() - band, y <= y.min() + band
    ramp = p.ramp_time
    history = lambda t: min(t / ramp, 1.0)  # noqa: E731  (scalar ramp of the grip speed)
    solver.add_bc(top, "velocity", [0.0, p.pull_speed], history, name="top grip")
    solver.add_bc(bottom, "velocity", [0.0, -p.pull_speed], history, name="bottom grip")
    return solver, {"grips": top | bottom, "setup_s": time.perf_counter() - t0}


def check_output_folder(out: str | Path, overwrite: bool) -> Path:
    """Make sure ``out`` may receive a demo output; remove a previous one when ``overwrite``.

    A missing or empty folder is fine. A non-empty folder is replaced only with ``overwrite``
    and only when it holds a previous demo output (its ``summary.json``); then only the files
    the demo writes are removed. Raises FileExistsError with the reason otherwise.
    """
    from mca_fem.runner.folder import check_output_folder as check_folder

    return check_folder(out, overwrite, programs=(PROGRAM,), outputs=_OUTPUT_GLOBS,
                        what="previous demo output", owner=PROGRAM)


# --------------------------------------------------------------------------- the run


def _warm_up() -> float:
    """Compile (or load from the Numba cache) every kernel the demo uses, on a tiny plate;
    returns the wall time [s]: the JIT time when the cache is cold."""
    t0 = time.perf_counter()
    tiny = DemoParams(width=4e-3, height=4e-3, notch_length=1e-3, t_end=1e-7, frames=1)
    solver, _ = notched_plate(tiny)
    solver.step(3)
    solver.check_stability()
    solver.damage()
    solver.fragments()
    return time.perf_counter() - t0


class _NotchedStepper(MCAStepper):
    """The notched plate's stepper: the shared MCA stepper that also notes the first break
    (time, step, centre of the damaged automata, pairs)."""

    first_break: dict | None = None

    def record(self) -> tuple[float, int]:
        residual, nb = super().record()
        s = self.solver
        if self.first_break is None and nb > 0:
            c = s.state.x[s.damage() > 0].mean(axis=0)
            self.first_break = {"time": s.state.t, "step": s.state.step, "x": float(c[0]),
                                "y": float(c[1]), "pairs": nb}
        return residual, nb


def run_demo(out: str | Path, params: DemoParams | None = None, progress: bool = True,
             overwrite: bool = False) -> dict:
    """Run the notched-plate scene and write its outputs to ``out``; returns the summary.

    Args:
        out: output folder (see :func:`check_output_folder` for what may be replaced).
        params: the scene (default :class:`DemoParams`).
        progress: show the live progress bar.
        overwrite: replace a previous demo output in ``out``.
    """
    import numpy as np

    from mca_fem.io.atomic import atomic_write_text
    from mca_fem.io.plots import plot_damage, plot_energy
    from mca_fem.io.progress import kernel_notice
    from mca_fem.runner.control import RunControl
    from mca_fem.runner.loop import simulate

    p = params or DemoParams()
    out = check_output_folder(out, overwrite)
    kernel_notice(2)
    jit_s = _warm_up()
    solver, info = notched_plate(p, checkpoint_dir=out)
    stepper = _NotchedStepper(solver, out, True, label="MCA", end_time=p.t_end,
                              record_every=p.energy_every, frames=p.frames)
    run = simulate(stepper, RunControl(), progress)
    log, series = stepper.log, stepper.series
    book = solver.energies()
    nb, frags = broken_pairs(solver), solver.fragments()
    n_frag = int(frags.max()) + 1
    plot_damage(solver.state.x, solver.damage(), solver.model.rad, out / "damage.png",
                title=f"Notched glass plate in tension: damage at t = "
                      f"{solver.state.t * 1e6:.1f} µs",
                subtitle=f"{solver.model.n} automata (r = {p.radius * 1e3:g} mm), {nb} broken "
                         f"pairs, {n_frag} fragment(s), grips at ±{p.pull_speed:g} m/s")
    plot_energy(log.as_arrays(), out / "energy.png", energy_unit="J/m",
                title="Energy balance of the notched plate (per metre of thickness)")
    summary = {
        "program": PROGRAM,
        "scene": "notched glass plate in tension (2D plane strain, MCA only)",
        "params": asdict(p),
        "automata": solver.model.n,
        "initial_bonds": int(solver.model.bonds.shape[0]),
        "dt_s": solver.dt,
        "dt_crit_s": solver.dt_crit,
        "end_time_s": solver.state.t,
        "steps": solver.state.step,
        "wall_s": run["wall_s"],
        "steps_per_s": solver.state.step / run["wall_s"],
        "status": run["status"],
        "jit_s": jit_s,
        "setup_s": info["setup_s"],
        "energies_J_per_m": book,
        "residual_over_input": relative_residual(book),
        "broken_pairs": nb,
        "fragments": n_frag,
        "fragments_over_10_automata": int((np.bincount(frags) >= 10).sum()),
        "first_break": stepper.first_break,
        "notch_tip_m": list(p.notch_tip),
        "vtu_frames": len(series.entries),
    }
    atomic_write_text(out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return summary


# --------------------------------------------------------------------------- command line


def impact_scene(quick: bool = False):
    """The default coupled scene of the demo: an 80 x 40 mm glass plate, breakable everywhere,
    hit by a 2.5 mm steel disc at 20 m/s, 25 µs; automata of r = 0.15 mm fill a first 30 x 15 mm
    zone under the impact point, the zone grows with the cone crack (``mca.grow``), and the FE
    continuum (h = 1 mm far away: a coarser one disperses the waves that drive the crack's
    branches) carries the rest (``quick``: the 60 x 30 mm plate of r = 0.25 mm automata of
    :func:`mca_fem.scene.plate_impact` with its 2 mm layer, 20 µs, also breakable everywhere
    and growing)."""
    from mca_fem.scene import plate_impact

    if quick:
        # a growing zone keeps the 2 mm (4 d) layer: with plate_impact's thinner default (1 mm)
        # the quick plate's broken pairs and rebound drift from all-MCA (-11.7 %, +9.8 %
        # against -5.0 %, +5.1 % at 2 mm, single runs; docs/benchmarks.md, issue 17)
        return plate_impact(speed=20.0, frames=5, uniform=True, grow=True, layer=2e-3)
    return plate_impact(W=0.08, H=0.04, zone_w=0.03, zone_h=0.015, layer=2e-3, radius=1.5e-4,
                        h=1e-3, R=2.5e-3, speed=20.0, end_time=25e-6, frames=25, uniform=True,
                        grow=True)


def _warm_up_coupled() -> float:
    """Compile (or load from the caches) the kernels and FE forms of a coupled run on a tiny
    scene; returns the wall time [s] (the JIT time when the caches are cold)."""
    import tempfile

    from mca_fem.runner.api import run
    from mca_fem.scene import plate_impact

    t0 = time.perf_counter()
    tiny = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                        h=1.5e-3, R=0.75e-3, speed=20.0, end_time=2e-7, frames=1)
    with tempfile.TemporaryDirectory() as tmp:
        res = run(tiny, "coupled", Path(tmp) / "warm", progress=False)
    if res.status == "interrupted":  # a Ctrl-C the warm-up's stepping took as a clean stop
        raise KeyboardInterrupt
    return time.perf_counter() - t0


def run_impact_demo(out: str | Path, quick: bool = False, progress: bool = True,
                    overwrite: bool = False) -> dict:
    """Run the coupled impact scene into ``out``; returns the summary (``jit_s`` added)."""
    import warnings

    from mca_fem.io.atomic import atomic_write_text
    from mca_fem.runner.api import run
    from mca_fem.runner.folder import check_output_folder as check_run_folder

    out = check_run_folder(out, overwrite)  # refuse before compiling anything
    with warnings.catch_warnings():  # (the warm-up's run says when the kernels compile)
        warnings.simplefilter("ignore")  # the warm-up's own warnings are not the user's
        jit_s = _warm_up_coupled()
    res = run(impact_scene(quick), "coupled", out, overwrite=True, progress=progress)
    summary = dict(res.summary, jit_s=jit_s)
    atomic_write_text(Path(out) / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return summary


def _print_impact(s: dict, out) -> None:
    e = s["energies_J_per_m"]
    p = s["projectiles"].get("disc", {})
    print(f"{s['status']}: {s['fe_steps']} FE steps x {s['subcycles']} automaton steps to "
          f"t = {s['end_time_s'] * 1e6:.2f} µs in {s['wall_s']:.1f} s (JIT / kernel load "
          f"{s['jit_s']:.1f} s, set-up {s['setup_s']:.1f} s)")
    print(f"  {s['automata']} automata ({s['overlap_automata']} in the handshake layer), "
          f"{s['fe_nodes']} FE nodes; {s['broken_pairs']} broken pairs, damaged area "
          f"{s['damaged_area'] * 1e6:.1f} mm²")
    z = s.get("zone") or {}
    if z.get("conversions"):
        print(f"  the zone grew with the crack: {z['conversions']} conversions, "
              f"{z['automata_initial']} -> {z['automata_final']} automata "
              f"({100 * z['zone_fraction_final']:.0f} % of the plate), "
              f"{z['growth_wall_s']:.1f} s of rebuilds")
    if p:
        print(f"  disc: {p['initial_velocity'][1]:+.1f} m/s -> {p['residual_velocity'][1]:+.2f} "
              f"m/s (rebound)")
    print(f"  energy [J/m]: kinetic {e['kinetic']:.4e}, elastic {e['elastic']:.4e}, broken "
          f"{e['broken']:.4e}, friction {e['friction']:.4e}, residual {e['residual']:+.2e} "
          f"({100 * s['residual_over_input']:+.3f} % of the input)")
    for w in s.get("warnings", []):
        print(f"  warning: {w}")
    print(f"  pictures in {out}: damage.png (FE stress + automata damage), energy.png; data: "
          f"energy.csv, loads.csv, automata.pvd, fields.bp, {SUMMARY}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem demo``."""
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--scene", choices=("impact", "notched"), default="impact",
                        help="impact (default): the coupled disc impact on a glass plate; "
                             "notched: the MCA-only notched plate in tension")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace a previous demo output in --out (only a folder holding "
                             f"its {SUMMARY})")
    parser.add_argument("--quick", action="store_true",
                        help="half-size plate and shorter run (a few seconds; tests, CI)")
    parser.add_argument("--no-progress", action="store_true", help="no live progress bar")
    parser.add_argument("--threads", type=int, default=None,
                        help="Numba threads (default: automatic, one thread unless the region has "
                             "20,000 automata or more and a second core is idle; "
                             "NUMBA_NUM_THREADS also sets it)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem demo``; returns the exit code (2 when the folder is refused)."""
    if args.threads is not None and args.threads < 1:
        print(f"mca-fem demo: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    from mca_fem.mca import threads

    threads.request(args.threads)
    if args.scene == "impact":
        sc = impact_scene(args.quick)
        print(f"mca-fem demo: {sc.name}, coupled FEM + MCA, {sc.end_time * 1e6:g} µs -> "
              f"{args.out}")
        try:
            s = run_impact_demo(args.out, args.quick, not args.no_progress, args.overwrite)
        except FileExistsError as err:
            print(f"mca-fem demo: {err}", file=sys.stderr)
            return 2
        _print_impact(s, args.out)
        return 0 if s["status"] == "completed" else 1
    p = DemoParams.quick() if args.quick else DemoParams()
    print(f"mca-fem demo: notched glass plate {p.width * 1e3:g} x {p.height * 1e3:g} mm, "
          f"r = {p.radius * 1e3:g} mm, notch {p.notch_length * 1e3:g} mm, grips at "
          f"±{p.pull_speed:g} m/s, {p.t_end * 1e6:g} µs -> {args.out}")
    try:
        s = run_demo(args.out, p, progress=not args.no_progress, overwrite=args.overwrite)
    except FileExistsError as err:
        print(f"mca-fem demo: {err}", file=sys.stderr)
        return 2
    e = s["energies_J_per_m"]
    print(f"done: {s['steps']} steps to t = {s['end_time_s'] * 1e6:.2f} µs in {s['wall_s']:.1f} s "
          f"({s['steps_per_s']:.0f} steps/s; JIT / kernel load {s['jit_s']:.1f} s, set-up "
          f"{s['setup_s']:.1f} s)")
    fb = s["first_break"]
    where = (f"t = {fb['time'] * 1e6:.2f} µs at (x, y) = ({fb['x'] * 1e3:.2f}, "
             f"{fb['y'] * 1e3:.2f}) mm" if fb else "never")
    print(f"  {s['automata']} automata, {s['broken_pairs']} broken pairs, {s['fragments']} "
          f"fragment(s); first break {where} (notch tip ({p.notch_tip[0] * 1e3:g}, "
          f"{p.notch_tip[1] * 1e3:g}) mm)")
    print(f"  energy [J/m]: grip work {e['boundary']:.4e}, kinetic {e['kinetic']:.4e}, elastic "
          f"{e['elastic']:.4e}, broken {e['broken']:.4e}, friction {e['friction']:.4e}, residual "
          f"{e['residual']:+.2e} ({100 * s['residual_over_input']:+.3f} % of the input)")
    print(f"  outputs in {args.out}: damage.png, energy.png, energy.csv, automata.pvd "
          f"(+ VTU series), {SUMMARY}")
    return 0
