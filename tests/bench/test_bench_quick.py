"""``mca-fem bench mca``: the lattices are the ones the spec names (built by the same builder the
full benchmark uses), and ``--quick --json`` reports every figure (not timed: the figures depend
on the machine; only their presence and sanity are checked).

References: the LAMMPS anchor lattice (``lattice hex``, 200 x 200 cells) has 80,401 atoms and
240,000 bonds; 11^3 FCC conventional cubes hold 4 x 11^3 = 5,324 sites.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from mca_fem.bench import mca as bench
from mca_fem.bench.lammps_peer import lammps_unavailable_reason, parse_matom_steps
from mca_fem.mca import params as P


@pytest.mark.parametrize("case,n,pairs", [
    (bench.FULL[0], 80_401, 240_000),
    (bench.FULL[1], 5_324, None),
    (bench.FULL[2], 108_000, None),
])
def test_full_benchmark_lattices(case, n, pairs):
    model = bench.bench_model(case.dim, case.cells)
    assert model.n == n
    bonds = model.bonds.shape[0]
    if pairs is not None:
        assert bonds == pairs
    else:  # FCC: 6 bonds per automaton in the bulk, fewer on the six faces
        assert 5.0 * n < bonds < 6.0 * n
    assert model.materials[0].nu == 0.3
    assert model.mat[0, P.CRIT] == P.CRIT_STRAIN  # the fracture criterion is evaluated
    assert case.steps >= (1000 if case.key != "_3d_large" else 200)


@pytest.fixture(scope="module")
def quick():
    run = subprocess.run([sys.executable, "-m", "mca_fem.cli", "bench", "mca", "--quick",
                          "--json"], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def _positive(r: dict, key: str) -> float:
    v = r[key]
    assert isinstance(v, (int, float)) and math.isfinite(v) and v > 0, (key, v)
    return v


@pytest.mark.validation  # a whole quick benchmark run (~36 s CPU): CI's validation stage
def test_quick_json_has_the_figures(quick):
    for key in ("automaton_steps_per_s", "automaton_steps_per_s_3d", "threads",
                "bytes_per_automaton", "jit_s", "cached_start_s",
                "automaton_steps_per_s_all_threads", "automaton_steps_per_s_3d_all_threads",
                "dt_crit_setup_s_2d", "dt_crit_setup_s_3d", "bytes_per_automaton_stepping_3d"):
        _positive(quick, key)
    assert quick["quick"] is True and isinstance(quick["threads"], int)
    # the quick lattices are the same builder at a reduced size
    assert quick["n_2d"] == bench.bench_model(2, bench.QUICK[0].cells).n == 3_281
    assert quick["pairs_2d"] == 9_600
    assert quick["n_3d"] == bench.bench_model(3, bench.QUICK[1].cells).n == 4 * 6**3
    # a run with the dt_crit eigen-solve peaks higher than stepping alone
    assert quick["bytes_per_automaton_3d"] >= quick["bytes_per_automaton_stepping_3d"]
    # a cold cache costs time: the cold first step comes later than the warm one
    assert quick["cold_start_s"] > quick["cached_start_s"]
    if quick["threads"] > 1:  # issue 19: the default thread count with the other core busy
        for sfx in ("", "_3d"):
            _positive(quick, f"threads_busy_core_ratio{sfx}")
            _positive(quick, f"speedup_alternated{sfx}")
            assert quick[f"threads_busy_core_default{sfx}"] >= 1
            ns = quick[f"ns_per_automaton{sfx}"]  # 2D elastic: the one-pass force kernel
            assert ns["pair_forces" if "pair_forces" in ns else "sides_forces"] > 0


def _lammps_installed() -> str | None:
    """The version of the ``lammps`` distribution of the peer's interpreter, or None."""
    python = os.environ.get("MCA_FEM_LAMMPS_PYTHON") or sys.executable
    code = "import importlib.metadata as m; print(m.version('lammps'))"
    probe = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=120,
                           check=False)
    return probe.stdout.strip() if probe.returncode == 0 else None


@pytest.mark.parametrize("line,rate", [
    # LAMMPS src/finish.cpp: "Performance: {:.3f} tau/day, {:.3f} timesteps/s, {:.3f} {}"
    # printed by the installed lammps 2025.7.22 on the anchor input (NX = NY = 10, spring)
    ("Performance: 43627074.154 tau/day, 10098.860 timesteps/s, 2.232 Matom-step/s", 2.232e6),
    ("Performance: 1.000 tau/day, 2.000 timesteps/s, 783.800 katom-step/s", 783.8e3),
    ("Performance: 9.5e+05 tau/day, 2.2e+05 timesteps/s, 1.234 Gatom-step/s", 1.234e9),
    # real units print ns/day and hours/ns first; an unprefixed unit is read as 1
    ("Performance: 0.001 ns/day, 0.100 hours/ns, 2.000 timesteps/s, 5.000 atom-step/s", 5.0),
])
def test_lammps_performance_line_in_every_unit(line, rate):
    log = f"Loop time of 1.0 on 1 procs\n\n{line}\n\n97.4% CPU use\n"
    assert parse_matom_steps("Performance: 1 tau/day, 1 timesteps/s, 1.000 Matom-step/s\n"
                             + log) == pytest.approx(rate, rel=1e-12)  # the last line counts
    assert parse_matom_steps("no performance line\n") is None


@pytest.mark.validation  # shares the quick benchmark run of test_quick_json_has_the_figures
def test_quick_lammps_peer_on_the_same_lattice(quick):
    """Skipped only when the ``lammps`` package is not installed (CI installs the [bench]
    extra before this stage); installed but not runnable (anchor input missing, import or run
    failing, log not parsed) fails with the reason."""
    version = _lammps_installed()
    if version is None:
        pytest.skip("the lammps package is not installed (pip install -e '.[bench]')")
    why = lammps_unavailable_reason()
    assert why is None, f"lammps {version} is installed but the peer cannot run: {why}"
    assert "lammps_bpm_rotational_steps_per_s" in quick, (
        f"lammps {version} is installed but the quick benchmark has no peer figures: "
        f"{sorted(k for k in quick if 'lammps' in k)}")
    assert quick["lammps_atoms"] == quick["n_2d"]  # LAMMPS built the same lattice
    for style in ("spring", "rotational"):
        peer = _positive(quick, f"lammps_bpm_{style}_steps_per_s")
        assert quick[f"ratio_bpm_{style}"] == pytest.approx(quick["automaton_steps_per_s"] / peer)
