"""The records of a run: force and displacement of every named boundary and impactor over time
(``loads.csv``), and the figures ``summary.json`` reports (broken pairs, residual, fragments,
damaged area, projectiles). Every recorder is collective for a distributed region: every rank
calls it; rank 0 writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["broken_pairs", "relative_residual", "LayerCracks", "LoadLog", "FemLoads",
           "MergedLoads", "any_rank", "rank_count", "projectile_automata", "fragment_sizes",
           "projectile_summary", "damaged_area", "fem_energy_columns", "rigid_summary"]


def broken_pairs(solver) -> int:
    """Number of initial bonds that are no longer linked."""
    return int(solver.whole_model.bonds.shape[0] - solver.linked_sides() // 2)


def relative_residual(book: dict[str, float]) -> float:
    """Energy-balance residual over the energy put in (initial + boundary + external) [-]."""
    scale = abs(book["initial"]) + abs(book["boundary"]) + abs(book["external"])
    return book["residual"] / scale if scale > 0 else 0.0


class LayerCracks:
    """(serial) The broken initial bonds with an end on an overlap automaton of a coupled scene
    (:func:`mca_fem.coupled_run.layer_cracks`, the same count), with the bonds that touch the
    overlap kept per coupled scene and one compiled pass over their slots
    (:func:`.watch_kernels.layer_broken_bonds`) instead of a sort of all linked slots at every
    record (a distributed region: ``layer_cracks``, which gathers)."""

    def __init__(self) -> None:
        self._of = None  # (coupled scene, model, overlap, bond ends, their overlap flags)

    def __call__(self, cs) -> int:
        """The count now of the coupled scene ``cs`` (serial)."""
        from mca_fem.mca import params as P
        from mca_fem.runner.watch_kernels import layer_broken_bonds

        model = cs.mca.model
        overlap = cs.coupler.coupled.weights.overlap
        kept = self._of
        if kept is None or kept[0] is not cs or kept[1] is not model or kept[2] is not overlap:
            b = np.asarray(model.bonds, dtype=np.int64)
            ov = np.asarray(overlap, dtype=bool)
            touch = ov[b[:, 0]] | ov[b[:, 1]]
            # a bond stored with i > j never matches the count's (min, max) keys: broken there
            ordered = b[:, 0] < b[:, 1]
            bi, bj = b[touch, 0].copy(), b[touch, 1].copy()
            oi, oj = ov[bi] & ordered[touch], ov[bj] & ordered[touch]
            self._of = kept = (cs, model, overlap, bi, bj, oi, oj)
        s = cs.mca.state
        return int(layer_broken_bonds(s.st, s.nbr, int(model.capacity), kept[3], kept[4],
                                      kept[5], kept[6], int(P.LINKED)))


class _Table:
    """Rows of floats under named columns, written as CSV (``repr``: exact) by rank 0."""

    columns: list[str]
    rows: list[list[float]]

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> (R,) array of the rows so far."""
        data = np.array(self.rows) if self.rows else np.zeros((0, len(self.columns)))
        return {c: data[:, k] for k, c in enumerate(self.columns)}

    def write(self, path: Path) -> None:
        """Write the table to ``path`` (rank 0 only)."""
        from mca_fem.io.atomic import atomic_write_text
        from mca_fem.io.ranks import is_root

        if not is_root():
            return
        lines = [",".join(self.columns)] + [",".join(repr(float(v)) for v in r)
                                           for r in self.rows]
        atomic_write_text(path, "\n".join(lines) + "\n")


class LoadLog(_Table):
    """Force and displacement of every named boundary and impactor of the automata over time.

    ``every_group``: a column for every support and load of the scene, also those no automaton
    carries (yet: a zone that grows may reach them; their force is 0, their displacement the
    mean of none, 0), so that the columns do not change during the run."""

    def __init__(self, solver, scene, groups: dict[str, np.ndarray], totals: dict,
                 projectiles=None, every_group: bool = False):
        self.solver, self.groups, self.totals = solver, dict(groups), dict(totals)
        if every_group:
            dim = solver.whole_model.dim
            for name in [s.boundary for s in scene.supports] + [ld.boundary for ld in
                                                                  scene.loads]:
                self.groups.setdefault(name, np.zeros(0, np.int64))
            for ld in scene.loads:
                self.totals.setdefault(ld.boundary, (np.zeros(dim), None))
            self.totals = {ld.boundary: self.totals[ld.boundary] for ld in scene.loads}
        self.supports = [s.boundary for s in scene.supports if s.boundary in self.groups]
        self.impactors = list(scene.impactors)
        self.projectiles = projectiles
        self.rows: list[list[float]] = []
        dim = solver.whole_model.dim
        ax = "xyz"[:dim]
        names = self.supports + list(totals) + [i.name for i in self.impactors]
        self.columns = ["time"] + [f"{n}_{q}_{a}" for n in names for q in ("force", "disp")
                                   for a in ax]
        if projectiles is not None:
            self.columns += [f"{n}_vel_{a}" for n in projectiles.names for a in ax]

    def record(self) -> None:
        """Append one row (collective for a distributed region: every rank calls it)."""
        view = self.solver.snapshot(("x", "v", "f"))
        s, t, whole = view.state, view.state.t, view.model
        row = [t]
        def mean_disp(idx):
            return (s.x[idx] - whole.x0[idx]).mean(axis=0) if idx.size else np.zeros(s.x.shape[1])

        for name in self.supports:  # reaction: the force the body exerts on the support
            idx = self.groups[name]
            row += list(s.f[idx].sum(axis=0)) + list(mean_disp(idx))
        for name, (total, hist) in self.totals.items():
            idx = self.groups[name]
            scale = 1.0 if hist is None else hist(t)
            row += list(total * scale) + list(mean_disp(idx))
        balls = 0
        for k, imp in enumerate(self.impactors):
            if hasattr(imp, "radius"):  # a RigidBall: the solver's balls in the scene's order
                force = self.solver.ball_force(balls)
                balls += 1
            else:
                force = -self._wall_force(k, view)
            row += list(force) + list(t * np.asarray(imp.velocity))
        if self.projectiles is not None:
            for name in self.projectiles.names:
                row += list(self.projectiles.mean_velocity(name, s.v, whole.mass))
        self.rows.append(row)

    def _wall_force(self, k: int, view) -> np.ndarray:
        """Force of wall k on the automata [N] (the solver keeps the wall forces of all walls
        summed; with one impactor that is its force)."""
        fw = self.solver.wall_forces()
        if sum(not hasattr(i, "radius") for i in self.impactors) > 1:
            imp = self.impactors[k]
            gap = (view.state.x - np.asarray(imp.point) - view.state.t
                   * np.asarray(imp.velocity)) @ np.asarray(imp.normal)
            near = gap < 1.5 * float(view.model.rad.max())
            return fw[near].sum(axis=0)
        return fw.sum(axis=0)

    def peaks(self) -> dict[str, dict[str, float]]:
        """Per name: peak force magnitude [N] and the component of the peak."""
        out = {}
        a = self.arrays()
        dim = self.solver.whole_model.dim
        for name in self.supports + list(self.totals) + [i.name for i in self.impactors]:
            f = np.stack([a[f"{name}_force_{c}"] for c in "xyz"[:dim]], axis=1)
            if f.shape[0] == 0:
                continue
            mag = np.linalg.norm(f, axis=1)
            k = int(np.argmax(mag))
            out[name] = {"peak_force": float(mag[k]), "time": float(a["time"][k]),
                         **{f"force_{c}": float(f[k, j]) for j, c in enumerate("xyz"[:dim])}}
        return out




class FemLoads(_Table):
    """Support reactions (force of the body on the support, -K u summed over its dofs) and
    mean displacement of its dofs, for ``loads.csv``; with rigid bodies in contact
    (:mod:`mca_fem.fem.rigid_contact`, mode ``fem``) the force of the body on each impactor
    and its travel (``<name>_force_*``, ``<name>_disp_*``, as the automata's :class:`LoadLog`)
    and each projectile's velocity (``<name>_vel_*``)."""

    def __init__(self, solver, scene, present: set[str] | None = None):
        from mca_fem.fem.bcs import group_dofs

        self.solver, dim = solver, solver.model.dim
        self.contact = solver.contacts[0] if getattr(solver, "contacts", ()) else None
        self.impactors = [i.name for i in scene.impactors] if self.contact else []
        self.projectiles = [p.name for p in scene.projectiles] if self.contact else []
        self.names = [s.boundary for s in scene.supports
                      if present is None or s.boundary in present]
        groups = solver.model.geometry.groups  # a group the region lost has no dofs
        self.dofs = {n: [group_dofs(solver.model, n, [c]) if n in groups
                         else np.zeros(0, np.int32) for c in range(dim)] for n in self.names}
        self._ku = solver.m.duplicate()
        ax = "xyz"[:dim]
        self.columns = ["time"] + [f"{n}_{q}_{a}" for n in self.names + self.impactors
                                   for q in ("force", "disp") for a in ax]
        self.columns += [f"{n}_vel_{a}" for n in self.projectiles for a in ax]
        self.rows: list[list[float]] = []

    def _rigid_columns(self) -> list[float]:
        """Impactors' force and travel, projectiles' velocity (the bodies in scene order:
        impactors, then projectiles; the same on every rank)."""
        c, row = self.contact, []
        if c is None:
            return row
        for j, _ in enumerate(self.impactors):
            row += [float(v) for v in c.force[j]]
            row += [float(v) for v in c.position[j] - c.bodies[j].position]
        for j in range(len(self.impactors), len(c.bodies)):
            row += [float(v) for v in c.velocity[j]]
        return row

    def record(self) -> None:
        """Append one row (collective under MPI: sums over the owned dofs of every rank)."""
        s = self.solver.state
        self.solver.K.mult(s.u.x.petsc_vec, self._ku)
        ku, u = self._ku.array_r, s.u.x.array
        if not hasattr(self, "_owned"):  # each group's owned dofs (ghosts are another's)
            self._owned = {n: [d[d < ku.size] for d in self.dofs[n]] for n in self.names}
        sums = []  # per name and component: reaction, displacement sum, dof count
        for n in self.names:
            owned = self._owned[n]
            sums += [-ku[d].sum() for d in owned] + [u[d].sum() for d in owned]
            sums += [float(d.size) for d in owned]
        tot = np.array(sums, dtype=float)
        comm = self.solver.model.mesh.comm
        if comm.size > 1:
            from mpi4py import MPI

            comm.Allreduce(MPI.IN_PLACE, tot)
        row, dim, k = [s.t], self.solver.model.dim, 0
        for _ in self.names:
            react, usum, count = (tot[k + j * dim:k + (j + 1) * dim] for j in range(3))
            row += [float(v) for v in react] + [float(v) for v in usum / np.maximum(count, 1)]
            k += 3 * dim
        self.rows.append(row + self._rigid_columns())


    def peaks(self) -> dict[str, dict[str, float]]:
        """Per support: peak reaction magnitude [N; N/m in 2D] and its time [s]."""
        out, a, dim = {}, self.arrays(), self.solver.model.dim
        for n in self.names + self.impactors:
            f = np.stack([a[f"{n}_force_{c}"] for c in "xyz"[:dim]], axis=1)
            k = int(np.argmax(np.linalg.norm(f, axis=1)))
            out[n] = {"peak_force": float(np.linalg.norm(f[k])), "time": float(a["time"][k])}
        return out


def fem_energy_columns(solver, e_start: float) -> dict[str, np.ndarray]:
    """The FE energy history under the MCA book's names (for energy.csv / energy.png). With
    rigid bodies in contact: ``kinetic`` includes the free bodies', ``contact`` is the energy
    stored in the contact (its own line), ``boundary`` includes the work of the impactors."""
    h = solver.energy_table()
    bal = (h["half_step"] + h["rigid"] + h["absorbed"] - h["external_work"]
           - h["support_work"] - h["impactor_work"])
    out = {"time": h["t"], "kinetic": h["kinetic"] + h["rigid_kinetic"], "elastic": h["strain"]}
    if getattr(solver, "contacts", ()):
        out["contact"] = h["contact"]
    out.update({"boundary": h["support_work"] + h["impactor_work"],
                "external": h["external_work"], "absorbed": h["absorbed"],
                "initial": np.full_like(bal, e_start), "residual": bal - e_start})
    return out


def rigid_summary(contact, scene) -> dict:
    """mode ``fem``: per projectile (a free rigid body): mass, initial and residual velocity
    [m/s] (the ``projectiles`` entry of summary.json, as the automata's
    :func:`projectile_summary`)."""
    out = {}
    if contact is None:
        return out
    n_imp = len(scene.impactors)
    for j, p in enumerate(scene.projectiles):
        body = contact.bodies[n_imp + j]
        v, v0 = contact.velocity[n_imp + j], np.asarray(p.velocity, float)
        out[p.name] = {"rigid": True, "mass": body.mass, "initial_velocity": v0.tolist(),
                       "residual_velocity": v.tolist(),
                       "residual_speed_along_initial": float(v @ v0 / np.linalg.norm(v0))}
    return out


class MergedLoads(_Table):
    """loads.csv of a coupled run: the automata's columns, then the FE region's (names of
    the FE side suffixed ``@fe`` where a boundary acts on both)."""

    def __init__(self, mca_log: LoadLog, fe_log: FemLoads):
        self.a, self.b = mca_log, fe_log
        taken = set(mca_log.columns)
        self.columns = mca_log.columns + [c if c not in taken else c.replace("_", "@fe_", 1)
                                          for c in fe_log.columns[1:]]

    @property
    def rows(self) -> list[list[float]]:
        return [ra + rb[1:] for ra, rb in zip(self.a.rows, self.b.rows)]


def any_rank(flag: bool) -> bool:
    """``flag`` true on any MPI rank (collective; serial: ``flag``)."""
    from mca_fem.io.ranks import world

    comm = world()
    return bool(flag) if comm.size == 1 else bool(comm.allreduce(bool(flag)))


def rank_count() -> int:
    """The MPI rank count (for summary.json)."""
    from mca_fem.io.ranks import world

    return int(world().size)


def projectile_automata(proj) -> int:
    """Number of automata of the scene's projectiles (0 without)."""
    return 0 if proj is None else sum(int(v.size) for v in proj.index.values())


def fragment_sizes(solver) -> list[int]:
    """Automata per fragment (fragment id order)."""
    return [int(v) for v in np.bincount(solver.fragments())]


def projectile_summary(proj, solver) -> dict:
    """Per projectile: automata, initial and residual (final mean) velocity [m/s]."""
    out = {}
    for name in proj.names:
        v = proj.mean_velocity(name, solver.state.v, solver.model.mass)
        v0 = proj.velocity[name]
        out[name] = {"automata": int(proj.index[name].size), "initial_velocity": v0.tolist(),
                     "residual_velocity": v.tolist(),
                     "residual_speed_along_initial": float(v @ v0 / np.linalg.norm(v0))}
    return out


def damaged_area(solver, n_body: int | None = None, threshold: float = 0.0) -> float:
    """Area (2D, m^2) or volume (3D, m^3) of the body automata with damage > ``threshold``."""
    d = solver.damage()[:n_body]
    return float(solver.model.vol[:n_body][d > threshold].sum())
