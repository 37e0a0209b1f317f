"""LAMMPS bonded-particle model (BPM) as a benchmark peer of the MCA kernels.

Runs the shared anchor input ``anchors/lammps-bpm2d.in`` (2D hexagonal bonded lattice, one core)
with ``bpm/spring`` and ``bpm/rotational`` bonds and reads the throughput from the LAMMPS log
(the "Performance:" line, in katom-, Matom- or Gatom-step/s as LAMMPS picks the unit).
LAMMPS is only a benchmark peer (``pip install lammps mpich``), never a runtime dependency: each
run happens in a fresh subprocess (LAMMPS and dolfinx both load MPICH, which is fragile in one
process), with the interpreter's ``lib/`` on ``LD_LIBRARY_PATH`` so that ``libmpi.so.12`` is
found.

Where things are looked for:

* the anchor input: ``$MCA_FEM_SHARED/anchors/lammps-bpm2d.in``, else
  ``<repo>/../shared/anchors/lammps-bpm2d.in``;
* the interpreter with the ``lammps`` package: ``$MCA_FEM_LAMMPS_PYTHON``, else the current one.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

__all__ = [
    "BOND_STYLES",
    "anchor_input",
    "lammps_unavailable_reason",
    "parse_atom_steps",
    "parse_cpu_share",
    "parse_matom_steps",
    "run_lammps_bpm",
    "run_lammps_style",
]

BOND_STYLES: dict[str, str] = {
    "spring": "bpm/spring|1.0 0.05 1.0",
    "rotational": "bpm/rotational|1.0 0.2 0.02 0.02 100 100 100 100 0.1 0.02 0.02 0.02",
}
"""Result-key stem -> "BSTYLE|BCOEFF" of the anchor input."""

_RUNNER = r"""
import sys
from lammps import lammps
path, log, nx, ny, nsteps, bstyle, bcoeff = sys.argv[1:8]
lmp = lammps(cmdargs=["-log", log, "-screen", "none", "-var", "NX", nx, "-var", "NY", ny,
                      "-var", "NSTEPS", nsteps, "-var", "BSTYLE", bstyle, "-var", "BCOEFF", bcoeff])
lmp.file(path)
print("ATOMS", lmp.get_natoms())
lmp.close()
"""

# LAMMPS (src/finish.cpp) ends its "Performance:" line with "{:.3f} {}" where the unit is
# "katom-step/s", "Matom-step/s" or "Gatom-step/s" (below 1e6, below 1e9, above), e.g.
# "Performance: 1.5e+04 tau/day, 3413.345 timesteps/s, 11.200 Matom-step/s"
_PERF = re.compile(r"^Performance:.*?([0-9][0-9.eE+-]*)\s+([kMG]?)atom-step/s", re.MULTILINE)
_SCALE = {"": 1.0, "k": 1e3, "M": 1e6, "G": 1e9}


def anchor_input() -> Path | None:
    """Path of the anchor input ``lammps-bpm2d.in``, or None when it cannot be found."""
    shared = os.environ.get("MCA_FEM_SHARED")
    if shared:
        candidates = [Path(shared) / "anchors" / "lammps-bpm2d.in"]
    else:
        repo = Path(__file__).resolve().parents[2]
        candidates = [repo.parent / "shared" / "anchors" / "lammps-bpm2d.in"]
    return next((c for c in candidates if c.is_file()), None)


def _python() -> str:
    return os.environ.get("MCA_FEM_LAMMPS_PYTHON") or sys.executable


def _env(python: str) -> dict[str, str]:
    """Environment of the subprocess: the interpreter's lib/ on LD_LIBRARY_PATH, one thread."""
    prefix = subprocess.run(
        [python, "-c", "import sys; print(sys.prefix)"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout.strip()
    env = dict(os.environ)
    lib = str(Path(prefix) / "lib")
    env["LD_LIBRARY_PATH"] = lib + (
        os.pathsep + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else ""
    )
    env["OMP_NUM_THREADS"] = "1"
    return env


def lammps_unavailable_reason() -> str | None:
    """Why the peer cannot run (missing input or ``lammps`` package), or None when it can."""
    if anchor_input() is None:
        return (
            "anchor input lammps-bpm2d.in not found (set MCA_FEM_SHARED to the shared/ "
            "folder, or keep shared/ beside the repository)"
        )
    python = _python()
    try:
        probe = subprocess.run(
            [python, "-c", "import lammps"],
            capture_output=True,
            text=True,
            timeout=120,
            env=_env(python),
        )
    except (OSError, subprocess.SubprocessError) as err:
        return f"cannot start {python}: {err}"
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return (
            f"the lammps package is not importable by {python} ({last}); "
            "pip install lammps mpich, or set MCA_FEM_LAMMPS_PYTHON"
        )
    return None


def parse_atom_steps(log_text: str) -> float | None:
    """The throughput of the last "Performance:" line of a LAMMPS log, in atom-steps/s: its
    "<x> katom-step/s", "<x> Matom-step/s" or "<x> Gatom-step/s" figure times 1e3, 1e6, 1e9
    (a bare "atom-step/s" is read as 1); None when the log has no such line."""
    hits = _PERF.findall(log_text)
    if not hits:
        return None
    value, prefix = hits[-1]
    return float(value) * _SCALE[prefix]


parse_matom_steps = parse_atom_steps  # the former name (it read only "Matom-step/s")

# LAMMPS (src/finish.cpp) after the loop: "{:.1f}% CPU use with {} MPI tasks x {} OpenMP threads"
_CPU = re.compile(r"([0-9][0-9.]*)% CPU use")


def parse_cpu_share(log_text: str) -> float | None:
    """The CPU share of the last run of a LAMMPS log (its "<x>% CPU use" / 100: the loop's CPU
    time over its wall time, so that ``rate / share`` is the throughput per CPU second); None
    when the log has no such line."""
    hits = _CPU.findall(log_text)
    return float(hits[-1]) / 100.0 if hits else None


def _run_one(
    path: Path, nx: int, ny: int, nsteps: int, style: str, timeout: float, workdir: str
) -> tuple[float | None, int | None, str, float | None]:
    bstyle, bcoeff = style.split("|")
    log = os.path.join(workdir, f"{bstyle.replace('/', '_')}.log")
    python = _python()
    try:
        run = subprocess.run(
            [python, "-c", _RUNNER, str(path), log, str(nx), str(ny), str(nsteps), bstyle, bcoeff],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=_env(python),
            cwd=workdir,
        )
    except subprocess.TimeoutExpired:
        return None, None, f"{bstyle}: timed out after {timeout:g} s", None
    text = Path(log).read_text() if os.path.exists(log) else ""
    rate = parse_atom_steps(text)
    atoms = re.search(r"ATOMS\s+(\d+)", run.stdout)
    if run.returncode != 0 or rate is None:
        tail = (run.stderr or text).strip().splitlines()[-3:]
        return (None, None, f"{bstyle}: LAMMPS failed (exit {run.returncode}): {' | '.join(tail)}",
                None)
    return rate, int(atoms.group(1)) if atoms else None, "", parse_cpu_share(text)


def run_lammps_bpm(
    nx: int = 200, ny: int = 200, nsteps: int = 1000, timeout: float = 900.0
) -> dict | None:
    """Throughput of LAMMPS BPM on the anchor lattice, bpm/spring and bpm/rotational bonds.

    Parameters
    ----------
    nx, ny : int, >= 2
        Lattice cells (200 x 200 gives 80,401 atoms and 240,000 bonds).
    nsteps : int, >= 1
        Timed steps (after 100 warm-up steps inside the input).
    timeout : float [s], > 0
        Per LAMMPS run.

    Returns
    -------
    dict or None
        ``{"lammps_bpm_spring_steps_per_s": float, "lammps_bpm_rotational_steps_per_s": float,
        "lammps_atoms": int}`` (throughputs in atom-steps/s, the last "Performance:" line of
        each log, in any of its k/M/G units) and ``lammps_bpm_<style>_cpu_share`` (the log's
        "% CPU use" / 100, None when absent),
        or None with the reason issued as a ``RuntimeWarning`` (LAMMPS not installed, input not
        found, run failed or timed out).
    """
    for name, v in (("nx", nx), ("ny", ny), ("nsteps", nsteps)):
        if not (isinstance(v, int) and v >= (1 if name == "nsteps" else 2)):
            raise ValueError(
                f"{name} must be an integer >= {1 if name == 'nsteps' else 2}, got {v!r}"
            )
    if not timeout > 0:
        raise ValueError(f"timeout must be > 0 [s], got {timeout!r}")
    reason = lammps_unavailable_reason()
    if reason:
        warnings.warn(f"LAMMPS peer skipped: {reason}", RuntimeWarning, stacklevel=2)
        return None
    path = anchor_input()
    result: dict = {}
    with tempfile.TemporaryDirectory(prefix="mca-fem-lammps-") as tmp:
        for key, style in BOND_STYLES.items():
            rate, atoms, why, share = _run_one(path, nx, ny, nsteps, style, timeout, tmp)
            if rate is None:
                warnings.warn(f"LAMMPS peer failed: {why}", RuntimeWarning, stacklevel=2)
                return None
            result[f"lammps_bpm_{key}_steps_per_s"] = rate
            result[f"lammps_bpm_{key}_cpu_share"] = share
            result["lammps_atoms"] = atoms
    return result


def run_lammps_style(
    key: str, nx: int, ny: int, nsteps: int, timeout: float = 900.0
) -> tuple[float, float | None] | None:
    """One LAMMPS run of the anchor with the bonds ``BOND_STYLES[key]`` ("spring" or
    "rotational"), nx x ny cells (>= 2), nsteps (>= 1) timed steps after the input's 100:
    (throughput [atom-steps/s], CPU share or None), or None with the reason issued as a
    ``RuntimeWarning``. The caller checks :func:`lammps_unavailable_reason` first."""
    if key not in BOND_STYLES:
        raise ValueError(f"key must be one of {sorted(BOND_STYLES)}, got {key!r}")
    path = anchor_input()
    if path is None:
        warnings.warn("LAMMPS peer skipped: anchor input not found", RuntimeWarning, stacklevel=2)
        return None
    with tempfile.TemporaryDirectory(prefix="mca-fem-lammps-") as tmp:
        rate, _, why, share = _run_one(path, nx, ny, nsteps, BOND_STYLES[key], timeout, tmp)
    if rate is None:
        warnings.warn(f"LAMMPS peer failed: {why}", RuntimeWarning, stacklevel=2)
        return None
    return rate, share


if __name__ == "__main__":  # python -m mca_fem.bench.lammps_peer
    print(run_lammps_bpm())
