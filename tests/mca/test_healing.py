"""Healing: unlinked pairs pressed together long enough relink (optional, per material).

A block is cut along its middle (the pairs across x = 0 set unlinked), squeezed between
prescribed-velocity ends for 20 us, then pulled. The opening of the cut is measured as the
separation of the two 1.2 mm bands beside it over the separation of the ends (an intact body
stretched uniformly gives 0.06). References: with a healing pressure below the contact pressure
every cut pair relinks (both sides of each pair together) and the pulled block carries tension
across the former cut like an intact one (opening < 0.15); with a healing pressure above the
contact pressure none relinks and the cut opens (> 0.5). Healing changes no stored energy: the
book closes to 1 % of the boundary work.
"""

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver


def cut_block(healing_pressure):
    mat = Material(E=1e9, nu=0.25, rho=1000.0, healing_pressure=healing_pressure,
                   healing_time=5e-6)
    model = block("hex", (20, 10), 0.5e-3, mat)
    solver = MCASolver(model, safety=0.8)
    s = solver.state
    rows = np.repeat(np.arange(model.n), model.capacity)
    x = model.x0[:, 0]
    nb = np.maximum(s.nbr, 0)
    across = (s.nbr >= 0) & (np.sign(x[rows] + 1e-9) != np.sign(x[nb] + 1e-9))
    s.st[across] = P.CONTACT
    solver.contacts = True
    xmax = x.max()
    push = lambda t: float(np.clip((20e-6 - t) / 5e-6, -1.0, 1.0))  # squeeze, then pull
    solver.add_bc(x > xmax - 0.6e-3, "velocity", [-0.2, 0.0], push)
    solver.add_bc(x < -xmax + 0.6e-3, "velocity", [0.2, 0.0], push)
    return solver, across


def opening(solver):
    """Mean x-gap growth across the cut relative to the ends' separation growth."""
    x0 = solver.model.x0[:, 0]
    u = solver.state.x[:, 0] - x0
    near_l = (x0 < 0) & (x0 > -1.2e-3)
    near_r = (x0 > 0) & (x0 < 1.2e-3)
    gap = u[near_r].mean() - u[near_l].mean()
    ends = u[x0 > x0.max() - 0.6e-3].mean() - u[x0 < -x0.max() + 0.6e-3].mean()
    return gap / ends


def test_sustained_pressure_heals_the_cut():
    solver, across = cut_block(healing_pressure=1e4)
    solver.run(15e-6)
    healed = (solver.state.st[across] == P.LINKED).mean()
    print(f"fraction of the cut relinked after the squeeze: {healed:.3f}")
    assert healed == 1.0
    solver.run(60e-6)
    ratio = opening(solver)
    book = solver.energies()
    print(f"healed: cut opening / end displacement = {ratio:.3e}, "
          f"balance {book['residual']:.2e} J/m of boundary work {book['boundary']:.2e}")
    assert (solver.state.st[across] == P.LINKED).all()
    assert abs(ratio) < 0.15
    assert abs(book["residual"]) <= 0.01 * abs(book["boundary"])


def test_too_little_pressure_does_not_heal():
    solver, across = cut_block(healing_pressure=1e9)
    solver.run(60e-6)
    ratio = opening(solver)
    print(f"not healed: cut opening / end displacement = {ratio:.3f}")
    assert not (solver.state.st[across] == P.LINKED).any()
    assert ratio > 0.5
