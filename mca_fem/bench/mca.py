"""``mca-fem bench mca``: throughput, memory, JIT and start-up of the MCA kernels.

Cases (the full law: nu = 0.3, rotations, tangential tractions, moments with the default
c_moment, the strain fracture criterion evaluated on every pair (``eps_crit = 1`` so nothing
breaks), the contact search, ``solver.energies()`` every 100 steps, float64):

* 2D: the hexagonal bonded lattice of the LAMMPS anchor (200 x 200 cells: 80,401 automata,
  240,000 pairs), 1,000 steps;
* 3D: FCC cubes of 11^3 conventional cells (5,324 automata, half-open so 4 per cell), 1,000
  steps, and of 30^3 cells (108,000 automata), 200 steps.

Figures: automaton-steps/s on one thread and on all threads (``numba.set_num_threads``); the
``dt_crit`` set-up (sparse eigen-solve in ``MCASolver(model)``) timed apart; memory per automaton
as the slope of peak RSS against N over fresh subprocesses, for a whole run (set-up with the
eigen-solve, then stepping) and for stepping alone; JIT time (a fresh process with an empty
``NUMBA_CACHE_DIR`` minus one with a warm cache, each timed from process start to the first
step done); warm start-up (``--startup-only``); LAMMPS BPM on the same 2D lattice when the
``lammps`` package is importable (:mod:`mca_fem.bench.lammps_peer`): one run of each bond style,
then bpm/spring alternated with ours in rounds (:func:`peer_rounds`: the medians of the
per-round wall- and CPU-time ratios; the CPU one is the target's). Targets are printed beside
the figures, not asserted. ``--quick`` shrinks everything (CI, <= ~60 s on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass

from mca_fem.bench.children import peak_rss, reset_peak_rss, run_child
from mca_fem.bench.lattice import (  # noqa: F401  (RADIUS, bench_material: re-exported)
    RADIUS, STARTUP_CELLS, bench_material, bench_model, excite)

_T_IMPORT = time.perf_counter()

ENERGY_EVERY = 100  # steps between energy books (the output cadence)
WARM_STEPS = 5  # untimed steps before timing (kernels loaded, contact search done)
TARGETS = {
    "ratio_bpm_rotational": 1.5,  # 2D, one thread, ours / LAMMPS bpm/rotational
    "ratio_bpm_spring": 0.5,  # 2D, one thread, ours / LAMMPS bpm/spring
    "automaton_steps_per_s_3d": 1.8e6,  # 5,324 cube, one thread
    "speedup": 1.7,  # all threads (2) over one
    "bytes_per_automaton_3d": 1500.0,
    "cached_start_s": 5.0,
}


@dataclass(frozen=True)
class Case:
    """One throughput case: a lattice size and a step count."""

    key: str  # JSON key suffix: "" (2D), "_3d", "_3d_large"
    dim: int
    cells: int  # 2D: LAMMPS hex cells per side; 3D: FCC conventional cubes per side
    steps: int


FULL = [Case("", 2, 200, 1000), Case("_3d", 3, 11, 1000), Case("_3d_large", 3, 30, 200)]
QUICK = [Case("", 2, 40, 200), Case("_3d", 3, 6, 200)]  # the large cube: same code path
MEMORY_CELLS = {False: {2: (50, 100, 150), 3: (12, 18, 24)}, True: {2: (30, 60), 3: (6, 12)}}
BUDGET_S = {False: 90.0, True: 3.0}  # wall-time cap of one timing run [s]
PEER_ROUNDS = {False: 5, True: 3}  # rounds of ours alternated with LAMMPS bpm/spring


# --------------------------------------------------------------------------- measurements


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def time_steps(solver, steps: int, budget_s: float) -> dict:
    """Step ``steps`` times (after WARM_STEPS untimed), booking energies every ENERGY_EVERY;
    returns automaton-steps/s over the timed steps and over the fastest block of steps.

    Timing stops early, after the block that passes ``budget_s`` of wall time (a shared,
    oversubscribed machine can slow parallel runs by orders of magnitude); ``timed`` says how
    many steps were timed.
    """
    solver.step(WARM_STEPS)
    solver.energies()
    n, done, blocks = solver.model.n, 0, []
    while done < steps and sum(dt for _, dt in blocks) < budget_s:
        k = min(ENERGY_EVERY, steps - done)
        t0 = time.perf_counter()
        solver.step(k)
        solver.energies()
        blocks.append((k, time.perf_counter() - t0))
        done += k
    total = sum(dt for _, dt in blocks)
    return {"rate": n * done / total, "best": max(n * k / dt for k, dt in blocks),
            "wall_s": total, "timed": done}


def _warm_kernels(dim: int) -> float:
    """Compile or load every kernel of a run on a tiny model; returns the wall time [s]."""
    from mca_fem.mca.solver import MCASolver

    t0 = time.perf_counter()
    solver = MCASolver(bench_model(dim, STARTUP_CELLS[dim]))
    excite(solver)
    solver.step(3)
    solver.energies()
    return time.perf_counter() - t0


def throughput(case: Case, threads: list[int], budget_s: float, quiet: bool) -> dict:
    """Build, set up and time one case on each thread count (in this process)."""
    import numba

    from mca_fem.mca.solver import MCASolver

    _warm_kernels(case.dim)
    t0 = time.perf_counter()
    model = bench_model(case.dim, case.cells)
    t1 = time.perf_counter()
    solver = MCASolver(model)
    t2 = time.perf_counter()
    out = {"n": model.n, "pairs": int(model.bonds.shape[0]), "steps": case.steps,
           "build_s": t1 - t0, "dt_crit_setup_s": t2 - t1, "dt": solver.dt}
    _log(f"  N = {model.n:,} automata, {out['pairs']:,} pairs; build {t1 - t0:.2f} s, "
         f"dt_crit set-up {t2 - t1:.2f} s", quiet)
    excite(solver)
    for nt in threads:
        numba.set_num_threads(nt)
        r = time_steps(solver, case.steps, budget_s)
        out[f"rate_{nt}"], out[f"best_{nt}"], out[f"timed_{nt}"] = r["rate"], r["best"], r["timed"]
        _log(f"  {nt} thread(s): {r['rate'] / 1e6:.3f} M automaton-steps/s (best block "
             f"{r['best'] / 1e6:.3f} M) over {r['timed']} steps, {r['wall_s']:.1f} s", quiet)
    numba.set_num_threads(max(threads))
    if len(threads) > 1:
        out["thread_figures"] = thread_figures(solver, out["rate_1"], case.steps, budget_s, quiet)
    out["solver"] = solver  # for the peer rounds (not a figure)
    return out


def thread_figures(solver, rate: float, steps: int, budget_s: float, quiet: bool) -> dict:
    """Default thread count quiet and with the other core busy, alternated with one thread in
    rounds, and ns per automaton of each pass (:mod:`mca_fem.bench.mca_threads`)."""
    from mca_fem.bench import mca_threads as MT

    quick = budget_s <= BUDGET_S[True]
    rounds = 3 if quick else 5
    k = MT.round_steps(solver.model.n, rate, 0.1 if quick else 0.6, steps)  # ~0.1 / 0.6 s
    out = MT.alternated(solver, k, rounds) | MT.busy_core(solver, k, rounds)
    out["ns_per_automaton"] = MT.pass_times(solver, k)
    _log(f"  default threads {out['threads_default']} (pool over one, alternated: "
         f"{out['speedup_alternated']:.2f}x); other core busy: default "
         f"{out['threads_busy_core_default']} thread(s) at {out['threads_busy_core_ratio']:.2f} "
         f"of one thread's step time, the pool at {out['threads_busy_core_pool_ratio']:.2f}; "
         f"ns/automaton: " + ", ".join(f"{n} {v:.0f}" for n, v in
                                       out["ns_per_automaton"].items()), quiet)
    return out


_MEMORY_CHILD = ("import sys; from mca_fem.bench.mca import memory_child; "
                 "memory_child(*sys.argv[1:])")


def memory_child(dim: str, cells: str, steps: str = "20") -> None:
    """Subprocess body of the memory measurement; prints one JSON line.

    After the imports and a warm-up on a tiny model (kernels loaded), the peak-RSS mark is
    reset (``/proc/self/clear_refs``, Linux; the loading peak would otherwise hide small
    models). Stepping first, with ``dt_crit`` taken from the tiny model (the eigen-solve of the
    big model is skipped by substituting that value), then the big model's real ``dt_crit``
    set-up: peak RSS after each stage (:func:`peak_rss`).
    """
    import mca_fem.mca.solver as S

    dim_, cells_ = int(dim), int(cells)
    _warm_kernels(dim_)
    dt_small = S.model_critical_time_step(bench_model(dim_, STARTUP_CELLS[dim_]))
    reset_peak_rss()
    real = getattr(S, "model_critical_time_step", None)
    if real is None:
        raise RuntimeError("mca_fem.mca.solver.model_critical_time_step is gone: update the "
                           "memory benchmark's substitution of the dt_crit eigen-solve")
    S.model_critical_time_step = lambda model: dt_small
    model = bench_model(dim_, cells_)
    solver = S.MCASolver(model)
    excite(solver)
    solver.step(int(steps))
    solver.energies()
    peak_stepping = peak_rss()
    t0 = time.perf_counter()
    real(model)
    setup_s = time.perf_counter() - t0
    peak_run = peak_rss()
    print(json.dumps({"n": model.n, "peak_stepping": peak_stepping, "peak_run": peak_run,
                      "dt_crit_setup_s": setup_s}))


def _slope(n: list[float], y: list[float]) -> float:
    """Least-squares slope dy/dn."""
    mn, my = sum(n) / len(n), sum(y) / len(y)
    return sum((a - mn) * (b - my) for a, b in zip(n, y)) / sum((a - mn) ** 2 for a in n)


def memory(dim: int, quick: bool, quiet: bool) -> dict:
    """Bytes per automaton: slopes of peak RSS against N (fresh subprocesses, one thread).

    glibc's fixed mmap threshold (``MALLOC_MMAP_THRESHOLD_``, no dynamic raise) makes every
    large array its own mapping, returned to the system when freed: the peak then follows the
    arrays alive, not what the heap happened to keep.
    """
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "MALLOC_MMAP_THRESHOLD_": "131072"}
    rows = [run_child(["-c", _MEMORY_CHILD, str(dim), str(c)], env)
            for c in MEMORY_CELLS[quick][dim]]
    n = [r["n"] for r in rows]
    out = {"run": _slope(n, [r["peak_run"] for r in rows]),
           "stepping": _slope(n, [r["peak_stepping"] for r in rows]), "sizes": n,
           "dt_crit_setup_s": [r["dt_crit_setup_s"] for r in rows]}
    _log(f"  memory {dim}D (N = {', '.join(f'{v:,}' for v in n)}): {out['run']:.0f} B/automaton "
         f"for a run incl. the dt_crit set-up, {out['stepping']:.0f} B/automaton stepping only",
         quiet)
    return out


def process_age() -> float:
    """Seconds since this process started (Linux /proc; else since this module's import)."""
    try:
        with open("/proc/self/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        start = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: starttime [ticks]
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start
    except (OSError, ValueError, IndexError, AttributeError):
        return time.perf_counter() - _T_IMPORT


def startup(dim: int) -> dict:
    """This process's start-up: from process start to the first step of a tiny model done."""
    t0 = process_age()
    from mca_fem.mca.solver import MCASolver

    t1 = process_age()
    model = bench_model(dim, STARTUP_CELLS[dim])
    t2 = process_age()
    solver = MCASolver(model)
    t3 = process_age()
    solver.step(1)
    t4 = process_age()
    return {"dim": dim, "since_process_start_s": t4, "before_imports_s": t0,
            "import_s": t1 - t0, "build_s": t2 - t1, "solver_s": t3 - t2, "first_step_s": t4 - t3}


def jit_and_startup(dim: int, quiet: bool) -> dict:
    """Cold (empty NUMBA_CACHE_DIR) and warm fresh processes of ``--startup-only``."""
    argv = ["-m", "mca_fem.cli", "bench", "mca", "--startup-only", "--json", "--dim", str(dim)]
    with tempfile.TemporaryDirectory(prefix="mca-fem-jit-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = run_child(argv, env)
        warm = run_child(argv, env)
    jit = cold["since_process_start_s"] - warm["since_process_start_s"]
    _log(f"  JIT {dim}D: first step {cold['since_process_start_s']:.1f} s after process start "
         f"with an empty cache, {warm['since_process_start_s']:.2f} s warm -> JIT {jit:.1f} s",
         quiet)
    return {"jit_s": jit, "cold_start_s": cold["since_process_start_s"],
            "cached_start_s": warm["since_process_start_s"], "warm": warm}


def peer_rounds(solver, cells: int, steps: int, rounds: int, quiet: bool) -> dict:
    """Ours on one thread alternated with LAMMPS bpm/spring on the same lattice, ``rounds``
    rounds of: ``steps`` steps of ``solver`` (energies every ENERGY_EVERY), then one LAMMPS
    run of ``steps`` steps (a fresh process). Per round two ratios: wall time (ours' rate over
    LAMMPS' reported one) and CPU time (ours per process CPU second over LAMMPS' rate divided
    by its "% CPU use": on a loaded machine both wait, and only CPU time compares the work).
    Returns the medians and per-round lists (empty when LAMMPS fails)."""
    import statistics
    import warnings

    import numba

    from mca_fem.bench.lammps_peer import run_lammps_style

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    n, rows = solver.model.n, []
    try:
        for _ in range(rounds):
            load = os.getloadavg()[0]
            w0, c0 = time.perf_counter(), time.process_time()
            done = 0
            while done < steps:
                k = min(ENERGY_EVERY, steps - done)
                solver.step(k)
                solver.energies()
                done += k
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                peer = run_lammps_style("spring", cells, cells, steps)
            for w in caught:
                _log(f"  {w.message}", quiet)
            if peer is None:
                return {}
            rate, share = peer
            cpu_rate = rate / share if share else float("nan")
            rows.append({"load": load, "ours": n * done / wall, "ours_cpu": n * done / cpu,
                         "peer": rate, "peer_cpu": cpu_rate})
    finally:
        numba.set_num_threads(before)
    wall_r = [r["ours"] / r["peer"] for r in rows]
    cpu_r = [r["ours_cpu"] / r["peer_cpu"] for r in rows]
    out = {"ratio_bpm_spring_median": statistics.median(wall_r),
           "ratio_bpm_spring_cpu_median": statistics.median(cpu_r),
           "ratio_bpm_spring_rounds": wall_r, "ratio_bpm_spring_cpu_rounds": cpu_r,
           "peer_rounds": rows}
    _log(f"  ours / bpm/spring alternated in {rounds} rounds (load "
         f"{min(r['load'] for r in rows):.1f}-{max(r['load'] for r in rows):.1f}): median "
         f"{out['ratio_bpm_spring_median']:.3f} wall time ({min(wall_r):.3f}-{max(wall_r):.3f}), "
         f"{out['ratio_bpm_spring_cpu_median']:.3f} CPU time ({min(cpu_r):.3f}-{max(cpu_r):.3f})",
         quiet)
    return out


def lammps(cells: int, steps: int, quiet: bool) -> dict | None:
    """LAMMPS BPM on the same 2D lattice, or None (reason printed) when it cannot run."""
    import warnings

    from mca_fem.bench.lammps_peer import lammps_unavailable_reason, run_lammps_bpm

    why = lammps_unavailable_reason()
    if why:
        _log(f"  LAMMPS peer skipped: {why}", quiet)
        return None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_lammps_bpm(nx=cells, ny=cells, nsteps=steps)
    for w in caught:
        _log(f"  {w.message}", quiet)
    return res


# --------------------------------------------------------------------------- report


def _target(value: float, target: float, larger: bool = True) -> str:
    ok = value >= target if larger else value <= target
    return f"[target {'>=' if larger else '<='} {target:g}: {'met' if ok else 'NOT met'}]"


LABELS = {"": "2D hex lattice", "_3d": "3D FCC cube", "_3d_large": "3D FCC cube (large)"}


def _throughput_figures(res: dict, cases: list[Case], threads: list[int], quiet: bool) -> dict:
    """The throughput keys of every case into res; returns the 2D case's solver (or None)."""
    kept = None
    for c in cases:
        _log(f"{LABELS[c.key]} ({c.cells} cells per side):", quiet)
        t = throughput(c, threads, BUDGET_S[res["quick"]], quiet)
        solver = t.pop("solver")
        kept = solver if c.dim == 2 else kept
        sk, nt = c.key or "_2d", threads[-1]
        res[f"automaton_steps_per_s{c.key}"] = t["rate_1"]
        res[f"automaton_steps_per_s{c.key}_all_threads"] = t[f"rate_{nt}"]
        res[f"automaton_steps_per_s{c.key}_best_block"] = t["best_1"]
        res[f"speedup{c.key}"] = t[f"rate_{nt}"] / t["rate_1"]
        for k in ("n", "pairs", "steps", "dt_crit_setup_s", "build_s"):
            res[f"{k}{sk}"] = t[k]
        res[f"steps_timed{sk}"] = [t[f"timed_{k}"] for k in threads]
        for k, v in t.get("thread_figures", {}).items():  # threads_busy_core_ratio, ...
            res[f"{k}{c.key}"] = v
    return kept


def _memory_figures(res: dict, dims: list[int], quiet: bool) -> None:
    for dim in dims:
        mem = memory(dim, res["quick"], quiet)
        res[f"bytes_per_automaton_{dim}d"] = mem["run"]
        res[f"bytes_per_automaton_stepping_{dim}d"] = mem["stepping"]
        res[f"memory_sizes_{dim}d"] = mem["sizes"]
        res[f"memory_dt_crit_setup_s_{dim}d"] = mem["dt_crit_setup_s"]
    res["bytes_per_automaton"] = res.get("bytes_per_automaton_3d",
                                         res.get("bytes_per_automaton_2d"))


def _jit_figures(res: dict, dims: list[int], quiet: bool) -> None:
    res["jit_dim"] = dims[0]  # jit_s, cached_start_s are that dimension's; the other gets _3d
    for dim in dims[:1] if res["quick"] else dims:
        j = jit_and_startup(dim, quiet)
        sfx = "" if dim == dims[0] else f"_{dim}d"
        res[f"jit_s{sfx}"], res[f"cached_start_s{sfx}"] = j["jit_s"], j["cached_start_s"]
        res[f"cold_start_s{sfx}"] = j["cold_start_s"]


def _peer_figures(res: dict, case: Case, solver, quiet: bool) -> None:
    peer = lammps(case.cells, case.steps, quiet)
    if peer:
        res.update(peer)
        for style in ("spring", "rotational"):
            res[f"ratio_bpm_{style}"] = (res["automaton_steps_per_s"]
                                         / peer[f"lammps_bpm_{style}_steps_per_s"])
        if solver is not None:  # the target's figure: alternated rounds, medians
            res.update(peer_rounds(solver, case.cells, case.steps, PEER_ROUNDS[res["quick"]],
                                   quiet))


def collect(dim: int | None = None, quick: bool = False, peer: bool = True,
            quiet: bool = False) -> dict:
    """Run the benchmark; returns the figures (the ``--json`` object).

    Args:
        dim: 2 or 3 to run only those cases, None for all.
        quick: the reduced sizes (CI).
        peer: run LAMMPS BPM beside the 2D case when it is installed.
        quiet: no progress lines on stderr.
    """
    import numba

    if dim not in (None, 2, 3):
        raise ValueError(f"dim must be 2, 3 or None, got {dim!r}")
    nt = numba.config.NUMBA_NUM_THREADS
    threads = [1] if nt == 1 else [1, nt]
    cases = [c for c in (QUICK if quick else FULL) if dim in (None, c.dim)]
    dims = sorted({c.dim for c in cases})
    from mca_fem.mca import threads as policy

    res: dict = {"quick": quick, "threads": nt, "load_average_start": os.getloadavg()[0],
                 "threading_layer": None, "spinning_limited": policy.spinning_limited()}
    solver_2d = _throughput_figures(res, cases, threads, quiet)
    _memory_figures(res, dims, quiet)
    _jit_figures(res, dims, quiet)
    if peer and 2 in dims:
        _peer_figures(res, cases[0], solver_2d, quiet)
    res["threading_layer"] = numba.threading_layer()
    res["load_average_end"] = os.getloadavg()[0]
    return res


def _print_cases(r: dict) -> None:
    nt = r["threads"]
    for key, label in LABELS.items():
        if f"automaton_steps_per_s{key}" not in r:
            continue
        sk = key or "_2d"
        one, all_ = r[f"automaton_steps_per_s{key}"], r[f"automaton_steps_per_s{key}_all_threads"]
        timed = " / ".join(map(str, r["steps_timed" + sk]))
        print(f"{label}: N = {r['n' + sk]:,} automata, {r['pairs' + sk]:,} pairs, "
              f"{r['steps' + sk]} steps (timed: {timed}); dt_crit set-up "
              f"{r['dt_crit_setup_s' + sk]:.2f} s")
        extra = f"  {_target(one, TARGETS['automaton_steps_per_s_3d'])}" if key == "_3d" else ""
        print(f"  1 thread : {one / 1e6:8.3f} M automaton-steps/s{extra}")
        print(f"  {nt} threads: {all_ / 1e6:8.3f} M automaton-steps/s, speed-up "
              f"{r['speedup' + key]:.2f}x  {_target(r['speedup' + key], TARGETS['speedup'])}")


def _print_peer(r: dict) -> None:
    if "lammps_bpm_spring_steps_per_s" not in r:
        return
    print(f"LAMMPS BPM (same 2D lattice, 1 core): bpm/spring "
          f"{r['lammps_bpm_spring_steps_per_s'] / 1e6:.3f} M, bpm/rotational "
          f"{r['lammps_bpm_rotational_steps_per_s'] / 1e6:.3f} M atom-steps/s")
    for style in ("rotational", "spring"):
        ratio = r[f"ratio_bpm_{style}"]
        print(f"  ours (1 thread) / bpm/{style} = {ratio:.2f} (one run each)  "
              f"{_target(ratio, TARGETS[f'ratio_bpm_{style}'])}")
    if "ratio_bpm_spring_cpu_median" in r:
        cpu, wall = r["ratio_bpm_spring_cpu_median"], r["ratio_bpm_spring_median"]
        print(f"  ours / bpm/spring alternated in {len(r['ratio_bpm_spring_rounds'])} rounds: "
              f"median {cpu:.3f} CPU time, {wall:.3f} wall time  "
              f"{_target(cpu, TARGETS['ratio_bpm_spring'])}")


def _print_memory_jit(r: dict) -> None:
    for dim in (2, 3):
        if f"bytes_per_automaton_{dim}d" not in r:
            continue
        run, step = r[f"bytes_per_automaton_{dim}d"], r[f"bytes_per_automaton_stepping_{dim}d"]
        tgt = f"  {_target(run, TARGETS['bytes_per_automaton_3d'], False)}" if dim == 3 else ""
        print(f"memory {dim}D: {run:,.0f} B/automaton (peak RSS slope, run incl. dt_crit "
              f"set-up){tgt}; {step:,.0f} B/automaton stepping only")
    for sfx, label in (("", f"{r['jit_dim']}D"), ("_3d", "3D")):
        if f"jit_s{sfx}" in r:
            warm, cold = r[f"cached_start_s{sfx}"], r[f"cold_start_s{sfx}"]
            print(f"JIT ({label}): {r[f'jit_s{sfx}']:.1f} s (cold start {cold:.1f} s); warm "
                  f"start-up to the first step {warm:.2f} s  "
                  f"{_target(warm, TARGETS['cached_start_s'], False)}")


def print_report(r: dict) -> None:
    """Human-readable figures of :func:`collect` with the targets beside them."""
    print(f"mca-fem bench mca{' --quick' if r['quick'] else ''}: figures taken on a shared "
          f"machine (load average {r['load_average_start']:.1f} at start, "
          f"{r['load_average_end']:.1f} at end, {os.cpu_count()} cores)")
    _print_cases(r)
    _print_peer(r)
    _print_memory_jit(r)


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem bench mca``."""
    parser.add_argument("--dim", type=int, choices=(2, 3), default=None,
                        help="run only the 2D lattice or only the 3D cubes (default both)")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes and few steps (CI: <= ~60 s on 2 cores)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (progress goes to stderr)")
    parser.add_argument("--startup-only", action="store_true",
                        help="only time this process from its start to the first step of a tiny "
                             "model (kernels from the Numba cache when warm)")
    parser.add_argument("--no-lammps", action="store_true", help="skip the LAMMPS BPM peer")
    parser.add_argument("--ranks", type=str, default=None, metavar="R1,R2",
                        help="strong scaling of the distributed region over these MPI rank "
                             "counts instead (e.g. 1,2; one thread per rank)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem bench mca``; returns the exit code."""
    if args.startup_only:
        r = startup(args.dim or 2)
        print(json.dumps(r) if args.json else
              f"start-up ({r['dim']}D): first step done {r['since_process_start_s']:.2f} s after "
              f"process start (imports {r['import_s']:.2f} s, model {r['build_s']:.2f} s, solver "
              f"{r['solver_s']:.2f} s, first step {r['first_step_s']:.2f} s)")
        return 0
    if args.ranks:
        from mca_fem.bench import mca_mpi

        ranks = [int(v) for v in args.ranks.split(",")]
        dim = args.dim or 2
        cells = {(2, False): 200, (2, True): 40, (3, False): 30, (3, True): 6}[(dim, args.quick)]
        rows = mca_mpi.run_ranks(ranks, dim, cells, 50 if args.quick else 200)
        print(json.dumps(rows[-1] | {"by_ranks": rows}) if args.json else mca_mpi.report(rows))
        return 0
    r = collect(args.dim, args.quick, peer=not args.no_lammps)
    if args.json:
        print(json.dumps(r))
    else:
        print_report(r)
    return 0
