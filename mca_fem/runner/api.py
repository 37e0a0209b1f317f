"""Run a :class:`~mca_fem.scene.Scene`: ``run(scene, mode="mca", out=DIR)`` and ``mca-fem run``.

Mode ``"mca"`` fills the whole body with automata (materials by cell group), puts the supports
and loads on the automata of their boundary groups (:mod:`mca_fem.mca.geometry_fill`), the
impactors as moving rigid walls or balls, and runs to the end time with a live progress bar. It
stops cleanly on Ctrl-C or instability, with a checkpoint. ``out`` then holds:

* ``automata.pvd`` + ``automata_*.vtu`` -- the point-cloud series (ParaView);
* ``energy.csv``, ``energy.png`` -- the energy book and its balance residual;
* ``loads.csv`` -- time [s], then per named boundary/impactor the force on it [N; N/m in 2D]
  and its displacement [m] (see :class:`Result`);
* ``damage.png``; ``load_displacement.png`` when a support or impactor moves;
* ``checkpoint.npz`` when the run was interrupted or went unstable;
* ``scene.toml`` -- the scene as a case file, from which ``mca-fem restart`` rebuilds the run
  (:mod:`mca_fem.restart`); a scene that cannot be written (a Python-function geometry or
  history) leaves none, and ``summary.json`` says why restart is unavailable;
* ``summary.json`` (written last): status, end time, steps, wall time, energies and residual,
  broken pairs, fragment count and sizes, peak loads on named boundaries, ``restart``
  (available or not, and why) and ``restarts`` (how many times the run was continued).

Ctrl-C stops the run at its next energy record (``output.energy_every`` steps at most) with a
checkpoint from which :mod:`mca_fem.restart` continues it bit for bit; a second Ctrl-C stops at
once (the checkpoint may then hold part of a step and is not offered for restart).
``stop_after_steps`` (for tests and batch queues) makes the same clean stop after a given
number of steps.

Mode ``"fem"`` runs the same scene as a P1 continuum with the explicit FE solver
(one elastic material, no impactors, no fracture); ``"coupled"`` runs the MCA zone as automata
and the rest as continuum, joined by the handshake layer (:mod:`mca_fem.coupled_run`).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mca_fem.io.progress import RunProgress

__all__ = ["run", "Result", "MODES", "check_output_folder", "add_arguments", "main"]

MODES = ("mca", "fem", "coupled")
PROGRAM = "mca-fem run"
SUMMARY = "summary.json"
SCENE_FILE = "scene.toml"
_OUTPUT_GLOBS = ("fields.bp", "fields_stress.bp", "checkpoint", "damage.png", "energy.png", "energy.csv",
                 "loads.csv", "load_displacement.png",
                 "automata.pvd", "automata_*.vtu", "checkpoint.npz", "unstable-step*",
                 SCENE_FILE, "fields-restart*", SUMMARY)


@dataclass
class Result:
    """What a run returns.

    Attributes:
        status: "completed", "interrupted" (Ctrl-C or ``stop_after_steps``) or "unstable".
        summary: the content of ``summary.json``.
        out: the output folder.
        solver: the :class:`~mca_fem.mca.solver.MCASolver` in its final state.
        loads: column -> (R,) arrays of ``loads.csv``: ``time`` [s], ``<name>_force_<x|y|z>``
            (force the body exerts on a support / impactor, the load applied for a load)
            [N; N/m in 2D], ``<name>_disp_<x|y|z>`` (mean displacement of its automata, or the
            punch travel) [m].
        groups: boundary/impactor name -> automata indices (M,) (empty for impactors).
    """

    status: str
    summary: dict
    out: Path
    solver: object
    loads: dict[str, np.ndarray] = field(default_factory=dict)
    groups: dict[str, np.ndarray] = field(default_factory=dict)


# --------------------------------------------------------------------------- output folder


def _is_previous_run(out: Path) -> bool:
    try:
        return json.loads((out / SUMMARY).read_text()).get("program") in (PROGRAM,
                                                                           "mca-fem demo")
    except (OSError, ValueError, AttributeError):
        return False


def check_output_folder(out: str | Path, overwrite: bool) -> Path:
    """Make ``out`` ready: a missing or empty folder is used; a previous run's folder (its
    ``summary.json`` from this program) is cleared only with ``overwrite``; anything else is
    refused with FileExistsError."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        out.mkdir(parents=True, exist_ok=True)
        return out
    if not _is_previous_run(out):
        raise FileExistsError(
            f"--out {out} is not empty and holds no previous run ({SUMMARY} from '{PROGRAM}'); "
            "refusing to write there, even with --overwrite. Choose a new or empty folder.")
    if not overwrite:
        raise FileExistsError(f"--out {out} holds a previous run; pass --overwrite to replace "
                              "it, or choose another folder.")
    import shutil

    for pattern in _OUTPUT_GLOBS:
        for f in out.glob(pattern):
            shutil.rmtree(f) if f.is_dir() else f.unlink()  # the .bp outputs are folders
    return out


# --------------------------------------------------------------------------- stops, restart


class _Stop(Exception):
    """A clean stop at a record point (Ctrl-C or ``stop_after_steps``); the message says why."""


class _Stopper:
    """Stops a run at a record point: after the first Ctrl-C (a second one raises
    KeyboardInterrupt at once, as without this), or once ``limit`` steps of this call are done.
    Use as a context manager around the stepping (it owns SIGINT in the main thread there).
    ``comm``: the MPI communicator of a distributed region, whose ranks must stop together."""

    def __init__(self, limit: int | None, step0: int, comm=None):
        self.limit, self.step0, self.requested = limit, step0, False
        self.comm = comm if comm is not None and comm.size > 1 else None
        self._previous, self._installed = None, False

    def __enter__(self) -> "_Stopper":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
            self._installed = True
        return self

    def __exit__(self, *exc) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous if self._previous is not None
                          else signal.default_int_handler)

    def _on_sigint(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nCtrl-C: stopping at the next record with a checkpoint (Ctrl-C again: at once)",
              file=sys.stderr)

    def check(self, step: int, t: float, finished: bool) -> None:
        """Called at each record point (``step``: the run's step counter, ``t`` [s]); raises
        :class:`_Stop` when a stop is due and the run is not ``finished``."""
        if finished:
            return
        if self.comm is not None:  # a Ctrl-C seen by any rank stops all of them here
            from mpi4py import MPI

            self.requested = self.comm.allreduce(self.requested, op=MPI.LOR)
        if self.requested:
            raise _Stop(f"stopped by Ctrl-C at t = {t:.6g} s")
        if self.limit is not None and step - self.step0 >= self.limit:
            raise _Stop(f"stopped after {step - self.step0} steps (stop_after_steps = "
                        f"{self.limit}) at t = {t:.6g} s")


@dataclass
class _RunControl:
    """What a run needs beyond its scene (set by :func:`run` and :mod:`mca_fem.restart`).

    Attributes:
        stop_after_steps: stop cleanly after this many steps of this call (None: run on).
        restart_note: why the run cannot be restarted ("" when it can).
        resume: the :class:`mca_fem.restart.Resume` of a continued run (None: a new run).
    """

    stop_after_steps: int | None = None
    restart_note: str = ""
    resume: object | None = None

    def stopper(self, step0: int, comm=None) -> _Stopper:
        return _Stopper(self.stop_after_steps, step0, comm)


def _write_scene(scene, out: Path) -> str:
    """Write ``scene.toml`` (a geometry path made absolute) for a later restart; returns "" or
    why the run cannot be restarted (the scene has no case file, or it does not read back
    equal)."""
    import os
    from dataclasses import replace

    from mca_fem.case import dump_case, parse_case
    from mca_fem.io.atomic import atomic_write_text

    if isinstance(scene.geometry, (str, os.PathLike)):
        scene = replace(scene, geometry=str(Path(scene.geometry).resolve()))
    try:
        text = dump_case(scene) + "\n"
    except (ValueError, TypeError) as err:
        return f"the scene cannot be written as a case file: {err}"
    try:
        same = parse_case(text, SCENE_FILE, out) == scene
    except ValueError:
        same = False
    if not same:
        return "the scene does not read back equal from its case file"
    atomic_write_text(out / SCENE_FILE, text)
    return ""


def _restart_fields(facts: dict, control: _RunControl, **state) -> dict:
    """``restart`` (available or not and why; what a restart needs) and ``restarts`` (how
    many times this run was continued) for summary.json. ``state``: solver flags to restore."""
    if facts["status"] == "completed":
        why = "the run completed"
    elif facts["status"] == "unstable":
        why = ("the run went unstable: continuing from its checkpoint repeats the blow-up; run "
               "the scene again with a smaller mca.safety")
    elif control.restart_note:
        why = control.restart_note
    elif not facts["clean"] or not facts["checkpoint"]:
        why = ("stopped at once by a second Ctrl-C (or an exception inside a step): the "
               "checkpoint may hold part of a step")
    else:
        why = ""
    info = {"available": not why, "reason": why}
    if not why:
        info.update(scene=SCENE_FILE, checkpoint=Path(facts["checkpoint"]).name, **state)
    return {"restart": info, "restarts": 0 if control.resume is None else control.resume.count}


# --------------------------------------------------------------------------- set-up


def _near_boundary(geo, name, x, r, band, optional: bool) -> np.ndarray:
    """Automata near boundary group ``name``; with ``optional`` none is an empty answer (the
    group lies on the FE region only) instead of an error."""
    from mca_fem.mca.geometry_fill import boundary_automata

    try:
        return boundary_automata(geo, name, x, r, band)
    except ValueError:
        if optional:
            return np.zeros(0, np.int64)
        raise


def _apply_supports(solver, scene, geo, band, taken, n_body=None, optional=False):
    """Supports on the automata of their boundary groups (the first ``n_body`` automata: the
    body, not the projectiles). ``taken`` marks automata that already carry a condition (or,
    in coupled mode, are tied to the FE); ``optional``: a group without free automata is
    skipped (coupled mode: the FE region carries it) instead of refused."""
    from mca_fem.mca.geometry_fill import boundary_automata
    from mca_fem.scene import history_function

    r, x = scene.mca.radius, solver.whole_model.x0[:n_body]
    groups = {}
    order = sorted(scene.supports, key=lambda s: s.kind != "fixed")  # fixed corners win
    for sup in order:
        idx = _near_boundary(geo, sup.boundary, x, r, band, optional)
        idx = idx[~taken[idx]]  # an automaton on two groups keeps the first one
        taken[idx] = True
        if idx.size == 0 and optional:
            continue
        if idx.size == 0:
            raise ValueError(f"support on {sup.boundary!r}: all its automata already belong to "
                             "another support")
        value = None if sup.kind == "fixed" else list(sup.velocity)
        solver.add_bc(idx, sup.kind, value, history_function(sup.history), name=sup.boundary)
        groups[sup.boundary] = idx
    return groups


def _apply_loads(solver, scene, geo, band, taken, n_body=None, keep_sample=None):
    """Tractions and pressures as forces on the boundary automata: the load on each quadrature
    point (spacing r/4) goes to the nearest automaton, so the total is exact. Automata with
    equal forces share one force group. ``keep_sample(points) -> bool``: the samples the
    automata carry (coupled mode: those outside the FE region); a load with none is skipped."""
    from mca_fem.mca.geometry_fill import boundary_automata, boundary_samples, nearest_shares
    from mca_fem.scene import history_function

    r, x = scene.mca.radius, solver.whole_model.x0[:n_body]
    groups, totals = {}, {}
    for load in scene.loads:
        idx = _near_boundary(geo, load.boundary, x, r, band, keep_sample is not None)
        idx = idx[~taken[idx]]
        pts, w, n = boundary_samples(geo, load.boundary, 0.25 * r)
        if keep_sample is not None:
            keep = keep_sample(pts)
            pts, w, n = pts[keep], w[keep], n[keep]
            if idx.size == 0 or pts.shape[0] == 0:
                continue
        taken[idx] = True
        if idx.size == 0:
            raise ValueError(f"load on {load.boundary!r}: all its automata carry a support")
        trac = -load.value * n if load.kind == "pressure" else np.tile(load.value, (w.size, 1))
        force = nearest_shares(x, idx, pts, trac * w[:, None])
        key = np.round(force / max(np.abs(force).max(), 1e-300), 9)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        hist = history_function(load.history)
        for g in range(inverse.max() + 1):
            members = idx[inverse.ravel() == g]
            fv = force[inverse.ravel() == g][0]
            solver.add_bc(members, "force", fv, hist, name=f"{load.boundary}#{g}")
        groups[load.boundary] = idx
        totals[load.boundary] = (force.sum(axis=0), hist)
    return groups, totals


def _apply_impactors(solver, scene):
    from mca_fem.scene import RigidBall

    whole = solver.whole_model
    x, r = whole.x0, scene.mca.radius
    for imp in scene.impactors:
        if isinstance(imp, RigidBall):
            gap = np.linalg.norm(x - np.asarray(imp.center), axis=1) - imp.radius - whole.rad
            if gap.min() < -1e-9 * r:
                raise ValueError(
                    f"impactor {imp.name!r}: the ball (centre {imp.center}, radius "
                    f"{imp.radius:g} m) overlaps the automata by {-gap.min():.4g} m (it would "
                    "start pressed into the body); start it clear of the body")
            solver.add_ball(imp.center, imp.radius, imp.velocity)
            continue
        gap = (x - np.asarray(imp.point)) @ np.asarray(imp.normal)
        if gap.min() < r * (1 - 1e-9):
            raise ValueError(
                f"impactor {imp.name!r}: the punch face is {gap.min():.4g} m from the nearest "
                f"automaton centre, less than the radius r = {r:g} m (it would start pressed "
                f"into the body); move it at least {r - gap.min():.4g} m back along its normal")
        solver.add_wall(imp.point, imp.normal, imp.friction, imp.velocity)


def body_model(scene, geo, names, materials=None):
    """The automata of the cell groups ``names`` plus the scene's projectiles (the lattice
    anchored at the lower corner of the whole mesh, so that ``mca`` and ``coupled`` runs of a
    scene share their automata positions):
    (MCAModel, number of body automata, :class:`~mca_fem.projectiles.ProjectileSet`).
    ``materials``: the material per group name (default the scene's)."""
    from mca_fem.mca.geometry_fill import fill_groups
    from mca_fem.mca.model import build_model
    from mca_fem.projectiles import add_projectiles

    origin = geo.mesh.geometry.x[:, : geo.dim].min(axis=0)  # one lattice for every mode
    pk, group = fill_groups(geo, names, scene.mca.radius, scene.mca.packing, origin=origin)
    table = materials or scene.materials
    mats = [table[n].with_(name=n) if table[n].name == "material" else table[n] for n in names]
    mid = group.astype(np.int32)
    n_body = pk.n
    pk, pmid, proj = add_projectiles(pk, scene.projectiles, len(mats))
    mats += [p.material for p in scene.projectiles]
    model = build_model(pk, mats, mid=np.concatenate([mid, pmid]), c_moment=scene.mca.c_moment)
    return model, n_body, proj


def make_mca_solver(model, safety: float, checkpoint_dir, set_velocities=None, owner=None):
    """The automata solver of a scene: :class:`~mca_fem.mca.solver.MCASolver` on one rank,
    :class:`~mca_fem.mca.parallel.ParallelMCASolver` (the same trajectory, distributed) under
    ``mpiexec``. ``set_velocities(v)`` sets initial velocities (N, dim) [m/s] in place;
    ``owner`` (N,) the rank of each automaton (default: recursive bisection)."""
    from mca_fem.io.ranks import world
    from mca_fem.mca.solver import MCASolver

    comm = world()
    if comm.size == 1:
        solver = MCASolver(model, safety=safety, checkpoint_dir=checkpoint_dir)
        if set_velocities is not None:
            set_velocities(solver.state.v)
        return solver
    from mca_fem.mca.parallel import ParallelMCASolver
    from mca_fem.mca.state import initial_state

    if model.n < comm.size:
        raise ValueError(f"{comm.size} MPI ranks for {model.n} automata: every rank needs "
                         f"automata; run on at most {model.n} ranks or use smaller automata "
                         f"(mca.radius)")
    state = initial_state(model)
    if set_velocities is not None:
        set_velocities(state.v)
    return ParallelMCASolver(model, comm, safety=safety, checkpoint_dir=checkpoint_dir,
                             owner=owner, state=state)


def build_mca(scene, geo, checkpoint_dir=None):
    """The MCA solver of a scene in ``mca`` mode: (solver, groups, load totals, projectiles)."""

    model, n_body, proj = body_model(scene, geo, sorted(scene.materials))
    solver = make_mca_solver(model, scene.mca.safety, checkpoint_dir, proj.set_velocities)
    band, taken = scene.mca.band, np.zeros(model.n, bool)  # automata with a condition
    groups = _apply_supports(solver, scene, geo, band, taken, n_body)
    load_groups, totals = _apply_loads(solver, scene, geo, band, taken, n_body)
    groups.update(load_groups)
    _apply_impactors(solver, scene)
    return solver, groups, totals, proj


# --------------------------------------------------------------------------- records


def broken_pairs(solver) -> int:
    """Number of initial bonds that are no longer linked."""
    return int(solver.whole_model.bonds.shape[0] - solver.linked_sides() // 2)


def relative_residual(book: dict[str, float]) -> float:
    """Energy-balance residual over the energy put in (initial + boundary + external) [-]."""
    scale = abs(book["initial"]) + abs(book["boundary"]) + abs(book["external"])
    return book["residual"] / scale if scale > 0 else 0.0


class _LoadLog:
    """Force and displacement of every named boundary and impactor over time."""

    def __init__(self, solver, scene, groups, totals, projectiles=None):
        self.solver, self.groups, self.totals = solver, groups, totals
        self.supports = [s.boundary for s in scene.supports if s.boundary in groups]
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
        for name in self.supports:  # reaction: the force the body exerts on the support
            idx = self.groups[name]
            row += list(s.f[idx].sum(axis=0)) + list((s.x[idx] - whole.x0[idx]).mean(axis=0))
        for name, (total, hist) in self.totals.items():
            idx = self.groups[name]
            scale = 1.0 if hist is None else hist(t)
            row += list(total * scale) + list((s.x[idx] - whole.x0[idx]).mean(0))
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

    def arrays(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows) if self.rows else np.zeros((0, len(self.columns)))
        return {c: data[:, k] for k, c in enumerate(self.columns)}

    def write(self, path: Path) -> None:
        from mca_fem.io.atomic import atomic_write_text
        from mca_fem.io.ranks import is_root

        if not is_root():
            return
        lines = [",".join(self.columns)] + [",".join(repr(float(v)) for v in r)
                                           for r in self.rows]
        atomic_write_text(path, "\n".join(lines) + "\n")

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


# --------------------------------------------------------------------------- the run


def _simulate(solver, scene, log, series, loads, out: Path, control: _RunControl) -> dict:
    """Step to the end time; returns status facts. Ctrl-C, ``stop_after_steps`` and
    instability end it cleanly; a continued run (``control.resume``) has its first records."""
    from mca_fem.mca.solver import UnstableRunError

    every = scene.output.energy_every
    n_steps = max(1, int(math.ceil(scene.end_time / solver.dt - 0.5)))
    frame_every = max(1, n_steps // scene.output.frames)
    if control.resume is None:
        log.record(solver)
        loads.record()
        series.write(solver.snapshot())
    wall0 = time.perf_counter()
    step0 = solver.state.step
    status, message, checkpoint, clean = "completed", "", None, True
    stopper = control.stopper(step0, getattr(solver, "comm", None))
    checkpoint_file = out / "checkpoint.npz"  # one file per rank under MPI (the solver names them)

    def on_check(s) -> None:
        book = log.record(s)
        loads.record()
        if s.state.step % frame_every < every or s.state.step >= n_steps:
            series.write(s.snapshot())
            log.write()
        rate = (s.state.step - step0) / max(time.perf_counter() - wall0, 1e-9)
        bar.update(s.state.t, rate, relative_residual(book), broken_pairs(s))
        stopper.check(s.state.step, s.state.t, s.state.t >= scene.end_time - 0.5 * s.dt)

    with RunProgress(scene.end_time, scene.output.progress, scene.name) as bar, stopper:
        try:
            solver.run(scene.end_time, check_every=every, on_check=on_check)
        except _Stop as stop:
            status, message = "interrupted", str(stop)
            solver.save(checkpoint_file)
            checkpoint = checkpoint_file
        except KeyboardInterrupt:
            status, message = "interrupted", f"stopped by Ctrl-C at t = {solver.state.t:.6g} s"
            solver.save(checkpoint_file)
            checkpoint, clean = checkpoint_file, False
        except UnstableRunError as err:
            status, message, checkpoint = "unstable", str(err), err.checkpoint
    if status == "completed" and series.entries[-1][0] != solver.state.t:
        series.write(solver.snapshot())
    log.write()
    return {"status": status, "message": message, "wall_s": time.perf_counter() - wall0,
            "checkpoint": str(checkpoint) if checkpoint else None, "clean": clean,
            "steps_done": solver.state.step - step0}


def _plot_load_displacement(loads: dict, names: list[str], dim: int, path: Path,
                            unit: str) -> Path | None:
    """Force against displacement of every moving boundary/impactor (largest components)."""
    from mca_fem.io.plots import _pyplot, _save

    curves = []
    for name in names:
        d = np.stack([loads[f"{name}_disp_{c}"] for c in "xyz"[:dim]], axis=1)
        f = np.stack([loads[f"{name}_force_{c}"] for c in "xyz"[:dim]], axis=1)
        if d.shape[0] < 2 or not np.any(d):
            continue
        ax = int(np.argmax(np.abs(d).max(axis=0)))
        curves.append((name, "xyz"[ax], d[:, ax], f[:, ax]))
    if not curves:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.8), dpi=130)
    for name, c, d, f in curves:
        ax.plot(d * 1e6, f, label=f"{name} ({c})")
    ax.set_xlabel("displacement [µm]")
    ax.set_ylabel(f"force on the boundary [{unit}]")
    ax.set_title("Load–displacement")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def _any_rank(flag: bool) -> bool:
    """``flag`` true on any MPI rank (collective; serial: ``flag``)."""
    from mca_fem.io.ranks import world

    comm = world()
    return bool(flag) if comm.size == 1 else bool(comm.allreduce(bool(flag)))


def _ranks_entry() -> int:
    """The MPI rank count for summary.json."""
    from mca_fem.io.ranks import world

    return int(world().size)


def _n_projectile(proj) -> int:
    return 0 if proj is None else sum(int(v.size) for v in proj.index.values())


def _fragment_sizes(solver) -> list[int]:
    return [int(v) for v in np.bincount(solver.fragments())]


def run(scene, mode: str = "mca", out: str | Path = "results/run", *, overwrite: bool = False,
        progress: bool | None = None, stop_after_steps: int | None = None) -> Result:
    """Run a scene and write its outputs into ``out``.

    Args:
        scene: the :class:`~mca_fem.scene.Scene`.
        mode: "mca" (all automata), "fem" (P1 continuum: one elastic material, no impactors),
            "coupled" (automata in ``scene.mca.zone`` and its layer, continuum elsewhere).
        out: output folder (see :func:`check_output_folder`).
        overwrite: replace a previous run in ``out``.
        progress: live progress bar (default: ``scene.output.progress``).
        stop_after_steps: for tests and batch queues: stop at the first record point after
            this many steps (automata steps in mode "mca", FE steps in "fem" and "coupled"),
            as Ctrl-C does: status "interrupted", a checkpoint, and ``mca-fem restart out``
            continues the run (:mod:`mca_fem.restart`).

    Returns:
        The :class:`Result`; ``status`` says whether it completed.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    return _execute(scene, mode, out, progress, _RunControl(_checked_stop(stop_after_steps)),
                    overwrite=overwrite)


def _checked_stop(stop_after_steps: int | None) -> int | None:
    if stop_after_steps is not None and (isinstance(stop_after_steps, bool) or not isinstance(
            stop_after_steps, int) or stop_after_steps < 1):
        raise ValueError(f"stop_after_steps must be an integer >= 1 or None, got "
                         f"{stop_after_steps!r}")
    return stop_after_steps


def _execute(scene, mode: str, out: str | Path, progress: bool | None, control: _RunControl,
             overwrite: bool = False) -> Result:
    """Build and run ``scene`` in ``mode``: a new run into a checked folder (``scene.toml``
    written there), or with ``control.resume`` the continuation of the run in ``out``."""
    import dolfinx_solver  # noqa: F401  (must precede dolfinx)
    from dataclasses import replace

    from mca_fem.fem.geometry import load
    from mca_fem.io.ranks import is_root, on_root, world

    if progress is not None:
        scene = replace(scene, output=replace(scene.output, progress=bool(progress)))
    t0 = time.perf_counter()
    # mode mca builds its automata from the whole mesh on every rank (the same model as a
    # serial run, then distributed by ParallelMCASolver); fem and coupled distribute the mesh
    geo = load(scene.geometry, _mesh_comm(mode))
    scene.check(geo)
    if mode == "fem":
        _check_fem_scene(scene)
    if mode == "coupled" and scene.mca.zone is None:
        raise ValueError("mode 'coupled' needs mca.zone: the cell group of the MCA zone "
                         f"(the mesh has {geo.describe_groups()})")
    if control.resume is None:
        out = on_root(check_output_folder, out, overwrite)
        control.restart_note = on_root(_write_scene, scene, out)
    out = Path(out)
    try:
        if mode == "fem":
            result = _run_fem(scene, geo, out, t0, control)
        elif mode == "coupled":
            from mca_fem.coupled_run import run_coupled

            result = run_coupled(scene, geo, out, t0, control)
        else:
            solver, groups, totals, proj = build_mca(scene, geo, checkpoint_dir=out)
            setup_s = time.perf_counter() - t0
            result = _run_and_report(scene, solver, groups, totals, out, setup_s, proj, control)
        world().Barrier()  # every rank returns once rank 0 has written the outputs
        return result
    except BaseException:
        # a scene refused while building leaves the new folder as it found it (empty)
        if control.resume is None and not (out / SUMMARY).exists():
            if is_root():
                (out / SCENE_FILE).unlink(missing_ok=True)
        raise


def _mesh_comm(mode: str):
    """The communicator a scene's mesh is loaded on: every rank holds the whole mesh in mode
    ``mca`` (COMM_SELF), the mesh is distributed in ``fem`` and ``coupled`` (COMM_WORLD)."""
    from mpi4py import MPI

    from mca_fem.io.ranks import world

    return MPI.COMM_SELF if mode == "mca" else world()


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


def _run_and_report(scene, solver, groups, totals, out, setup_s, proj=None,
                    control: _RunControl | None = None) -> Result:
    from mca_fem.io.atomic import atomic_write_text
    from mca_fem.io.automata import AutomataSeries
    from mca_fem.io.energy import EnergyLog
    from mca_fem.io.plots import plot_damage, plot_energy
    from mca_fem.io.ranks import is_root

    root = is_root()
    dim = solver.model.dim
    unit_e, unit_f = ("J/m", "N/m") if dim == 2 else ("J", "N")
    log, series = EnergyLog(out / "energy.csv", root), AutomataSeries(out, "automata", root)
    loads = _LoadLog(solver, scene, groups, totals, proj)
    control = control or _RunControl()
    if control.resume is not None:  # the state, records and frames of the stopped run
        control.resume.mca(solver, log, series, loads)
    facts = _simulate(solver, scene, log, series, loads, out, control)
    loads.write(out / "loads.csv")
    book = solver.energies()
    has_contacts = _any_rank(solver._has_contacts)  # noqa: SLF001
    nb = broken_pairs(solver)
    live, solver = solver, solver.snapshot()  # the whole region, serial-shaped, for the report
    sizes = _fragment_sizes(solver)
    arrays = loads.arrays()
    moving = [s.boundary for s in scene.supports if s.kind == "velocity"]
    moving += list(totals) + [i.name for i in scene.impactors]
    ld = None
    if root:
        if dim == 2:
            plot_damage(solver.state.x, solver.damage(), solver.model.rad, out / "damage.png",
                        title=f"{scene.name}: damage at t = {solver.state.t * 1e6:.2f} µs",
                        subtitle=f"{solver.model.n} automata, {nb} broken pairs, {len(sizes)} "
                                 f"fragment(s), status {facts['status']}")
        plot_energy(log.as_arrays(), out / "energy.png", energy_unit=unit_e,
                    title=f"{scene.name}: energy balance")
        ld = _plot_load_displacement(arrays, moving, dim, out / "load_displacement.png", unit_f)
    summary = {
        "program": PROGRAM, "scene": scene.name, "mode": "mca", "status": facts["status"],
        "message": facts["message"], "checkpoint": facts["checkpoint"], "dim": dim,
        "automata": solver.model.n, "initial_bonds": int(solver.model.bonds.shape[0]),
        "radius_m": scene.mca.radius, "packing": scene.mca.packing,
        "dt_s": solver.dt, "dt_crit_s": solver.dt_crit, "end_time_s": solver.state.t,
        "requested_end_time_s": scene.end_time, "steps": solver.state.step,
        "wall_s": facts["wall_s"], "setup_s": setup_s,
        "steps_per_s": facts["steps_done"] / max(facts["wall_s"], 1e-9),
        f"energies_{unit_e.replace('/', '_per_')}": book,
        "residual_over_input": relative_residual(book),
        "broken_pairs": nb, "fragments": len(sizes), "fragment_sizes": sorted(sizes)[::-1][:20],
        "damaged_area": damaged_area(solver, solver.model.n - _n_projectile(proj)),
        "crack_surface": nb * solver.model.packing.contact_area,
        "crack": scene.crack_summary(solver, solver.model.n - _n_projectile(proj)),
        "projectiles": projectile_summary(proj, solver) if proj is not None else {},
        f"peak_loads_{unit_f.replace('/', '_per_')}": loads.peaks(),
        "boundary_automata": {k: int(v.size) for k, v in groups.items()},
        "vtu_frames": len(series.entries),
        "load_displacement_png": _any_rank(ld is not None),
        "ranks": _ranks_entry(),
        **_restart_fields(facts, control, has_contacts=has_contacts),
    }
    if root:
        atomic_write_text(out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return Result(facts["status"], summary, out, live, arrays, groups)


# --------------------------------------------------------------------------- fem mode


def _check_fem_scene(scene) -> None:
    elastic = {(m.E, m.nu, m.rho) for m in scene.materials.values()}
    if len(elastic) != 1:
        raise ValueError(f"mode 'fem' takes one elastic material (the FE model has one; "
                         f"strengths are ignored), the scene's groups differ: "
                         f"{ {n: (m.E, m.nu, m.rho) for n, m in scene.materials.items()} }")
    if scene.impactors or scene.projectiles:
        raise ValueError("mode 'fem' has no contact: impactors and projectiles need mode 'mca' "
                         "or 'coupled'")


def _fem_records(scene):
    from mca_fem.fem import bcs
    from mca_fem.scene import history_function

    out = []
    for s in scene.supports:
        out.append(bcs.Fixed(s.boundary) if s.kind == "fixed" else
                   bcs.Velocity(s.boundary, list(s.velocity), history_function(s.history)))
    for ld in scene.loads:
        h = history_function(ld.history)
        out.append(bcs.Pressure(ld.boundary, ld.value, h) if ld.kind == "pressure" else
                   bcs.Traction(ld.boundary, list(ld.value), h))
    return out


class _FemLoads:
    """Support reactions (force of the body on the support, -K u summed over its dofs) and
    mean displacement of its dofs, for ``loads.csv``."""

    def __init__(self, solver, scene, present=None):
        from mca_fem.fem.bcs import group_dofs

        self.solver, dim = solver, solver.model.dim
        self.names = [s.boundary for s in scene.supports
                      if present is None or s.boundary in present]
        self.dofs = {n: [group_dofs(solver.model, n, [c]) for c in range(dim)]
                     for n in self.names}
        self._ku = solver.m.duplicate()
        ax = "xyz"[:dim]
        self.columns = ["time"] + [f"{n}_{q}_{a}" for n in self.names for q in ("force", "disp")
                                   for a in ax]
        self.rows: list[list[float]] = []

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
        self.rows.append(row)

    arrays, write = _LoadLog.arrays, _LoadLog.write

    def peaks(self):
        out, a, dim = {}, self.arrays(), self.solver.model.dim
        for n in self.names:
            f = np.stack([a[f"{n}_force_{c}"] for c in "xyz"[:dim]], axis=1)
            k = int(np.argmax(np.linalg.norm(f, axis=1)))
            out[n] = {"peak_force": float(np.linalg.norm(f[k])), "time": float(a["time"][k])}
        return out


def _fem_energy_columns(solver, e_start: float) -> dict[str, np.ndarray]:
    """The FE energy history under the MCA book's names (for energy.csv / energy.png)."""
    h = solver.energy_table()
    bal = h["half_step"] + h["absorbed"] - h["external_work"] - h["support_work"]
    return {"time": h["t"], "kinetic": h["kinetic"], "elastic": h["strain"],
            "boundary": h["support_work"], "external": h["external_work"],
            "absorbed": h["absorbed"], "initial": np.full_like(bal, e_start),
            "residual": bal - e_start}


def _run_fem(scene, geo, out: Path, t0: float, control: _RunControl | None = None) -> Result:
    """The scene as a P1 plane-strain (2D) or 3D continuum, explicit, no fracture."""
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.output import FieldWriter, save_checkpoint
    from mca_fem.io.atomic import atomic_write_text
    from mca_fem.io.plots import plot_energy
    from mca_fem.io.ranks import is_root

    mat = next(iter(scene.materials.values()))
    solver = ExplicitSolver(ElasticModel.create(geo, mat), _fem_records(scene),
                            safety=scene.mca.safety)
    setup_s = time.perf_counter() - t0
    dim = solver.model.dim
    unit_e, unit_f = ("J/m", "N/m") if dim == 2 else ("J", "N")
    n_steps = max(1, int(math.ceil(scene.end_time / solver.dt - 0.5)))
    every, frames = scene.output.energy_every, max(1, n_steps // scene.output.frames)
    loads, status, message, clean = _FemLoads(solver, scene), "completed", "", True
    e_start = solver.energies.balance  # of the initial state (also when continuing)
    control = control or _RunControl()
    resume = control.resume
    if resume is not None:  # the state and load records of the stopped run
        resume.fem(solver, loads)
    step0 = solver.state.step
    stopper = control.stopper(step0, solver.model.mesh.comm)
    wall0 = time.perf_counter()
    with FieldWriter(solver, out / ("fields" if resume is None else resume.fields_stem)) as fw, \
            RunProgress(scene.end_time, scene.output.progress, f"{scene.name} (fem)") as bar, \
            stopper:
        if resume is None:
            fw.write()
            loads.record()
        try:
            while solver.state.step < n_steps:
                k = min(every, n_steps - solver.state.step)
                res = solver.run(k, record_every=k, check_every=k)
                loads.record()
                if res.status != "ok":
                    status, message = "unstable", res.message
                    break
                if solver.state.step % frames < every or solver.state.step >= n_steps:
                    fw.write()
                res_rel = (solver.energies.balance - e_start) / max(
                    abs(e_start) + abs(solver.energies.support_work)
                    + abs(solver.energies.external_work), 1e-300)
                bar.update(solver.state.t, (solver.state.step - step0)
                           / (time.perf_counter() - wall0), res_rel, 0)
                stopper.check(solver.state.step, solver.state.t, solver.state.step >= n_steps)
        except _Stop as stop:
            status, message = "interrupted", str(stop)
        except KeyboardInterrupt:
            status, message = "interrupted", f"stopped by Ctrl-C at t = {solver.state.t:.6g} s"
            clean = False
    checkpoint = None
    if status != "completed":  # the FE checkpoint is a folder of one .npz per rank
        checkpoint = str(save_checkpoint(solver, out / "checkpoint"))
    wall = time.perf_counter() - wall0
    from mca_fem.io.energy import EnergyLog

    cols = _fem_energy_columns(solver, e_start)
    root = is_root()
    log = EnergyLog(out / "energy.csv", root)
    for r in range(cols["time"].size):
        log.append(r, float(cols["time"][r]), {k: float(v[r]) for k, v in cols.items()
                                               if k != "time"})
    log.write()
    if root:
        plot_energy(cols, out / "energy.png", energy_unit=unit_e,
                    title=f"{scene.name} (fem): energy balance")
    loads.write(out / "loads.csv")
    arrays = loads.arrays()
    moving = [s.boundary for s in scene.supports if s.kind == "velocity"]
    ld = (_plot_load_displacement(arrays, moving, dim, out / "load_displacement.png", unit_f)
          if root else None)
    book = {k: float(v[-1]) for k, v in cols.items() if k != "time"}
    scale = abs(e_start) + abs(book["boundary"]) + abs(book["external"])
    summary = {
        "program": PROGRAM, "scene": scene.name, "mode": "fem", "status": status,
        "message": message, "checkpoint": checkpoint, "dim": dim, "dofs": int(solver.model.V.dofmap.index_map.size_global
                                                    * dim),
        "dt_s": solver.dt, "dt_crit_s": solver.dt_crit, "end_time_s": solver.state.t,
        "requested_end_time_s": scene.end_time, "steps": solver.state.step, "wall_s": wall,
        "setup_s": setup_s, "steps_per_s": (solver.state.step - step0) / max(wall, 1e-9),
        f"energies_{unit_e.replace('/', '_per_')}": book,
        "residual_over_input": book["residual"] / scale if scale > 0 else 0.0,
        "broken_pairs": 0, "fragments": 1,
        f"peak_loads_{unit_f.replace('/', '_per_')}": loads.peaks(),
        "fields": (resume.fields if resume is not None else []) + [p.name for p in fw.paths],
        "load_displacement_png": _any_rank(ld is not None),
        **_restart_fields({"status": status, "clean": clean, "checkpoint": checkpoint},
                          control),
    }
    if root:
        atomic_write_text(out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return Result(status, summary, out, solver, arrays, {})


# --------------------------------------------------------------------------- command line


def add_arguments(parser) -> None:
    """Options of ``mca-fem run``."""
    parser.add_argument("case", type=Path, help="the case file (TOML, see docs/scenes.md)")
    parser.add_argument("--mode", choices=MODES, default="mca", help="mca (default), fem, coupled")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--overwrite", action="store_true",
                        help=f"replace a previous run in --out (only a folder holding its "
                             f"{SUMMARY})")
    parser.add_argument("--no-progress", action="store_true", help="no live progress bar")
    parser.add_argument("--threads", type=int, default=1,
                        help="Numba threads (default 1: small scenes on a shared machine gain "
                             "nothing from a second thread)")


def main(args) -> int:
    """Run ``mca-fem run``; exit code 0 (completed), 1 (stopped early), 2 (refused input)."""
    from mca_fem.case import CaseError, load_case
    from mca_fem.io.ranks import say

    if args.threads < 1:
        say(f"mca-fem run: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    import numba

    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    try:
        scene = load_case(args.case)
        res = run(scene, args.mode, args.out, overwrite=args.overwrite,
                  progress=False if args.no_progress else None)
    except (CaseError, ValueError, FileExistsError, NotImplementedError) as err:
        say(f"mca-fem run: {err}", file=sys.stderr)
        return 2
    s = res.summary
    size = (f"{s['automata']} automata" if "automata" in s else f"{s['dofs']} dofs")
    if s.get("mode") == "coupled":
        size += f" + {s['dofs']} FE dofs (k = {s['subcycles']})"
    say(f"{s['status']}: {s['steps']} steps to t = {s['end_time_s'] * 1e6:.3f} µs in "
          f"{s['wall_s']:.1f} s ({s['steps_per_s']:.0f} steps/s), {size}, "
          f"{s['broken_pairs']} broken pairs, {s['fragments']} fragment(s), energy residual "
          f"{100 * s['residual_over_input']:+.3f} % of the input -> {res.out}")
    if s["message"]:
        say(f"  {s['message']}")
    if s["restart"]["available"]:
        say(f"  continue it with: mca-fem restart {res.out}")
    return 0 if res.status == "completed" else 1
