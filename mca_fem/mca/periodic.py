"""An all-MCA region with periodic boundaries along some axes, its cell at rest or following a
prescribed velocity gradient (simple shear, pure shear, tension).

Design (a "self halo"): the region's N automata are followed by G images, copies of the
originals that sit across the cell's faces (:mod:`mca_fem.mca.periodic_cell`). Before each kernel
pass the originals' state is copied into the images (``_sync``, the hook a distributed region
uses for its ghost automata): positions ``x_orig + H(t) s`` and velocities ``v_orig + L H(t) s``,
rotations and spins, then the side quantities (mean strain, σ_m, σ_eq; per slot the plastic
strains, shear tractions and moments). The unchanged kernels then compute every pair that
crosses a face between an original and an image; the images' own results are discarded (each
pass overwrites them), sums run over the originals only.

The cell's motion does work on the region through the images: the force ``f_g`` the pairs put
on image g (the kernels compute it in the image's row, which holds the pairs to originals) moves
with the offset ``c_g = H(t) s_g``, and each physical pair across a face is seen from two images,
so the power is ``-1/2 sum_g f_g . dc_g/dt``; it is booked (trapezoid) as boundary work, so the
energy book closes for a deforming cell as well.

Pairs break across the faces as inside (a mark on any of a pair's four sides, two real and two
image ones, marks all four); a broken pair stays a contact pair, but no contact search runs
(new contacts are not found) and no pair heals. Serial only (an MPI run is refused), all-MCA
only (coupling weights are refused); supports and walls only away from the periodic faces.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from mca_fem.mca import params as P
from mca_fem.mca.model import MCAModel
from mca_fem.mca.periodic_cell import (PeriodicCell, PeriodicLayout, extended_model, image_slots,
                                       periodic_layout, refuse_healing)
from mca_fem.mca.solver import DEFAULT_SAFETY, MCASolver
from mca_fem.mca.state import initial_state
from mca_fem.mca.time_step import MATRIX_FREE_ABOVE

__all__ = ["PeriodicMCASolver", "periodic_critical_time_step"]

_AXES = "xyz"


def periodic_critical_time_step(model: MCAModel, layout: PeriodicLayout) -> float:
    """Stable step [s] of the periodic region's linearised law (the originals, their pairs
    across the faces by their reference vectors; no safety factor)."""
    from mca_fem.mca.linear import linear_stiffness, lumped_mass, stiffness_operator
    from mca_fem.mca.stable_step import critical_time_step

    cp = [mt.c_p for mt in model.materials]
    mat = model.materials[int(np.argmax(cp))]
    big = model.n > MATRIX_FREE_ABOVE
    build = stiffness_operator if big else linear_stiffness
    kmat = build(model.x0, layout.pairs, model.packing, mat, model.c_moment,
                 bond_vectors=layout.bond_vectors)
    mass = lumped_mass(model.packing, mat)
    if big:
        return critical_time_step(kmat, mass, tol=1e-4) * (1 - 1e-4)
    return critical_time_step(kmat, mass)


def _refuse_mpi() -> None:
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.COMM_WORLD.Get_size() > 1:
        raise ValueError("periodic boundaries run in one process only: this run has "
                         f"{mpi.COMM_WORLD.Get_size()} MPI ranks (run it without mpiexec)")


class PeriodicMCASolver(MCASolver):
    """:class:`MCASolver` of a region periodic along some axes.

    Args:
        model: the originals (one period cell; e.g.
            :func:`mca_fem.mca.periodic_cell.periodic_block`), equal radii, no coupling
            weights, no healing (fracture: pairs break, no contact search).
        period (dim,) [m]: period per axis, 0 = not periodic; a period must exceed 2 x the
            pair cutoff (2r (1 + 1e-3)) and the automata's span along its axis.
        velocity_gradient (dim, dim) [1/s]: L of the cell, default at rest.
        rate: "true" (default, ``dH/dt = L H``, F = expm(t L)) or "engineering" (the cell's
            vectors at a constant velocity, F = I + t L): :class:`PeriodicCell`.
        dt, safety, allow_unsafe, checkpoint_dir: as :class:`MCASolver`; the stable step is
            the periodic region's (:func:`periodic_critical_time_step`).
        contacts: must be None or False (no contact search across the faces).

    The state holds the originals in rows ``0 .. n_own-1`` and the images after them (set
    initial conditions on the originals, e.g. ``state.v[:solver.n_own]``, or
    :meth:`set_affine_velocity`). Boundary conditions take indices or a mask (N,) of the
    originals.
    """

    def __init__(self, model: MCAModel, period: ArrayLike, velocity_gradient: ArrayLike | None = None,
                 rate: str = "true", dt: float | None = None, safety: float = DEFAULT_SAFETY,
                 allow_unsafe: bool = False, contacts: bool | None = None,
                 checkpoint_dir: str | Path | None = None):
        _refuse_mpi()
        if not isinstance(model, MCAModel):
            raise ValueError(f"model must be an MCAModel, got {type(model).__name__}")
        if model.wm is not None or not np.all(model.wi == 1.0):
            raise ValueError("periodic boundaries are for all-MCA runs: this model carries "
                             "coupling weights (coupled mode is not supported)")
        refuse_healing(model)
        if contacts:
            raise ValueError("contacts=True: periodic boundaries do not search contacts "
                             "across the cell faces (use contacts=None or False)")
        if not np.all(model.rad == model.rad[0]):
            raise ValueError("periodic boundaries need automata of one radius")
        self.cell = PeriodicCell.make(period, velocity_gradient, dim=model.dim, rate=rate)
        self.layout = periodic_layout(model.x0, float(model.rad[0]), self.cell,
                                      n_c=model.packing.n_c)
        self.n_own = model.n
        self.base_model = model
        ext = extended_model(model, self.layout, self.cell.period)
        state = self._image_state(ext)
        self._images = self.layout.orig
        cap = model.capacity
        self._src_slots = (self._images[:, None] * cap + np.arange(cap)).ravel()
        linked = np.flatnonzero(state.nbr[model.n * cap:] >= 0)
        self._img_slot = model.n * cap + linked  # the linked image sides ...
        self._img_src = self._src_slots[linked]  # ... the real sides they copy ...
        self._img_mir = state.mir[self._img_slot].astype(np.int64)  # ... and their mirrors
        self._c_prev: np.ndarray | None = None
        self._f_prev: np.ndarray | None = None
        super().__init__(ext, dt=dt, safety=safety, allow_unsafe=allow_unsafe, contacts=False,
                         state=state, checkpoint_dir=checkpoint_dir,
                         dt_crit=periodic_critical_time_step(model, self.layout))

    def _image_state(self, ext: MCAModel):
        """The unstressed state of the extended region, the images' rows in their originals'
        slot layout (:func:`image_slots`)."""
        s = initial_state(ext)
        n, cap = self.n_own, ext.capacity
        ns0 = n * cap
        img_nbr, owner, partner = image_slots(s.nbr, cap, self.layout)
        src = (self.layout.orig[:, None] * cap + np.arange(cap)).ravel()
        s.nbr[ns0:] = img_nbr
        s.st[ns0:] = np.where(img_nbr >= 0, P.LINKED, P.FREE)
        s.mir[ns0:] = -1
        s.mir[owner] = partner
        s.mir[partner] = owner
        s.count[n:] = (img_nbr.reshape(-1, cap) >= 0).sum(axis=1)
        linked = img_nbr >= 0
        s.r0[ns0:] = np.where(linked, s.r0[src], 0.0)
        s.nprev[ns0:] = np.where(linked[:, None], s.nprev[src], 0.0)
        return s

    # ------------------------------------------------------------------ the self halo

    def _offsets(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        cache = self.__dict__.get("_off_cache")
        if cache is not None and (cache[0] == t or not self.cell.deforming):
            return cache[1], cache[2]
        c, cdot = self.cell.offsets(self.layout.shift, t)
        self._off_cache = (t, c, cdot)
        return c, cdot

    def _sync(self, stage: str, count: int = 0) -> int:
        s, o = self.state, self._images
        n = self.n_own
        if stage == "positions":
            if self.cell.deforming and self._c_prev is not None:
                self._f_prev = self._image_pair_forces()  # the last pass's, for the trapezoid
            t = s.t + self.dt if self._stepping else s.t
            c, cdot = self._offsets(t)
            np.add(s.x[o], c, out=s.x[n:])
            np.add(s.v[o], cdot, out=s.v[n:])
            for a in (s.rot, s.rot_prev, s.om, s.zoff, s.back, s.eps_p):
                a[n:] = a[o]
            self._c_now = c
        elif stage == "sides":
            for a in (s.ebar, s.sig_m, s.sig_eq):
                a[n:] = a[o]
            ns0 = n * self.model.capacity
            for a in (s.epl, s.gpl, s.tau, s.mom, self.mean_weights):  # 2D: ē's slot weights
                if a.shape[0]:
                    a[ns0:] = a[self._src_slots]
        elif stage == "marks":
            if count:
                count += self._mirror_image_marks()
            if s.fclip.shape[0]:
                s.fclip[n:] = 0.0  # the clipped work is the originals' (energy book)
            self._book_cell_work(s.f[n:])  # before the walls' and balls' forces join f
        return count

    def _mirror_image_marks(self) -> int:
        """Breaks across the faces: a pair there has two real sides (in two originals' rows)
        and two image sides (their copies, each the mirror of one real side); a mark on any of
        the four marks all four (as :func:`~mca_fem.mca.topology.mirror_breaks` does for the
        two sides of an inner pair). Returns the number of sides marked here."""
        st = self.state.st
        img, src, mir = self._img_slot, self._img_src, self._img_mir
        added = 0
        for _ in range(2):  # the second image side of a pair sees the first's marks
            flag = (st[img] == P.BREAKING) | (st[src] == P.BREAKING) | (st[mir] == P.BREAKING)
            for rows in (img[flag], src[flag], mir[flag]):
                new = rows[st[rows] == P.LINKED]
                st[new] = P.BREAKING
                added += int(new.size)
        return added

    def _image_pair_forces(self) -> np.ndarray:
        """(G, dim) the pair forces on the images at the last force pass (``state.f`` of the
        images' rows without the walls' and balls' forces; after the breaks of a step that
        broke, as the step's next opening kick uses)."""
        s, n = self.state, self.n_own
        f = s.f[n:].copy()
        if self._walls:
            f -= self._fwall[n:]
        if self._balls:
            f -= self._fball[n:].sum(axis=1)
        return f

    def _book_cell_work(self, f_images: np.ndarray) -> None:
        """Work of the moving images on the region (module docstring), trapezoid over the step
        between the last two force passes, into the boundary work ``e_boundary[0]``;
        ``f_images`` (G, dim): the pair forces on the images of this pass."""
        if not self.cell.deforming:
            return
        s = self.state
        c = self._c_now
        if self._c_prev is not None and self._c_prev is not c:
            dc = c - self._c_prev
            s.e_boundary[0] -= 0.25 * float(np.sum((self._f_prev + f_images) * dc))
        self._c_prev = c

    def restore(self, path: str | Path) -> None:
        """As :meth:`MCASolver.restore` (a checkpoint of this periodic region); the cell's work
        book continues from the saved forces on the images (add the walls and balls before
        restoring)."""
        super().restore(path)
        self._c_prev = self._offsets(self.state.t)[0]

    def _sum(self, a: np.ndarray) -> float:
        """Sums over the originals (the images' rows repeat them)."""
        return float(a[: self.n_own].sum())

    # ------------------------------------------------------------------ set-up

    def set_affine_velocity(self) -> None:
        """Velocities of the originals ``v = dF/dt F^-1 x`` [m/s] (``L x`` at t = 0) and spins
        the vorticity of L [rad/s] (the homogeneous flow of the cell at the current time), for
        the automata to move with the cell from the start. Force-free, hence exactly kept, for
        simple shear and the "engineering" rate; with the "true" rate of a non-nilpotent L
        the flow accelerates (a = L^2 x), which the automata follow only through their pairs."""
        s, n, L = self.state, self.n_own, self.cell.velocity_gradient
        F = self.cell.deformation(s.t)
        grad = L if self.cell.rate == "true" else L @ np.linalg.inv(F)
        s.v[:n] = s.x[:n] @ grad.T
        w = 0.5 * (grad - grad.T)
        if self.model.dim == 2:
            s.om[:n] = w[1, 0]
        else:
            s.om[:n] = np.array([w[2, 1], w[0, 2], w[1, 0]])

    def add_bc(self, automata: np.ndarray, kind: str, value: ArrayLike | float | None = None,
               history=None, name: str | None = None, **kw) -> int:
        """As :meth:`MCASolver.add_bc`, on originals: indices (M,) or a mask (N,) of
        ``n_own``. A support (any kind but "force") on a face normal to a periodic axis is
        refused (:meth:`_check_support`)."""
        n = self.n_own
        a = np.asarray(automata)
        if a.dtype == bool:
            if a.shape != (n,):
                raise ValueError(f"automata: a mask must have shape ({n},) (the originals), "
                                 f"got {a.shape}")
            idx = np.flatnonzero(a)
        else:
            idx = a.astype(np.int64).ravel()
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise ValueError(f"automata: indices must lie in [0, {n - 1}] (the originals)")
        if kind != "force" and idx.size:
            self._check_support(idx, kind)
        mask = np.zeros(self.model.n, bool)
        mask[idx] = True
        return super().add_bc(mask, kind, value, history, name, **kw)

    def _check_support(self, idx: np.ndarray, kind: str) -> None:
        """Refuse a support on a face normal to a periodic axis: a group holding half or more
        of the automata within one radius of the lowest or highest lattice plane along that
        axis (a support that merely reaches the seam, e.g. the bottom face of a strip periodic
        along x, holds a few of them)."""
        x, r = self.base_model.x0, float(self.base_model.rad[0])
        held = np.zeros(self.n_own, bool)
        held[idx] = True
        for k in np.flatnonzero(self.cell.periodic):
            for face in (x[:, k] <= x[:, k].min() + 1.01 * r, x[:, k] >= x[:, k].max() - 1.01 * r):
                if np.count_nonzero(held & face) >= 0.5 * np.count_nonzero(face):
                    raise ValueError(
                        f"add_bc {kind!r}: the group holds {np.count_nonzero(held & face)} of "
                        f"the {np.count_nonzero(face)} automata on a face normal to the "
                        f"periodic axis {_AXES[int(k)]}, which has no faces (put supports on "
                        f"the faces of non-periodic axes only)")

    def add_wall(self, point: ArrayLike, normal: ArrayLike, friction: float = 0.0,
                 velocity: ArrayLike | None = None) -> int:
        """As :meth:`MCASolver.add_wall`; a wall whose normal has a component along a periodic
        axis is refused."""
        nrm = np.asarray(normal, dtype=float).ravel()
        if nrm.shape == (self.model.dim,):
            bad = np.flatnonzero(self.cell.periodic & (np.abs(nrm) > 1e-12 * np.abs(nrm).max()))
            if bad.size:
                raise ValueError(f"add_wall: the normal {nrm.tolist()} has a component along the "
                                 f"periodic axis {_AXES[int(bad[0])]} (a periodic axis has no "
                                 f"faces for a wall)")
        return super().add_wall(point, normal, friction, velocity)

    def wall_forces(self) -> np.ndarray:
        """Force of the rigid walls on each original (N, dim) [N; N/m in 2D] at the last force
        pass (the images' rows repeat them)."""
        return self._fwall[: self.n_own]

    def ball_force(self, k: int) -> np.ndarray:
        """Force of the originals on ball k (dim,) [N; N/m in 2D] at the last force pass."""
        return -self._fball[: self.n_own, k].sum(axis=0)

    def set_weights(self, wi, wm, wp) -> None:
        """Refused: periodic boundaries are for all-MCA runs (no coupling)."""
        raise ValueError("periodic boundaries are for all-MCA runs: coupling weights "
                         "(coupled mode) are not supported")

    # ------------------------------------------------------------------ results

    @property
    def image_sides(self) -> tuple[np.ndarray, np.ndarray]:
        """(K,) int64 each: the linked slots of the images and the originals' slots (real
        sides) whose state they copy."""
        return self._img_slot, self._img_src

    def cell_stress(self) -> np.ndarray:
        """The cell's mean Love--Weber stress (nsig,) [Pa] (the originals' volume-weighted
        mean; component order as ``state.sig``)."""
        n, v = self.n_own, self.model.vol[: self.n_own]
        return (self.state.sig[:n] * v[:, None]).sum(axis=0) / v.sum()

    def momentum(self) -> np.ndarray:
        """Total momentum of the originals (dim,) [kg m/s; per metre in 2D]."""
        n = self.n_own
        return (self.model.mass[:n, None] * self.state.v[:n]).sum(axis=0)
