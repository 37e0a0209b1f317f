"""Explicit elastodynamics against closed forms and conservation laws."""

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import ElasticModel, ExplicitSolver, PointProbe, bcs, load

from fem_helpers import STEEL, centroid_time, hann, rel, wave_bar


def _rect(h=0.05, L=1.0, H=0.5, degree=1, plane="strain"):
    return ElasticModel.create(load(meshes.rectangle(L, H, h)), STEEL, plane=plane,
                               degree=degree)


def _random_v(solver, seed=1):
    """Broadband (white, nodal) initial velocities [m/s], the same on every rank count."""
    x = solver.model.V.tabulate_dof_coordinates()
    rng_vals = np.sin(1e3 * x[:, 0] + 37.0 * x[:, 1] * 1e2 + 11.0 * x[:, 2] * 1e2 + seed)
    return np.repeat(rng_vals, solver.model.dim) * np.tile(
        np.arange(1, solver.model.dim + 1), len(x))


@pytest.mark.parametrize("dim", [2, 3])
def test_half_step_energy_conserved(dim):
    """Undamped, unforced, broadband initial velocities, Δt = 0.9 Δt_crit, 10⁴ steps: the
    half-step energy stays within 1e-4 of E0 (measured ~1e-14; the scheme conserves it
    exactly up to round-off)."""
    model = _rect() if dim == 2 else ElasticModel.create(
        load(meshes.box(0.4, 0.2, 0.2, 0.1)), STEEL)
    solver = ExplicitSolver(model, [bcs.Fixed("left")])
    solver.set_initial(v0=_random_v(solver))
    e0 = solver.energies.half_step
    res = solver.run(10_000, record_every=100)
    hist = np.array(solver.history)
    assert res.status == "ok"
    assert np.max(np.abs(hist[1:, 3] - e0)) / e0 < 1e-4


def test_critical_step_is_sharp():
    """Δt_crit (no safety factor): at 0.99 Δt_crit a broadband run stays bounded for 5000
    steps, at 1.02 Δt_crit it grows and stops cleanly with status 'unstable' (the limit is
    located within 2 %); the hand-over callback gets the state; the default step is refused
    above SAFETY·Δt_crit."""
    model = _rect(h=0.1)
    ref = ExplicitSolver(model, [bcs.Fixed("left")])
    ok = ExplicitSolver(model, [bcs.Fixed("left")], dt=0.99 * ref.dt_crit, allow_unsafe=True)
    ok.set_initial(v0=_random_v(ok))
    assert ok.run(5000).status == "ok"
    bad = ExplicitSolver(model, [bcs.Fixed("left")], dt=1.02 * ref.dt_crit, allow_unsafe=True)
    bad.set_initial(v0=_random_v(bad))
    seen = []
    res = bad.run(5000, on_failure=seen.append)
    assert res.status == "unstable" and "dt_crit" in res.message and seen == [bad]
    with pytest.raises(ValueError, match="dt_crit"):
        ExplicitSolver(model, [bcs.Fixed("left")], dt=ref.dt_crit)
    h_over_cp = 0.1 / STEEL.c_p
    assert 0.3 < ref.dt_crit / h_over_cp < 1.0  # P1 lumped triangles: O(0.5-0.8) h/c_p


@pytest.mark.parametrize("dim", [2, 3])
def test_p_wave_arrival(dim):
    """A Hann P pulse (λ = 40 h) in a laterally constrained bar arrives between two stations
    at c_p = sqrt((λ+2μ)/ρ) within 1 % (centroid of v_x² at x = 0.3 and 0.7 m; measured
    2D 0.2 %, 3D 0.2 %)."""
    h = 0.005 if dim == 2 else 0.01
    solver, T = wave_bar(dim, 1.2, h, 40 * h)
    x1, x2 = 0.3, 0.7
    y = h  # on the bar's axis (n_across = 2)
    pts = np.array([[x1, y, y if dim == 3 else 0.0], [x2, y, y if dim == 3 else 0.0]])
    mine = _points_here(solver.model, pts)
    probe = PointProbe(solver.model, pts[mine])
    t_end = (x2 + 40 * h) / STEEL.c_p + T
    ts, sig = [], []
    while solver.state.t < t_end:
        solver.step()
        ts.append(solver.state.t)
        sig.append(_gather(probe.values(solver.state.v)[:, 0], mine))
    ts, sig = np.array(ts), np.array(sig)
    c = (x2 - x1) / (centroid_time(ts, sig[:, 1]) - centroid_time(ts, sig[:, 0]))
    assert rel(c, STEEL.c_p) < 0.01, c / STEEL.c_p


def _points_here(model, pts):
    """Mask of the points this rank evaluates (each point on exactly one rank, the lowest
    one that owns a cell containing it)."""
    import dolfinx.geometry as dgeo

    mesh = model.mesh
    tdim = mesh.topology.dim
    owned = np.arange(mesh.topology.index_map(tdim).size_local, dtype=np.int32)
    tree = dgeo.bb_tree(mesh, tdim, entities=owned)
    coll = dgeo.compute_colliding_cells(mesh, dgeo.compute_collisions_points(tree, pts), pts)
    mine = np.array([mesh.comm.rank if len(coll.links(i)) else mesh.comm.size
                     for i in range(len(pts))])
    first = np.zeros_like(mine)
    mesh.comm.Allreduce(mine, first, op=MPI.MIN)
    return first == mesh.comm.rank


def _gather(local_vals, mask):
    """Values at all points (ordered as the mask) from the ranks that own them."""
    comm = MPI.COMM_WORLD
    out = np.zeros(len(mask))
    out[mask] = local_vals
    return comm.allreduce(out)


def test_absorbing_boundary_reflection():
    """A normally incident P pulse (λ = 40 h) on a Lysmer–Kuhlemeyer boundary: the energy left
    in the bar after the pulse has reached it is ≤ 5 % of the injected energy (measured
    0.02 %); the energy accounts balance to 1e-9 of the injected energy."""
    h = 0.005
    solver, T = wave_bar(2, 0.6, h, 40 * h, right="absorbing")
    t_end = T + 1.5 * (0.6 + 40 * h) / STEEL.c_p
    solver.run(int(np.ceil(t_end / solver.dt)))
    e = solver.energies
    assert e.half_step / e.support_work < 0.05, e.half_step / e.support_work
    assert abs(e.balance) / e.support_work < 1e-9
