"""Near incompressibility: the computed stable step holds, fracture does not (docs/theory-mca.md,
"Integration and the stable step").

References (measured):
- a free 2D hex block at ν = 0.4999999 (λ/G = 5e6) runs at 0.99 Δt_crit with its book closed
  to ~1e-6 of the energy and blows up at 1.02 Δt_crit within 1000 steps (the same holds for
  every ν from 0.3 to 0.5 − 5e-14: the limit is sharp to 1 %);
- the glass bar of examples/cases/bar_tension.toml, pulled to fracture: the breaks release
  +0.040 J/m at ν = 0.45 and −0.090 J/m at ν = 0.49 (at 0.4999999 the bar shatters and the run
  stops as unstable at step 110,160 whatever the step): a broken pair's automata gain more
  pressure energy than the pair held. Hence ``Material`` refuses fracture above
  ``NU_MAX_BREAKABLE`` = 0.45 and names the limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.materials import NU_MAX_BREAKABLE, Material
from mca_fem.mca import params as P
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import box, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.solver import MCASolver

NU = 0.4999999


def test_a_breakable_material_near_incompressibility_is_refused_with_the_limit():
    brittle = Fracture("strain", eps_crit=1e-3)
    with pytest.raises(ValueError, match=r"nu = 0.4999999 with fracture.*nu <= 0.45"):
        Material(E=70e9, nu=NU, rho=2500.0, strength=brittle)
    with pytest.raises(ValueError, match="nu <= 0.45"):
        Material(E=70e9, nu=0.3, rho=2500.0, strength=brittle).with_(nu=0.46)
    assert Material(E=70e9, nu=NU_MAX_BREAKABLE, rho=2500.0, strength=brittle)
    assert Material(E=70e9, nu=NU, rho=2500.0)  # unbreakable: accepted
    assert Material(E=70e9, nu=NU, rho=2500.0, strength=Fracture("none"))


def _block(ratio: float) -> tuple[MCASolver, float]:
    r = 1e-3
    pk = fill_region("hex", r, box([0, 0], [16 * r, 16 * r]), [0, 0], [16 * r, 16 * r])
    model = build_model(pk, Material(E=1e9, nu=NU, rho=1000.0))
    dt_crit = MCASolver(model).dt_crit
    solver = MCASolver(model, dt=ratio * dt_crit, allow_unsafe=True)
    rng = np.random.default_rng(0)
    solver.state.v[:] = rng.normal(0.0, 1e-3, solver.state.v.shape)
    solver.state.om[:] = rng.normal(0.0, 1.0, solver.state.om.shape)
    return solver, dt_crit


def test_the_computed_step_holds_near_incompressibility():
    solver, _ = _block(0.99)
    solver.step(3000)
    book = solver.energies()
    assert np.isfinite(book["residual"])
    assert abs(book["residual"]) <= 1e-4 * book["initial"], book
    solver, _ = _block(1.02)
    with np.errstate(all="ignore"):
        solver.step(1000)
        book = solver.energies()
    assert not (abs(book["residual"]) <= book["initial"]), book  # blown up (or NaN)


def _bar(nu: float) -> MCASolver:
    """The glass bar of examples/cases/bar_tension.toml (r = 0.1 mm, strain criterion 1e-3),
    the fracture criterion set on the model directly (Material refuses it above 0.45)."""
    r, L, H = 1e-4, 0.012, 0.002
    pk = fill_region("hex", r, box([0, 0], [L, H]), [0, 0], [L, H])
    model = build_model(pk, Material(E=70e9, nu=nu, rho=2500.0))
    model.mat[:, P.CRIT] = P.CRIT_STRAIN
    model.mat[:, P.CRIT_A] = 1e-3
    solver = MCASolver(model, contacts=True)
    x = pk.points
    solver.add_bc(np.flatnonzero(x[:, 0] < x[:, 0].min() + 1.5 * r), "fixed")
    solver.add_bc(np.flatnonzero(x[:, 0] > x[:, 0].max() - 1.5 * r), "velocity", [2.0, 0.0],
                  lambda t: min(t / 2e-6, 1.0))
    solver.run(6e-6)
    return solver


def test_breaks_release_energy_up_to_the_limit_and_not_near_incompressibility():
    ok = _bar(NU_MAX_BREAKABLE).energies()
    bad = _bar(0.49).energies()
    assert ok["broken"] > 0.02, ok  # measured 0.040 J/m
    assert bad["broken"] < -0.03, bad  # measured -0.090 J/m: the breaks make energy
