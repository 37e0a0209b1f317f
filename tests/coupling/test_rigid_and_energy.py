"""Rigid translation through the layer, and the coupled energy over many steps.

References: a rigid translation is stress free (exact: the velocities stay uniform and the
automaton stresses stay at the round-off of the positions); the half-step energy of the
coupled velocity-Verlet scheme with an exact velocity projection is conserved (velocity Verlet
on the constrained linear system) up to the MCA law's geometric nonlinearity. Tolerances
(measured): velocity deviation 1e-10 (3.1e-11), MCA stress 2e-12 of E u/d (1.7e-13),
displacement mismatch 5e-12 u (4.7e-13); energy drift 1e-5 of E0 (9.0e-7 over 2000 steps;
1.8e-6 in issue 13), velocity mismatch 1e-10 (1.4e-11).
"""

import numpy as np

from mca_fem.coupling.scenes import StripLayout

from coupled_helpers import coupled_strip

LAYOUT = StripLayout(radius=5e-4, rows=8, fe_left=8, layer=4, mca=6, fe_right=8)


def test_rigid_translation_is_stress_free():
    cs = coupled_strip(LAYOUT)
    v0 = np.array([3.0, -1.5])
    cs.fe.state.v.x.array[:] = np.tile(v0, cs.fe.state.v.x.array.size // 2)
    cs.mca.state.v[:] = v0
    cs.initialise()
    cs.step(300)
    vf = cs.fe.state.v.x.array.reshape(-1, 2)
    dv = max(np.abs(vf - v0).max(), np.abs(cs.mca.state.v - v0).max()) / np.linalg.norm(v0)
    u = np.linalg.norm(v0) * 300 * cs.dt
    mat = cs.mca.model.materials[0]
    sig = np.abs(cs.mca.state.sig).max() / (mat.E * u / (2 * LAYOUT.radius))
    print(f"rigid translation: velocity deviation {dv:.2e}, MCA stress {sig:.2e} of E u/d, "
          f"displacement mismatch {cs.displacement_mismatch() / u:.2e} of u")
    assert dv <= 1e-10
    assert sig <= 2e-12
    assert cs.displacement_mismatch() <= 5e-12 * u


def test_coupled_energy_conserved():
    """A smooth P-like pulse started in the left FE part, 2000 steps at 0.9 of the smaller
    region limit: it crosses the overlap into the automata and back out."""
    cs = coupled_strip(LAYOUT)
    fe = cs.fe
    X = fe.model.V.tabulate_dof_coordinates()[:, :2]
    x_c, width = LAYOUT.x(4), 4 * LAYOUT.dx
    bump = np.exp(-(((X[:, 0] - x_c) / width) ** 2))
    v = np.zeros_like(X)
    v[:, 0] = bump
    v[:, 1] = 0.3 * bump * np.sin(X[:, 1] / LAYOUT.height * np.pi)
    fe.state.v.x.array[:] = v.ravel()
    cs.initialise()
    e0 = cs.energies()["balance"]
    worst = 0.0
    for _ in range(20):
        cs.step(100)
        worst = max(worst, abs(cs.energies()["balance"] - e0) / e0)
    book = cs.energies()
    mismatch = max(r.after for r in cs.records) / np.abs(v).max()
    print(f"energy drift {worst:.2e} of E0 over {cs.step_count} steps; MCA share "
          f"{(book['mca_kinetic'] + book['mca_elastic']) / e0:.3f}; multiplier work "
          f"{book['multiplier_work'] / e0:.1e}; velocity mismatch after correction {mismatch:.1e}")
    assert book["mca_kinetic"] + book["mca_elastic"] > 1e-3 * e0  # the pulse reached the automata
    assert worst <= 1e-5
    assert mismatch <= 1e-10
