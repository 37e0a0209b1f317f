"""``mca-fem bench modes``: one scene in fem, mca and coupled, pulled to failure (quick size).

References and tolerances: the continuum's reaction follows the static stiffness of the same
mesh and supports (a static solve, 68.49 kN/m per um at r = 0.4 mm): slope and end reaction
within 5e-3 and 3e-3 (measured 6.8e-4, 2.5e-4); the
all-MCA run is the reference of the coupled one: the first fracture's load within 10 %
(measured 975 against 994 kN/m, at the same pull) and both break pairs (195 and 199), with a
third of the automata; energy residuals below 1 % of the input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.bench import modes


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    result = modes.run_modes(4e-4, 1.0, tmp_path_factory.mktemp("modes"))
    modes.plot(result, tmp_path_factory.mktemp("fig") / "modes.png")
    return result


@pytest.fixture(scope="module")
def rows(result):
    return {r["mode"]: r for r in result["rows"]}


def static_stiffness():
    """Reaction on 'left' per unit pull of 'right' [N/m per m] of the same mesh and supports
    (both edges clamped, 'right' moved in x), from a static linear solve: 2 W / u^2 with
    W = u.K u / 2 the strain energy. An other solution of the FE run's quasi-static state."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.fem import bcs, solve_static
    from mca_fem.fem.geometry import load
    from mca_fem.fem.model import ElasticModel

    sc = modes.scene(4e-4, 1.0)
    model = ElasticModel.create(load(sc.geometry), sc.materials["domain"], plane="strain")
    u0 = 1e-6
    u = solve_static(model, [bcs.Displacement("left", [0.0, 0.0]),
                             bcs.Displacement("right", [u0, 0.0])], solver="mumps")
    K = model.assemble_stiffness()
    x, y = K.createVecRight(), K.createVecRight()
    x.array[:] = u.x.petsc_vec.array
    K.mult(x, y)
    return x.dot(y) / u0**2


def test_fem_reaction_is_the_static_stiffness(result, rows):
    """The continuum's reaction against the pull follows the static stiffness of the same
    mesh: the slope over the second half of the pull within 5e-3 (measured -6.8e-4: the ramp
    over 4 transits leaves a small elastic ripple), the end reaction within 3e-3 (measured
    -2.5e-4)."""
    fem = rows["fem"]
    assert math.isnan(fem["first_peak_N_per_m"]) and fem["broken_pairs"] == 0
    pull, force = result["pictures"]["fem"][2], result["pictures"]["fem"][3]
    late = pull > 0.5 * pull.max()
    slope = np.polyfit(pull[late], force[late], 1)[0]
    k = static_stiffness()
    end = fem["end_reaction_N_per_m"] / (k * fem["end_pull_m"])
    print(f"\nfem: slope {slope / k - 1:+.1e}, end reaction {end - 1:+.1e} off the static "
          f"stiffness {k / 1e9:.3f} kN/m per um")
    assert slope == pytest.approx(k, rel=5e-3)
    assert end == pytest.approx(1.0, rel=3e-3)


def test_coupled_breaks_like_all_mca(rows):
    mca, cpl = rows["mca"], rows["coupled"]
    print(f"\nfirst fracture: mca {mca['first_peak_N_per_m']:.4g}, coupled "
          f"{cpl['first_peak_N_per_m']:.4g} N/m; automata {mca['automata']} / {cpl['automata']}")
    assert abs(cpl["first_peak_N_per_m"] / mca["first_peak_N_per_m"] - 1) <= 0.10
    assert mca["broken_pairs"] > 50 and cpl["broken_pairs"] > 50
    assert cpl["automata"] < 0.5 * mca["automata"]
    for r in rows.values():
        assert abs(r["residual_over_input"]) < 0.01
