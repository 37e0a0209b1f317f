"""Session start of the default run under pytest-xdist (``./test``: ``-n 2``): the big Numba
kernels are compiled once, into the shared cache, before the workers start.

With a cold cache (a fresh clone, CI) each worker compiles every kernel it meets, and both
workers meet the same big kernels (the 2D and 3D side and pair passes, in their elastic and
yielding signatures) in their first files, at the same time: each is compiled twice. Compiling
is some 2/3 of a cold run's CPU time. Here the controller first runs two warm-up processes
side by side, one on tests that compile the 2D kernels and one on tests that compile the 3D
ones (so each big kernel is compiled in one process only), into the same ``NUMBA_CACHE_DIR``;
the workers then load them from the cache. The warm-up's results are not reported (the same
tests run again in the workers); a failed or missing warm-up test only costs time. It runs only
in an xdist controller with at least two workers, on the whole suite (no test paths given, or
``tests``), and only when the cache lacks a current entry for one of the big kernels;
``MCA_FEM_TEST_WARMUP=0`` turns it off; a warm-up still running after ``WARMUP_LIMIT_S`` is stopped
(the workers then compile what it had not).
"""

import hashlib
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Two groups of tests, cheap to run, that between them compile the big kernels: the 3D family
# and the 2D family (plus the coupling and FE kernels), each kernel in one group. Chosen from
# a cold run's per-test compile times (docs/benchmarks.md, session 15: the default test run).
WARMUP = (
    (
        "tests/mca/test_periodic.py::test_simple_shear_gives_g_gamma_everywhere[fcc]",
        "tests/mca/test_periodic.py::test_j2_shear_follows_the_closed_form[0.0-fcc]",
        "tests/mca/test_yield_fracture.py::test_restart_of_a_yielded_3d_block_is_bit_identical",
        "tests/mca/test_local_forces.py::test_pulled_bar_local_equals_full[True-20000000.0-3]",
        "tests/mca/test_local_forces.py::test_pulled_bar_with_wall_and_ball_local_equals_full[3]",
        "tests/fem/test_corotational.py::test_small_strain_is_the_linear_element[3]",
    ),
    (
        "tests/mca/test_periodic.py::test_simple_shear_gives_g_gamma_everywhere[hex]",
        "tests/mca/test_lattice_limit.py::"
        "test_two_material_body_is_stable_at_its_critical_step[hex-30-glass/steel]",
        "tests/scenes/test_crack.py::test_summary_entry_in_mca_and_coupled_mode",
        "tests/mca/test_surface_mean_strain.py::"
        "test_energy_book_closes_through_breaks_with_the_weights",
        "tests/coupling/test_p1_close.py::test_p1_close_step_is_the_dense_projection[False-2]",
        "tests/mca/test_patch.py::test_patch_2d_hex[hydrostatic-0.0]",
        "tests/mca/test_linear.py::"
        "test_symmetric_hessian_of_the_energy_with_rigid_null_space[square-6]",
    ),
)
# the kernels whose current cache entries mean "warm": (source file, function name)
_BIG = (("mca_fem/mca/kernels2d.py", "update_sides"), ("mca_fem/mca/kernels3d.py", "update_sides"),
        ("mca_fem/mca/kernels3d.py", "pair_forces"))
WARMUP_LIMIT_S = 900.0  # [s] of wall time for the whole warm-up (cold: 150-420 s at load 2-6)
_IDS_ENV = "MCA_FEM_TEST_WARMUP_IDS"  # in a warm-up process: the node ids it runs


def _xdist_workers(config) -> int:
    """Number of xdist workers this (controller) process starts; 0 in a worker or without
    xdist."""
    if hasattr(config, "workerinput"):
        return 0
    n = getattr(config.option, "numprocesses", None)
    return int(n) if isinstance(n, int) else 0


def _cache_is_current() -> bool:
    """True when ``NUMBA_CACHE_DIR`` holds an index for each of the big kernels whose stamp is
    its source file's SHA-256 (numba's own freshness test; its folder per source directory is
    ``<directory name>_<sha1 of the directory's path>``)."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache or not Path(cache).is_dir():
        return False
    for src, name in _BIG:
        source = ROOT / src
        folder = source.parent
        sub = Path(cache) / f"{folder.name}_{hashlib.sha1(str(folder).encode()).hexdigest()}"
        digest = hashlib.sha256(source.read_bytes()).digest()
        found = False
        for index in sub.glob(f"{source.stem}.{name}-*.nbi"):
            try:
                with open(index, "rb") as fh:
                    pickle.load(fh)  # numba's version
                    stamp, _ = pickle.loads(fh.read())
            except Exception:  # noqa: BLE001 - an unreadable index is a cold one
                continue
            found = found or stamp == digest
        if not found:
            return False
    return True


def pytest_sessionstart(session) -> None:
    """Compile the big kernels into the shared Numba cache before xdist starts its workers
    (xdist's own session start is ``trylast``: this hook runs first)."""
    config = session.config
    whole = config.args_source == pytest.Config.ArgsSource.TESTPATHS or config.args == ["tests"]
    if (os.environ.get("MCA_FEM_TEST_WARMUP", "1") == "0" or _xdist_workers(config) < 2
            or not whole or _cache_is_current()):
        return
    t0 = time.perf_counter()
    procs = []
    for group in WARMUP:
        files = sorted({n.split("::")[0] for n in group if (ROOT / n.split("::")[0]).is_file()})
        env = dict(os.environ, MCA_FEM_TEST_WARMUP="0", **{_IDS_ENV: "\n".join(group)})
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
               "-o", "addopts=", "-m", "not mpi and not validation", *files]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
    codes = []
    for p in procs:  # a warm-up that hangs must not hang the suite: stopped, its tests rerun
        try:
            codes.append(p.wait(timeout=max(1.0, WARMUP_LIMIT_S - (time.perf_counter() - t0))))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            codes.append("stopped")
    sys.stdout.write(f"\n[warm-up] Numba kernels compiled into the cache in "
                     f"{time.perf_counter() - t0:.0f} s by {len(procs)} processes "
                     f"(pytest exit codes {codes})\n")
    sys.stdout.flush()


def pytest_collection_modifyitems(config, items) -> None:
    """In a warm-up process, keep only its node ids (an id that no longer exists is skipped)."""
    wanted = os.environ.get(_IDS_ENV)
    if not wanted:
        return
    keep = set(wanted.split("\n"))
    selected = [it for it in items if it.nodeid in keep]
    deselected = [it for it in items if it.nodeid not in keep]
    if deselected:
        config.hook.pytest_deselected(items=deselected)
    items[:] = selected

