"""Progress of a run: a live bar (rich) on a terminal, plain lines in a log file; and the
notice that the automata kernels are about to be compiled (a cold Numba cache)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

__all__ = ["RunProgress", "kernels_cold", "kernel_notice"]

#: plain progress lines (no terminal): one per this fraction of the end time, and at least one
#: per ``_LINE_EVERY_S`` seconds of wall time
_LINE_STEP = 0.1
_LINE_EVERY_S = 60.0


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


class RunProgress:
    """Progress of a run: simulated time, steps/s, ETA, energy residual, broken pairs.

    On a terminal a live rich bar; when stdout is not a terminal (a log file, a pipe) a plain
    line at every tenth of the end time, at least once a minute, and at the end, so that a log
    holds whole lines instead of a bar cut to 80 columns. ``plain`` forces the one or the other
    (None: decided by stdout)."""

    def __init__(self, t_end: float, enabled: bool, label: str, *, plain: bool | None = None):
        from mca_fem.io.ranks import is_root

        # one bar per run: an MPI run shows it on rank 0
        self.t_end, self.enabled, self.label = t_end, enabled and is_root(), label
        self.plain = (not _is_terminal(sys.stdout)) if plain is None else plain
        self._bar = self._task = None
        self._wall0 = self._last_wall = 0.0
        self._next_mark, self._last, self._shown = 1, None, None  # the next tenth

    def __enter__(self) -> "RunProgress":
        if self.enabled and self.plain:
            self._wall0 = self._last_wall = time.perf_counter()
        elif self.enabled:
            from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self._bar = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(),
                TextColumn("t = {task.fields[t_us]:8.3f} / {task.fields[end_us]:.3f} µs"),
                TextColumn("{task.fields[rate]:>7.0f} steps/s"),
                TextColumn("residual {task.fields[res]:+.2e}"),
                TextColumn("broken {task.fields[broken]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.t_end, t_us=0.0,
                                            end_us=self.t_end * 1e6, rate=0.0, res=0.0, broken=0)
        return self

    def update(self, t: float, rate: float, residual: float, broken: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=min(t, self.t_end), t_us=t * 1e6, rate=rate,
                             res=residual, broken=broken)
        elif self.enabled and self.plain:
            self._last = (t, rate, residual, broken)
            now = time.perf_counter()
            frac = t / self.t_end if self.t_end > 0 else 1.0
            if frac >= self._next_mark * _LINE_STEP - 1e-9 or \
                    now - self._last_wall >= _LINE_EVERY_S:
                self._line(now)
                while self._next_mark * _LINE_STEP - 1e-9 <= frac:
                    self._next_mark += 1

    def _line(self, now: float) -> None:
        t, rate, residual, broken = self._last
        frac = min(t / self.t_end, 1.0) if self.t_end > 0 else 1.0
        wall = now - self._wall0
        eta = f", ETA {wall * (1 - frac) / frac:.0f} s" if 0 < frac < 1 else ""
        print(f"{self.label}: t = {t * 1e6:.3f} / {self.t_end * 1e6:.3f} µs "
              f"({100 * frac:3.0f} %), {rate:.0f} steps/s, residual {residual:+.2e}, broken "
              f"{broken}, elapsed {wall:.0f} s{eta}", flush=True)
        self._last_wall, self._shown = now, self._last

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
        elif self.enabled and self.plain and self._last is not self._shown:
            self._line(time.perf_counter())  # where it ended (stopped early, or the last bit)


# --------------------------------------------------------------------------- the kernels


def kernels_cold(dim: int) -> bool:
    """True when a main automata kernel of dimension ``dim`` is not loaded in this process yet
    and the Numba cache holds no index of it for its source as it is now (its first call then
    compiles it: about 20 s for all of them). Reads four small index files; False when that
    cannot be told."""
    try:
        from numba.core.caching import FunctionCache

        from mca_fem.mca import kernels2d, kernels3d, motion

        k = kernels2d if dim == 2 else kernels3d
        drift = motion.kick_drift_2d if dim == 2 else motion.kick_drift_3d
        for kernel in (k.pair_forces, k.stored_energy, drift, motion.kick):
            if kernel.signatures:  # compiled (or loaded) in this process already
                continue
            fn = kernel.py_func
            source = Path(fn.__code__.co_filename)
            folder = Path(FunctionCache(fn).cache_path)
            # numba names the index <module>.<function>-<line>.py<version>.nbi
            index = folder.glob(f"{source.stem}.{fn.__qualname__}-*.nbi")
            if not any(_index_fresh(p, source) for p in index):
                return True
        return False
    except Exception:  # noqa: BLE001  (a notice only: never stop a run over it)
        return False


def _index_fresh(index: Path, source: Path) -> bool:
    """Whether a Numba cache index holds compiled code of ``source`` as it is now: its
    stamp is the source's sha256 (numba >= 0.61) or its (mtime, size) (older numba)."""
    import hashlib
    import pickle

    try:
        with index.open("rb") as f:
            pickle.load(f)  # numba's version tag
            stamp, overloads = pickle.loads(f.read())
    except Exception:  # noqa: BLE001  (unreadable: judge by the times)
        return index.stat().st_mtime >= source.stat().st_mtime
    st = source.stat()
    now = (hashlib.sha256(source.read_bytes()).digest(), (st.st_mtime, st.st_size))
    return bool(overloads) and any(stamp == s for s in now)


def kernel_notice(dim: int) -> None:
    """Say on rank 0, before the run compiles them, that the kernels are being compiled when
    the Numba cache is cold (the first run after an install or a change of the kernels)."""
    from mca_fem.io.ranks import say

    if kernels_cold(dim):
        say("compiling the automata kernels (first run only, ~20 s; cached for the next "
            "runs)...", flush=True)
