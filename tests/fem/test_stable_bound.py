"""The proven lower bound of the continuum's stable step (``stable.frequency_bounds``, used
by a growing zone's rebuilds) against the eigen-solve (SLEPc, ``stable.max_frequency``)."""

import numpy as np
import pytest

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver, bcs, load, stable

from fem_helpers import STEEL


def _model(kind: str) -> ElasticModel:
    if kind == "2d":  # unstructured (gmsh) triangles, graded into a zone
        geo = load(meshes.rectangle(0.04, 0.02, 2e-3, zone=(0.01, 0.01, 0.03, 0.02),
                                    layer=2e-3, h_zone=5e-4))
    elif kind == "2d-structured":
        geo = load(meshes.rectangle(0.04, 0.02, 1e-3, structured=True))
    else:
        geo = load(meshes.box(0.02, 0.01, 0.01, 2.5e-3))
    return ElasticModel.create(geo, STEEL)


def _weighted(model: ElasticModel) -> None:
    """A handshake-like weight α in [0.05, 1] ramping across the body (as the layer's)."""
    x = model.alpha.function_space.tabulate_dof_coordinates()[:, 0]
    model.alpha.x.array[:] = np.clip((x - x.min()) / np.ptp(x) * 2.0, 0.05, 1.0)


@pytest.mark.parametrize("kind", ["2d", "2d-structured", "3d"])
@pytest.mark.parametrize("weights", [False, True])
def test_bounds_hold_and_approach_the_limit(kind, weights):
    """Every bound is at least ω_max of the eigen-solve (to its 1e-8 tolerance), the bounds do
    not increase, and the step of the 30th is within 15 % of the eigen-solve's limit (measured
    0.3-4.7 %: ρ(|A|) lies above λ_max(A)); the first (the row sums, Gershgorin: 0.80-0.94 of
    the limit) is the loosest."""
    model = _model(kind)
    if weights:
        _weighted(model)
    K, m = model.assemble_stiffness(), model.lumped_mass()
    omega = stable.max_frequency(K, m)
    bounds = np.array(list(stable.frequency_bounds(K, m, steps=30)))
    ratio = omega / bounds  # = the bound's step over the limit
    print(f"{kind} weights={weights}: step ratio first {ratio[0]:.3f}, 5th {ratio[5]:.3f}, "
          f"30th {ratio[-1]:.4f}")
    assert np.all(bounds >= omega * (1.0 - 1e-8))
    assert np.all(np.diff(bounds) <= 0.0)
    assert ratio[-1] > 0.85
    assert ratio[0] < ratio[-1]


def test_solver_limit_within_proving_step():
    """ExplicitSolver.critical_dt inside ``stable.proving_step``: a step the bounds cover gives
    a limit ≤ the eigen-solve's and whose safety fraction covers the step (``limit_is_bound``);
    a step no bound covers (0.99 of the safe step: above the 30th bound's) gives the
    eigen-solve's limit bit for bit; outside the context the eigen-solve as always."""
    model = _model("2d")
    exact = ExplicitSolver(model, [bcs.Fixed("left")])
    assert not exact.limit_is_bound
    step = 0.8 * exact.safety * exact.dt_crit
    with stable.proving_step(step):
        bound = ExplicitSolver(model, [bcs.Fixed("left")], dt=step)
    assert bound.limit_is_bound
    assert bound.dt_crit <= exact.dt_crit
    assert bound.safety * bound.dt_crit >= step
    with stable.proving_step(0.99 * exact.safety * exact.dt_crit):
        solved = ExplicitSolver(model, [bcs.Fixed("left")])
    assert not solved.limit_is_bound
    assert solved.dt_crit == exact.dt_crit
    with stable.proving_step(step):
        bound.reassemble()  # the weights' second limit: bounded too
    assert bound.limit_is_bound and bound.dt_crit <= exact.dt_crit


def test_proving_step_refuses_a_bad_step():
    """A step that is not a finite number > 0 is refused, naming the parameter."""
    for bad in (0.0, -1e-8, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="step must be a finite number > 0"):
            with stable.proving_step(bad):
                pass
