"""The energy book of elastic scenes closes (issue 15, item 3).

Reference: the explicit scheme conserves its half-step energy (kinetic as
1/2 v_{n-1/2} M v_{n+1/2}, stored at x_n) up to an O(dt^2) oscillation, so that in a scene
without dissipation ``kinetic + elastic - boundary - external - initial`` stays at that level
when every work is booked on the same time grid as the measure. A term booked at the wrong time
leaves an O(dt) error (it halves with the step); a missing term does not fall at all. Each test
below fails on the book before its fix (figures in the comments) and measures the residual
against a tolerance about ten times what the fixed book leaves.

1. Moving rigid walls (flat punches) of the automata: the wall kernels book the work of a step
   as ``dt F_{n+1} . v_wall``; the Verlet book needs the trapezoid ``dt (F_n + F_{n+1})/2 .
   v_wall``. Their difference telescopes to ``dt/2 P_N`` (P the walls' power), taken off by
   :meth:`mca_fem.mca.energy.EnergyBook.wall_half_step`.
2. Velocity supports of the FE region in mode coupled: the FE solver books their work to the
   half step t_{n+1/2}, the coupled measure is taken at t_n; the work from t_{n-1/2} to t_n
   (:meth:`mca_fem.fem.explicit.ExplicitSolver.half_step_support_work`) was missing from the
   coupled book (the external loads already had their shift).
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest

from mca_fem import run
from mca_fem.case import load_case
from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.scene import punch_on_block

CASE = Path(__file__).resolve().parents[2] / "examples" / "cases" / "plate_with_hole.toml"
GLASS = Material(E=70e9, nu=0.22, rho=2500.0)


def _pressed_block(kind: str, cells: tuple[int, ...], friction: float, safety: float = 0.9):
    """A block on a fixed floor, pressed by a wall moving down at 1 m/s and sideways at
    0.3 m/s (both walls touching, unstressed, at the start), run for 1500 steps' worth of
    0.9 dt_crit (at ``safety``): returns the book."""
    r = 2.5e-4
    model = block(kind, cells, r, GLASS)
    solver = MCASolver(model, safety=safety)
    dim, z = model.dim, model.x0[:, -1]
    up = np.zeros(dim)
    up[-1] = 1.0
    solver.add_wall((z.min() - r) * up, up, friction=friction)
    v = -1.0 * up
    v[0] = 0.3
    solver.add_wall((z.max() + r) * up, -up, friction=friction, velocity=v)
    solver.step(int(1500 * 0.9 / safety))
    return solver.energies()


@pytest.mark.parametrize("kind,cells", [("hex", (12, 8)), ("fcc", (3, 3, 3))])
@pytest.mark.parametrize("friction", [0.0, 0.5])
def test_a_moving_wall_books_its_work_on_the_verlet_grid(kind, cells, friction):
    """Residual over the wall work (0.3 J/m .. 340 J/m): before -6.6e-4 .. -6.7e-4 (hex and
    fcc, either friction); now hex -3.2e-6 / -3.0e-6 (mu 0 / 0.5), fcc -2.6e-6 / -2.4e-6."""
    book = _pressed_block(kind, cells, friction)
    rel = book["residual"] / book["boundary"]
    print(f"{kind} mu={friction}: residual/boundary {rel:+.2e}, friction {book['friction']:.2e}")
    assert book["boundary"] > 0 and book["elastic"] > 0.9 * book["boundary"]
    assert abs(rel) <= 3e-5


def test_punch_on_block_closes_in_mode_mca(tmp_path):
    """scene.punch_on_block (a frictionless punch pressing a block held on 'bottom', 12 P-wave
    transits): residual_over_input before -2.13e-3 (-1.06e-3 at safety 0.45); now -4.3e-6."""
    res = run(punch_on_block(progress=False), "mca", tmp_path / "punch", progress=False)
    rel = res.summary["residual_over_input"]
    print(f"punch on block (mca): residual over input {rel:+.2e}")
    assert abs(rel) <= 5e-5


def test_coupled_velocity_support_work_is_booked_at_the_measure_time(tmp_path):
    """examples/cases/plate_with_hole.toml without its pellet, elastic ('left' fixed, 'right'
    pulled at 1 m/s, the support on the FE region), mode coupled to 3 us: residual_over_input
    before +8.19e-3 (+4.15e-3 at safety 0.45: O(dt)); now +6.4e-8 (+3.5e-8 at 0.45)."""
    scene = load_case(CASE)
    mats = {k: dc.replace(m, strength=None) for k, m in scene.materials.items()}
    scene = dc.replace(scene, materials=mats, projectiles=(),
                       output=dc.replace(scene.output, progress=False))
    res = run(scene, "coupled", tmp_path / "hole", progress=False)
    book = res.summary["energies_J_per_m"]
    rel = res.summary["residual_over_input"]
    print(f"plate with hole, pulled (coupled): residual over input {rel:+.2e}, "
          f"boundary {book['boundary']:.4g} J/m")
    assert book["boundary"] > 0.5  # the pull does work (0.74 J/m)
    assert abs(rel) <= 1e-6


def test_elastic_impact_residual_is_the_schemes_second_order_error(tmp_path):
    """An elastic disc impact (mode mca, the plate and the disc elastic, contact switching on
    and off) leaves a residual of -0.67 % of the input at safety 0.9 (the residual the main
    job's -0.2 % is made of): is a work term missing, or is it the scheme's own error at the
    contact switches (the pair force's kink, crossed inside a step)? A missing term does not
    fall with the step; the Verlet scheme's error does, as dt^2. Measured: -0.67, -0.175,
    -0.045 % at safety 0.9, 0.45, 0.225, orders 1.94 and 1.98; checked: order 2 within 0.2 at
    both halvings, and below 0.1 % of the input at the finest step."""
    from mca_fem.scene import glass, plate_impact

    residual = []
    for safety in (0.9, 0.45, 0.225):
        sc = plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, layer=1e-3,
                          radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, end_time=6e-6,
                          frames=1)
        el = glass(None)
        sc = dc.replace(sc, materials={n: el for n in sc.materials},
                        mca=dc.replace(sc.mca, safety=safety))
        res = run(sc, "mca", tmp_path / f"s{safety}", progress=False)
        assert res.summary["broken_pairs"] == 0
        residual.append(res.summary["residual_over_input"])
    order = [float(np.log2(residual[k] / residual[k + 1])) for k in range(2)]
    print(f"elastic impact residuals {residual}, orders {order}")
    assert all(abs(p - 2.0) < 0.2 for p in order)
    assert abs(residual[-1]) < 1e-3
