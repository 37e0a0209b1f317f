"""Benchmark child processes and their memory figures.

* :func:`run_child`: ``python <argv>`` in a fresh process, its figures as the JSON object on
  its last stdout line;
* :func:`run_children`: a benchmark child under ``mpiexec`` once per rank count;
* :func:`peak_rss` / :func:`reset_peak_rss`: this process's peak resident memory and the reset
  of its mark (Linux ``/proc``), for memory slopes measured in fresh children.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def run_child(argv: list[str], env: dict[str, str] | None = None,
              timeout: float = 1800.0) -> dict:
    """Run ``python <argv>`` (this interpreter; environment ``env``, default this one's) and
    parse the JSON object on its last stdout line. ``timeout`` [s]. A failing child (non-zero
    exit or no output) raises RuntimeError with the end of its stderr."""
    run = subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                         timeout=timeout, env=env)
    lines = run.stdout.strip().splitlines()
    if run.returncode != 0 or not lines:
        tail = " | ".join(run.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"benchmark child {argv[:4]} failed (exit {run.returncode}): {tail}")
    return json.loads(lines[-1])


def run_children(module: str, ranks: list[int], args: list[str],
                 timeout: float = 1800.0) -> list[dict]:
    """``mpiexec -n R python -m <module> --child <args>`` for each R in ``ranks`` (one Numba
    and OpenMP thread per rank); each child prints its figures as one JSON line last (rank 0).
    ``timeout`` [s] per child. Returns those dicts in the order of ``ranks``; a failing child
    raises RuntimeError with its stderr's end."""
    mpiexec = Path(sys.executable).with_name("mpiexec")
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = []
    for r in ranks:
        cmd = [str(mpiexec), "-n", str(r), sys.executable, "-m", module, "--child", *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return out


def peak_rss() -> int:
    """Peak resident set size of this process [bytes].

    ``VmHWM`` of ``/proc/self/status`` where available: ``getrusage(RUSAGE_SELF).ru_maxrss``
    is the same figure on Linux, except that a child started by fork + exec inherits the
    parent's RSS at the fork in it (a 250 MB benchmark parent would hide a small model).
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def reset_peak_rss() -> None:
    """Return freed heap to the OS (glibc ``malloc_trim``) and reset the peak-RSS mark
    (``/proc/self/clear_refs``), so that a model's memory is not absorbed by memory already
    resident; no-op where unsupported."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except (OSError, AttributeError):
        pass
