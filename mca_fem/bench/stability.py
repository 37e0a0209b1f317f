"""``mca-fem bench stability``: stability map of the coupled FEM + MCA scheme.

Scene: the conforming coupled strip of the coupling tests (:mod:`mca_fem.coupling.scenes`;
8 automata rows, r = 0.5 mm, FE | overlap | 6 MCA columns | overlap | FE with 8 FE-only
columns each side, plane strain, steel) with the smooth velocity pulse of the multi-rate
energy test (Gaussian in x at column 4, 4 columns wide, a 0.3 transverse part), stepped by
:class:`mca_fem.coupling.multirate.MultiRateSolver` (FE at Δ, automata at δ = Δ/k; k = 1 is
the common-step :class:`~mca_fem.coupling.CoupledSolver`).

Axes:

* Δt/Δt_crit from 0.1 to 1.2, where Δt_crit(k) = min(Δt_crit,FE, k·Δt_crit,MCA) is the
  computed limit the solvers enforce (unweighted regions, no safety factor): Δ <= Δt_crit,FE
  and δ <= Δt_crit,MCA. For k = 1 the automata bind (Δt_crit,MCA), for k >= 2 the FE does.
* subcycles k = 1 ... 8 (overlap of 4 columns);
* overlap (layer) width 1 ... 7 columns = 0.87 ... 6.1 automaton diameters (column spacing
  √3 r), k = 1 (and k = 2 in the full run). The conforming strip builder only makes
  h_FE = d (FE nodes on every automaton centre), so
* the FE size h/d (1 ... 8) and the layer width in automaton diameters (1 ... 6 d, below the
  coupled mode's minimum of 2 d in the benchmark's explicit unsafe mode) are swept on a second
  scene, the strip of the scenes' ``coupled`` mode (zone and layer from gmsh groups, any FE
  mesh): :mod:`mca_fem.bench.stability_axes` (``axes`` of the plan; rows with ``axis``
  "h_over_d" / "layer" in the CSV, the JSON's ``axes`` entry, panels (d)-(f)).

Steps above the limit are run by building the solver at a permitted step and then setting
Δ and k on it before its ``initialise()`` (the coupled solvers have no ``allow_unsafe``).

Each run lasts the same physical time T (``t_end`` × Δt_crit,MCA; Δ = T / ceil(T / (ratio ·
Δt_crit(k))), so the ratio actually run is at most the nominal one). Criterion: the energy
book E(t) (the solvers' half-step measure) is checked every ``check`` FE steps; a run is
**unstable** when E is non-finite or |E − E0| > E0 at a check, or when a step raises; else
stable. Figures per run: the energy residual max |E − E0|/E0 over the checks (at the failing
check for unstable runs) and, for stable runs, the displacement error at T: the relative L2
norm of (FE dofs, automata displacements) against a k = 1 run at ``ref_ratio`` of the same
layout.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mca_fem.bench import output as O
from mca_fem.bench import stability_axes as AX
from mca_fem.bench.energy_check import GROWTH, advance, displacements  # noqa: F401  (GROWTH)

RADIUS = 5e-4  # automaton radius [m]
ROWS, FE_LEFT, MCA_COLS, FE_RIGHT = 8, 8, 6, 8  # the strip of the coupling energy tests
BASE_LAYER = 4  # overlap width [columns] of the k axis
DEFAULT_OUT = "results/bench/stability"
CRITERION = ("unstable: energy book non-finite or |E - E0| > E0 at a check (every `check` FE "
             "steps), or a step raised; stable: neither within T")


@dataclass(frozen=True)
class Plan:
    """What the map covers; ``t_end`` in units of Δt_crit,MCA."""

    ratios: tuple[float, ...]  # nominal Δt / Δt_crit(k)
    ks: tuple[int, ...]  # subcycles on the k axis (BASE_LAYER)
    layers: tuple[int, ...]  # overlap widths [columns] on the layer axis
    layer_ks: tuple[int, ...]  # subcycles on the layer axis
    t_end: float  # run length T / Δt_crit,MCA
    ref_ratio: float  # Δt / Δt_crit of the k = 1 reference run (error measure)
    check: int = 10  # FE steps between energy checks
    axes: AX.AxisPlan | None = None  # the h/d and layer-width sweeps (None: not run)

    def validate(self) -> None:
        """Clear errors for a plan the strip cannot run."""
        if not self.ratios or any(not (0 < r <= 10) for r in self.ratios):
            raise ValueError(f"ratios must lie in (0, 10], got {self.ratios}")
        if any(int(k) != k or k < 1 for k in self.ks + self.layer_ks):
            raise ValueError(f"subcycles must be integers >= 1, got {self.ks}, {self.layer_ks}")
        if any(int(w) != w or not 1 <= w <= 12 for w in self.layers):
            raise ValueError(f"layer widths must be 1 ... 12 columns, got {self.layers}")
        if not (self.t_end > 0 and 0 < self.ref_ratio <= min(self.ratios) and self.check >= 1):
            raise ValueError("t_end > 0, 0 < ref_ratio <= min(ratios) and check >= 1 needed")


FULL = Plan(ratios=(0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 1.0, 1.02, 1.05, 1.1, 1.2),
            ks=tuple(range(1, 9)), layers=(1, 2, 3, 4, 5, 6, 7), layer_ks=(1, 2),
            t_end=300.0, ref_ratio=0.05, axes=AX.FULL)
QUICK = Plan(ratios=(0.25, 0.5, 0.9, 1.0, 1.05, 1.2), ks=(1, 2, 4, 8), layers=(1, 2, 4, 6),
             layer_ks=(1,), t_end=100.0, ref_ratio=0.1, axes=AX.QUICK)


@dataclass
class Run:
    """One stability run (times [s]; ratios of the computed limits)."""

    layer: int  # overlap width [columns]
    layer_d: float  # overlap width [automaton diameters]
    k: int
    ratio_nominal: float
    ratio: float  # Δ / Δt_crit(k) actually run
    dt: float  # FE step Δ
    dt_fine: float  # automata step δ
    fe_ratio: float  # Δ / Δt_crit,FE
    mca_ratio: float  # δ / Δt_crit,MCA
    binding: str  # "FE" or "MCA": which limit Δt_crit(k) is
    steps_planned: int
    steps: int  # FE steps done
    status: str  # "stable" | "unstable"
    energy_residual: float
    energy_end: float  # (E(T) - E0) / E0 (stable runs)
    error: float = math.nan  # displacement error at T vs the reference
    note: str = ""
    seconds: float = 0.0
    u: np.ndarray | None = field(default=None, repr=False)  # final displacements (not saved)

    def row(self) -> dict:
        d = asdict(self)
        d.pop("u")
        return d


def layout(layer: int):
    """The strip with an overlap of ``layer`` columns."""
    from mca_fem.coupling.scenes import StripLayout

    return StripLayout(radius=RADIUS, rows=ROWS, fe_left=FE_LEFT, layer=int(layer), mca=MCA_COLS,
                       fe_right=FE_RIGHT)


def _regions(lay):
    """Unweighted FE and MCA solvers of the strip and their Δt_crit [s] (FE, MCA)."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.coupling.scenes import strip_fe_mesh, strip_mca_model
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.materials import STEEL
    from mca_fem.mca.solver import MCASolver
    from mca_fem.mca.time_step import model_critical_time_step

    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(lay), STEEL, plane="strain"))
    model = strip_mca_model(lay, STEEL)
    # the strip's own limit (its eigen-solve), not the lattice's bulk one below it (up to 3 %
    # lower with free faces): the map measures how sharp the computed limit is
    mca = MCASolver(model, dt_crit=model_critical_time_step(model, method="eigen"))
    return fe, mca, float(fe.dt_crit), float(mca.dt_crit)


def limits(lay) -> tuple[float, float]:
    """(Δt_crit,FE, Δt_crit,MCA) [s] of the unweighted regions of ``lay``."""
    return _regions(lay)[2:]


def pulse_solver(lay, k: int, dt: float):
    """:class:`MultiRateSolver` of the strip with the velocity pulse, FE step ``dt`` [s] and k
    substeps, allowed above the computed limit: built at a permitted step (half the smaller
    limit, k = 1), then given Δ and k before ``initialise()`` (which re-derives both regions'
    steps and forces from them). Returns (solver, Δt_crit,FE, Δt_crit,MCA)."""
    from mca_fem.coupling.multirate import MultiRateSolver

    fe, mca, fe_crit, mca_crit = _regions(lay)
    s = MultiRateSolver.create(fe, mca, lay.zone(), k=1, dt=0.5 * min(fe_crit, mca_crit),
                               inline_axis=0)
    s.k, s.dt = int(k), float(dt)
    X = fe.model.V.tabulate_dof_coordinates()[:, :2]
    bump = np.exp(-(((X[:, 0] - lay.x(4)) / (4 * lay.dx)) ** 2))
    v = np.zeros_like(X)
    v[:, 0] = bump
    v[:, 1] = 0.3 * bump * np.sin(X[:, 1] / lay.height * np.pi)
    fe.state.v.x.array[:] = v.ravel()
    s.initialise()
    return s, fe_crit, mca_crit


def run_case(layer: int, k: int, ratio: float, t_end: float, check: int = 10,
             lims: tuple[float, float] | None = None) -> Run:
    """One run: ``ratio`` × Δt_crit(k), k substeps, for T = ``t_end`` × Δt_crit,MCA."""
    t0 = time.perf_counter()
    lay = layout(layer)
    fe_crit, mca_crit = lims or limits(lay)
    lim = min(fe_crit, k * mca_crit)
    T = t_end * mca_crit
    steps = max(1, int(math.ceil(T / (ratio * lim) * (1 - 1e-12))))
    dt = T / steps
    s, fe_crit, mca_crit = pulse_solver(lay, k, dt)
    status, done, res, note = advance(s, steps, check)
    e_end = math.nan
    u = None
    if status == "stable":
        e_end = (float(s.energies()["total"]) - float(s.e0)) / float(s.e0)
        u = displacements(s)
    return Run(layer=layer, layer_d=layer * math.sqrt(3) / 2, k=k, ratio_nominal=ratio,
               ratio=dt / lim, dt=dt, dt_fine=dt / k, fe_ratio=dt / fe_crit,
               mca_ratio=dt / k / mca_crit, binding="FE" if fe_crit <= k * mca_crit else "MCA",
               steps_planned=steps, steps=done, status=status, energy_residual=res,
               energy_end=e_end, note=note, seconds=time.perf_counter() - t0, u=u)


def _error(run: Run, ref: Run) -> float:
    if run.u is None or ref.u is None:
        return math.nan
    return float(np.linalg.norm(run.u - ref.u) / np.linalg.norm(ref.u))


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def cases(plan: Plan) -> list[tuple[int, int, float]]:
    """The (layer, k, ratio) runs of a plan: the k axis at BASE_LAYER, the layer axis at
    ``layer_ks``; each once."""
    out = [(BASE_LAYER, k, r) for k in plan.ks for r in plan.ratios]
    out += [(w, k, r) for k in plan.layer_ks for w in plan.layers for r in plan.ratios]
    return list(dict.fromkeys(out))


def collect(plan: Plan = FULL, quick: bool = False, quiet: bool = False) -> dict:
    """Run every case of ``plan`` and the references; returns the ``--json`` object."""
    plan.validate()
    t0 = time.perf_counter()
    todo = cases(plan)
    lims = {w: limits(layout(w)) for w in sorted({c[0] for c in todo})}
    refs = {w: run_case(w, 1, plan.ref_ratio, plan.t_end, plan.check, lims[w]) for w in lims}
    for w, ref in refs.items():
        if ref.status != "stable":
            raise RuntimeError(f"the reference run (layer {w}, k = 1, {plan.ref_ratio} Δt_crit) "
                               f"is not stable: {ref.note}")
    runs = []
    for i, (w, k, r) in enumerate(todo):
        run = run_case(w, k, r, plan.t_end, plan.check, lims[w])
        run.error = _error(run, refs[w])
        runs.append(run)
        _log(f"  [{i + 1}/{len(todo)}] layer {w}, k = {k}, Δt/Δt_crit = {run.ratio:.3f}: "
             f"{run.status}, residual {run.energy_residual:.2e}, error {run.error:.2e} "
             f"({run.steps} steps, {run.seconds:.1f} s)", quiet)
    res = {"quick": quick, "plan": asdict(plan), "criterion": CRITERION,
           "fe_over_d": 1.0, "base_layer": BASE_LAYER,
           "dt_crit": {str(w): {"fe": v[0], "mca": v[1]} for w, v in lims.items()},
           "references": [refs[w].row() for w in refs], "runs": [r.row() for r in runs],
           "largest_stable": largest_stable(runs)}
    if plan.axes is not None:
        _log("  the h/d and layer-width axes (gmsh-group strip of the coupled mode)", quiet)
        res["axes"] = AX.collect(plan.axes, quiet)
    res["wall_s"] = time.perf_counter() - t0
    return res


def csv_rows(res: dict) -> list[dict]:
    """The CSV rows: the strip map's runs (``axis`` "strip", h/d = 1) and the axes' runs."""
    rows = [{"axis": "strip", "h_over_d": 1.0, **r} for r in res["runs"]]
    return rows + list(res.get("axes", {}).get("runs", []))


def largest_stable(runs: list[Run]) -> dict[str, float | None]:
    """Per (layer, k): the largest ratio run stable below the smallest unstable one."""
    out: dict[str, float | None] = {}
    for key in sorted({(r.layer, r.k) for r in runs}):
        mine = sorted((r for r in runs if (r.layer, r.k) == key), key=lambda r: r.ratio)
        first_bad = next((r.ratio for r in mine if r.status != "stable"), math.inf)
        ok = [r.ratio for r in mine if r.status == "stable" and r.ratio < first_bad]
        out[f"layer{key[0]}_k{key[1]}"] = max(ok) if ok else None
    return out


# --------------------------------------------------------------------------- output


def _grid(runs: list[dict], rows_key: str, rows: list, fixed: dict, fmt) -> list[str]:
    ratios = sorted({r["ratio_nominal"] for r in runs})
    lines = [f"{rows_key:>6} | " + " ".join(f"{x:>8.2f}" for x in ratios)]
    for v in rows:
        cells = []
        for x in ratios:
            hit = [r for r in runs if r[rows_key] == v and r["ratio_nominal"] == x
                   and all(r[a] == b for a, b in fixed.items())]
            cells.append(f"{fmt(hit[0]) if hit else '':>8}")
        lines.append(f"{v:>6} | " + " ".join(cells))
    return lines


def _cell_residual(r: dict) -> str:
    return f"{r['energy_residual']:.0e}" if r["status"] == "stable" else f"X@{r['steps']}"


def _cell_error(r: dict) -> str:
    return f"{r['error']:.0e}" if r["status"] == "stable" else "X"


def print_report(res: dict) -> None:
    """Printed tables: status and energy residual, then displacement error, per axis."""
    runs, p = res["runs"], res["plan"]
    print(f"mca-fem bench stability{' --quick' if res['quick'] else ''}: coupled strip "
          f"(h_FE = d), T = {p['t_end']:g} Δt_crit,MCA, {len(runs)} runs, "
          f"{res['wall_s']:.0f} s")
    print(f"criterion: {res['criterion']}")
    print("Δt_crit(k) = min(Δt_crit,FE, k Δt_crit,MCA); " + "; ".join(
        f"layer {w}: FE {v['fe']:.4g} s, MCA {v['mca']:.4g} s" for w, v in res["dt_crit"].items()))
    for title, fmt in (("energy residual max|E-E0|/E0 (X@n: unstable at FE step n)",
                        _cell_residual),
                       ("displacement error at T vs k = 1 at "
                        f"{p['ref_ratio']} Δt_crit", _cell_error)):
        print(f"\n{title}; k axis, overlap {res['base_layer']} columns; columns Δt/Δt_crit")
        print("\n".join(_grid(runs, "k", list(p["ks"]), {"layer": res["base_layer"]}, fmt)))
        for k in p["layer_ks"]:
            print(f"same, overlap axis [columns; x0.866 = diameters], k = {k}")
            print("\n".join(_grid(runs, "layer", list(p["layers"]), {"k": k}, fmt)))
    print("\nlargest stable Δt/Δt_crit: " + ", ".join(
        f"{k} {v:.3f}" if v is not None else f"{k} none" for k, v in
        res["largest_stable"].items()))
    if "axes" in res:
        AX.print_axes(res["axes"])


def plot(res: dict, path: Path) -> Path:
    """Map figure: (a) k × ratio, (b) overlap width × ratio (each k of the layer axis side by
    side), marker o stable / x unstable, colour log10 energy residual; (c) displacement
    error of the stable runs against the ratio; with the axes a second row (d)-(f)
    (:func:`mca_fem.bench.stability_axes.plot_axes`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    runs, p = res["runs"], res["plan"]
    norm = LogNorm(vmin=1e-7, vmax=1e1)
    rows = 2 if "axes" in res else 1
    fig, grid = plt.subplots(rows, 3, figsize=(15.5, 4.8 * rows), layout="constrained",
                             squeeze=False)
    ax_k, ax_w, ax_e = grid[0]
    sc = None

    def scatter(ax, sel, y, dy=0.0):
        nonlocal sc
        for stable, marker in ((True, "o"), (False, "X")):
            pts = [r for r in sel if (r["status"] == "stable") == stable]
            if pts:
                c = [min(max(r["energy_residual"], 1e-7), 1e1)
                     if math.isfinite(r["energy_residual"]) else 1e1 for r in pts]
                sc = ax.scatter([r["ratio_nominal"] for r in pts], [y(r) + dy for r in pts],
                                c=c, norm=norm, cmap="viridis", marker=marker, s=38,
                                edgecolors="k", linewidths=0.4)

    scatter(ax_k, [r for r in runs if r["layer"] == res["base_layer"] and r["k"] in p["ks"]],
            lambda r: r["k"])
    ax_k.set_ylabel("subcycles k")
    ax_k.set_yticks(list(p["ks"]))
    ax_k.set_title(f"(a) overlap {res['base_layer']} columns "
                   f"({res['base_layer'] * math.sqrt(3) / 2:.2f} d)", fontsize=9)
    n_k = len(p["layer_ks"])
    shifts = list(np.linspace(-0.12, 0.12, n_k)) if n_k > 1 else [0.0]
    for k, dy in zip(p["layer_ks"], shifts):
        scatter(ax_w, [r for r in runs if r["k"] == k and r["layer"] in p["layers"]],
                lambda r: r["layer_d"], dy)
    widths = sorted({w * math.sqrt(3) / 2 for w in p["layers"]})
    ax_w.set_yticks(widths, [f"{w:.2f}" for w in widths])
    ax_w.set_ylabel("overlap width [automaton diameters d]")
    ks = ", ".join(f"k = {k}" + (f" (y {dy:+.2f})" if n_k > 1 else "")
                   for k, dy in zip(p["layer_ks"], shifts))
    ax_w.set_title(f"(b) overlap width, conforming strip (h_FE = d); {ks}", fontsize=9)
    for ax in (ax_k, ax_w):
        ax.axvline(1.0, color="r", lw=0.8, ls="--")
        ax.set_xlabel("Δt / Δt_crit(k)")
        ax.grid(True, lw=0.3)
    ax_k.scatter([], [], marker="o", c="w", edgecolors="k", label="stable")
    ax_k.scatter([], [], marker="X", c="w", edgecolors="k", label="unstable")
    ax_k.legend(fontsize=7, loc="upper left")
    if sc is not None:
        fig.colorbar(sc, ax=ax_w, label="energy residual max|E − E0| / E0")
    for k in p["ks"]:
        sel = sorted((r for r in runs if r["layer"] == res["base_layer"] and r["k"] == k
                      and r["status"] == "stable" and r["error"] > 0), key=lambda r: r["ratio"])
        if sel:
            ax_e.loglog([r["ratio"] for r in sel], [r["error"] for r in sel], "o-", ms=3,
                        label=f"k = {k}")
    ax_e.set_xlabel("Δt / Δt_crit(k)")
    ax_e.set_ylabel(f"displacement error at T (vs k = 1 at {p['ref_ratio']} Δt_crit)")
    ax_e.set_title("(c) stable runs of (a)", fontsize=9)
    ax_e.grid(True, which="major", lw=0.3)
    ax_e.legend(fontsize=7, ncol=2)
    if "axes" in res:
        sc2 = AX.plot_axes(res["axes"], grid[1], norm)
        if sc2 is not None:
            fig.colorbar(sc2, ax=grid[1][1], label="energy residual max|E − E0| / E0")
    fig.suptitle("mca-fem bench stability" + (" --quick" if res["quick"] else "")
                 + f": coupled strip with a velocity pulse, T = {p['t_end']:g} Δt_crit,MCA; "
                 "Δt_crit(k) = min(Δt_crit,FE, k Δt_crit,MCA)"
                 + ("\n(a)-(c) conforming strip; (d)-(f) the coupled mode's gmsh-group strip, "
                    f"T = {res['axes']['plan']['t_end']:g} Δt_crit,MCA" if "axes" in res else ""),
                 fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench stability``."""
    parser.add_argument("--quick", action="store_true", help="a coarse map (CI: <= 60 s)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (progress goes to stderr)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                        help=f"folder of stability_map.csv/.png (default {DEFAULT_OUT})")
    parser.add_argument("--docs", action="store_true",
                        help="also copy the figure and the CSV to docs/figures (full runs only)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem bench stability``; returns the exit code."""
    import numba

    O.check_docs_option(args.quick, args.docs)
    out = O.out_dir(args.out)
    numba.set_num_threads(1)
    res = collect(QUICK if args.quick else FULL, args.quick)
    csv = O.write_csv(csv_rows(res), out / "stability_map.csv")
    return O.finish(res, args, csv, Path(plot(res, out / "stability_map.png")), print_report)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    sys.exit(main(p.parse_args()))
