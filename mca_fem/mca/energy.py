"""The energy book of an MCA region (kinetic, stored, the works of plasticity, friction, breaks,
clipping and boundaries) and the stability check that stops an unstable run with a
checkpoint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from mca_fem.mca import balls, walls


@njit(cache=True)
def _kinetic_terms(v, om, f, fbc, trq, inv_m, inv_j, constrained, hh, out, translation):
    """Per automaton the translational (``translation`` True) or the rotational kinetic term,
    out (N,) = m v^2 or J w^2 [J x 2], with ``hh`` = (dt/2)^2 > 0 the half-step term
    ``- hh |a|^2`` of the free automata (``constrained`` (N,) bool False) taken off (``hh`` = 0:
    none). v, f, fbc (N, dim); om, trq (N, n_rot); inv_m, inv_j (N,). The arithmetic of the
    numpy expressions it replaced, element by element (squares summed left to right,
    ``1/(1/m)``): the same bits, without their (N, dim) temporaries."""
    u, g, inv = (v, f, inv_m) if translation else (om, trq, inv_j)
    for i in range(u.shape[0]):
        u2 = 0.0
        a2 = 0.0
        for d in range(u.shape[1]):
            u2 = u2 + u[i, d] * u[i, d] if d else u[i, d] * u[i, d]
            c = ((g[i, d] + fbc[i, d]) if translation else g[i, d]) * inv[i]
            a2 = a2 + c * c if d else c * c
        if hh > 0.0 and not constrained[i]:
            u2 = u2 - hh * a2
        out[i] = (1.0 / inv[i]) * u2


class UnstableRunError(RuntimeError):
    """The run went unstable (NaN or energy growth); ``checkpoint`` names the saved state."""

    def __init__(self, message: str, checkpoint: Path | None):
        super().__init__(message)
        self.checkpoint = checkpoint


class EnergyBook:
    """Energies and stability checks of :class:`mca_fem.mca.solver.MCASolver` (a mixin)."""

    def stored_energies(self) -> np.ndarray:
        """Stored energy per automaton (N,) [J; J/m in 2D] at the current state: its own pair
        sides and its pressure term (the kernels' ``stored_energy``; needs the ē of the last
        force pass); walls not included."""
        s, m = self.state, self.model
        out = np.empty(m.n)
        if m.dim == 2:
            self.k.stored_energy(s.x, s.rot, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0,
                                 s.epl, s.tau, s.mom, s.wp, m.capacity, m.packing.contact_area,
                                 s.ebar, out)
        else:
            self.k.stored_energy(s.x, m.rad, m.vol, m.mid, m.mat, m.wi, s.nbr, s.st, s.r0, s.epl,
                                 s.tau, s.mom, s.wp, m.capacity, m.packing.contact_area, s.ebar,
                                 out)
        return out

    def stored_energy(self) -> float:
        """Elastic energy stored in the pairs at the current state [J] (2D: J/m)."""
        s, m = self.state, self.model
        out = self.stored_energies()
        total = self._sum(out)
        if self._walls:
            pts, nrm, _, _ = self._wall_arrays(s.t)
            kern = walls.wall_energy_2d if m.dim == 2 else walls.wall_energy_3d
            kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area, pts, nrm, s.wtau, out)
            total += self._sum(out)
        if self._balls:
            kern = balls.ball_energy_2d if m.dim == 2 else balls.ball_energy_3d
            kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area,
                 np.array([b.center + s.t * b.velocity for b in self._balls]),
                 np.array([b.radius for b in self._balls]), out)
            total += self._sum(out)
        return total

    def wall_half_step(self) -> float:
        """``dt/2 P`` [J; J/m in 2D], P the power of the moving walls on the automata at the last
        force pass (W; W/m in 2D).

        The walls' kernels book the work of step n -> n+1 as ``dt P_{n+1}``, the Verlet book
        needs the trapezoid ``dt (P_n + P_{n+1})/2``: their difference telescopes to
        ``dt/2 (P_N - P_0)``, an O(dt) error (-2.1e-3 of the input on a punched block at 0.9
        of the stable step, halved with dt). :meth:`energies` takes ``dt/2 P_N`` off the booked
        boundary work and :meth:`total_energy` (the initial energy) adds ``dt/2 P_0``."""
        if not self._walls:
            return 0.0
        s, m = self.state, self.model
        pts, nrm, vel, _ = self._wall_arrays(s.t)
        out = self._scratch("wall_power", (m.n,))
        kern = walls.wall_power_2d if m.dim == 2 else walls.wall_power_3d
        kern(s.x, m.rad, m.mid, m.mat, m.packing.contact_area, pts, nrm, vel, s.wtau, out)
        return 0.5 * self.dt * self._sum(out)

    def kinetic_energy(self, half_step: bool = True) -> float:
        """Kinetic energy [J] of translation and rotation.

        ``half_step=True`` gives ``1/2 v_{n-1/2} . M v_{n+1/2}`` (the measure the Verlet scheme
        conserves with W(u_n)), computed as ``1/2 M (v_n^2 - (h a_n)^2)`` on free automata.
        """
        s = self.state
        n = self.model.n
        h = 0.5 * self.dt
        ek = np.empty(n)  # one (N,) buffer: translation, then rotation (peak memory)
        args = (s.v, self._om2(), s.f, self._fbc, s.trq.reshape(n, -1), self._inv_m, self._inv_j,
                self._constrained, h * h if half_step else 0.0)
        _kinetic_terms(*args, ek, True)
        e_trans = self._sum(ek)
        _kinetic_terms(*args, ek, False)
        return float(0.5 * e_trans + 0.5 * self._sum(ek))

    def energies(self) -> dict[str, float]:
        """The energy book [J] (2D: J per metre of thickness).

        kinetic, elastic: from the state; plastic, friction, broken: energy removed from storage
        by the return map, friction slip and pair breaks; clipped: work of the tensile contact
        forces not applied; boundary, external, absorbed: work of constraints, external forces
        and springs, dashpots. ``residual = kinetic + elastic + plastic + friction + broken +
        clipped + absorbed - boundary - external - initial``.
        """
        s = self.state
        book = {
            "kinetic": self.kinetic_energy(),
            "elastic": self.stored_energy(),
            "plastic": self._sum(s.w_plastic),
            "friction": self._sum(s.w_friction),
            "broken": self._sum(s.w_broken),
            "clipped": self._total(float(s.w_clip[0])),
            "boundary": (self._total(float(s.e_boundary[0])) + self._sum(s.w_walls)
                         - self.wall_half_step()),
            "external": self._total(float(s.e_boundary[1])),
            "absorbed": self._total(float(s.e_boundary[2])),
            "initial": self.e0 if self.e0 is not None else self.total_energy(),
        }
        book["residual"] = (book["kinetic"] + book["elastic"] + book["plastic"] + book["friction"]
                            + book["broken"] + book["clipped"] + book["absorbed"]
                            - book["boundary"] - book["external"] - book["initial"])
        return book

    def total_energy(self) -> float:
        """Kinetic (half-step) plus stored elastic energy plus the moving walls' half step
        (:meth:`wall_half_step`; 0 without walls) [J]: the book's measure of the state."""
        return self.kinetic_energy() + self.stored_energy() + self.wall_half_step()

    def check_stability(self, growth: float = 0.5) -> None:
        """Stop with a checkpoint when the state is not finite or the energy balance residual
        exceeds ``growth`` times the energy put in (an unstable run gains energy)."""
        s = self.state
        finite = bool(np.isfinite(s.x).all() and np.isfinite(s.v).all())
        book = self.energies() if finite else None
        scale = 0.0
        if book is not None:
            scale = abs(book["initial"]) + abs(book["boundary"]) + abs(book["external"])
        bad = (not finite) or not math.isfinite(book["residual"]) or (
            scale > 0 and book["residual"] > growth * scale)
        if bad:
            path = self.save(self.checkpoint_dir / f"unstable-step{s.step}.npz")
            why = "non-finite positions or velocities" if not finite else (
                f"energy grew by {book['residual']:.3e} J (balance scale {scale:.3e} J)")
            raise UnstableRunError(
                f"MCA run unstable at step {s.step} (t = {s.t:.6g} s, dt/dt_crit = "
                f"{self.dt / self.dt_crit:.3f}): {why}; state saved to {path}", path)
