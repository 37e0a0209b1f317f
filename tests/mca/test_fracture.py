"""A notched plate pulled apart breaks from the notch tip, and its energy book closes.

2D plane strain, hexagonal packing, brittle (equivalent-strain criterion), edge notch at
mid-height; top and bottom rows pulled apart at a prescribed velocity ramped over 10 us.
References: the stress concentration at a notch tip makes the first unlinked pair lie at the
tip (within 2 automaton diameters) and the crack then crosses the ligament (two fragments);
energy conservation: kinetic + elastic + broken + clipped + friction - boundary work = E0 with a
residual <= 1 % of the work done by the supports (the work of clipped tensile contact forces is
booked as its own term).
"""

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, difference, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.solver import MCASolver

R = 0.25e-3
W, H = 20e-3, 12e-3
NOTCH = 6e-3  # length from the left edge


def notched_plate(eps_crit=1.2e-3, velocity=1.0):
    notch = box([-1.0, -0.6 * R], [NOTCH, 0.6 * R])
    region = difference(box([0, -H / 2], [W, H / 2]), notch)
    pk = fill_region("hex", R, region, [0, -H / 2], [W, H / 2])
    mat = Material(E=70e9, nu=0.22, rho=2500.0, strength=Fracture("strain", eps_crit=eps_crit))
    solver = MCASolver(build_model(pk, mat, c_moment=0.25), safety=0.8)
    y = pk.points[:, 1]
    ramp = lambda t: min(t / 10e-6, 1.0)
    solver.add_bc(y > H / 2 - 1.5 * R, "velocity", [0.0, velocity], ramp, name="top")
    solver.add_bc(y < -H / 2 + 1.5 * R, "velocity", [0.0, -velocity], ramp, name="bottom")
    return solver


def test_notched_plate_breaks_from_tip_and_energy_closes():
    solver = notched_plate()
    rows = np.repeat(np.arange(solver.model.n), solver.model.capacity)
    first = None
    while solver.state.t < 60e-6:
        solver.step(20)
        if first is None and (solver.state.st == P.CONTACT).any():
            k = np.flatnonzero(solver.state.st == P.CONTACT)
            mids = 0.5 * (solver.model.x0[rows[k]] + solver.model.x0[solver.state.nbr[k]])
            first = mids
    assert first is not None, "the plate did not break"
    dist = np.linalg.norm(first - [NOTCH, 0.0], axis=1).min()
    book = solver.energies()
    frag = np.bincount(solver.fragments())
    work = book["boundary"]
    print(f"first break {dist / (2 * R):.2f} d from the tip; fragments of size {frag[:3]}; "
          f"work {work:.3e} J/m, broken {book['broken']:.3e}, clipped {book['clipped']:.2e}, "
          f"friction {book['friction']:.2e}, residual {book['residual'] / work:.2e} of the work")
    assert dist <= 2 * (2 * R)
    assert frag[1] > 0.2 * solver.model.n, "the crack should separate the plate in two"
    assert abs(book["residual"]) <= 0.01 * work
