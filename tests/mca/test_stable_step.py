"""The stable step: computed, enforced, and watched when the user allows an unsafe run.

References: the formulation's checked table of dt_crit / (r / c_p) for the local many-body form
(2D hexagonal J = m r^2/2; 3D FCC J = 2 m r^2/5, no moments), 1.5 %, on bodies large enough
that their surfaces shift the limit by < 0.5 % (the limit converges from above with size); velocity Verlet is stable
below dt_crit and unstable above it (a run at 0.95 dt_crit conserves energy; at 1.2 dt_crit the
energy grows and the run stops with a checkpoint).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver, UnstableRunError
from mca_fem.mca.state import load_state

TABLE = {"hex": {0.0: 1.00, 0.25: 1.22, 0.4: 1.73}, "fcc": {0.0: 0.89, 0.25: 1.10, 0.4: 1.55}}


@pytest.mark.parametrize("kind,cells", [("hex", (24, 24)), ("fcc", (8, 8, 8))])
@pytest.mark.parametrize("nu", [0.0, 0.25, 0.4])
def test_dt_crit_matches_table(kind, cells, nu):
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    solver = MCASolver(block(kind, cells, 1e-3, mat, c_moment=0.0))
    ratio = solver.dt_crit * mat.c_p / 1e-3
    print(f"{kind} nu={nu}: dt_crit c_p / r = {ratio:.3f} (table {TABLE[kind][nu]})")
    assert ratio == pytest.approx(TABLE[kind][nu], rel=0.015)


def test_step_above_limit_is_refused():
    mat = Material(E=1e9, nu=0.3, rho=1000.0)
    model = block("hex", (6, 6), 1e-3, mat)
    limit = MCASolver(model).dt_crit
    with pytest.raises(ValueError, match=r"exceeds the stable limit dt_crit = .* allow_unsafe"):
        MCASolver(model, dt=1.01 * limit)


def _excite(solver, seed=5):
    rng = np.random.default_rng(seed)
    s = solver.state
    s.v[:] = 1e-5 * solver.model.materials[0].c_p * rng.standard_normal(s.v.shape)


def test_unsafe_run_is_stopped_with_checkpoint(tmp_path):
    mat = Material(E=1e9, nu=0.3, rho=1000.0)
    model = block("hex", (8, 8), 1e-3, mat)
    limit = MCASolver(model).dt_crit
    stable = MCASolver(model, dt=0.95 * limit, allow_unsafe=True)
    _excite(stable)
    stable.run(2000 * stable.dt)
    assert abs(stable.energies()["residual"]) <= 1e-3 * stable.e0
    bad = MCASolver(model, dt=1.2 * limit, allow_unsafe=True, checkpoint_dir=tmp_path)
    _excite(bad)
    with pytest.raises(UnstableRunError) as err:
        bad.run(5000 * bad.dt)
    assert "dt/dt_crit = 1.200" in str(err.value)
    state, meta = load_state(err.value.checkpoint)
    assert state.step == bad.state.step and meta["dt"] == bad.dt
