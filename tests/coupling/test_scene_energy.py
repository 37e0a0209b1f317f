"""The coupled energy over 10^4 steps on a non-conforming, unstructured handshake (a gmsh
layer around a box zone): the elastic disc impact of :func:`mca_fem.scene.plate_impact`
(unbreakable glass). After the disc has bounced off, elastic waves cross the layer for 10^4
automaton steps.

Reference: conservation (issue #5: within 1e-3 of E0 over 10^4 steps, half-step measure).
* k = 1: the layer's FE size is one automaton diameter, so both stable steps agree (measured
  drift after the impact: below 1e-5);
* k = 2: FE size two diameters, the FE at twice the automata's step (measured: 1.6e-4, the
  bounded O(Δ²) oscillation of the multi-rate book).
The impact itself (contact with friction) costs the MCA contact book 1.2e-3 (k = 1) and 2.5e-3
(k = 2) of the input once (docs/scenes.md, limits); checked within 5e-3.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest


def _build(tmp: Path, h_zone: float):
    import dolfinx_solver  # noqa: F401

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.scene import plate_impact

    sc = plate_impact(speed=10.0, eps_crit=1.0, h_zone=h_zone)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_coupled(sc, load(sc.geometry), tmp)


@pytest.mark.validation
@pytest.mark.parametrize("h_zone, k", [(5e-4, 1), (1e-3, 2)])
def test_coupled_scene_energy_over_1e4_steps(tmp_path, h_zone, k):
    from mca_fem.coupled_run import coupled_book

    cs = _build(tmp_path, h_zone)
    cp = cs.coupler
    assert cp.k == k
    e0 = coupled_book(cs, None)["initial"]
    steps = 0
    while True:  # until the disc has bounced off
        cp.step(50)
        steps += 50 * k
        v = cs.projectiles.mean_velocity("disc", cs.mca.state.v, cs.mca.model.mass)
        if v[1] > 0 and steps >= 1000:
            break
    after_impact = coupled_book(cs, e0)["residual"]
    assert abs(after_impact) <= 5e-3 * e0
    worst, done = 0.0, 0
    while done < 10_000:
        cp.step(50)
        done += 50 * k
        worst = max(worst, abs(coupled_book(cs, e0)["residual"] - after_impact))
    print(f"k = {k}: impact {after_impact / e0:+.2e}, then {done} automaton steps: drift "
          f"{worst / e0:.2e} of E0")
    assert worst <= 1e-3 * e0
