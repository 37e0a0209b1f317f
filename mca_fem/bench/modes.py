"""Where pure FEM fails: one scene in ``fem``, ``mca`` and ``coupled`` side by side.

``mca-fem bench modes [--quick] [--json] [--out DIR]``: a 30 × 30 mm glass plate with a 6 mm
hole, held on ``left`` and pulled on ``right`` (a velocity ramped up over 4 P-wave transits,
then held) until the ring around the hole breaks. The ring (8.2 mm radius, 20 % of the plate)
is breakable glass (strain criterion ε_c = 1e-3), the rest elastic glass; ``coupled`` makes
the ring automata inside a 2 mm handshake layer, ``mca`` the whole plate.

The elastic continuum cannot break: its reaction on ``left`` keeps rising with the pull, while
the automata's (all of them, or the ring's inside the continuum) drops when the first cracks
run from the hole. Printed, and in ``DIR/modes.csv``: per mode the wall time, automata and
dofs, the reaction before the first drop (:func:`first_peak`, [N/m]) and the pull at it [m],
the reaction and pull at the end, the broken pairs and the energy residual. ``DIR/modes.png``: the three end states (FE von Mises stress, the automata's damage)
and the three load–pull curves. Figures, nothing asserted (tests/bench checks the quick run).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

MODES = ("fem", "mca", "coupled")
W, D, RZ, LAYER = 0.03, 0.006, 0.0082, 0.002


def scene(radius: float, speed: float):
    """The plate with the hole (module docstring); automata of ``radius`` [m], FE size 2 r in
    the rings; the right edge pulled at ``speed`` [m/s]."""
    from mca_fem.scene import MCASettings, MeshBuilder, Output, Scene, Support, glass

    brittle, elastic = glass(1e-3), glass(None)
    transit = W / elastic.c_p
    geo = MeshBuilder("plate_with_hole", {"W": W, "H": W, "d": D, "h": 3e-3,
                                          "zone_radius": RZ, "layer": LAYER,
                                          "h_zone": 2 * radius})
    return Scene(geo, {"mca_zone": brittle, "handshake": elastic, "domain": elastic},
                 MCASettings(radius=radius, zone="mca_zone", grow=False), end_time=16 * transit,
                 supports=[Support("left"),
                           Support("right", "velocity", [speed, 0.0],
                                   [[0.0, 0.0], [4 * transit, 1.0]])],
                 output=Output(frames=1, energy_every=20, progress=False),
                 name="plate with a hole pulled to failure")


def _field_picture(res):
    """(points (n, 2), triangles (C, 3), von Mises (C,) [Pa]) of an FE solver's end state."""
    from mca_fem.io.plots import cell_von_mises_2d

    fe = res.solver if res.summary["mode"] == "fem" else res.solver.fe
    V = fe.model.V
    x = V.tabulate_dof_coordinates()[:, :2]
    tri = V.dofmap.list
    mat = fe.model.material
    return x, tri, cell_von_mises_2d(x, tri, fe.state.u.x.array.reshape(-1, 2), mat.E, mat.nu)


def _automata(res):
    """(positions (N, 2), damage (N,), radii (N,)) of the automata, or None (mode fem)."""
    if res.summary["mode"] == "fem":
        return None
    mca = res.solver if res.summary["mode"] == "mca" else res.solver.mca
    view = mca.snapshot(("x", "st", "nbr"))
    return view.state.x, view.damage(), view.model.rad


def first_peak(force: np.ndarray, drop: float = 0.1) -> tuple[float, int]:
    """The load (and its record index) before the first drop by more than ``drop`` of the
    load reached so far (once that is 5 % of the largest): the first fracture's strength;
    (nan, -1) when the load never drops."""
    reached = np.maximum.accumulate(force)
    loaded = reached > 0.05 * max(float(force.max()), 1e-300)  # past the start's ripples
    falls = np.flatnonzero(loaded & (force < (1.0 - drop) * reached))
    if falls.size == 0:
        return math.nan, -1
    k = int(np.argmax(force[: falls[0]]))
    return float(force[k]), k


def run_modes(radius: float, speed: float, out: Path) -> dict:
    """Run the scene in the three modes into ``out/<mode>``; returns the figures and the
    arrays for the picture."""
    from mca_fem.runner.api import run

    rows, pictures = [], {}
    for mode in MODES:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the coupled layer warns when the crack reaches it
            res = run(scene(radius, speed), mode, out / mode, progress=False)
        wall = time.perf_counter() - t0
        loads = res.loads
        force = loads["left_force_x"]  # the force the plate exerts on the held edge [N/m]
        pull = loads["right_disp_x"]
        first, at = first_peak(force)
        s = res.summary
        rows.append({"mode": mode, "wall_s": wall, "automata": int(s.get("automata", 0)),
                     "dofs": int(s["dofs"]) if "dofs" in s else 0,
                     "first_peak_N_per_m": first,
                     "pull_at_first_peak_m": float(pull[at]) if at >= 0 else math.nan,
                     "end_reaction_N_per_m": float(force[-1]), "end_pull_m": float(pull[-1]),
                     "broken_pairs": int(s.get("broken_pairs", 0)),
                     "residual_over_input": float(s["residual_over_input"])})
        pictures[mode] = (_field_picture(res) if mode != "mca" else None, _automata(res),
                          pull, force)
    return {"radius_m": radius, "speed_m_per_s": speed, "rows": rows, "pictures": pictures}


def plot(result: dict, path: Path) -> Path:
    """Three end states and the load–pull curves in one PNG."""
    from mca_fem.io.plots import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.3), dpi=110,
                             gridspec_kw={"width_ratios": [1, 1, 1, 1.25]})
    vmax = max(float(np.percentile(p[0][2], 99)) for p in result["pictures"].values()
               if p[0] is not None)
    for ax, mode in zip(axes[:3], MODES):
        field, auto, _, _ = result["pictures"][mode]
        if field is not None:
            x, tri, vm = field
            tp = ax.tripcolor(x[:, 0] * 1e3, x[:, 1] * 1e3, tri, facecolors=vm / 1e6,
                              cmap="viridis", vmin=0, vmax=vmax / 1e6)
        if auto is not None:
            xa, dmg, rad = auto
            ax.scatter(xa[:, 0] * 1e3, xa[:, 1] * 1e3, s=(rad.mean() * 1e3 * 9) ** 2,
                       c=dmg, cmap="Reds", vmin=0, vmax=0.5, linewidths=0)
        ax.set_aspect("equal")
        ax.set_title({"fem": "fem: continuum only (no fracture)", "mca": "mca: all automata",
                      "coupled": "coupled: automata in the ring"}[mode], fontsize=9)
        ax.set_xlabel("x [mm]")
    fig.colorbar(tp, ax=axes[:3], shrink=0.7, label="FE von Mises [MPa] (automata: damage)")
    ax = axes[3]
    for mode in MODES:
        _, _, pull, force = result["pictures"][mode]
        ax.plot(pull * 1e6, force / 1e3, label=mode)
    ax.set_xlabel("pull on 'right' [µm]")
    ax.set_ylabel("reaction on 'left' [kN/m]")
    ax.set_title("load against pull", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.suptitle(f"Plate with a hole pulled to failure, r = {result['radius_m'] * 1e3:g} mm",
                 fontsize=10)
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def write_csv(rows: list[dict], path: Path) -> Path:
    """The rows (dicts) as CSV at ``path`` (:func:`mca_fem.bench.output.write_csv`); returns
    ``path``."""
    from mca_fem.bench.output import write_csv as write

    return write(rows, path)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench modes``."""
    parser.add_argument("--quick", action="store_true", help="coarse automata (CI)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, default=None,
                        help="where modes.png and modes.csv go (default: a temporary folder; "
                             "docs/figures for the documented figure)")


def main(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    radius = 4e-4 if args.quick else 2e-4
    with tempfile.TemporaryDirectory() as tmp:
        result = run_modes(radius, 1.0, Path(tmp))
        out = Path(args.out) if args.out else Path(tmp) / "figures"
        out.mkdir(parents=True, exist_ok=True)
        png = plot(result, out / "modes.png")
        csv = write_csv(result["rows"], out / "modes.csv")
        if args.json:
            print(json.dumps({"radius_m": radius, "rows": result["rows"]}))
            return 0
        print(f"plate with a hole pulled to failure, r = {radius * 1e3:g} mm (one process, "
              f"one thread):")
        for r in result["rows"]:
            first = (f"first fracture at {r['first_peak_N_per_m'] / 1e3:7.1f} kN/m "
                     f"({r['pull_at_first_peak_m'] * 1e6:5.1f} µm)"
                     if math.isfinite(r["first_peak_N_per_m"]) else "no fracture" + " " * 23)
            print(f"  {r['mode']:8s} {r['wall_s']:6.1f} s, {r['automata']:6d} automata, "
                  f"{r['dofs']:6d} dofs: {first}, end {r['end_reaction_N_per_m'] / 1e3:7.1f} "
                  f"kN/m at {r['end_pull_m'] * 1e6:5.1f} µm, {r['broken_pairs']} broken "
                  f"pairs, energy residual {100 * r['residual_over_input']:+.2f} %")
        if args.out:
            print(f"  -> {png}, {csv}")
    return 0
