"""A coupled body (FE + automata, conforming strip) rotated rigidly by 90°: with the
corotational continuum (``ExplicitSolver(internal_force="corotational")``) neither region
carries stress, and the coupler hands no force to the layer automata (issue 18, item 3).

Reference: a rigid rotation changes no strain; the stress in the body frame must not change
by more than 1e-8 of E·1e-3 (the issue's tolerance), in one increment of 90° and over 1,000
increments (the laws evaluated after each, as the automata's objectivity test does). The
small-strain continuum under the same motion carries 2(λ+μ)(1 − cos θ) (closed form).
"""

import math

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem.coupling.scenes import StripLayout, strip_fe_mesh, strip_mca_model
from mca_fem.coupling.stepper import CoupledSolver
from mca_fem.fem import ElasticModel, ExplicitSolver
from mca_fem.fem.bcs import rotation_matrix
from mca_fem.materials import Material
from mca_fem.mca.solver import MCASolver

MAT = Material(E=2e11, nu=0.3, rho=7800.0)
TOL = 1e-8 * MAT.E * 1e-3


def _coupled(internal_force: str):
    lay = StripLayout(radius=5e-4, rows=6, fe_left=4, layer=3, mca=4, fe_right=4)
    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(lay), MAT, plane="strain"),
                        internal_force=internal_force)
    mca = MCASolver(strip_mca_model(lay, MAT))
    return CoupledSolver.create(fe, mca, lay.zone(), inline_axis=0, record=False)


def _sig2(sig: np.ndarray) -> np.ndarray:
    """(n, 2, 2) in-plane stress of the automata's (xx, yy, xy, zz) rows."""
    return np.stack([np.stack([sig[:, 0], sig[:, 2]], -1), np.stack([sig[:, 2], sig[:, 1]], -1)],
                    -2)


def rotate(cs, angle_deg: float, increments: int) -> dict:
    """Turn both regions rigidly about the strip's centre in ``increments`` equal steps; the
    forces of both regions after each. Returns the largest FE stress, the automata's
    body-frame stress change, the FE internal force and the carried constraint force per
    overlap automaton, all [Pa] (forces over the automaton's contact area)."""
    fe, mca = cs.fe, cs.mca
    dim = 2
    X = fe.model.V.tabulate_dof_coordinates()[:, :dim]
    x0 = np.asarray(mca.model.x0)
    c = 0.5 * (x0.min(axis=0) + x0.max(axis=0))
    s = mca.state
    sig0 = _sig2(s.sig.copy())
    for k in range(1, increments + 1):
        th = math.radians(angle_deg) * k / increments
        Q = rotation_matrix(np.array([1.0]), th)
        fe.state.u.x.array[:] = ((X - c) @ Q.T + c - X).ravel()
        fe.compute_acceleration(fe.state.t, fe.state.v.x.petsc_vec)
        s.rot_prev[:] = s.rot
        s.x[:] = (x0 - c) @ Q.T + c
        s.rot[:] = th
        mca._forces()
    area = mca.model.packing.contact_area
    body = np.einsum("ji,njk,kl->nil", Q, _sig2(s.sig), Q)
    _, mu_f = cs._force_part()
    out = {"mca": float(np.abs(body - sig0).max()),
           "constraint": float(np.abs(mu_f).max() / cs.h / area),
           "fe_force": float(np.abs(fe._w.ku.array).max() / area)}
    if fe._corot is not None:
        out["fe"] = float(np.abs(fe._corot.stress).max())
    return out


@pytest.mark.parametrize("increments", [1, 1000])
def test_coupled_body_rotated_by_90_degrees(increments):
    cs = _coupled("corotational")
    out = rotate(cs, 90.0, increments)
    print(f"{increments} increment(s): " + ", ".join(f"{k} {v / (MAT.E * 1e-3):.1e}"
                                                     for k, v in out.items()) + " of E*1e-3")
    for k, v in out.items():
        assert v <= TOL, k


def test_small_strain_continuum_is_not_objective():
    """The linear continuum under the same motion: ε = (cos θ − 1) I, so its nodal forces are
    of the order 2(λ+μ)(1 − cos θ) × area (the issue's 1,464 × E·1e-3 for its material)."""
    cs = _coupled("matvec")
    out = rotate(cs, 90.0, 1)
    mu, lam = cs.fe.model.lame()
    print(f"linear: FE force {out['fe_force'] / (MAT.E * 1e-3):.3g} of E*1e-3, "
          f"2(λ+μ) = {2 * (lam + mu) / (MAT.E * 1e-3):.4g}")
    assert out["fe_force"] >= 0.1 * 2 * (lam + mu)
    assert out["mca"] <= TOL  # the automata are objective either way


def test_coupled_energy_book_with_the_corotational_continuum():
    """A small pulse crossing the coupled strip: with the corotational continuum the book
    (CoupledSolver.energies takes the FE strain energy Σ W_e) closes as with the linear one
    (measured over 2,000 steps: 5.0e-7 linear, 1.3e-6 corotational)."""
    out = {}
    for kind in ("matvec", "corotational"):
        lay = StripLayout(radius=5e-4, rows=6, fe_left=8, layer=3, mca=4, fe_right=8)
        fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(lay), MAT, plane="strain"),
                            internal_force=kind)
        cs = CoupledSolver.create(fe, MCASolver(strip_mca_model(lay, MAT)), lay.zone(),
                                  inline_axis=0, record=False)
        X = fe.model.V.tabulate_dof_coordinates()[:, :2]
        u = np.zeros_like(X)
        u[:, 0] = 1e-7 * np.exp(-((X[:, 0] - lay.x(3)) / 3e-3) ** 2)
        fe.set_initial(u.ravel(), None)
        cs.initialise()
        e0 = cs.energies()["total"]
        dev = 0.0
        for _ in range(20):
            cs.step(100)
            dev = max(dev, abs(cs.energies()["total"] - e0) / e0)
        out[kind] = dev
    print(out)
    assert out["matvec"] <= 5e-6
    assert out["corotational"] <= 1.3e-5
