"""Thread figures of ``mca-fem bench mca`` (issue 19): what the default thread count costs or
gains, measured on the benchmark's own solver, and the time of each kernel pass.

* :func:`alternated`: wall time per step of the default thread count, of the whole pool and of
  one thread, alternated in rounds (the median of the per-round ratios: a shared machine's load
  changes between rounds, rarely within one);
* :func:`busy_core`: the same with the other core busy: this function starts a process that
  spins (``while 1: pass``) for the duration, and the default count is decided under it as a
  run would decide it (:func:`mca_fem.mca.threads.choose` with the measured free cores);
* :func:`pass_times`: ns per automaton of each kernel pass of a step on one thread (the
  solver's kernel modules wrapped by timers for a few steps; the Python call overhead, ~1 µs a
  call, is included).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections import defaultdict
from contextlib import contextmanager

__all__ = ["alternated", "busy_core", "pass_times", "round_steps"]


def round_steps(n: int, rate: float, seconds: float, cap: int) -> int:
    """Steps of one timing window: ``seconds`` [s] at ``rate`` automaton-steps/s for ``n``
    automata, between 5 and ``cap``."""
    return max(5, min(cap, int(seconds * rate / max(n, 1))))


def _per_step(solver, steps: int) -> tuple[float, float]:
    """(wall, CPU of the whole process) time per step [s] over ``steps`` steps."""
    t0, c0 = time.perf_counter(), time.process_time()
    solver.step(steps)
    return (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


def _rounds(solver, counts: dict[str, int], steps: int, rounds: int,
            cpu: dict[str, list[float]] | None = None) -> dict[str, list[float]]:
    """Wall time per step [s] of each named thread count, alternated in ``rounds`` rounds
    (and, into ``cpu`` when given, the CPU time per step of all the process's threads)."""
    import numba

    before = numba.get_num_threads()
    out: dict[str, list[float]] = {k: [] for k in counts}
    try:
        for _ in range(rounds):
            for name, nt in counts.items():
                numba.set_num_threads(nt)
                solver.step(1)  # the first region on a new count starts its team
                wall, c = _per_step(solver, steps)
                out[name].append(wall)
                if cpu is not None:
                    cpu.setdefault(name, []).append(c)
    finally:
        numba.set_num_threads(before)
    return out


def _ratio(times: dict[str, list[float]], a: str, b: str) -> float:
    """Median over the rounds of times[a] / times[b]."""
    return statistics.median(x / y for x, y in zip(times[a], times[b]))


def alternated(solver, steps: int, rounds: int) -> dict:
    """Quiet-machine figures (no spinner): the default thread count for this region
    (``threads_default``), the median per-round speed-up of the pool over one thread
    (``speedup_alternated``) and of the default (``speedup_default``), the load average;
    ``work_ratio_alternated``: the CPU time per step of all the pool's threads over one
    thread's (median of the per-round ratios; the extra work of the pool, what bounds its
    speed-up by ``pool / work_ratio``: a figure a loaded machine changes much less than the
    wall-time speed-up)."""
    from mca_fem.mca import threads

    pool = threads.pool_cores()
    default = threads.choose(None, solver.model.n, free=threads.free_cores(refresh=True))
    counts = {"one": 1, "pool": pool, "default": default}
    cpu: dict[str, list[float]] = {}
    t = _rounds(solver, counts, steps, rounds, cpu)
    import os

    return {"threads_default": default, "speedup_alternated": _ratio(t, "one", "pool"),
            "speedup_default": _ratio(t, "one", "default"),
            "work_ratio_alternated": _ratio(cpu, "pool", "one"),
            "step_s_one": statistics.median(t["one"]), "step_s_pool": statistics.median(t["pool"]),
            "load_average": os.getloadavg()[0], "rounds": rounds, "round_steps": steps}


def busy_core(solver, steps: int, rounds: int) -> dict:
    """Figures with another process spinning on one core: ``threads_busy_core_ratio`` (wall
    time per step of the default count over one thread, median of the per-round ratios; the
    default decided under the spinner), ``threads_busy_core_default`` (that count),
    ``threads_busy_core_pool_ratio`` (the whole pool over one thread) and the free cores the
    policy measured."""
    import os

    from mca_fem.mca import threads

    spinner = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
    try:
        time.sleep(0.3)  # the spinner running before the free cores are sampled
        free = threads.free_cores(refresh=True)
        default = threads.choose(None, solver.model.n, free=free)
        counts = {"one": 1, "default": default, "pool": threads.pool_cores()}
        t = _rounds(solver, counts, steps, rounds)
        load = os.getloadavg()[0]
    finally:
        spinner.kill()
        spinner.wait()
    threads.free_cores(refresh=True)  # not the spinner's figure for later callers
    return {"threads_busy_core_ratio": _ratio(t, "default", "one"),
            "threads_busy_core_default": default,
            "threads_busy_core_pool_ratio": _ratio(t, "pool", "one"),
            "threads_busy_core_free_cores": free, "threads_busy_core_load_average": load,
            "threads_busy_core_step_s_one": statistics.median(t["one"])}


class _Timed:
    """A module whose callables add their wall time to ``acc`` under their name."""

    def __init__(self, module, acc: dict, calls: dict):
        self._module, self._acc, self._calls = module, acc, calls

    def __getattr__(self, name: str):
        f = getattr(self._module, name)
        if not callable(f):
            return f
        acc, calls = self._acc, self._calls

        def timed(*args, **kw):
            t0 = time.perf_counter()
            r = f(*args, **kw)
            acc[name] += time.perf_counter() - t0
            calls[name] += 1
            return r

        return timed


@contextmanager
def _timed_kernels(solver, acc: dict, calls: dict):
    import mca_fem.mca.solver as S

    k, motion = solver.k, S.motion
    solver.k = _Timed(k, acc, calls)
    S.motion = _Timed(motion, acc, calls)
    try:
        yield
    finally:
        solver.k, S.motion = k, motion


def pass_times(solver, steps: int) -> dict:
    """ns per automaton and step of each kernel pass, one thread: ``{name: ns}`` over
    ``steps`` steps (``drift`` = kick_drift_2d/3d; ``other``: the rest of the step, i.e. the
    boundary conditions, contact search, Python)."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    acc: dict = defaultdict(float)
    calls: dict = defaultdict(int)
    try:
        solver.step(1)
        with _timed_kernels(solver, acc, calls):
            t0 = time.perf_counter()
            solver.step(steps)
            total = time.perf_counter() - t0
    finally:
        numba.set_num_threads(before)
    scale = 1e9 / (steps * solver.model.n)
    out = {("drift" if name.startswith("kick_drift") else name): t * scale
           for name, t in acc.items()}
    out["other"] = (total - sum(acc.values())) * scale
    out["step"] = total * scale
    return out
