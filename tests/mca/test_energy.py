"""Energy conservation of the explicit scheme (no damping, no fracture).

Reference: velocity Verlet conserves the half-step energy 1/2 v_{n-1/2} M v_{n+1/2} + W(u_n) of
a conservative system up to a bounded O(dt^2) oscillation. Random velocities (strain amplitude
~1e-4), rotations excited and a P pulse, nu = 0.3, dt = 0.5 dt_crit, 10^4 steps: the energy stays
within 1e-4 of E0 (the law is hypo-elastic in shear, so exact conservation is not expected; the
measured drift is printed).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

MAT = Material(E=1e9, nu=0.3, rho=1000.0)


@pytest.mark.parametrize("kind,cells", [("hex", (20, 20)), ("fcc", (4, 4, 4))])
def test_half_step_energy_is_conserved(kind, cells):
    model = block(kind, cells, 1e-3, MAT, c_moment=0.25)
    solver = MCASolver(model, safety=0.5)
    rng = np.random.default_rng(11)
    s = solver.state
    c, r = MAT.c_p, model.packing.radius
    s.v[:] = 1e-4 * c * rng.standard_normal(s.v.shape) / np.sqrt(model.dim)
    s.om[:] = 1e-4 * c / r * rng.standard_normal(s.om.shape)
    x = model.x0[:, 0]
    width = 4 * r
    s.v[:, 0] += 1e-4 * c * np.exp(-((x - x.min() - 5 * r) / width) ** 2)  # a P pulse
    energies = []
    for _ in range(100):
        solver.step(100)
        energies.append(solver.total_energy())
    e0 = solver.e0
    dev = np.abs(np.array(energies) - e0).max() / e0
    trend = np.polyfit(np.arange(len(energies)), np.array(energies) / e0, 1)[0] * len(energies)
    book = solver.energies()
    print(f"{kind}: max |E - E0|/E0 = {dev:.2e}, linear trend over 1e4 steps {trend:.2e}, "
          f"balance residual {book['residual'] / e0:.2e}")
    assert solver.state.step == 10_000
    assert dev <= 1e-4
