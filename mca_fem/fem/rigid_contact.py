"""Rigid bodies pressing on the FE boundary: a penalty contact between their surfaces and the
boundary nodes, the bodies integrated with the FE step.

Bodies (:class:`RigidBody`): a ball (2D: a disc/cylinder per metre of thickness; 3D: a sphere)
or a plane (a half-space, e.g. a flat punch). A body is *free* (a mass: a projectile, moved by
the contact forces) or *kinematic* (no mass: it moves at its constant velocity whatever the
body does, like the automata's rigid walls and balls of :mod:`mca_fem.mca.rigid`).

Law (frictionless, normal only; the automata's rigid-wall law with the node in place of an
automaton): the gap of boundary node i at x_i = X_i + u_i is ``g = |x - c| - R`` (ball) or
``g = (x - p) . n`` (plane, n into the body); it is pressed when g < 0 with the force
``-k_i g n_i`` (n_i the body's outward normal at the node) and stores ``k_i g^2 / 2``. As for an
automaton pressed by a wall (strain overlap / r, the P-wave modulus), the stiffness is

    k_i = penalty · M A_i / d_i,     M = λ + 2μ (the model's, plane strain or stress),
    A_i = ∫_∂Ω φ_i ds  (the node's share of the boundary, m² or m per metre),
    d_i = m_i / (ρ A_i) (the depth of material its lumped mass m_i carries, ≈ h/2),

so that k_i / m_i = penalty · c_p² / d_i²: the contact spring is as stiff as the material under
the node (``penalty`` = 1, the default). The onset is the boundary itself (g = 0), as the
automata's contact with a rigid body starts where its surface touches; an optional C1 ramp of
the stiffness over the first overlap (``onset``, the automata's unlinked-pair onset) trades
stiffness for a smoother energy book (:class:`RigidContact`).

Stable step (:meth:`RigidContact.omega2`): the contact adds to M^-1/2 K M^-1/2 the matrix
Σ_i k_i w_i w_iᵀ (w_i: n_i/√m_i at the node, −n_i/√M_b at the body); its largest eigenvalue
ω_c² is at most (√α + √β)² with α = max_i k_i/m_i and β = max_b Σ_{i touching b} k_i / M_b (β = 0
for kinematic bodies); Σ k_i over the nodes touching a ball is bounded by max(k_i/A_i) times
the surface of the ball of radius R + 2 max d_i, over those touching a free plane by the sum
over the whole boundary. The explicit solver adds (RESOLVE ω_c)² to ω_K²
(:mod:`mca_fem.fem.explicit`): not for stability alone but so that a node's contact
oscillation is resolved (:data:`RESOLVE`).

Time stepping (velocity Verlet, the FE's own step): a free body's half kick and drift after the
FE drift, the forces from u_{n+1} and the bodies at t_{n+1}, the second half kick after the FE's.
Each node's force and the body's are equal and opposite, so momentum is exchanged exactly.
Energy: the bodies' half-step kinetic energy ½ M V_{n+½}² plus Σ ½ k_i g_i^n g_i^{n+1} (the
product form of the FE's ½ u_n K u_{n+1}: exact for a fixed set of pressed nodes on a plane;
with the onset ramp the mean of the stored energies at t_n and t_{n+1}) is
``energies.rigid`` of the solver; the work of a kinematic body is booked step by step as
``−F_n · V Δt`` (``energies.impactor_work``).

MPI: each rank takes its *owned* boundary nodes (ghosts are another rank's: counted once);
the forces on the bodies and the contact energies are summed over the ranks by one Allreduce
per step; every rank holds and integrates the same bodies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RigidBody", "RigidContact", "SHAPES"]

SHAPES = ("ball", "plane")

#: The contact frequency enters the step estimate as (RESOLVE · ω_c)²: with the safety 0.9 a
#: pressed node then oscillates at ω_c Δt ≤ 0.9. A unilateral spring stepped by velocity
#: Verlet bounces with a restitution that depends on the phase of the touch: within ±2.5 %
#: for ω Δt ≤ 1, ±24 % at 1.27 (the bare stability bound with ω_c ≈ ω_K), up to 2.2× at 1.8,
#: so that without it the pressed nodes' chatter booked errors of 1e-3 to 1e-2 of the input
#: and a stiff penalty (16) created 170 % of it; with it every test scene closes to ≤ 3.3e-4.
RESOLVE = 2.0


@dataclass
class RigidBody:
    """A rigid body of :class:`RigidContact`.

    Attributes:
        name: label in outputs.
        shape: "ball" (2D: disc, 3D: sphere) or "plane" (a half-space).
        position: (dim,) ball centre, or a point of the plane, at t = 0 [m].
        velocity: (dim,) initial velocity (kinematic: the constant velocity) [m/s].
        radius: ball radius R [m] (ball only).
        normal: (dim,) plane normal pointing into the FE body [-] (plane only; normalised).
        mass: [kg; kg/m in 2D] of a free body (a plane with a mass: a flat-faced rigid mass);
            None: kinematic (infinite mass).
    """

    name: str
    shape: str
    position: np.ndarray
    velocity: np.ndarray
    radius: float = 0.0
    normal: np.ndarray | None = None
    mass: float | None = None

    def __post_init__(self) -> None:
        where = f"rigid body {self.name!r}"
        if self.shape not in SHAPES:
            raise ValueError(f"{where}: shape must be one of {SHAPES}, got {self.shape!r}")
        self.position = np.asarray(self.position, float).ravel()
        self.velocity = np.asarray(self.velocity, float).ravel()
        if self.position.size not in (2, 3) or self.velocity.size != self.position.size:
            raise ValueError(f"{where}: position and velocity must be vectors of 2 or 3 "
                             f"numbers of the same size, got {self.position} and {self.velocity}")
        if not (np.isfinite(self.position).all() and np.isfinite(self.velocity).all()):
            raise ValueError(f"{where}: position and velocity must be finite")
        if self.shape == "ball" and not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"{where}: radius must be a finite number > 0 [m], got "
                             f"{self.radius!r}")
        if self.shape == "plane":
            nrm = np.asarray(self.normal if self.normal is not None else [], float).ravel()
            if nrm.size != self.position.size or not np.linalg.norm(nrm) > 0:
                raise ValueError(f"{where}: a plane needs a non-zero normal of "
                                 f"{self.position.size} components, got {self.normal!r}")
            self.normal = nrm / np.linalg.norm(nrm)
        if self.mass is not None and not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"{where}: mass must be a finite number > 0 [kg] or None "
                             f"(kinematic), got {self.mass!r}")

    @property
    def free(self) -> bool:
        """True for a body with a mass (moved by the contact)."""
        return self.mass is not None


@dataclass
class _Nodes:
    """The owned boundary nodes of this rank: dofs (n, dim) owned unrolled, rest coordinates
    X (n, dim) [m], stiffness k (n,) [N/m], the last gaps g (n, B) [m] and those before."""

    dofs: np.ndarray
    X: np.ndarray
    k: np.ndarray
    g: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    g_prev: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    onset: np.ndarray = field(default_factory=lambda: np.zeros(0))  # overlap of the ramp [m]
    phi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # stored energy (n, B)
    phi_prev: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def _reduce(comm, values: np.ndarray, op) -> np.ndarray:
    """Elementwise reduction of a float array over the ranks (buffer Allreduce)."""
    values = np.ascontiguousarray(values, dtype=float)
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=op)
    return out


class RigidContact:
    """Penalty contact of rigid bodies with the FE boundary: pass it to
    :class:`~mca_fem.fem.explicit.ExplicitSolver` (``contacts=[...]``), which attaches it.

    Args:
        bodies: the :class:`RigidBody` records.
        penalty: stiffness factor on k_i = M A_i / d_i [-], > 0 (see the module docstring).
        onset: the automata's C1 contact onset as a strain [-]: the stiffness rises from 0 to
            k_i over the overlap ``onset * d_i`` (force k δ²/(2 δ_s), then k (δ − δ_s/2)); 0
            (default) the linear law of the automata's rigid walls and balls; None: the FE
            material's ``contact_onset``. The ramp smooths the nodes' on/off chatter: on the
            mass-on-bar test 1e-2 closes the book to -5.0e-5 of the input instead of 2.7e-4,
            but the contact is softer (the bar's velocity error 2.4 % instead of 1.07 %).

    After each step: :attr:`position`, :attr:`velocity` (B, dim) of the bodies [m, m/s] and
    :attr:`force` (B, dim), the force of the FE body on each [N; N/m in 2D], at the step's end.
    """

    def __init__(self, bodies: Sequence[RigidBody], penalty: float = 1.0,
                 onset: float | None = 0.0):
        self.bodies = list(bodies)
        if not self.bodies:
            raise ValueError("bodies must hold at least one RigidBody")
        if not all(isinstance(b, RigidBody) for b in self.bodies):
            raise ValueError(f"bodies must be RigidBody records, got {bodies!r}")
        names = [b.name for b in self.bodies]
        if len(set(names)) != len(names):
            raise ValueError(f"rigid body names must differ, got {names}")
        if not (isinstance(penalty, (int, float)) and math.isfinite(penalty) and penalty > 0):
            raise ValueError(f"penalty must be a finite number > 0, got {penalty!r}")
        self.penalty = float(penalty)
        self.onset = onset
        self.position = np.array([b.position for b in self.bodies])
        self.velocity = np.array([b.velocity for b in self.bodies])
        self.force = np.zeros_like(self.position)
        self._free = np.array([b.free for b in self.bodies])
        self._mass = np.array([b.mass if b.free else np.inf for b in self.bodies])
        self._v_half = self.velocity.copy()
        self._stored = self._stored_half = 0.0
        self._omega2 = None
        self.nodes: _Nodes | None = None

    # -- set-up ------------------------------------------------------------------------------
    def attach(self, model, m) -> None:
        """Find this rank's owned boundary nodes of ``model`` (P1) and their stiffness from the
        lumped mass ``m`` (PETSc Vec [kg]); called by the explicit solver. Collective."""
        import dolfinx.fem as fem
        import dolfinx.fem.petsc as fpetsc
        import ufl
        from mpi4py import MPI
        from petsc4py import PETSc

        if model.degree != 1:
            raise ValueError(f"rigid contact needs a P1 model (boundary nodes at the vertices), "
                             f"got degree {model.degree}")
        dim = model.dim
        if self.position.shape[1] != dim:
            raise ValueError(f"rigid bodies have {self.position.shape[1]} components, the mesh "
                             f"is {dim}D")
        V, comm = model.V, model.mesh.comm
        w = ufl.TestFunction(V)
        ones = fem.Constant(model.mesh, np.ones(dim))
        b = fpetsc.assemble_vector(fem.form(ufl.inner(ones, w) * ufl.ds))
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        area = b.array_r[0::dim].copy()  # ∫ φ_i ds of the owned nodes
        b.destroy()
        nodes = np.flatnonzero(area > 0)
        mass = m.array_r[nodes * dim]
        area = area[nodes]
        mu, lam = model.lame()
        depth = mass / (model.material.rho * area)
        k = self.penalty * (lam + 2.0 * mu) * area / depth
        X = V.tabulate_dof_coordinates()[nodes, :dim].copy()
        dofs = nodes[:, None] * dim + np.arange(dim)
        onset = model.material.contact_onset if self.onset is None else float(self.onset)
        shape = (nodes.size, len(self.bodies))
        self.nodes = _Nodes(dofs, X, k, np.zeros(shape), np.zeros(shape), onset * depth,
                            np.zeros(shape), np.zeros(shape))
        self._ramp = onset > 0
        loc = np.array([np.max(k / mass, initial=0.0), np.max(k / area, initial=0.0),
                        np.max(depth, initial=0.0)])
        alpha, k_area, d_max = _reduce(comm, loc, MPI.MAX)
        k_sum = comm.allreduce(float(k.sum()), op=MPI.SUM)
        beta = 0.0
        for body in self.bodies:
            if not body.free:
                continue
            if body.shape == "ball":  # at most the ball's surface (grown by a node's reach)
                reach = body.radius + 2.0 * d_max
                surface = 2 * math.pi * reach if dim == 2 else 4 * math.pi * reach**2
                beta = max(beta, min(k_area * surface, k_sum) / body.mass)
            else:  # a free plane: every boundary node may touch it
                beta = max(beta, k_sum / body.mass)
        self._omega2 = (RESOLVE * (math.sqrt(alpha) + math.sqrt(beta))) ** 2
        self._comm = comm
        self._buf = np.zeros(len(self.bodies) * dim + 2)
        self._check_clear(X, comm)

    def _check_clear(self, X: np.ndarray, comm) -> None:
        """Every body starts clear of the boundary (ValueError naming it; collective)."""
        from mpi4py import MPI

        gaps = np.array([np.min(self._gap(b, self.position[j], X)[0], initial=np.inf)
                         for j, b in enumerate(self.bodies)])
        gaps = _reduce(comm, gaps, MPI.MIN)
        extent = comm.allreduce(float(np.ptp(X, axis=0).max(initial=0.0)) if X.size else 0.0,
                                op=MPI.MAX)
        for body, gap in zip(self.bodies, gaps):
            if gap < -1e-9 * extent:
                raise ValueError(f"rigid body {body.name!r} ({body.shape} at {body.position}) "
                                 f"starts inside the FE body by {-gap:.4g} m; start it clear of "
                                 f"the boundary")

    def omega2(self) -> float:
        """(RESOLVE ω_c)² [rad²/s²]: the squared frequency bound the contact adds to the step
        estimate (see the module)."""
        if self._omega2 is None:
            raise RuntimeError("RigidContact.omega2 before attach")
        return self._omega2

    # -- the step ----------------------------------------------------------------------------
    def add_forces(self, t: float, u: np.ndarray, f: np.ndarray) -> None:
        """Add the contact forces at the displacement u to f (both owned unrolled dofs of this
        rank, [m] and [N]); sets :attr:`force` and the stored energies. Collective."""
        nd = self.nodes
        dim = nd.X.shape[1]
        x = nd.X + u[nd.dofs]
        local = self._buf
        local[:] = 0.0
        for j, body in enumerate(self.bodies):
            gap, normal = self._gap(body, self.position[j], x)
            nd.g[:, j] = np.minimum(gap, 0.0)
            pressed = np.flatnonzero(gap < 0.0)
            nd.phi[:, j] = 0.0
            if pressed.size:
                mag, phi = self._law(-gap[pressed], nd.k[pressed], nd.onset[pressed])
                fn = mag[:, None] * normal[pressed]
                f[nd.dofs[pressed]] += fn
                nd.phi[pressed, j] = phi
                local[j * dim:(j + 1) * dim] = -fn.sum(axis=0)
        local[-2] = float(nd.phi.sum())
        if self._ramp:  # the mean of the step's ends (second order)
            local[-1] = 0.5 * (local[-2] + float(nd.phi_prev.sum()))
        else:  # the product form of a linear spring: exact while the pressed set holds
            local[-1] = 0.5 * float(np.sum(nd.k[:, None] * nd.g * nd.g_prev))
        total = local if self._comm.size == 1 else self._allreduce(local)
        self.force = total[:-2].reshape(len(self.bodies), dim).copy()
        self._stored, self._stored_half = float(total[-2]), float(total[-1])

    def _allreduce(self, local: np.ndarray) -> np.ndarray:
        from mpi4py import MPI

        out = np.empty_like(local)
        self._comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def _law(self, overlap: np.ndarray, k: np.ndarray, ramp: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Force magnitudes [N] and stored energies [J] at the overlaps [m] (> 0): linear
        ``k overlap``, or with the onset ramp (stiffness rising from 0 to k over ``ramp``,
        the automata's C1 contact onset) ``k overlap^2 / (2 ramp)`` below it."""
        if not self._ramp:
            return k * overlap, 0.5 * k * overlap * overlap
        low = overlap < ramp
        mag = np.where(low, k * overlap**2 / (2.0 * ramp), k * (overlap - 0.5 * ramp))
        phi = np.where(low, k * overlap**3 / (6.0 * ramp),
                       k * (0.5 * overlap**2 - 0.5 * ramp * overlap + ramp**2 / 6.0))
        return mag, phi

    @staticmethod
    def _gap(body: RigidBody, pos: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gaps (n,) [m] and the body's outward unit normals (n, dim) at the points x."""
        if body.shape == "plane":
            return (x - pos) @ body.normal, np.broadcast_to(body.normal, x.shape)
        r = x - pos
        d = np.sqrt(np.einsum("ij,ij->i", r, r))
        return d - body.radius, r / np.maximum(d, 1e-300)[:, None]

    def start(self, dt: float) -> None:
        """At the solver's initialise (after the first force pass): v_{-½} of the free bodies
        and the gaps of the half-step energy."""
        a = self._acceleration()
        self._v_half = self.velocity - 0.5 * dt * a
        self.nodes.g_prev[:] = self.nodes.g
        self.nodes.phi_prev[:] = self.nodes.phi
        self._stored_half = self._stored

    def drift(self, dt: float, t_new: float) -> float:
        """The bodies to t_new = t + dt: a free body's half kick and drift, a kinematic one
        at its velocity; returns the work of the kinematic bodies over the step [J; J/m]."""
        work = -dt * float(np.sum(self.force[~self._free] * self.velocity[~self._free]))
        free = self._free
        self._v_half = self.velocity.copy()
        self._v_half[free] += 0.5 * dt * self._acceleration()[free]
        self.position[free] += dt * self._v_half[free]
        for j, body in enumerate(self.bodies):
            if not body.free:
                self.position[j] = body.position + t_new * body.velocity
        self.nodes.g_prev[:] = self.nodes.g
        self.nodes.phi_prev[:] = self.nodes.phi
        return work

    def kick(self, dt: float) -> None:
        """The second half kick of the free bodies (forces of the step's end)."""
        free = self._free
        self.velocity[free] = self._v_half[free] + 0.5 * dt * self._acceleration()[free]

    def _acceleration(self) -> np.ndarray:
        a = np.zeros_like(self.force)
        a[self._free] = self.force[self._free] / self._mass[self._free, None]
        return a

    # -- energies ----------------------------------------------------------------------------
    def kinetic(self) -> float:
        """Kinetic energy of the free bodies at the full step [J; J/m in 2D]."""
        v = self.velocity[self._free]
        return float(0.5 * np.sum(self._mass[self._free] * np.einsum("ij,ij->i", v, v)))

    def stored(self) -> float:
        """Energy stored in the pressed contacts at the full step [J; J/m]."""
        return self._stored

    def half_step_energy(self) -> float:
        """½ M V_{n+½}² of the free bodies + Σ ½ k g^n g^{n+1} [J; J/m] (the solver's
        ``energies.rigid``)."""
        v = self._v_half[self._free]
        kin = 0.5 * np.sum(self._mass[self._free] * np.einsum("ij,ij->i", v, v))
        return float(kin) + self._stored_half

    def power(self) -> float:
        """Σ |F · V| of the kinematic bodies at the last force pass [W; W/m in 2D]."""
        kin = ~self._free
        return float(np.abs(np.einsum("ij,ij->i", self.force[kin], self.velocity[kin])).sum())

    def momentum(self) -> np.ndarray:
        """Momentum of the free bodies (dim,) [kg m/s; per metre in 2D]."""
        return (self._mass[self._free, None] * self.velocity[self._free]).sum(axis=0)

    # -- checkpoints -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """The bodies' state (positions, velocities) for a checkpoint."""
        return {"position": self.position.copy(), "velocity": self.velocity.copy()}

    def restore(self, state: dict) -> None:
        """Restore :meth:`state_arrays` (before the solver's force pass recomputes the
        forces)."""
        pos, vel = np.asarray(state["position"], float), np.asarray(state["velocity"], float)
        if pos.shape != self.position.shape or vel.shape != self.velocity.shape:
            raise ValueError(f"rigid-body state of shape {pos.shape} does not fit the "
                             f"{len(self.bodies)} bodies of this contact")
        self.position[:], self.velocity[:] = pos, vel
