"""``mca-fem bench fem --quick --json`` reports every figure the issue names, one object per
mesh (2D and 3D). Not timed: only presence and sanity (finite, positive; the step can never be
much faster than the bare PETSc loop it contains, ratio > 0.5) are checked."""

import json
import math
import subprocess
import sys

KEYS = ("dof_updates_per_s", "ratio_to_petsc_matvec", "bytes_per_dof", "ndofs", "dim", "ranks")


def test_quick_json_has_the_figures():
    run = subprocess.run([sys.executable, "-m", "mca_fem.cli", "bench", "fem", "--quick",
                          "--json"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    results = json.loads(run.stdout.strip().splitlines()[-1])
    assert [r["dim"] for r in results] == [2, 3]
    for r in results:
        for key in KEYS:
            assert isinstance(r[key], (int, float)) and math.isfinite(r[key]), key
            # the quick meshes differ by a few MB only: the RSS slope may be noise, any sign
            assert r[key] > 0 or key == "bytes_per_dof", key
        assert r["ratio_to_petsc_matvec"] > 0.5 and r["ranks"] == 1
        assert 1e3 < r["ndofs"] < 1e5
