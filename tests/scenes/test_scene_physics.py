"""Scenes run in mca mode, checked against elastic closed forms (2D plane strain).

References: uniaxial in-plane stress under plane strain has sigma_xx = E' eps_xx with
E' = E / (1 - nu^2). The MCA body's cross-section per unit thickness is its rows times the hex
row spacing sqrt(3) r (the cell area 2 sqrt(3) r^2 per automaton over the 2r pitch), its
width per row the columns times 2r.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem import run
from mca_fem.scene import bar_in_tension, glass, punch_on_block


@pytest.fixture(scope="module")
def bar(tmp_path_factory):
    scene = bar_in_tension(progress=False)
    return scene, run(scene, out=tmp_path_factory.mktemp("bar"))


def test_bar_reaction_matches_EA_eps(bar):
    """Bar held on 'left', pulled on 'right' at 0.5 m/s (ramped over 4 transits, 10 transits):
    the slope of the reaction against the pull displacement over the second half of the run is
    E' A / L_free within 3 %. L_free = L - r: the supports take the automata within one radius of
    their boundary (x = 0 and r on alternate rows), so the free length is L on even rows and
    L - 2r on odd ones. Measured: 0.983 (the clamped ends also stop the lateral contraction)."""
    scene, res = bar
    assert res.status == "completed"
    r, mat = scene.mca.radius, scene.materials["domain"]
    L = scene.geometry.args["L"]
    x0 = res.solver.model.x0
    rows = np.unique(np.round(x0[:, 1] / (math.sqrt(3) * r))).size
    area = rows * math.sqrt(3) * r
    e_plane = mat.E / (1 - mat.nu**2)
    a = res.loads
    d, f = a["right_disp_x"], -a["right_force_x"]  # f > 0: tension
    late = d > 0.5 * d.max()
    slope = np.polyfit(d[late], f[late], 1)[0]
    ratio = slope / (e_plane * area / (L - r))
    assert abs(ratio - 1) < 0.03, ratio


def test_bar_is_in_equilibrium_and_conserves_energy(bar):
    """Quasi-static at the end: the two reactions balance within 2 %; the energy book closes to
    1e-6 of the work put in (no fracture: glass() is unbreakable here)."""
    _, res = bar
    left, right = res.loads["left_force_x"][-1], res.loads["right_force_x"][-1]
    assert abs(left + right) < 0.02 * abs(right)
    assert abs(res.summary["residual_over_input"]) < 1e-6
    assert res.summary["broken_pairs"] == 0 and res.summary["fragments"] == 1


def test_flat_punch_force_matches_block_stiffness(tmp_path):
    """Frictionless flat punch pressing a block held on 'bottom' (1 m/s, 12 transits): contact
    force against punch travel, slope over the second half, is E' W_row / H_rows within 5 %
    (the wall contact adds a compliance of order r/H; measured 0.984), and the reported peak
    load is that stiffness times the deepest travel within 5 % (measured 0.989)."""
    scene = punch_on_block(progress=False)
    res = run(scene, out=tmp_path / "punch")
    r, mat = scene.mca.radius, scene.materials["domain"]
    x0 = res.solver.model.x0
    rows = np.unique(np.round(x0[:, 1] / (math.sqrt(3) * r))).size
    cols = np.unique(np.round(x0[:, 0] / r)).size  # hex: alternate rows offset by r
    width = (cols + 1) / 2 * 2 * r
    d, f = -res.loads["punch_disp_y"], res.loads["punch_force_y"]
    late = d > 0.5 * d.max()
    slope = np.polyfit(d[late], f[late], 1)[0]
    k = mat.E / (1 - mat.nu**2) * width / (rows * math.sqrt(3) * r)
    ratio = slope / k
    # the reported peak load is reached at the deepest travel: the closed-form stiffness times
    # that travel, with the same wall-contact compliance as the slope
    peak = res.summary["peak_loads_N_per_m"]["punch"]["peak_force"]
    peak_ratio = peak / (k * d.max())
    print(f"punch: slope {ratio:.4f}, reported peak {peak_ratio:.4f} of E' W / H x travel")
    assert abs(ratio - 1) < 0.05, ratio
    assert abs(peak_ratio - 1) < 0.05, peak_ratio


def test_bar_breaks_when_pulled_past_the_failure_strain(tmp_path):
    """With eps_crit = 1e-3 and a pull to a mean strain of about 2e-3 the bar breaks into at
    least two fragments, each larger than 10 automata, and the reaction drops below 10 % of its
    peak."""
    scene = bar_in_tension(L=0.012, H=0.002, radius=1e-4, speed=4.0, transits=12,
                           material=glass(1e-3), progress=False)
    res = run(scene, out=tmp_path / "broken")
    sizes = res.summary["fragment_sizes"]
    assert len([s for s in sizes if s > 10]) >= 2
    f = np.abs(res.loads["left_force_x"])
    assert f[-1] < 0.1 * f.max()
