"""Conversion of continuum cells to automata: the new automata adopt the continuum's state.

When FE cells become automata during a run (a zone that grows with the fracture), the new
automata must carry the continuum's kinematics and stress at once.
:func:`adopt_affine_state` takes, per new automaton, the FE field at its lattice site (u, v and
their gradients) and sets

- **per automaton** (the new ones only): ``x = x0 + u``, ``v``; the orientation from the
  rotation of ``F = I + grad_u`` and the spin ``om`` = half the curl of v in the current
  configuration (the axial vector of skew(grad_v F^-1), grad_v taken w.r.t. the reference
  position; for a rigid spin W of a strained body exactly W's); no plastic strain, back-stress or s_zz offset (the continuum is elastic:
  convert before it would yield); no wall shear traction; ``rot_prev = rot`` (the state just
  after a force evaluation; the next drift overwrites it anyway);
- **per slot**, both sides of every pair with at least one new automaton, the value the law's
  side update builds in ONE increment from the reference configuration (reference direction
  n0 = the lattice direction x0_j - x0_i, reference orientation the identity) to the current
  configuration, i.e. what :func:`mca_fem.mca.analysis.impose` builds from the reference:

  - ``epl = 0`` (no plastic pair strain): the normal part is ``g = 2G (r - r0)/r0``, the
    total form of the law, from the current distance against the stored r0 (nothing else is
    stored for it; ē and the pressure follow from the geometry in the force pass);
  - shear traction: 2D ``tau = kt (r dphi - q_ij theta_i - q_ji theta_j)``, dphi the exact
    angle from n0 to n, theta the automata's orientation angles; 3D ``tau = kt P_t(-(q_ij R_i
    n0 + q_ji R_j n0))`` (the tangent part w.r.t. the current n), with the kernels' traction
    per unit slip kt (2G/r0 for one material) and arms q = r r_i/(r_i + r_j);
  - moment: 2D ``km (theta_j - theta_i)``, 3D ``km rotvec(q_j conj(q_i))`` (zero in a uniform
    field), km = c_moment G r_i;
  - ``nprev = n`` (the current direction: the state after the force evaluation), ``heal = 0``.

  Under the affine map x = F x0 with a uniform rotation this is the patch-test state: the
  Love--Weber stress of every automaton with a complete neighbourhood is Hooke's sigma(eps) to
  first order in the strain, and the stored energy V0 (lam/2 (tr eps)^2 + G eps:eps) per
  automaton.

Pairs. The slot state is a function of the configuration (the positions and the orientations
of both automata), the state that linear elastic loading from the reference builds along ANY
path (the law is path-independent at first order). Hence:

- a pair of two new automata with different gradients uses the pair's mean: each arm is turned
  by its own automaton's rotation (2D: the mean angle (theta_i + theta_j)/2 of equal radii, the
  rotation part of the mean gradient), and the pair's stretch and turn are those of the actual
  displacement difference u_j - u_i (for a field linear over the pair: the mean gradient
  applied to the pair vector);
- a pair of a new and an OLD automaton uses the same rule, with the old automaton's actual
  position and orientation (its state since the start is a rotation from the identity) and the
  new side's from its own gradient. When the old automaton sits in the same field (the zone's
  automata are tied to the continuum) this is the new side's gradient up to the field's
  variation over one pair; when it does not (it vibrates, it rotated in a crack), the state is
  still the one of the configuration, so no eigen-rotation is frozen into the pair: taking the
  new side's rotation for both arms would store a permanent pre-stress
  kt r (theta_old - theta_new)/2 that no later increment removes.
- Unlinked (contact) pairs of a new automaton are reset to a fresh contact (no traction or
  moment, ``nprev = n``); free slots are left alone.

Finite strain. The normal part is exact at any strain (total form). The tangential traction is
a rate (hypo-elastic) law: one increment and many increments along a straight path to the same
configuration agree at first order; they differ at second order in the strain (100 increments
against one, strain 1e-4, E = 70 GPa, nu = 0.25: 2e-6 (2D hex, uniaxial strain), 6e-6 (2D
simple shear), 8e-6 (3D FCC, uniaxial strain), 3e-10 (3D simple shear) of max|sigma|), below
the kernels' geometric non-linearity (e = (r - r0)/r0 against n.eps.n), which makes the
Love--Weber stress differ from linear Hooke by O(|eps|) relatively (1.1e-4 to 1.6e-4 at strain
1e-4) on either route. The rotation is the polar
rotation of F (exact for finite rigid rotations: the adopted state is objective); the "half the
curl" of the design note is its first-order part and is available as ``rotation="curl"`` (what
:func:`mca_fem.mca.analysis.affine_dofs` uses); they differ at O(|grad_u|^2) (3e-14 for a
simple shear of 1e-4), nothing for a symmetric gradient.

In a coupled scene (docs/coupling.md, "Conversion accuracy"): after a conversion of a body in a
uniform strain and velocity the automata are in the affine state to 0.0 (adopting it again on
every automaton changes nothing); what a conversion changes there is the layer's: its ghost
forces and stored-energy error where its weights are the midpoint ones (h ≈ d), and the
kinetic energy of the mass its mass weights miss. With the consistent weights the wave after a
conversion is 1.7e-6 of the stored energy against 1.8e-6 without one (2D), 6e-7 in 3D.

Everything is vectorised NumPy over the M automata and the affected slots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mca_fem.mca import params as P

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from mca_fem.mca.solver import MCASolver

__all__ = ["Adoption", "adopt_affine_state", "affected_slots", "automaton_energies",
           "axial_vector", "polar_rotation", "quaternion_from_matrix", "quaternion_from_rotvec"]


@dataclass(frozen=True)
class Adoption:
    """What :func:`adopt_affine_state` did.

    Attributes:
        automata (M,) int64: the adopted automata.
        slots (S,) int64: the slots whose pair state was set (both sides of every pair with a
            new automaton, free slots excluded).
        breaks: pair sides that met their fracture criterion in the force evaluation (0 when
            not evaluated).
        elastic_before, elastic_after: stored energy of the region [J; J/m in 2D] before and
            after (after = before when not evaluated: the stored energy needs the force pass).
        kinetic_before, kinetic_after: half-step kinetic energy of the region (the energy
            book's measure, which depends on the forces) before and after [J; J/m in 2D].
    """

    automata: np.ndarray
    slots: np.ndarray
    breaks: int
    elastic_before: float
    elastic_after: float
    kinetic_before: float
    kinetic_after: float

    @property
    def energy_change(self) -> float:
        """The change of kinetic plus stored energy caused by the adoption [J] (the line of
        its own in the energy book)."""
        return (self.elastic_after - self.elastic_before
                + self.kinetic_after - self.kinetic_before)


# ---------------------------------------------------------------------------- rotations

def axial_vector(w: np.ndarray) -> np.ndarray:
    """Rotation part (half the curl) of gradients w (M, dim, dim): 2D (M,) angle-like,
    3D (M, 3) axial vector of skew(w)."""
    if w.shape[-1] == 2:
        return 0.5 * (w[:, 1, 0] - w[:, 0, 1])
    return 0.5 * np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                           w[:, 1, 0] - w[:, 0, 1]], axis=1)


def polar_rotation(f: np.ndarray) -> np.ndarray:
    """Rotation of the polar decomposition F = R U of deformation gradients f (M, dim, dim):
    2D the angle (M,) [rad], 3D the rotation matrices (M, 3, 3). Raises ValueError for
    det F <= 0."""
    det = np.linalg.det(f)
    if not np.all(det > 0):
        raise ValueError("grad_u gives a deformation gradient I + grad_u with det <= 0")
    if f.shape[-1] == 2:
        return np.arctan2(f[:, 1, 0] - f[:, 0, 1], f[:, 0, 0] + f[:, 1, 1])
    uu, _, vt = np.linalg.svd(f)
    return uu @ vt


def quaternion_from_rotvec(theta: np.ndarray) -> np.ndarray:
    """Unit quaternions (M, 4) (w, x, y, z) of rotation vectors theta (M, 3) [rad]."""
    a = np.linalg.norm(theta, axis=1)
    half = 0.5 * a
    s = np.where(a > 1e-8, np.sin(half) / np.where(a > 1e-8, a, 1.0), 0.5 - a * a / 48.0)
    return np.column_stack([np.cos(half), theta * s[:, None]])


def quaternion_from_matrix(rm: np.ndarray) -> np.ndarray:
    """Unit quaternions (M, 4) (w, x, y, z), w >= 0, of rotation matrices rm (M, 3, 3)
    (Shepperd's method: the largest of the four squared components is taken first)."""
    r00, r11, r22 = rm[:, 0, 0], rm[:, 1, 1], rm[:, 2, 2]
    tr = r00 + r11 + r22
    cand = np.stack([1.0 + tr, 1.0 + r00 - r11 - r22, 1.0 - r00 + r11 - r22,
                     1.0 - r00 - r11 + r22], axis=1)
    pick = np.argmax(cand, axis=1)
    big = 0.5 * np.sqrt(np.maximum(cand[np.arange(len(rm)), pick], 1e-300))
    inv = 0.25 / big
    a = rm[:, 2, 1] - rm[:, 1, 2]
    b = rm[:, 0, 2] - rm[:, 2, 0]
    c = rm[:, 1, 0] - rm[:, 0, 1]
    d = rm[:, 0, 1] + rm[:, 1, 0]
    e = rm[:, 0, 2] + rm[:, 2, 0]
    g = rm[:, 1, 2] + rm[:, 2, 1]
    q = np.empty((len(rm), 4))
    q[:] = np.column_stack([big, a * inv, b * inv, c * inv])  # pick 0
    for p, row in ((1, (a * inv, big, d * inv, e * inv)), (2, (b * inv, d * inv, big, g * inv)),
                   (3, (c * inv, e * inv, g * inv, big))):
        sel = pick == p
        q[sel] = np.column_stack(row)[sel]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack([aw * bw - ax * bx - ay * by - az * bz,
                            aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw])


def _qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternions q (as kernels3d._rotate)."""
    w = q[:, :1]
    u = q[:, 1:]
    c = np.cross(u, v)
    return v + 2.0 * (w * c + np.cross(u, c))


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (M, 3) of unit quaternions (M, 4) (sign taken so that w >= 0)."""
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
    u = q[:, 1:]
    s = np.linalg.norm(u, axis=1)
    fac = np.where(s > 1e-300, 2.0 * np.arctan2(s, q[:, 0]) / np.where(s > 1e-300, s, 1.0), 2.0)
    return u * fac[:, None]


# ---------------------------------------------------------------------------- slots

def affected_slots(solver: MCASolver, automata: ArrayLike) -> np.ndarray:
    """Slots (S,) int64 of every pair with at least one of ``automata``, both sides (the
    owner's and the mirror), free slots excluded."""
    s, m = solver.state, solver.model
    new = np.zeros(m.n, bool)
    new[np.asarray(automata, np.int64)] = True
    owner = np.repeat(np.arange(m.n), m.capacity)
    used = s.st != P.FREE
    other = np.where(s.nbr >= 0, s.nbr, 0)
    return np.flatnonzero(used & (new[owner] | new[other]))


def _set_pairs(solver: MCASolver, slots: np.ndarray) -> None:
    """The one-increment-from-the-reference state of the given slots (see the module text)."""
    s, m = solver.state, solver.model
    cap, dim = m.capacity, m.dim
    i = slots // cap
    j = s.nbr[slots].astype(np.int64)
    d = s.x[j] - s.x[i]
    r = np.linalg.norm(d, axis=1)
    n = d / r[:, None]
    d0 = m.x0[j] - m.x0[i]
    n0 = d0 / np.linalg.norm(d0, axis=1)[:, None]
    r0 = s.r0[slots]
    ri, rj = m.rad[i], m.rad[j]
    frac = np.where(rj == ri, 0.5, ri / (ri + rj))
    qi = r * frac
    qj = r - qi
    mi, mj = m.mid[i], m.mid[j]
    gi, gj = m.mat[mi, P.G], m.mat[mj, P.G]
    q0i = r0 * frac
    kt = np.where(mi == mj, 2.0 * gi / r0, 2.0 * gi * gj / ((r0 - q0i) * gi + q0i * gj))
    km = m.mat[mi, P.C_MOMENT] * gi * ri
    linked = s.st[slots] == P.LINKED
    if dim == 2:
        dphi = np.arctan2(n0[:, 0] * n[:, 1] - n0[:, 1] * n[:, 0], (n0 * n).sum(axis=1))
        thi, thj = s.rot[i], s.rot[j]
        tau = kt * (r * dphi - qi * thi - qj * thj)
        mom = km * (thj - thi)
        s.tau[slots] = np.where(linked, tau, 0.0)
        s.mom[slots] = np.where(linked, mom, 0.0)
    else:
        b = qi[:, None] * _qrotate(s.rot[i], n0) + qj[:, None] * _qrotate(s.rot[j], n0)
        slip = (b * n).sum(axis=1)[:, None] * n - b
        tau = kt[:, None] * slip
        qc = s.rot[i] * np.array([1.0, -1.0, -1.0, -1.0])
        mom = km[:, None] * _rotvec(_qmul(s.rot[j], qc))
        s.tau[slots] = np.where(linked[:, None], tau, 0.0)
        s.mom[slots] = np.where(linked[:, None], mom, 0.0)
    s.nprev[slots] = n
    for a in (s.epl, s.gpl, s.heal):  # optional slot arrays: empty when not held (mca.state)
        if a.shape[0]:
            a[slots] = 0.0


# ---------------------------------------------------------------------------- adoption

def _field(a: ArrayLike | None, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``a`` as float64 of ``shape`` (a single value per automaton may be broadcast from its
    trailing shape; None gives zeros)."""
    if a is None:
        return np.zeros(shape)
    arr = np.asarray(a, dtype=float)
    try:
        out = np.broadcast_to(arr, shape).copy()
    except ValueError:
        raise ValueError(f"{name} must have shape {shape} (or {shape[1:]} for all), "
                         f"got {arr.shape}") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite")
    return out


def adopt_affine_state(solver: MCASolver, automata: ArrayLike, u: ArrayLike,
                       v: ArrayLike | None = None, grad_u: ArrayLike | None = None,
                       grad_v: ArrayLike | None = None, *, rotation: str = "polar",
                       evaluate: bool = True) -> Adoption:
    """Give new automata the continuum's state (see the module text for every quantity).

    Args:
        solver: the region; changed in place.
        automata (M,) int: the new automata (local rows), unique. The other automata keep
            their state exactly (positions, velocities, orientations, spins and every slot of a
            pair without a new automaton, bit for bit; with ``evaluate``, ``rot_prev = rot``
            for all, see below); their derived quantities (ē, stress, forces) change through
            their pairs with new automata.
        u, v (M, dim) or (dim,): displacement [m] and velocity [m/s] of the field at the sites.
        grad_u, grad_v (M, dim, dim) or (dim, dim): their gradients, ``grad[a, b] = d/dx_b of
            component a`` (None: zero).
        rotation: "polar" (the rotation of the polar decomposition of I + grad_u, exact for
            finite rigid rotations) or "curl" (the exponential map of half the curl of u, as
            :func:`mca_fem.mca.analysis.affine_dofs`); the spin is half the curl of v in the
            current configuration (of grad_v F^-1).
        evaluate: run the force pass at the new state (stresses ``state.sig``, forces and
            torques for the next kick, possible breaks) without advancing the incremental state
            of the other pairs (their orientation increments since the last pass are not applied
            a second time: ``rot_prev`` is set to ``rot`` for every automaton, which the next
            drift does anyway), and report the energies before and after. Call it at a
            synchronisation point (after a full step). Without it the caller must run such a
            pass before the next step's kick.
    Returns:
        an :class:`Adoption` record (slots set, breaks, energies for the book).
    """
    s, m = solver.state, solver.model
    dim, n = m.dim, m.n
    idx = np.asarray(automata).ravel()
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise ValueError(f"automata mask must have shape ({n},), got {idx.shape}")
        idx = np.flatnonzero(idx)
    idx = idx.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"automata indices must lie in [0, {n - 1}]")
    if np.unique(idx).size != idx.size:
        raise ValueError("automata must be unique")
    if rotation not in ("polar", "curl"):
        raise ValueError(f"rotation must be 'polar' or 'curl', got {rotation!r}")
    mm = idx.size
    uu = _field(u, (mm, dim), "u")
    vv = _field(v, (mm, dim), "v")
    gu = _field(grad_u, (mm, dim, dim), "grad_u")
    gv = _field(grad_v, (mm, dim, dim), "grad_v")
    f = np.eye(dim) + gu
    if rotation == "polar":
        rt = polar_rotation(f)
        rot = rt if dim == 2 else quaternion_from_matrix(rt)
    else:
        if not np.all(np.linalg.det(f) > 0):
            raise ValueError("grad_u gives a deformation gradient I + grad_u with det <= 0")
        th = axial_vector(gu)
        rot = th if dim == 2 else quaternion_from_rotvec(th)

    e_before = k_before = 0.0
    if evaluate:
        e_before = solver.stored_energy()
        k_before = solver.kinetic_energy()

    s.x[idx] = m.x0[idx] + uu
    s.v[idx] = vv
    s.rot[idx] = rot
    s.rot_prev[idx] = rot
    # the spin of the spatial velocity gradient grad_v F^-1 (a rigid spin W of a strained body:
    # grad_v = W F, so exactly W's; grad_v alone gives omega (1 + tr(eps)/2))
    s.om[idx] = axial_vector(gv @ np.linalg.inv(f))
    s.eps_p[idx] = 0.0
    s.back[idx] = 0.0
    s.zoff[idx] = 0.0
    if s.wtau.size:
        s.wtau[idx] = 0.0
    slots = affected_slots(solver, idx)
    _set_pairs(solver, slots)

    breaks = 0
    e_after, k_after = e_before, k_before
    if evaluate:
        breaks = _evaluate(solver, slots)
        e_after = solver.stored_energy()
        k_after = solver.kinetic_energy()
    return Adoption(idx, slots, breaks, e_before, e_after, k_before, k_after)


def _evaluate(solver: MCASolver, slots: np.ndarray) -> int:
    """Force pass at the current configuration that leaves the incremental state of the
    untouched slots as it was. The orientation increments since the last pass were already
    applied by that pass, so they are set to zero for this one: ``rot_prev = rot`` for every
    automaton, and left so (it is then the orientation at the last force evaluation, as its
    name says; the next drift overwrites it, so the dynamics are unchanged, and a further
    :meth:`compute_forces` by the caller is harmless instead of applying the old automata's last
    rotation increment a second time). The untouched slots' traction, moment and direction
    are put back bit for bit (the zero increment leaves them unchanged in 2D; in 3D it moves
    them by round-off, 1e-16 relative). Returns the number of sides marked to break."""
    s = solver.state
    keep = s.st != P.FREE
    keep[slots] = False
    st0 = s.st.copy()
    saved = (s.tau.copy(), s.mom.copy(), s.nprev.copy(), s.gpl.copy())
    s.rot_prev[:] = s.rot
    breaks = solver.compute_forces()
    same = keep & (s.st == st0)  # a slot broken in this pass keeps its reset state
    s.tau[same], s.mom[same], s.nprev[same] = saved[0][same], saved[1][same], saved[2][same]
    if s.gpl.shape[0]:  # held only when a material yields (mca.state)
        s.gpl[same] = saved[3][same]
    return breaks


def automaton_energies(solver: MCASolver) -> np.ndarray:
    """Stored energy per automaton (N,) [J; J/m in 2D] at the current state (its own sides and
    its pressure term, :meth:`MCASolver.stored_energies`; needs the ē of the last force pass)."""
    return solver.stored_energies()
