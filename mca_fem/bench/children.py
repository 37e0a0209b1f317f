"""Start a benchmark child under ``mpiexec`` once per rank count and collect its figures."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def run_children(module: str, ranks: list[int], args: list[str],
                 timeout: float = 1800.0) -> list[dict]:
    """``mpiexec -n R python -m <module> --child <args>`` for each R in ``ranks`` (one Numba
    and OpenMP thread per rank); each child prints its figures as one JSON line last (rank 0).
    Returns those dicts in order; a failing child raises RuntimeError with its stderr's end."""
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
