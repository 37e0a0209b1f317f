"""Static linear elasticity against closed forms: manufactured solution rates, Timoshenko
cantilever, Howland's strip with a hole; CG+GAMG against MUMPS."""

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import bcs, load, solve_static
from mca_fem.fem.model import ElasticModel
from mca_fem.materials import Material

from fem_helpers import rel

UNIT = Material(E=1.0, nu=0.3, rho=1.0)
SIDES = ("left", "right", "bottom", "top")


def _mms_exact(x):
    return ufl.as_vector([ufl.sin(np.pi * x[0]) * ufl.sin(np.pi * x[1]),
                          0.5 * x[0] ** 2 * ufl.cos(np.pi * x[1])])


def _l2_error(u, exact) -> float:
    import dolfinx.fem as fem

    mesh = u.function_space.mesh
    e = u - exact(ufl.SpatialCoordinate(mesh))
    val = fem.assemble_scalar(fem.form(ufl.inner(e, e) * ufl.dx(metadata={"quadrature_degree": 8})))
    return float(np.sqrt(mesh.comm.allreduce(val)))


def _mms_errors(degree: int, ns=(8, 16, 32), solver="cg-gamg"):
    hs, errs = [], []
    for n in ns:
        geo = load(meshes.rectangle(1.0, 1.0, 1.0 / n, structured=True))
        model = ElasticModel.create(geo, UNIT, plane="strain", degree=degree)
        f = lambda x: -ufl.div(model.sigma(_mms_exact(x)))  # noqa: E731
        u = solve_static(model, [bcs.Displacement(s, _mms_exact) for s in SIDES]
                         + [bcs.BodyForce(f)], solver=solver)
        hs.append(1.0 / n)
        errs.append(_l2_error(u, _mms_exact))
    return np.array(hs), np.array(errs)


@pytest.mark.parametrize("degree,rate", [(1, 2.0), (2, 3.0)])
def test_manufactured_solution_rate(degree, rate):
    """L2 error of a manufactured smooth field (Dirichlet on all sides, body force
    -div σ(u_ex)) falls as h^(p+1): fitted rate within 0.1 of 2 (P1) / 3 (P2) on h = 1/8..1/32
    (measured 1.96 / 3.01)."""
    hs, errs = _mms_errors(degree)
    fitted = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(fitted - rate) < 0.1, (fitted, errs)


def test_gamg_matches_mumps():
    """CG+GAMG (rigid-body near-nullspace, rtol 1e-10) and MUMPS agree to 1e-8 relative."""
    _, e1 = _mms_errors(2, ns=(8,), solver="cg-gamg")
    _, e2 = _mms_errors(2, ns=(8,), solver="mumps")
    assert rel(e1[0], e2[0]) < 1e-6
    geo = load(meshes.rectangle(1.0, 1.0, 1.0 / 8, structured=True))
    model = ElasticModel.create(geo, UNIT, plane="stress", degree=2)
    spec = [bcs.Fixed("left"), bcs.Traction("right", [0.3, -0.1])]
    ua, ub = solve_static(model, spec), solve_static(model, spec, solver="mumps")
    diff = ua.x.petsc_vec.copy()
    diff.axpy(-1.0, ub.x.petsc_vec)
    assert diff.norm() / ub.x.petsc_vec.norm() < 1e-8


def timoshenko_field(P, L, D, E, nu):
    """Timoshenko & Goodier's exact plane-stress cantilever field (load P at x = L, clamp
    at x = 0 with u given by this field), y in [-D/2, D/2], unit thickness."""
    inertia = D**3 / 12

    def u(x):
        ux = -P * x[1] / (6 * E * inertia) * ((6 * L - 3 * x[0]) * x[0]
                                             + (2 + nu) * (x[1] ** 2 - D**2 / 4))
        uy = P / (6 * E * inertia) * (3 * nu * x[1] ** 2 * (L - x[0])
                                      + (4 + 5 * nu) * D**2 * x[0] / 4 + (3 * L - x[0]) * x[0] ** 2)
        return ufl.as_vector([ux, uy])

    tip = P * L**3 / (3 * E * inertia) + (4 + 5 * nu) * P * D**2 * L / (24 * E * inertia)
    return u, tip


@pytest.mark.parametrize("degree,cells_across", [(2, 4), (1, 32)])
def test_cantilever_timoshenko(degree, cells_across):
    """Plane-stress cantilever L/D = 20 (P2 with h = D/4, refined P1 with h = D/32): tip
    deflection within 2 % of Timoshenko PL³/3EI + (4+5ν)PD²L/24EI (measured P2 1.6e-6,
    P1 −0.34 %). Clamp model: the exact Timoshenko–Goodier displacement imposed on x = 0; the
    tip carries the exact parabolic shear traction."""
    from mca_fem.fem.probe import PointProbe

    mat = Material(E=200e9, nu=0.3, rho=7800.0)
    L, D, P = 20.0, 1.0, 1e3
    uex, tip = timoshenko_field(P, L, D, mat.E, mat.nu)
    geo = load(meshes.cantilever(L, D, D / cells_across))
    model = ElasticModel.create(geo, mat, plane="stress", degree=degree)
    trac = lambda x: model.sigma(uex(x)) * ufl.as_vector([1.0, 0.0])  # noqa: E731
    u = solve_static(model, [bcs.Displacement("clamp", uex), bcs.Traction("tip", trac)])
    pts = np.array([[L, 0.0, 0.0]]) if _owns(model, [L, 0.0]) else np.zeros((0, 3))
    d = PointProbe(model, pts).values(u)[:, 1] if len(pts) else np.zeros(0)
    d = MPI.COMM_WORLD.allgather(d.tolist())
    deflection = [v for part in d for v in part][0]
    assert rel(deflection, tip) < 0.02, (deflection, tip)


def _owns(model, xy) -> bool:
    """True on the one rank that owns a cell containing the point (lowest rank wins)."""
    return _owner_rank(model.mesh, np.array([[xy[0], xy[1], 0.0]])) == model.mesh.comm.rank


def _owner_rank(mesh, p) -> int:
    import dolfinx.geometry as dgeo

    tdim = mesh.topology.dim
    nown = mesh.topology.index_map(tdim).size_local
    tree = dgeo.bb_tree(mesh, tdim, entities=np.arange(nown, dtype=np.int32))
    cells = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, p), p)
    mine = mesh.comm.rank if len(cells.links(0)) else mesh.comm.size
    return mesh.comm.allreduce(mine, op=MPI.MIN)


def peak_sxx(model, u) -> float:
    """max σ_xx [Pa] over the DG(p-1) nodes (the peak at the hole's top)."""
    import dolfinx.fem as fem

    S = model.stress_space()
    s = fem.Function(S)
    s.interpolate(fem.Expression(model.sigma(u)[0, 0], S.element.interpolation_points))
    return model.mesh.comm.allreduce(float(np.max(s.x.array)), op=MPI.MAX)


@pytest.mark.parametrize("d_over_w,howland", [(0.2, 3.14), (0.1, 3.03)])
def test_strip_with_hole_howland(d_over_w, howland):
    """Quarter strip W = 1, length 4W, central hole d/W = 0.2 (0.1), P2 graded to d/40 at the
    hole, remote (gross) tension σ0: peak hoop stress / σ0 within 3 % of Howland's 3.14 (3.03)
    (measured 3.156, +0.5 % (3.038, +0.3 %))."""
    W = 1.0
    d = d_over_w * W
    geo = load(meshes.strip_with_hole(W, 4 * W, d, h=0.1, h_hole=d / 40))
    model = ElasticModel.create(geo, UNIT, plane="stress", degree=2)
    u = solve_static(model, [bcs.Fixed("symmetry_x", (0,)), bcs.Fixed("symmetry_y", (1,)),
                             bcs.Traction("right", [1.0, 0.0])])
    scf = peak_sxx(model, u)
    assert rel(scf, howland) < 0.03, scf
