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
    half-step energy stays within 3e-14 of E0 (measured 1.2e-15 in 2D, 2.5e-15 in 3D: the scheme
    conserves it exactly, so what remains is the round-off of the two quadratic forms; any
    inconsistency between the energy and the update shows at the scale of the full-step energy,
    which oscillates by 0.61 (2D) and 0.14 (3D) of E0 for this broadband start at 0.9 Δt_crit)."""
    model = _rect() if dim == 2 else ElasticModel.create(
        load(meshes.box(0.4, 0.2, 0.2, 0.1)), STEEL)
    solver = ExplicitSolver(model, [bcs.Fixed("left")])
    solver.set_initial(v0=_random_v(solver))
    e0 = solver.energies.half_step
    res = solver.run(10_000, record_every=100)
    hist = np.array(solver.history)
    drift = np.max(np.abs(hist[1:, 3] - e0)) / e0
    full = hist[:, 1] + hist[:, 2]  # the full-step energy is conserved only to O(dt^2)
    print(f"{dim}D half-step energy drift over 10^4 steps: {drift:.1e} of E0; full-step "
          f"energy oscillation {np.ptp(full) / e0:.1e}")
    assert res.status == "ok"
    assert drift < 3e-14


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


def test_energy_balance_with_loads_damping_and_drive():
    """Traction history, body force, prescribed velocity, dashpots and Rayleigh damping together:
    half-step energy + absorbed − external work − support work stays at its initial value to
    1e-9 of the largest account over 2000 steps (the scheme's exact discrete balance)."""
    model = _rect(h=0.1)
    T = 2e-4
    spec = [bcs.Fixed("left", (0,)), bcs.Velocity("bottom", [0.5], hann(T), components=(1,)),
            bcs.Traction("right", [1e6, 2e5], hann(2 * T)),
            bcs.Pressure("top", 3e5, lambda t: min(t / T, 1.0)),
            bcs.BodyForce([0.0, -9.81 * STEEL.rho]), bcs.Absorbing("top")]
    solver = ExplicitSolver(model, spec, rayleigh=(50.0, 1e-8))
    b0 = solver.energies.balance
    solver.run(2000)
    e = solver.energies
    scale = max(abs(e.external_work), abs(e.support_work), e.absorbed, e.half_step)
    assert e.absorbed > 0 and e.external_work != 0 and e.support_work != 0
    assert abs(e.balance - b0) / scale < 1e-9


def test_alpha_weight_inside_integrals():
    """α(x) = x/L on [0, L] x [0, H]: lumped mass total = ∫ α ρ = ρ L H / 2 per component and
    ½ uᵀKu of the uniform strain u = (ε x, 0) = ½ (λ+2μ) ε² ∫ α = ¼ (λ+2μ) ε² L H (both exact
    to 1e-12: α is integrated at quadrature points, not applied to assembled vectors)."""
    L, H = 1.0, 0.5
    model = _rect(h=0.1, L=L, H=H)
    model.alpha.interpolate(lambda x: 0.05 + 0.95 * x[0] / L)
    amean = 0.05 + 0.95 / 2
    m = model.lumped_mass()
    assert rel(m.sum(), 2 * STEEL.rho * L * H * amean) < 1e-12
    K = model.assemble_stiffness()
    import dolfinx.fem as fem

    u = fem.Function(model.V)
    eps = 1e-4
    u.interpolate(lambda x: np.vstack([eps * x[0], 0 * x[0]]))
    Ku = K.createVecLeft()
    K.mult(u.x.petsc_vec, Ku)
    mu, lam = model.lame()
    assert rel(0.5 * Ku.dot(u.x.petsc_vec), 0.5 * (lam + 2 * mu) * eps**2 * L * H * amean) < 1e-12
    assert m.min()[1] > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_p2_hrz_masses_positive(dim):
    """P2 HRZ lumped masses are all > 0 and sum to the total mass (1e-12), where row-sum P2
    lumping gives zero (triangles) or negative (tetrahedra) vertex masses; a P2 run conserves
    the half-step energy to 1e-10 over 500 steps."""
    geo = load(meshes.rectangle(1.0, 0.5, 0.1) if dim == 2 else meshes.box(0.4, 0.2, 0.2, 0.1))
    model = ElasticModel.create(geo, STEEL, degree=2)
    m = model.lumped_mass()
    vol = 0.5 if dim == 2 else 0.016
    assert m.min()[1] > 0 and rel(m.sum(), dim * STEEL.rho * vol) < 1e-12
    import dolfinx.fem as fem
    import dolfinx.fem.petsc as fpetsc

    w = ufl.TestFunction(model.V)
    rowsum = fpetsc.assemble_vector(fem.form(ufl.inner(ufl.as_vector([1.0] * dim), w) * ufl.dx))
    assert rowsum.min()[1] <= 1e-14 * rowsum.max()[1]
    solver = ExplicitSolver(model, [bcs.Fixed("left")])
    solver.set_initial(v0=_random_v(solver))
    e0 = solver.energies.half_step
    solver.run(500)
    assert rel(solver.energies.half_step, e0) < 1e-10


@pytest.mark.parametrize("dim", [2, 3])
def test_probe_rigid_motion(dim):
    """v = c + ω × x (rigid motion, exact in P1): the probe returns v and ½ curl v = ω at
    arbitrary points to 1e-12."""
    geo = load(meshes.rectangle(1.0, 0.5, 0.1) if dim == 2 else meshes.box(0.4, 0.2, 0.2, 0.1))
    model = ElasticModel.create(geo, STEEL)
    import dolfinx.fem as fem

    v = fem.Function(model.V)
    c = np.array([0.3, -0.2, 0.1])[:dim]
    w = np.array([0.7, -1.1, 2.5]) if dim == 3 else np.array([0.0, 0.0, 2.5])

    def field(x):
        r = np.cross(w, x.T).T
        return (c[:, None] + r[:dim])

    v.interpolate(field)
    rng = np.random.default_rng(0)
    lo, hi = np.zeros(3), np.array([1.0, 0.5, 0.0] if dim == 2 else [0.4, 0.2, 0.2])
    pts = lo + (hi - lo) * rng.random((20, 3))
    mask = _points_here(model, pts)
    probe = PointProbe(model, pts[mask])
    assert np.allclose(probe.values(v), field(pts[mask].T).T, atol=1e-12, rtol=0)
    rot = probe.rotation(v)
    expect = np.full(mask.sum(), w[2]) if dim == 2 else np.tile(w, (mask.sum(), 1))
    assert np.allclose(rot, expect, atol=1e-12, rtol=0)


def test_probe_rejects_foreign_points():
    """A point outside the rank's cells: ValueError naming the point."""
    model = _rect(h=0.25)
    with pytest.raises(ValueError, match="no cell"):
        PointProbe(model, np.array([[5.0, 5.0, 0.0]]))


def test_velocity_correction_and_internal_force_variants():
    """correct_velocity adds dv exactly at the given dofs and keeps supports at zero; the
    'assemble' internal force (form into a reused vector) gives the same accelerations as the
    stored-K mat-vec after 20 steps (1e-12 relative)."""
    model = _rect(h=0.1)
    a = ExplicitSolver(model, [bcs.Fixed("left")])
    b = ExplicitSolver(model, [bcs.Fixed("left")], internal_force="assemble", dt=a.dt)
    for s in (a, b):
        s.set_initial(v0=_random_v(s))
        s.run(20)
    diff = a.state.a.x.petsc_vec.copy()
    diff.axpy(-1.0, b.state.a.x.petsc_vec)
    assert diff.norm() / a.state.a.x.petsc_vec.norm() < 1e-12
    dofs = np.arange(0, 40, dtype=np.int32)
    before = a.state.v.x.array.copy()
    a.correct_velocity(dofs, np.full(len(dofs), 0.25))
    fixed = a.constrained_dofs
    free = np.setdiff1d(dofs, fixed)
    assert np.allclose(a.state.v.x.array[free] - before[free], 0.25, rtol=0, atol=1e-15)
    assert np.all(a.state.v.x.array[fixed] == 0.0)


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_von_mises_uniaxial(plane):
    """Uniaxial stress σ_xx = E ε (plane stress: u = (ε x, −ν ε y); plane strain: u = (ε x, 0)
    gives σ = (λ+2μ, λ, λ) ε): von Mises equals the closed form to 1e-10."""
    import dolfinx.fem as fem

    model = _rect(h=0.25, plane=plane)
    u = fem.Function(model.V)
    eps, nu = 1e-4, STEEL.nu
    if plane == "stress":
        u.interpolate(lambda x: np.vstack([eps * x[0], -nu * eps * x[1]]))
        expect = STEEL.E * eps
    else:
        u.interpolate(lambda x: np.vstack([eps * x[0], 0 * x[0]]))
        expect = 2 * STEEL.G * eps  # |σxx − σyy| with σyy = σzz = λ ε
    vm = model.von_mises(u)
    assert np.allclose(vm.x.array, expect, rtol=1e-10)


def test_reassemble_after_alpha_change():
    """Halving α everywhere halves every lumped mass and K entry: Δt_crit is unchanged
    (1e-6 relative: ω² = K/M is invariant) and the half-step energy of the same initial
    velocity halves (1e-12)."""
    model = _rect(h=0.1)
    s = ExplicitSolver(model, [bcs.Fixed("left")])
    v0 = _random_v(s)
    s.set_initial(v0=v0)
    e_full, dt_full = s.energies.half_step, s.dt_crit
    model.alpha.x.array[:] = 0.5
    s.reassemble()
    s.set_initial(v0=v0)
    assert rel(s.dt_crit, dt_full) < 1e-6
    assert rel(s.energies.half_step, 0.5 * e_full) < 1e-12
    assert set(s.energy_table()) >= {"t", "kinetic", "strain", "external_work", "absorbed"}
