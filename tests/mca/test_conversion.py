"""Conversion of continuum cells to automata: new automata adopt the continuum's affine state.

Reference: linear elasticity, sigma = lam tr(eps) I + 2 G eps (3D; 2D plane strain with
sigma_zz = lam tr(eps)), strain-energy density lam/2 (tr eps)^2 + G eps:eps; and the independent
route of the patch tests: every automaton put in the affine state x = x0 + grad x0 in one
increment from the reference by ``analysis.affine_dofs`` + ``analysis.impose`` (the kernels' own
side update). The conversion patch: a block where an inner ball of automata starts at the
reference while the rest hold the affine state (so the pairs across the ball's edge hold a
wrong state), then the ball is adopted with :func:`mca_fem.mca.conversion.adopt_affine_state`.

At strain 1e-4 the kernels' exact pair geometry (e = (r - r0)/r0) makes the Love--Weber stress
differ from linear Hooke by O(eps) relatively on either route (measured 1.1e-4 to 2.2e-4 of
max|sigma|); the Hooke comparison therefore takes the odd part (sigma(+grad) - sigma(-grad))/2,
the linear response up to O(eps^3), and the raw stress is compared with the independent route.
"""

from functools import cache

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import params as P
from mca_fem.mca.conversion import (
    adopt_affine_state,
    automaton_energies,
    axial_vector,
    polar_rotation,
    quaternion_from_matrix,
)
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.time_step import model_safe_time_step

MAT = Material(E=70e9, nu=0.25, rho=2500.0)
AMP = 1e-4
CELLS = {"hex": (14, 14), "fcc": (5, 5, 5)}


def grad_of(case: str, dim: int) -> np.ndarray:
    """Uniaxial-strain tension along x, or a simple shear (non-symmetric: it has a rotation)."""
    g = np.zeros((dim, dim))
    if case == "tension":
        g[0, 0] = AMP
    else:
        g[0, 1] = AMP
    return g


def hooke(eps: np.ndarray) -> np.ndarray:
    """Hooke stress in the kernels' component order (2D xx,yy,xy,zz; 3D xx,yy,zz,yz,xz,xy)."""
    tr = np.trace(eps)
    s = MAT.lam * tr * np.eye(eps.shape[0]) + 2 * MAT.G * eps
    if eps.shape[0] == 2:
        return np.array([s[0, 0], s[1, 1], s[0, 1], MAT.lam * tr])
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1]])


def tensor(sig: np.ndarray, dim: int) -> np.ndarray:
    """(N, dim, dim) in-plane / full stress tensors of the kernels' stress rows."""
    if dim == 2:
        xx, yy, xy = sig[:, 0], sig[:, 1], sig[:, 2]
        return np.stack([np.stack([xx, xy], -1), np.stack([xy, yy], -1)], -2)
    xx, yy, zz, yz, xz, xy = sig.T
    return np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1),
                     np.stack([xz, yz, zz], -1)], -2)


@cache
def model_of(kind: str, cells: tuple):
    return block(kind, cells, 1e-3, MAT)


@cache
def dt_of(kind: str, cells: tuple) -> float:
    """The Gershgorin lower bound of the stable step (no eigen-solve per solver)."""
    return model_safe_time_step(model_of(kind, cells))


def inner_ball(model, depth: int = 3) -> np.ndarray:
    """Automata more than ``depth`` layers deep and within half the block's half-width of the
    centre: the adopted region."""
    deep = analysis.surface_layers(model, depth) == 0
    rad = np.linalg.norm(model.x0, axis=1)
    return np.flatnonzero(deep & (rad < 0.5 * np.abs(model.x0).max()))


def dofs(model, u: np.ndarray, th: np.ndarray) -> np.ndarray:
    return np.concatenate([u.ravel(), th.ravel()])


def converted(model, grad, inner, dt=1e-12, rot_dofs=None, **kw):
    """A solver whose automata outside ``inner`` hold the affine state of ``grad`` (from the
    reference, one increment) while ``inner`` sits at the reference; then ``inner`` adopted."""
    dim, n = model.dim, model.n
    sol = MCASolver(model, dt=dt)
    u = model.x0 @ (grad - (np.eye(dim) if rot_dofs is not None else 0)).T
    if rot_dofs is None:
        th = np.tile(analysis.rotation_part(grad), (n, 1))
    else:
        th = np.tile(rot_dofs, (n, 1))
    u[inner] = 0.0
    th[inner] = 0.0
    analysis.impose(sol, dofs(model, u, th))
    before = sol.state.copy()
    ad = adopt_affine_state(sol, inner, model.x0[inner] @ grad.T if rot_dofs is None
                            else model.x0[inner] @ (grad - np.eye(dim)).T,
                            kw.pop("v", None), grad if rot_dofs is None else grad - np.eye(dim),
                            kw.pop("grad_v", None), **kw)
    return sol, ad, before


def reference(model, grad, dt=1e-12):
    ref = MCASolver(model, dt=dt)
    analysis.impose(ref, analysis.affine_dofs(model, grad))
    return ref


# ---------------------------------------------------------------------------- stress patch

@pytest.mark.parametrize("case", ["tension", "shear"])
@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_conversion_patch_stress(kind, case):
    """Adopted automata (and their old neighbours) carry Hooke's stress at once; the adopted
    state equals the independent one-increment route slot by slot; untouched state is kept
    bit for bit.

    Measured (E = 70 GPa, nu = 0.25, strain 1e-4; 45 adopted of 218 in 2D, 38 of 666 in 3D):
    odd part against Hooke 2D 1.1e-9 (tension) / 2.7e-9 (shear), 3D 1.3e-9 / 4.1e-9 of
    max|sigma| (O(strain^2), the odd part's remainder; the issue's bound is 1e-6); raw stress
    against the independent route 4e-16 / 7e-11 (2D), 7e-13 / 6e-11 (3D) (the shear figure is the polar rotation against the route's half curl, O(strain^2));
    slot tractions 1e-16 / 8e-10 (2D), 7e-13 / 6e-10 (3D) of max|sigma|, moments <= 1e-10 of
    max|sigma| r, directions identical; raw stress against linear Hooke 1.1e-4 to 1.6e-4 (the
    geometric O(strain) of both routes).
    """
    model = model_of(kind, CELLS[kind])
    dim = model.dim
    grad = grad_of(case, dim)
    inner = inner_ball(model)
    full = analysis.surface_layers(model, 1) == 0  # complete neighbourhoods
    assert len(inner) > 30
    ref_sig = {}
    sig = {}
    for sign in (1.0, -1.0):
        sol, ad, before = converted(model, sign * grad, inner)
        ref = reference(model, sign * grad)
        sig[sign], ref_sig[sign] = sol.state.sig.copy(), ref.state.sig.copy()
        if sign > 0:
            s, r = sol.state, ref.state
            href = np.abs(hooke(0.5 * (grad + grad.T))).max()
            used = s.st != P.FREE
            d_tau = np.abs(s.tau[used] - r.tau[used]).max() / href
            d_mom = np.abs(s.mom[used] - r.mom[used]).max() / (href * model.packing.radius)
            d_n = np.abs(s.nprev[used] - r.nprev[used]).max()
            print(f"{kind} {case}: slots vs route tau {d_tau:.1e}, mom {d_mom:.1e}, n {d_n:.1e}")
            assert d_tau <= 1e-8 and d_mom <= 1e-8 and d_n <= 1e-14
            assert np.array_equal(s.epl, r.epl) and not ad.breaks
            # untouched: old automata's kinematics and every slot without a new automaton
            old = np.ones(model.n, bool)
            old[inner] = False
            for name in ("x", "v", "rot", "om"):
                assert np.array_equal(getattr(s, name)[old], getattr(before, name)[old]), name
            assert np.array_equal(s.rot_prev, s.rot)  # the increments are consumed
            keep = used.copy()
            keep[ad.slots] = False
            for name in ("tau", "mom", "nprev", "r0", "epl", "st"):
                if getattr(s, name).shape[0] == 0:  # epl: held only when a material yields
                    continue
                assert np.array_equal(getattr(s, name)[keep], getattr(before, name)[keep]), name
            # the new-old pairs were wrong before the adoption
            assert np.abs(before.tau[ad.slots] - r.tau[ad.slots]).max() / href > 1e-2
            # a further force pass by the caller (a coupler's initialisation) changes nothing
            # but round-off: measured 0 (2D), 2.6e-13 of max|sigma| (3D: the slip of a zero
            # increment is 1e-16 of the arm, times 2G)
            sol.compute_forces()
            assert np.abs(s.sig - sig[sign]).max() <= 3e-12 * href
    h = hooke(0.5 * (grad + grad.T))
    scale = np.abs(h).max()
    odd = 0.5 * (sig[1.0] - sig[-1.0])
    err_hooke = np.abs(odd[full] - h).max() / scale
    err_route = np.abs(sig[1.0][full] - ref_sig[1.0][full]).max() / scale
    raw = np.abs(sig[1.0][inner] - h).max() / scale
    print(f"{kind} {case}: {len(inner)} adopted of {model.n}; odd part vs Hooke {err_hooke:.1e}, "
          f"raw vs route {err_route:.1e}, raw vs Hooke {raw:.1e} (geometric, O(strain))")
    assert err_hooke <= 5e-8
    assert err_route <= 1e-9
    assert raw <= 1e-3


@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_non_uniform_field_is_loading_from_reference(kind):
    """Per-automaton fields: a quadratic displacement (the gradient varies from site to site,
    pairs between new automata of different gradients, and new-old pairs). With the route's
    rotation measure (half the curl) the adopted state is the one-increment state of the same
    field from the reference (impose of u and the local rotation at every site), slot by slot.
    Measured: tractions 3e-16 (2D), 1.2e-12 (3D) of their maximum, stresses 2e-16, 5e-13."""
    model = model_of(kind, CELLS[kind])
    dim, n = model.dim, model.n
    x0 = model.x0
    L = np.abs(x0).max()
    rng = np.random.default_rng(7)
    a = rng.normal(size=(dim, dim)) * AMP
    c = rng.normal(size=(dim, dim, dim)) * AMP / L
    u_all = x0 @ a.T + 0.5 * np.einsum("abc,nb,nc->na", c, x0, x0)
    g_all = a[None] + 0.5 * (np.einsum("abc,nc->nab", c, x0) + np.einsum("acb,nc->nab", c, x0))
    th_all = np.atleast_2d(axial_vector(g_all)).reshape(n, -1)
    ref = MCASolver(model, dt=1e-12)
    analysis.impose(ref, dofs(model, u_all, th_all))
    inner = inner_ball(model, depth=2)
    sol = MCASolver(model, dt=1e-12)
    u, th = u_all.copy(), th_all.copy()
    u[inner] = 0.0
    th[inner] = 0.0
    analysis.impose(sol, dofs(model, u, th))
    adopt_affine_state(sol, inner, u_all[inner], None, g_all[inner], None, rotation="curl")
    used = sol.state.st != P.FREE
    scale = np.abs(ref.state.tau[used]).max()
    d_tau = np.abs(sol.state.tau[used] - ref.state.tau[used]).max() / scale
    d_mom = np.abs(sol.state.mom[used] - ref.state.mom[used]).max() / np.abs(ref.state.mom).max()
    d_sig = np.abs(sol.state.sig - ref.state.sig).max() / np.abs(ref.state.sig).max()
    print(f"{kind} quadratic field: tau {d_tau:.1e}, mom {d_mom:.1e}, sig {d_sig:.1e}")
    assert d_tau <= 1e-10 and d_mom <= 1e-10 and d_sig <= 1e-10


# ---------------------------------------------------------------------------- rigid motion

def _rotation(dim: int, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """A finite rotation matrix (dim, dim) and its rotation dofs (2D angle, 3D vector)."""
    if dim == 2:
        c, s = np.cos(angle), np.sin(angle)
        return np.array([[c, -s], [s, c]]), np.array([angle])
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rm = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    return rm, angle * axis


@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_rigid_motion_objectivity_and_kinetic_energy(kind):
    """A rigid motion on top of the strain: (1) a finite rotation of 30 degrees superposed
    on the strain rotates the adopted stress (R sigma R^T), measured 2.7e-12 (2D and 3D) of
    max|sigma| against the unrotated adoption; (2) a uniform velocity and spin leave the stress
    at adoption unchanged (bit for bit) and the kinetic energy is 1/2 sum(m v^2 + J w^2) of the
    field (measured 1e-16 relative); (3) one step of the rigid motion leaves the body-frame
    stress of the deep automata (no force reaches them in one step) unchanged: measured 1e-9
    (2D), 9e-9 (3D) of max|sigma| with a spin of 1e-6 rad per step (adopting the automata
    without their spin changes it by 5.6e-4, measured in 2D)."""
    cells = CELLS[kind] if kind == "hex" else (6, 6, 6)
    model = model_of(kind, cells)
    dim, n = model.dim, model.n
    eps = np.zeros((dim, dim))
    eps[0, 0] = AMP
    eps[0, 1] = eps[1, 0] = 0.5 * AMP
    deep = analysis.surface_layers(model, 4) == 0
    inner = np.flatnonzero(deep)
    assert len(inner) > 10
    scale = np.abs(hooke(eps)).max()
    # (1) finite rotation
    base, _, _ = converted(model, eps, inner)
    rm, rvec = _rotation(dim, np.radians(30.0))
    f = rm @ (np.eye(dim) + eps)
    rot, _, _ = converted(model, f, inner, rot_dofs=rvec)
    sig0, sig1 = tensor(base.state.sig[inner], dim), tensor(rot.state.sig[inner], dim)
    err_rot = np.abs(np.einsum("ab,nbc,dc->nad", rm, sig0, rm) - sig1).max() / scale
    # (2) rigid velocity field v = v0 + W x, spin = axial(W)
    v0 = np.full(dim, 0.3)
    omega = 1e-6 / dt_of(kind, cells)
    w = np.zeros((dim, dim))
    w[0, 1], w[1, 0] = -omega, omega
    if dim == 3:
        w[1, 2], w[2, 1] = -0.5 * omega, 0.5 * omega
    x_all = model.x0 @ (np.eye(dim) + eps).T
    v_all = v0 + x_all @ w.T
    dt = dt_of(kind, cells)
    # grad_v w.r.t. the reference position (as grad_u): W F for the spin W of the strained body
    moving, _, _ = converted(model, eps, inner, dt=dt, v=v_all[inner],
                             grad_v=w @ (np.eye(dim) + eps))
    calm, _, _ = converted(model, eps, inner, dt=dt)
    assert np.array_equal(moving.state.sig, calm.state.sig)
    spin = axial_vector(w[None])[0]
    ke_field = 0.5 * np.sum(model.mass[inner] * (v_all[inner] ** 2).sum(axis=1)
                            + model.inertia[inner] * np.sum(np.atleast_1d(spin) ** 2))
    ke = moving.kinetic_energy(half_step=False)  # the old automata are at rest
    err_ke = abs(ke / ke_field - 1.0)
    # (3) the whole body in the rigid motion, one step
    s = moving.state
    old = np.setdiff1d(np.arange(n), inner)
    s.v[old] = v_all[old]
    s.om[old] = spin
    before = tensor(s.sig[inner], dim)
    moving.step(1)
    if dim == 2:
        a = omega * dt
        turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    else:
        ax = spin / np.linalg.norm(spin)
        k = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
        a = np.linalg.norm(spin) * dt
        turn = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    after = np.einsum("ba,nbc,cd->nad", turn, tensor(s.sig[inner], dim), turn)
    err_step = np.abs(after - before).max() / scale
    print(f"{kind}: {len(inner)} adopted; finite rotation {err_rot:.1e}, kinetic energy "
          f"{err_ke:.1e}, one rigid step {err_step:.1e} of max|sigma|")
    assert err_rot <= 1e-10
    assert err_ke <= 1e-14
    assert err_step <= 1e-7


# ---------------------------------------------------------------------------- energy, waves

@pytest.mark.parametrize("case", ["tension", "shear"])
@pytest.mark.parametrize("kind", ["hex", "fcc"])
def test_conversion_energy_and_emitted_waves(kind, case):
    """Stored energy of the adopted automata against the Hooke density times their volume,
    and the kinetic energy of any wave over 500 steps (0.9 dt_crit) with the two outer layers
    held in the affine state. The step is the Gershgorin bound (0.83 dt_crit in 2D, 0.76 in 3D).

    Measured: energy 1.2e-5 (2D tension), 1.0e-9 (2D shear), 3.3e-5 (3D tension), 2.5e-9
    (3D shear) relative: the kernels' exact pair geometry, O(strain) for a volume change, O(strain^2)
    for the isochoric shear. Largest kinetic energy over the 500 steps: 1e-21, 2e-20, 4e-22,
    2e-19 of the stored energy (round-off: the adopted state is in equilibrium; the issue's
    bound is 1e-5, asserted here with 1e-15). Control: the
    same adoption with the pairs' shear tractions and moments left at zero (positions only)
    emits 5e-3 to 2e-2 of the stored energy (checked in 2D tension here: 5.6e-3; its stored
    energy is then 17 % off).
    """
    cells = CELLS[kind]
    model = model_of(kind, cells)
    dim = model.dim
    grad = grad_of(case, dim)
    eps = 0.5 * (grad + grad.T)
    inner = inner_ball(model)
    dens = 0.5 * MAT.lam * np.trace(eps) ** 2 + MAT.G * (eps * eps).sum()
    runs = [False, True] if (kind, case) == ("hex", "tension") else [False]
    for naive in runs:
        sol, ad, _ = converted(model, grad, inner, dt=dt_of(kind, cells))
        if naive:
            sol.state.tau[ad.slots] = 0.0
            sol.state.mom[ad.slots] = 0.0
            sol.state.rot_prev[:] = sol.state.rot
            sol.compute_forces()
        w = automaton_energies(sol)[inner].sum()
        err_w = abs(w / (dens * model.vol[inner].sum()) - 1.0)
        sol.add_bc(analysis.surface_layers(model, 2) > 0, "fixed")
        stored = sol.stored_energy()
        kmax = 0.0
        for _ in range(50):
            sol.step(10)
            kmax = max(kmax, sol.kinetic_energy())
        print(f"{kind} {case}{' naive' if naive else ''}: energy {err_w:.1e}, "
              f"max kinetic / stored over 500 steps {kmax / stored:.1e}")
        if naive:
            assert kmax / stored > 1e-3
        else:
            assert err_w <= 3e-4
            assert kmax / stored <= 1e-15


# ---------------------------------------------------------------------------- helpers, input

def test_rotation_helpers():
    """Polar rotation and quaternions against closed forms (2D angle, 3D Rodrigues)."""
    rm, rvec = _rotation(3, 2.5)  # a large angle: Shepperd's branch other than the trace
    u = np.diag([1.1, 0.9, 1.05])
    q = quaternion_from_matrix(polar_rotation((rm @ u)[None]))[0]
    half = 0.5 * np.linalg.norm(rvec)
    want = np.r_[np.cos(half), np.sin(half) * rvec / np.linalg.norm(rvec)]
    assert np.abs(q - want).max() <= 1e-14
    r2, _ = _rotation(2, 0.4)
    assert abs(polar_rotation((r2 @ np.diag([1.2, 0.8]))[None])[0] - 0.4) <= 1e-15


def test_bad_input():
    model = model_of("hex", CELLS["hex"])
    sol = MCASolver(model, dt=1e-12)
    with pytest.raises(ValueError, match="unique"):
        adopt_affine_state(sol, [3, 3], np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        adopt_affine_state(sol, [3, 4], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="det"):
        adopt_affine_state(sol, [3], np.zeros(2), None, np.diag([-2.0, 0.0]))
    with pytest.raises(ValueError, match="rotation"):
        adopt_affine_state(sol, [3], np.zeros(2), rotation="euler")
