"""Finite rotations of the continuum: the corotational P1 internal force
(:mod:`mca_fem.fem.corotational`, ``ExplicitSolver(internal_force="corotational")``) and the
rigid-rotation support (:class:`mca_fem.fem.bcs.Rotation`); issue 18, item 3.

References: the linear stiffness dolfinx assembles (small strains), the closed form of a
rigidly rotated and of a rotated prestressed body (Q (D ε0) Qᵀ), the exact rigid path
c + Q(ωt)(X − c), and the energy book. Stress tolerance 1e-8 of E·1e-3 (the issue's).
"""

import math

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver
from mca_fem.fem.bcs import Rotation, rotation_matrix
from mca_fem.fem.geometry import load
from mca_fem.materials import Material

MAT = Material(E=2e11, nu=0.3, rho=7800.0)
TOL = 1e-8 * MAT.E * 1e-3


def _model(dim: int, h: float = 1e-3) -> ElasticModel:
    if dim == 2:
        return ElasticModel.create(load(meshes.rectangle(0.01, 0.005, h)), MAT, plane="strain")
    return ElasticModel.create(load(meshes.box(0.004, 0.003, 0.002, h)), MAT)


def _omega(dim: int) -> np.ndarray:
    return np.array([1.0]) if dim == 2 else np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)


def _force(solver, u: np.ndarray) -> np.ndarray:
    solver.state.u.x.array[:] = u
    solver._internal(solver.state.u, solver._w.ku)
    return solver._w.ku.array.copy()


@pytest.mark.parametrize("dim", [2, 3])
def test_small_strain_is_the_linear_element(dim):
    """f(u) = K u + O(|∇u|²): the relative difference falls ∝ the amplitude."""
    model = _model(dim)
    lin = ExplicitSolver(model, track_energy=False)
    cor = ExplicitSolver(model, internal_force="corotational", track_energy=False)
    X = model.V.tabulate_dof_coordinates()[:, :dim]
    shape = np.random.default_rng(3).standard_normal(X.shape).ravel()
    rel = []
    for amp in (1e-7, 1e-8):
        u = amp * shape
        a, b = _force(lin, u), _force(cor, u)
        rel.append(np.abs(a - b).max() / np.abs(a).max())
    print(f"{dim}D: relative difference {rel}")
    assert rel[1] <= 6e-5  # measured 6.2e-6 (2D), 6.5e-6 (3D) at 1e-8
    assert rel[1] / rel[0] == pytest.approx(0.1, rel=0.1)  # first order in the amplitude


@pytest.mark.parametrize("angle", [10.0, 45.0, 90.0, 180.0])
@pytest.mark.parametrize("prestrain", [0.0, 1e-3])
@pytest.mark.parametrize("dim", [2, 3])
def test_rotated_body_in_one_go(dim, angle, prestrain):
    """u = (Q (I + ε0) − I) X: the stress is Q (D ε0) Qᵀ exactly (Biot strain U − I = ε0);
    the linear element gives 2(λ+μ)(1 − cos θ) on the diagonal (2D, no prestrain)."""
    model = _model(dim)
    cor = ExplicitSolver(model, internal_force="corotational", track_energy=False)
    X = model.V.tabulate_dof_coordinates()[:, :dim]
    Q = rotation_matrix(_omega(dim), math.radians(angle))
    eps0 = prestrain * (np.eye(dim) + 0.5 * np.ones((dim, dim)))
    F = Q @ (np.eye(dim) + eps0)
    f = _force(cor, (X @ F.T - X).ravel())
    mu, lam = model.lame()
    sig0 = 2 * mu * eps0 + lam * np.trace(eps0) * np.eye(dim)
    err = np.abs(cor._corot.stress - Q @ sig0 @ Q.T).max()
    print(f"{dim}D {angle} deg prestrain {prestrain}: stress error {err / (MAT.E * 1e-3):.1e} "
          f"of E*1e-3")
    assert err <= TOL
    if prestrain == 0.0:
        assert np.abs(f).max() <= TOL * 1e-3 ** (dim - 1)  # nodal forces [N]: σ × area
    if dim == 2 and prestrain == 0.0:
        lin = ExplicitSolver(model, track_energy=False)
        import dolfinx.fem as fem

        lin.state.u.x.array[:] = (X @ Q.T - X).ravel()
        space = fem.functionspace(model.mesh, ("DG", 0, (2, 2)))
        s = fem.Function(space)
        s.interpolate(fem.Expression(model.sigma(lin.state.u), space.element.interpolation_points))
        xx = s.x.array.reshape(-1, 4)[:, 0]
        closed = 2 * (lam + mu) * (math.cos(math.radians(angle)) - 1.0)
        assert np.allclose(xx, closed, rtol=1e-9, atol=TOL)


@pytest.mark.parametrize("dim", [2, 3])
def test_rotation_support_over_1000_steps(dim):
    """Every node driven by Rotation about a point: after 1,000 steps to 90° the nodes are on
    the exact rigid path (linear or corotational: the support moves every node) and the
    corotational stress is ≤ 1e-8 E·1e-3."""
    model = _model(dim)
    dt = ExplicitSolver(model, track_energy=False).dt
    omega = _omega(dim) * (0.5 * math.pi / (1000 * dt))
    centre = [0.003, 0.001] if dim == 2 else [0.001, 0.002, 0.0005]
    out = {}
    for kind in ("corotational", "matvec"):
        s = ExplicitSolver(model, [Rotation("domain", centre, omega)], dt=dt,
                           internal_force=kind)
        s.step(1000)
        X = model.V.tabulate_dof_coordinates()[:, :dim]
        Q = rotation_matrix(omega, s.state.t)
        exact = (X - centre) @ Q.T + centre - X
        out[kind] = (np.abs(s.state.u.x.array - exact.ravel()).max(), s)
    path, cor = out["corotational"]
    stress = np.abs(cor._corot.stress).max()
    print(f"{dim}D: path error {path:.2e} m, corotational stress {stress / (MAT.E * 1e-3):.1e} "
          f"of E*1e-3")
    assert path <= 1e-14  # measured 6.5e-16 (2D), 1.3e-17 m (3D): round-off
    assert stress <= TOL
    assert out["matvec"][0] <= 1e-14  # the same prescribed path


def test_free_spin_conserves_angular_momentum_and_energy():
    """A free body spinning by 90° in 1,000 steps: the corotational force derives from an
    objective energy, so velocity Verlet conserves the angular momentum to round-off; the
    energy book (W(u_n) + ½ Δt f_n·v_{n+½} in place of ½ u_n K u_{n+1}) holds to O(Δt²)
    without drift."""
    model = _model(2)
    s = ExplicitSolver(model, internal_force="corotational")
    X = model.V.tabulate_dof_coordinates()[:, :2]
    c = X.mean(axis=0)
    om = 0.5 * math.pi / (1000 * s.dt)
    s.set_initial(None, (np.column_stack([c[1] - X[:, 1], X[:, 0] - c[0]]) * om).ravel())
    m = s.mass.reshape(-1, 2)[:, 0]

    def momentum() -> float:
        x = X + s.state.u.x.array.reshape(-1, 2) - c
        v = s.state.v.x.array.reshape(-1, 2)
        return float(np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])))

    L0, e0 = momentum(), s.energies.balance
    drift = []
    for _ in range(10):
        s.step(100)
        drift.append(abs(s.energies.balance - e0) / e0)
    print(f"angular momentum {(momentum() - L0) / L0:.1e}, energy {max(drift):.1e}")
    assert abs(momentum() - L0) <= 1e-14 * abs(L0)  # measured 2.3e-16
    assert max(drift) <= 2e-5  # measured 1.9e-6, oscillating


def test_polar_rotation_3d_small_and_large_stretch():
    """R of F = Q U: Q itself for U near I (Newton–Schulz) and for U of order one (Higham's
    fallback; equivalently RᵀF = U symmetric positive)."""
    from mca_fem.fem.corotational import _polar3

    rng = np.random.default_rng(5)
    for scale in (1e-3, 0.3, 1.5):
        for _ in range(20):
            Q = rotation_matrix(rng.standard_normal(3), 1.0)
            A = rng.standard_normal((3, 3))
            U = np.eye(3) + scale * 0.5 * (A + A.T) / 3.0
            if np.linalg.eigvalsh(U).min() <= 0.05:
                continue
            R, T, E = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
            _polar3(Q @ U, R, T, E)
            assert np.abs(R - Q).max() <= 1e-12
