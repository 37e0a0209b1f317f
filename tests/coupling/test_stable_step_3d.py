"""The coupled step against the weighted FE limit, and an unstable coupled run stopping cleanly.

Found on issue 17's 3D sphere-on-block (mca_fem/bench/coupling3d.py, FE size h = d in the layer):
the first build took its step from the *unweighted* continuum's limit (0.9 x 5.30e-8 = 4.77e-8 s)
while the weighted layer limits the FE region to 4.48e-8 s; the run grew from round-off and,
about 200 steps in, the automata's contact search met positions of 1e16 m, whose cell counts
overflowed an int64 cast in ``pair_search.cell_grid`` and let the binning kernel write outside
its arrays (a segmentation fault).

References:
* the weighted FE limit computed independently: SciPy's Lanczos (eigsh, tol 1e-10) on
  D^-1/2 K D^-1/2 of the assembled weighted stiffness and lumped mass (the solver uses SLEPc at
  1e-8); the chosen step must not exceed the safety fraction of it (relative slack 1e-6, the
  two eigen-solvers' difference is ~1e-9);
* the same scene stepped through the sphere's impact (600 FE steps, 366 broken pairs): its energy
  book closes within 2.5e-3 of the input (measured 2.4e-4; the h = 2 d run of this block closes
  to 4.2e-4, docs/benchmarks.md); at the old step it stopped unstable at FE step 114;
* far-flung finite points: the cell-list pairs equal a brute-force distance check;
* an automaton given a speed that drifts it by more than its radius in one step stops the run
  as unstable at that very FE step, with the message and a checkpoint.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

from mca_fem.mca.pair_search import neighbour_pairs


def test_far_points_pairs_match_brute_force():
    rng = np.random.default_rng(3)
    near = rng.uniform(0.0, 4e-3, (60, 3))
    far = np.array([[2e16, -1e16, 3e15], [2e16, -1e16, 3e15 + 1e-4], [-5e15, 7e15, 1e16]])
    p = np.vstack([near, far])
    cut = 1.2e-3
    got = neighbour_pairs(p, cut)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    i, j = np.nonzero(np.triu(d <= cut, 1))
    want = np.column_stack([i, j])
    np.testing.assert_array_equal(got, want[np.lexsort((want[:, 1], want[:, 0]))])
    assert [60, 61] in got.tolist()


def test_points_spanning_beyond_float_range_rejected():
    p = np.array([[-1e308, 0.0, 0.0], [1e308, 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite box"):
        neighbour_pairs(p, 1e-3)


def _block():
    from mca_fem.bench.coupling3d import sphere_block

    sc = sphere_block("full", h_over_d=1.0, gap=1.1)
    return dataclasses.replace(sc, end_time=2.4e-5,
                               mca=dataclasses.replace(sc.mca, grow=False))


def _weighted_limit(fe) -> float:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    indptr, indices, vals = fe.K.getValuesCSR()
    K = sp.csr_matrix((vals, indices, indptr), shape=fe.K.getSize())
    s = 1.0 / np.sqrt(np.asarray(fe.mass))
    A = sp.diags(s) @ K @ sp.diags(s)
    lam = spla.eigsh(A, k=1, which="LA", tol=1e-10, return_eigenvectors=False)[0]
    return 2.0 / math.sqrt(lam)


@pytest.mark.validation
def test_block_step_within_weighted_fe_limit():
    """~15-30 s: the issue's block at h = d (26,460 FE dofs) built and its K eigen-solved."""
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    sc = _block()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), Path(tempfile.mkdtemp(prefix="stable3d-")))
    cp = cs.coupler
    crit = _weighted_limit(cp.fe)
    assert cp.dt <= sc.mca.safety * crit * (1 + 1e-6), (cp.dt, crit)
    assert cp.dt / cp.k <= cp.mca.dt_crit


@pytest.mark.validation
def test_block_runs_stable_through_contact(tmp_path):
    """~30-90 s: the block at h = d to 24 µs (595 FE steps), the sphere hitting it after ~250."""
    from mca_fem import run

    res = run(_block(), "coupled", tmp_path / "block", progress=False, stop_after_steps=600)
    s = res.summary
    assert res.status in ("completed", "interrupted"), s["message"]
    assert s["dt_fe_s"] <= 0.9 * s["dt_crit_fe_s"] * (1 + 1e-12)
    assert s["max_residual_over_input"] < 2.5e-3  # measured 2.4e-4 (366 broken pairs)


def test_runaway_automaton_stops_as_unstable(tmp_path, monkeypatch):
    """A 2D plate (plate_impact, ~1 s): an automaton set to drift 10 radii in one step."""
    from mca_fem import run
    from mca_fem.coupling.multirate import MultiRateSolver
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.02, H=0.01, zone_w=0.006, zone_h=0.003, layer=1e-3, radius=2.5e-4,
                      h=4e-3, R=0.75e-3, speed=10.0, end_time=2e-5, frames=1)
    sc = dataclasses.replace(sc, mca=dataclasses.replace(sc.mca, grow=False))
    one_step = MultiRateSolver._one_step
    kicked = {}

    def kick(self):
        one_step(self)
        if self.step_count == 7:
            s = self.mca.state
            s.v[0] = [10 * float(self.mca.model.rad[0]) / self.dt_fine, 0.0]
            kicked["step"] = self.step_count

    monkeypatch.setattr(MultiRateSolver, "_one_step", kick)
    res = run(sc, "coupled", tmp_path / "runaway", progress=False)
    assert res.status == "unstable"
    assert "drifts more than 5 times the smallest radius" in res.summary["message"]
    assert "FE step 7" in res.summary["message"]
    assert Path(res.summary["checkpoint"]).exists()
