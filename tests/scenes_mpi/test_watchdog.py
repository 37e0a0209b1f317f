"""The MPI watchdog (:mod:`mca_fem.runner.watchdog`): a hang or an error on one rank ends the
job within seconds with a message naming the stage, instead of waiting forever.

These tests launch ``mpiexec -n 2`` / ``-n 3`` themselves on a small coupled scene with a defect
injected on one rank (an extra collective, an error), with the limits set short through the
environment; they run in the serial suite (not under an outer ``mpiexec``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MPIEXEC = Path(sys.executable).parent / "mpiexec"

SCRIPT = textwrap.dedent('''
    import sys
    from mpi4py import MPI
    import mca_fem.coupled_run as cr
    from mca_fem import run
    from mca_fem.runner import steppers
    from mca_fem.scene import MCASettings, MeshBuilder, Output, Scene, Support, glass

    comm = MPI.COMM_WORLD
    defect, out = sys.argv[1], sys.argv[2]
    real = cr._check_sizes

    def check_sizes(scene, zone, layer_h, unsafe=False):
        real(scene, zone, layer_h, unsafe)
        if defect == "setup-hang" and comm.rank == 0:
            comm.Barrier()  # a collective the other ranks never enter
        if defect == "setup-error" and comm.rank == comm.size - 1:
            raise ValueError(f"injected refusal on rank {comm.rank}")

    cr._check_sizes = check_sizes
    real_record = steppers.CoupledStepper.record

    def record(self):
        if defect == "step-hang" and self.step >= 40 and comm.rank == 0:
            comm.Barrier()
        return real_record(self)

    steppers.CoupledStepper.record = record
    mat = glass(None)
    geo = MeshBuilder("plate_with_hole", {"W": 0.012, "H": 0.008, "d": 0.002, "h": 1e-3,
                                          "zone_radius": 0.0018, "layer": 0.001,
                                          "h_zone": 5e-4})
    scene = Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                  MCASettings(radius=2.5e-4, zone="mca_zone"), end_time=3e-6,
                  supports=[Support("left"), Support("right", "velocity", [0.5, 0.0])],
                  output=Output(frames=1, energy_every=20, progress=False))
    res = run(scene, "coupled", out, progress=False)
    print("completed", res.status, flush=True)
''')


def _launch(tmp_path: Path, ranks: int, defect: str, env_extra: dict) -> tuple[int, str, float]:
    if not MPIEXEC.exists() or shutil.which(str(MPIEXEC)) is None:
        pytest.skip(f"no mpiexec next to {sys.executable}")
    script = tmp_path / "watched.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "PMIX_", "HYDRA_", "MPI_LOCALNRANKS", "OMPI_"))}
    env.update({"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                "NUMBA_CACHE_DIR": str(ROOT / ".numba-cache"), **env_extra})
    for attempt in range(2):
        t0 = time.perf_counter()
        done = subprocess.run([str(MPIEXEC), "-n", str(ranks), sys.executable, str(script),
                               defect, str(tmp_path / f"out{attempt}")], check=False, env=env,
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
        text = done.stdout + done.stderr
        # a job that printed nothing at all never started its ranks (seen once in a loaded
        # suite, exit code != 0 and no output): launch it once more; the watchdog's own
        # messages are what the tests check
        if text.strip():
            break
    return done.returncode, text, time.perf_counter() - t0


@pytest.mark.parametrize("ranks", [2, 3])
def test_a_hang_in_the_set_up_aborts_with_the_stage(tmp_path, ranks):
    """Rank 0 enters a collective the others never reach: after MCA_FEM_WATCHDOG_S = 5 s the
    job ends, with the stage named ("set-up of the coupled run")."""
    code, text, wall = _launch(tmp_path, ranks, "setup-hang", {"MCA_FEM_WATCHDOG_S": "5"})
    print(f"\n{ranks} ranks, {wall:.1f} s:\n{text[-600:]}")
    assert code != 0 and "completed" not in text
    assert "stage 'set-up of the coupled run' has not finished after 5 s" in text
    assert wall < 60  # (the rank whose line says "aborting every rank" may be cut short)


def test_a_hang_while_stepping_names_the_output_interval(tmp_path):
    """A hang after step 40: the stage named is the output interval it happened in."""
    code, text, wall = _launch(tmp_path, 2, "step-hang", {"MCA_FEM_WATCHDOG_S": "5"})
    print(f"\n{wall:.1f} s:\n{text[-600:]}")
    assert code != 0 and "completed" not in text
    assert "stage 'the output interval from step" in text


@pytest.mark.parametrize("ranks", [2, 3])
def test_an_error_on_one_rank_only_ends_the_job_with_its_message(tmp_path, ranks):
    """An error on the last rank only, where the others go on into the next collective: the
    failing rank waits MCA_FEM_ERROR_GRACE_S = 3 s for them, then prints its error and ends the
    job (no rank waits for the watchdog's long limit)."""
    code, text, wall = _launch(tmp_path, ranks, "setup-error",
                               {"MCA_FEM_ERROR_GRACE_S": "3", "MCA_FEM_WATCHDOG_S": "120"})
    print(f"\n{ranks} ranks, {wall:.1f} s:\n{text[-600:]}")
    assert code != 0 and "completed" not in text
    assert f"ValueError: injected refusal on rank {ranks - 1}" in text
    assert "aborting every rank" in text and wall < 90
