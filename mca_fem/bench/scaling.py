"""``mca-fem bench scaling``: time per step and peak memory against problem size.

Kinds (one thread, each size measured in its own fresh subprocess):

* ``mca2d``: the 2D hexagonal bench lattice of ``mca-fem bench mca`` (full law, the strain
  criterion evaluated on every pair, contact search), N automata;
* ``mca3d``: the 3D FCC bench cube, N automata;
* ``fe2d`` / ``fe3d``: the explicit FE step of ``mca-fem bench fem`` (P1 on a structured unit
  square / cube, stored-K mat-vec, lumped mass), N unrolled dofs;
* ``coupled``: the conforming coupled strip of ``mca-fem bench coupling`` (common step), N =
  automata + FE nodes.

Figures: seconds per step (best of five blocks of about ``BLOCK_S`` each, after warm steps;
the CPU time of the one-threaded process, which leaves out the waits for a core on a shared
machine, and the wall time beside it), the least-squares slope of log(CPU time per step)
against log N (linear cost: 1; the target band 0.9-1.1 is printed, not asserted) and memory as
the slope of peak RSS against N [bytes per automaton, per dof]. The MCA children step with dt
taken from a small lattice of the same kind (no eigen-solve: the figure is the stepping
memory); the FE and coupled children's peaks include their set-up (stiffness assembly, the
Δt_crit eigen-solves).

Peak RSS is ``VmHWM`` (``/proc/self/status``), reset after the imports and a warm-up on a tiny
model, so that the peak is the model's and not the loading's. ``ru_maxrss`` is recorded beside
it: it cannot be reset, and a child spawned by a large parent starts with the parent's RSS in
it (Linux keeps the pre-exec high-water mark), so it is not used for the slopes.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mca_fem.bench import output as O
from mca_fem.bench.children import reset_peak_rss, run_child

BLOCK_S = {False: 0.3, True: 0.05}  # minimum wall time of one timed block [s]
BLOCKS = 5  # timed blocks per size (the best is kept: shared machines)
TARGET_SLOPE = (0.9, 1.1)
TARGET_BYTES_PER_AUTOMATON_3D = 1500.0
DEFAULT_OUT = "results/bench/scaling"
CHILD_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
             "MALLOC_MMAP_THRESHOLD_": "131072"}  # large arrays freed back to the OS


@dataclass(frozen=True)
class Kind:
    """One scaling series: a size parameter per run (lattice cells, mesh cells per side, strip
    rows), what N counts, and the sizes of the full and the quick runs."""

    key: str
    label: str
    unit: str  # what N counts (per-unit memory figure)
    full: tuple[int, ...]
    quick: tuple[int, ...]


KINDS = {k.key: k for k in (
    # 2D hex: about 2 c^2 automata: 1,861 ... 353,641 (2.28 decades); quick 221 ... 7,321
    Kind("mca2d", "MCA 2D hex lattice", "automaton", (30, 60, 100, 150, 220, 300, 420),
         (10, 30, 60)),
    # 3D FCC: 4 c^3 automata: 864 ... 157,216 (2.26 decades); quick 108 ... 4,000
    Kind("mca3d", "MCA 3D FCC cube", "automaton", (6, 9, 13, 19, 27, 34), (3, 6, 10)),
    # 2D P1: 2 (n+1)^2 dofs: 3,362 ... 407,682 (2.08 decades); quick 162 ... 7,442
    Kind("fe2d", "FE 2D P1 (plane strain)", "dof", (40, 80, 160, 240, 320, 450), (8, 30, 60)),
    # 3D P1: 3 (n+1)^3 dofs: 2,187 ... 397,953 (2.26 decades); quick 192 ... 10,125
    Kind("fe3d", "FE 3D P1", "dof", (8, 13, 20, 30, 40, 50), (3, 8, 14)),
    # strip of r rows, 2.5 r columns per piece: N = 632 ... about 65,000 (2.0 decades);
    # quick 196 ... 4,776
    Kind("coupled", "coupled strip (common step)", "automaton+node", (8, 16, 32, 56, 80),
         (4, 8, 24)),
)}


# --------------------------------------------------------------------------- child side


def _vm_field(name: str) -> int | None:
    """A ``/proc/self/status`` memory field [B], or None where unavailable."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(name + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _ru_maxrss() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def _per_step(step, block_s: float) -> tuple[float, float, int]:
    """Seconds per step of ``step(n)``, best over BLOCKS blocks of about block_s each:
    (wall, CPU time of this process, n). One thread: the CPU time leaves out the time the
    process waited for a core on a shared machine."""
    step(2)
    t0 = time.perf_counter()
    step(1)
    one = max(time.perf_counter() - t0, 1e-7)
    n = max(1, int(math.ceil(block_s / one)))
    wall = cpu = math.inf
    for _ in range(BLOCKS):
        t0, c0 = time.perf_counter(), time.process_time()
        step(n)
        wall = min(wall, (time.perf_counter() - t0) / n)
        cpu = min(cpu, (time.process_time() - c0) / n)
    return wall, cpu, n


@functools.lru_cache(maxsize=None)
def _lattice_limit(dim: int) -> float:
    """Δt_crit [s] of a small bench lattice of ``dim`` (computed once per process, in the
    warm-up: its eigen-solve and imports stay out of the measured peak)."""
    from mca_fem.bench.lattice import STARTUP_CELLS, bench_model
    from mca_fem.mca.solver import model_critical_time_step

    return model_critical_time_step(bench_model(dim, STARTUP_CELLS[dim]))


def _mca_solver(dim: int, cells: int):
    """The bench lattice stepping at the default safety times a small same-lattice model's
    Δt_crit (the big model's eigen-solve is skipped: its memory is not stepping memory)."""
    from mca_fem.bench.lattice import bench_model, excite
    from mca_fem.mca.solver import MCASolver

    class KnownLimit(MCASolver):
        """MCASolver with a given Δt_crit [s] instead of its eigen-solve (dt left to the
        default safety: an explicit dt would assemble K for its Gershgorin check)."""

        def __init__(self, model, dt_crit: float):
            self._known = float(dt_crit)
            super().__init__(model)

        @property
        def dt_crit(self) -> float:
            return self._known

    solver = KnownLimit(bench_model(dim, cells), _lattice_limit(dim))
    excite(solver)
    return solver, {"automata": solver.model.n, "dofs": 0, "n": solver.model.n}


def _fe_solver(dim: int, n: int):
    from mca_fem.bench.fem import wave_solver

    solver = wave_solver(dim, n)
    ndofs = int(solver.state.u.x.array.size)
    return solver, {"automata": 0, "dofs": ndofs, "n": ndofs}


def _coupled_solver(rows: int, _unused: int = 0):
    """The coupled strip of ``bench coupling`` with ``rows`` rows and 2.5 rows of columns per
    piece (FE left, MCA, FE right), overlaps of 4 columns, with a small velocity pulse."""
    import numpy as np

    from mca_fem.coupling import CoupledSolver
    from mca_fem.coupling.scenes import StripLayout, strip_fe_mesh, strip_mca_model
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.materials import STEEL
    from mca_fem.mca.solver import MCASolver

    cols = max(5, int(round(2.5 * rows)))
    lay = StripLayout(radius=1e-3, rows=rows, fe_left=cols, layer=4, mca=cols, fe_right=cols)
    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(lay), STEEL, plane="strain"))
    cs = CoupledSolver.create(fe, MCASolver(strip_mca_model(lay, STEEL)), lay.zone(),
                              inline_axis=0, record=False)
    x = fe.model.V.tabulate_dof_coordinates()[:, 0]
    v = np.zeros_like(fe.state.v.x.array)
    v[0::2] = 1e-3 * np.exp(-(((x - lay.x(cols // 2)) / (4 * lay.dx)) ** 2))
    fe.set_initial(v0=v)
    cs.initialise()
    nodes = int(fe.state.u.x.array.size) // 2
    return cs, {"automata": cs.mca.model.n, "dofs": 2 * nodes, "n": cs.mca.model.n + nodes}


def _build(kind: str, size: int):
    if kind == "mca2d":
        return _mca_solver(2, size)
    if kind == "mca3d":
        return _mca_solver(3, size)
    if kind in ("fe2d", "fe3d"):
        return _fe_solver(int(kind[2]), size)
    if kind == "coupled":
        return _coupled_solver(size)
    raise ValueError(f"unknown kind {kind!r}; one of {sorted(KINDS)}")


def _warm(kind: str) -> None:
    """Load the kernels and forms of ``kind`` on a tiny model (not measured)."""
    tiny = {"mca2d": 10, "mca3d": 3, "fe2d": 4, "fe3d": 2, "coupled": 4}[kind]
    solver, _ = _build(kind, tiny)
    solver.step(3)


def child(kind: str, size: int, quick: bool) -> dict:
    """Subprocess body: warm up, reset the peak-RSS mark, build the model of ``size``, time
    its step; returns the figures (one JSON line on stdout in ``--child`` mode)."""
    if kind != "mca2d" and kind != "mca3d":
        import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numba

    numba.set_num_threads(1)
    _warm(kind)
    reset_peak_rss()
    base = _vm_field("VmRSS") or 0
    t0 = time.perf_counter()
    solver, counts = _build(kind, size)
    build_s = time.perf_counter() - t0
    wall_s, cpu_s, steps = _per_step(solver.step, BLOCK_S[quick])
    peak = _vm_field("VmHWM") or _ru_maxrss()
    return {"kind": kind, "size": size, **counts, "step_s": cpu_s, "wall_step_s": wall_s,
            "steps_per_block": steps,
            "peak_rss": peak, "base_rss": base, "ru_maxrss": _ru_maxrss(), "build_s": build_s}


# --------------------------------------------------------------------------- parent side


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def measure_kind(kind: Kind, sizes: tuple[int, ...], quick: bool, quiet: bool) -> dict:
    """Run one child per size of ``kind``; returns the rows and the fitted slopes."""
    env = {**os.environ, **CHILD_ENV}
    rows = []
    for size in sizes:
        argv = ["-m", "mca_fem.bench.scaling", "--child", kind.key, str(size)]
        r = run_child(argv + (["--quick"] if quick else []), env, timeout=900.0)
        rows.append(r)
        _log(f"  {kind.key} size {size}: N = {r['n']:,}, {1e3 * r['step_s']:.4g} ms/step CPU "
             f"({1e3 * r['wall_step_s']:.4g} wall), "
             f"peak {r['peak_rss'] / 2**20:.1f} MB (build {r['build_s']:.1f} s)", quiet)
    n = [float(r["n"]) for r in rows]
    return {"label": kind.label, "unit": kind.unit, "rows": rows,
            "slope": O.loglog_slope(n, [r["step_s"] for r in rows]),
            "slope_upper": O.loglog_slope(n[-3:], [r["step_s"] for r in rows[-3:]]),
            "slope_wall": O.loglog_slope(n, [r["wall_step_s"] for r in rows]),
            "bytes_per_unit": O.linear_slope(n, [float(r["peak_rss"]) for r in rows]),
            "decades": math.log10(max(n) / min(n)) if min(n) > 0 else math.nan}


def collect(kinds: list[str] | None = None, quick: bool = False, quiet: bool = False,
            sizes: dict[str, tuple[int, ...]] | None = None) -> dict:
    """Measure every kind (default all); ``sizes`` overrides a kind's size list. Returns the
    ``--json`` object (without file paths)."""
    keys = list(KINDS) if kinds is None else kinds
    bad = [k for k in keys if k not in KINDS]
    if bad:
        raise ValueError(f"unknown kinds {bad}; choose from {list(KINDS)}")
    t0 = time.perf_counter()
    res: dict = {"quick": quick, "threads": 1, "load_average_start": os.getloadavg()[0],
                 "target_slope": list(TARGET_SLOPE), "cases": {}}
    for key in keys:
        kind = KINDS[key]
        chosen = (sizes or {}).get(key) or (kind.quick if quick else kind.full)
        if len(chosen) < 2:
            raise ValueError(f"{key}: at least two sizes are needed for a slope, got {chosen}")
        _log(f"{kind.label}:", quiet)
        res["cases"][key] = measure_kind(kind, tuple(chosen), quick, quiet)
    c = res["cases"]
    res["slopes"] = {k: v["slope"] for k, v in c.items()}
    for key, name in (("mca2d", "bytes_per_automaton_2d"), ("mca3d", "bytes_per_automaton_3d"),
                      ("fe2d", "bytes_per_dof_2d"), ("fe3d", "bytes_per_dof_3d"),
                      ("coupled", "bytes_per_unit_coupled")):
        if key in c:
            res[name] = c[key]["bytes_per_unit"]
    res["load_average_end"] = os.getloadavg()[0]
    res["wall_s"] = time.perf_counter() - t0
    return res


# --------------------------------------------------------------------------- output


def csv_rows(res: dict) -> list[dict]:
    """One flat row per measured size."""
    out = []
    for key, case in res["cases"].items():
        for r in case["rows"]:
            out.append({"kind": key, "size": r["size"], "n": r["n"], "unit": case["unit"],
                        "automata": r["automata"], "dofs": r["dofs"], "cpu_step_s": r["step_s"],
                        "wall_step_s": r["wall_step_s"],
                        "ns_per_unit_step": 1e9 * r["step_s"] / r["n"],
                        "peak_rss_B": r["peak_rss"], "base_rss_B": r["base_rss"],
                        "ru_maxrss_B": r["ru_maxrss"], "build_s": r["build_s"]})
    return out


def plot(res: dict, path: Path) -> Path:
    """Log-log figure: time per step and peak RSS above the post-warm-up RSS against N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11.0, 4.4))
    for key, case in res["cases"].items():
        n = np.array([r["n"] for r in case["rows"]], float)
        t = np.array([r["step_s"] for r in case["rows"]])
        mem = np.array([r["peak_rss"] - r["base_rss"] for r in case["rows"]], float)
        line, = ax_t.loglog(n, t, "o-", label=f"{case['label']}: slope {case['slope']:.2f}")
        ax_m.loglog(n, np.maximum(mem, 1e4) / 2**20, "s-", color=line.get_color(),
                    label=f"{case['label']}: {case['bytes_per_unit']:,.0f} B/{case['unit']}")
    ref = np.array([1e3, 1e6])
    ax_t.loglog(ref, 2e-8 * ref, "k:", lw=0.8, label="slope 1")
    ax_t.set_xlabel("N (automata, dofs, automata + nodes)")
    ax_t.set_ylabel("CPU time per step [s], one thread")
    ax_m.set_xlabel("N")
    ax_m.set_ylabel("peak RSS above the warm-up RSS [MB]")
    for ax in (ax_t, ax_m):
        ax.legend(fontsize=7)
        ax.grid(True, which="major", lw=0.3)
    title = "mca-fem bench scaling" + (" --quick" if res["quick"] else "")
    fig.suptitle(f"{title} (one thread, each size a fresh process)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _band(slope: float) -> str:
    lo, hi = TARGET_SLOPE
    if not math.isfinite(slope):
        return "[no fit]"
    return f"[target {lo}-{hi}: {'met' if lo <= slope <= hi else 'NOT met'}]"


def print_report(res: dict) -> None:
    """Table of every size and the fitted slopes, with the targets beside them."""
    print(f"mca-fem bench scaling{' --quick' if res['quick'] else ''}: one thread, each size "
          f"a fresh process (load {res['load_average_start']:.1f} -> "
          f"{res['load_average_end']:.1f}, {os.cpu_count()} cores, {res['wall_s']:.0f} s)")
    print(f"{'kind':>8} {'size':>5} {'N':>9} {'CPU ms/step':>11} {'wall':>9} {'ns/N/step':>10} "
          f"{'peak MB':>8} {'build s':>7}")
    for key, case in res["cases"].items():
        for r in case["rows"]:
            print(f"{key:>8} {r['size']:>5} {r['n']:>9,} {1e3 * r['step_s']:>11.4g} "
                  f"{1e3 * r['wall_step_s']:>9.4g} {1e9 * r['step_s'] / r['n']:>10.1f} "
                  f"{r['peak_rss'] / 2**20:>8.1f} {r['build_s']:>7.2f}")
    print("CPU time per step ~ N^slope (least squares over all sizes; over the largest three, "
          "and of the wall time, in brackets)")
    for key, case in res["cases"].items():
        mem = case["bytes_per_unit"]
        tgt = ""
        if key == "mca3d":
            ok = mem <= TARGET_BYTES_PER_AUTOMATON_3D
            tgt = f" [target <= {TARGET_BYTES_PER_AUTOMATON_3D:.0f}: {'met' if ok else 'NOT met'}]"
        print(f"  {case['label']:<30} slope {case['slope']:.3f} (largest "
              f"{case['slope_upper']:.3f}, wall {case['slope_wall']:.3f}) over "
              f"{case['decades']:.2f} decades {_band(case['slope'])}; memory "
              f"{mem:,.0f} B per {case['unit']}{tgt}")


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench scaling``."""
    parser.add_argument("--quick", action="store_true",
                        help="small sizes (CI: <= 60 s); the slopes then include fixed costs")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (progress goes to stderr)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                        help=f"folder of scaling.csv and scaling.png (default {DEFAULT_OUT})")
    parser.add_argument("--kinds", nargs="+", choices=list(KINDS), default=None,
                        help="measure only these series (default all)")
    parser.add_argument("--docs", action="store_true",
                        help="also copy the figure and the CSV to docs/figures (full runs only)")
    parser.add_argument("--child", nargs=2, metavar=("KIND", "SIZE"), help=argparse.SUPPRESS)


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem bench scaling``; returns the exit code."""
    if getattr(args, "child", None):
        kind, size = args.child
        print(json.dumps(child(kind, int(size), bool(args.quick))))
        return 0
    O.check_docs_option(args.quick, args.docs)
    out = O.out_dir(args.out)
    res = collect(args.kinds, args.quick, quiet=False)
    csv = O.write_csv(csv_rows(res), out / "scaling.csv")
    return O.finish(res, args, csv, Path(plot(res, out / "scaling.png")), print_report)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    sys.exit(main(p.parse_args()))
