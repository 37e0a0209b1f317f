"""A growth that must fail, launched under ``mpiexec -n 2`` with a timeout: every rank stops
with the same message, nobody hangs (issue 14; the MPI stages run the same check on 2 and 3
ranks in ``test_growth_mpi.py``).

The scene's zone would take the whole body at its first growth (a margin of 100 automaton
diameters): :func:`mca_fem.zone_growth.grow` raises the GrowthError on every rank alike and the
run stops with status "stopped", the reason and a checkpoint. This test launches the job itself
(it runs in the serial suite, as ``test_watchdog.py``), with the watchdog's limit short and a
subprocess timeout, and checks that each rank prints the same status and message. Reference:
the message a serial run of the same scene gives (in this process).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MPIEXEC = Path(sys.executable).parent / "mpiexec"

SCENE = textwrap.dedent('''
    from dataclasses import replace
    from mca_fem.scene import glass, plate_impact

    def failing_scene():
        sc = plate_impact(W=0.024, H=0.012, zone_w=0.008, zone_h=0.004, layer=1e-3,
                          radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, frames=1,
                          end_time=2e-6)
        mat = glass(1e-3)
        sc = replace(sc, materials={n: mat for n in sc.materials})
        return replace(sc, mca=replace(sc.mca, grow=True, grow_margin=100.0))
''')

SCRIPT = SCENE + textwrap.dedent('''
    import sys
    import warnings
    from pathlib import Path
    from mpi4py import MPI
    from mca_fem import run

    comm = MPI.COMM_WORLD
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(failing_scene(), "coupled", sys.argv[1], progress=False)
    # one file per rank: the ranks' stdout lines reach mpiexec's pipe interleaved
    line = f"rank {comm.rank}: {res.status}: {res.summary.get('message')}"
    (Path(sys.argv[2]) / f"rank{comm.rank}.txt").write_text(line)
''')


def _serial_message(tmp_path: Path) -> str:
    from mca_fem import run

    space: dict = {}
    exec(SCENE, space)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(space["failing_scene"](), "coupled", tmp_path / "serial", progress=False)
    assert res.status == "stopped"
    return res.summary["message"]


def test_a_failing_growth_stops_every_rank_with_one_message(tmp_path, ranks=2):
    if not MPIEXEC.exists() or shutil.which(str(MPIEXEC)) is None:
        pytest.skip(f"no mpiexec next to {sys.executable}")
    script = tmp_path / "fail.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "PMIX_", "HYDRA_", "MPI_LOCALNRANKS", "OMPI_"))}
    env.update({"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                "NUMBA_CACHE_DIR": str(ROOT / ".numba-cache"), "MCA_FEM_WATCHDOG_S": "60",
                "MCA_FEM_ERROR_GRACE_S": "10"})
    t0 = time.perf_counter()
    done = subprocess.run([str(MPIEXEC), "-n", str(ranks), sys.executable, str(script),
                           str(tmp_path / "out"), str(tmp_path)], check=False, env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=180)
    wall = time.perf_counter() - t0
    text = done.stdout + done.stderr
    lines = [(tmp_path / f"rank{r}.txt").read_text() if (tmp_path / f"rank{r}.txt").exists()
             else f"rank {r}: no line" for r in range(ranks)]
    print(f"\n{ranks} ranks, {wall:.1f} s, exit {done.returncode}:\n" + "\n".join(lines))
    assert done.returncode == 0, text[-2000:]
    expected = _serial_message(tmp_path)
    assert "the zone would take the whole body" in expected
    assert lines == [f"rank {r}: stopped: {expected}" for r in range(ranks)]
    assert (tmp_path / "out" / "checkpoint").is_dir()
