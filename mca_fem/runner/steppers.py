"""One stepper per mode, all with the interface :func:`mca_fem.runner.loop.simulate` steps:

========================  ==============================================================
``label``                 the progress bar's name of the run
``end_time``              the scene's end time [s]
``record_every``          steps between two records (automaton steps in mode ``mca``, FE
                          steps in ``fem`` and ``coupled``)
``n_steps``, ``frames``   the run's step count and the number of output frames it asks for
``substeps``              automaton steps per step (the rate the progress bar shows)
``comm``                  the communicator whose ranks stop together (None: serial)
``step``, ``t``           the step counter and the time [s]
``steps_left()``          steps to the end time (0: done)
``advance(k)``            k steps; raises :class:`~mca_fem.runner.control.Unstable`
``record()``              the records of a record point: (residual over input, broken
                          pairs) for the progress bar; may raise ``Unstable``
``record_first()``        the first records and frame of a new run
``resume(r)``             the state and records of a stopped run (:mod:`mca_fem.restart`)
``write_frame()``         one output frame; ``final_frame()`` the last one if not yet written
``flush()``               write the energy records so far
``save_checkpoint()``     the checkpoint of a clean stop; returns its path
``with stepper:``         opens and closes the output files of the run
========================  ==============================================================
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from mca_fem.mca.validity import RangeWatch
from mca_fem.runner.control import Unstable
from mca_fem.runner.records import (FemLoads, LayerCracks, LoadLog, any_rank, broken_pairs,
                                    relative_residual)

__all__ = ["MCAStepper", "FEMStepper", "CoupledStepper"]


def _n_steps(end_time: float, dt: float) -> int:
    return max(1, int(math.ceil(end_time / dt - 0.5)))


class _NoFiles:
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None


class MCAStepper(_NoFiles):
    """Mode ``mca``: an MCASolver (or ParallelMCASolver) stepped to ``end_time`` [s], with the
    energy book (``energy.csv``), the automata VTU series and, for a scene, the load log of its
    named boundaries (:meth:`for_scene`)."""

    substeps = 1

    def __init__(self, solver, out: Path, root: bool, *, label: str, end_time: float,
                 record_every: int, frames: int, loads: LoadLog | None = None):
        from mca_fem.io.automata import AutomataSeries
        from mca_fem.io.energy import EnergyLog

        self.solver, self.out, self.label, self.end_time = solver, out, label, end_time
        self.log = EnergyLog(out / "energy.csv", root)
        self.series = AutomataSeries(out, "automata", root)
        self.loads = loads
        self.record_every, self.frames = record_every, frames
        self.n_steps = _n_steps(end_time, solver.dt)
        self.comm = getattr(solver, "comm", None)
        self.checkpoint_path = out / "checkpoint.npz"  # one file per rank under MPI
        self.range = RangeWatch()  # warnings: the run left the range of the laws

    @classmethod
    def for_scene(cls, solver, scene, groups: dict, totals: dict, projectiles, out: Path,
                  root: bool) -> "MCAStepper":
        """The stepper of a scene's automata, with the load log of its named boundaries."""
        return cls(solver, out, root, label=scene.name, end_time=scene.end_time,
                   record_every=scene.output.energy_every, frames=scene.output.frames,
                   loads=LoadLog(solver, scene, groups, totals, projectiles))

    @property
    def step(self) -> int:
        return self.solver.state.step

    @property
    def t(self) -> float:
        return self.solver.state.t

    def steps_left(self) -> int:
        s = self.solver
        if not s.state.t < self.end_time - 0.5 * s.dt:
            return 0
        return max(int(math.ceil((self.end_time - s.state.t) / s.dt - 0.5)), 1)

    def advance(self, k: int) -> None:
        from mca_fem.mca.solver import UnstableRunError

        try:
            self.solver.step(k)
            self.solver.check_stability()
        except UnstableRunError as err:
            raise Unstable(str(err), str(err.checkpoint) if err.checkpoint else None) from err

    def record(self) -> tuple[float, int]:
        book = self.log.record(self.solver)
        if self.loads is not None:
            self.loads.record()
        self.range.check(self.solver, self.comm)
        return relative_residual(book), broken_pairs(self.solver)

    def record_first(self) -> None:
        self.log.record(self.solver)
        if self.loads is not None:
            self.loads.record()
        self.series.write(self.solver.snapshot())

    def resume(self, resume) -> None:
        resume.mca(self.solver, self.log, self.series, self.loads)
        self.range = RangeWatch(resume.summary.get("warnings", []))

    def write_frame(self) -> None:
        self.series.write(self.solver.snapshot())

    def final_frame(self) -> None:
        if self.series.entries[-1][0] != self.solver.state.t:
            self.series.write(self.solver.snapshot())

    def flush(self) -> None:
        self.log.write()

    def save_checkpoint(self) -> str:
        self.solver.save(self.checkpoint_path)
        return str(self.checkpoint_path)


class FEMStepper:
    """Mode ``fem``: the explicit FE solver stepped to the end time, with its support
    reactions, the rigid bodies' forces and velocities and the FE fields (``fields.bp``;
    ``fields-restart<n>.bp`` after a restart). Its energy history is the solver's own
    (:meth:`ExplicitSolver.energy_table`, the rigid bodies and their contact included)."""

    substeps = 1

    def __init__(self, solver, scene, out: Path, resume=None):
        self.solver, self.out, self.label = solver, out, f"{scene.name} (fem)"
        self.end_time = scene.end_time
        self.loads = FemLoads(solver, scene)
        self.e_start = solver.energies.balance  # of the initial state (also when continuing)
        self.record_every, self.frames = scene.output.energy_every, scene.output.frames
        self.n_steps = _n_steps(scene.end_time, solver.dt)
        self.comm = solver.model.mesh.comm
        self.fields_path = out / ("fields" if resume is None else resume.fields_stem)
        self.checkpoint_path = out / "checkpoint"  # a folder of one .npz per rank
        self.fields, self._result = None, None

    def __enter__(self) -> "FEMStepper":
        from mca_fem.fem.output import FieldWriter

        self.fields = FieldWriter(self.solver, self.fields_path).__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.fields.__exit__(*exc)

    @property
    def step(self) -> int:
        return self.solver.state.step

    @property
    def t(self) -> float:
        return self.solver.state.t

    def steps_left(self) -> int:
        return max(0, self.n_steps - self.solver.state.step)

    def advance(self, k: int) -> None:
        self._result = self.solver.run(k, record_every=k, check_every=k)

    def record(self) -> tuple[float, int]:
        self.loads.record()
        if self._result.status != "ok":
            raise Unstable(self._result.message, self.save_checkpoint())
        e = self.solver.energies
        rel = (e.balance - self.e_start) / max(
            abs(self.e_start) + abs(e.support_work) + abs(e.external_work)
            + abs(e.impactor_work), 1e-300)
        return rel, 0

    def record_first(self) -> None:
        self.fields.write()
        self.loads.record()

    def resume(self, resume) -> None:
        resume.fem(self.solver, self.loads)

    def write_frame(self) -> None:
        self.fields.write()

    def final_frame(self) -> None:
        return None  # the last step always writes its frame

    def flush(self) -> None:
        return None

    def save_checkpoint(self) -> str:
        from mca_fem.fem.output import save_checkpoint

        return str(save_checkpoint(self.solver, self.checkpoint_path))


class CoupledStepper:
    """Mode ``coupled``: the multi-rate coupled solver of a
    :class:`~mca_fem.coupled_run.CoupledScene` stepped in FE steps of ``k`` automaton steps,
    with the coupled energy book, the load logs of both regions, the automata VTU series and
    the FE fields. A non-finite state or an energy that grows by half the balance scale stops
    it as unstable (checkpoint ``unstable-step<n>``); a crack reaching the layer draws one
    :class:`~mca_fem.coupled_run.LayerCrackWarning`. With growth (``mca.grow``, resolved by
    :func:`~mca_fem.scene_parts.growth_on`) a pre-check runs after every FE step and the full
    check of the triggers where it fires and on its own cadence, whatever the record cadence
    (:mod:`mca_fem.runner.growth_watch`); the zone grows where they ask
    (:mod:`mca_fem.zone_growth`); a zone that cannot grow stops the run with status "stopped",
    the reason and a checkpoint. The FE fields of a grown continuum (another mesh) go on in
    ``fields-grow<n>.bp``."""

    def __init__(self, cs, scene, out: Path, root: bool, resume=None):
        from mca_fem.coupled_run import coupled_book
        from mca_fem.io.automata import AutomataSeries
        from mca_fem.io.energy import EnergyLog

        from mca_fem.zone_growth import GrowthSettings

        cp = cs.coupler
        self.cs, self.out, self.scene = cs, out, scene
        from mca_fem.scene_parts import growth_on

        self.growth = GrowthSettings.of(scene.mca) if growth_on(scene, "coupled") else None
        if self.growth is not None:
            from mca_fem.runner.growth_watch import GrowthWatch

            self.watch = GrowthWatch(self.growth)
        self.field_files: list[str] = []
        self.label, self.end_time = f"{scene.name} (coupled)", scene.end_time
        self.initial = coupled_book(cs, None)["initial"]  # of the state at t = 0
        origin = cs.resume_origin  # a restarted grown run: its scene was built mid-run
        if origin is not None:
            self.initial = origin["initial"]
            cs.load_shift0, cs.support_shift0 = origin["load_shift0"], origin["support_shift0"]
        self.log = EnergyLog(out / "energy.csv", root)
        self.series = AutomataSeries(out, "automata", root)
        self.loads = LoadLog(cs.mca, scene, cs.groups, cs.totals, cs.projectiles,
                             every_group=self.growth is not None)
        self.fe_loads = FemLoads(cs.fe, scene, present=self._fe_present(cs))
        self.record_every = max(1, scene.output.energy_every // cp.k)
        self.frames, self.substeps = scene.output.frames, cp.k
        self.n_steps = _n_steps(scene.end_time, cp.dt)
        if origin is not None:  # the schedule of the first zone's step, as the run had it
            self.record_every, self.n_steps = origin["record_every"], origin["n_steps"]
        self.comm = cs.fe.model.mesh.comm
        self.fields_path = out / ("fields" if resume is None else resume.fields_stem)
        previous = resume.summary if resume is not None else {}
        self.layer_cracks = previous.get("layer_broken_pairs", 0)
        self._layer_count = LayerCracks()
        self.max_residual = previous.get("max_residual_over_input", 0.0)
        self.book, self.fields, self._step = None, None, cp.step_count
        self.range = RangeWatch(previous.get("warnings", []))

    def __enter__(self) -> "CoupledStepper":
        from mca_fem.fem.output import FieldWriter

        self._step = self.cs.coupler.step_count  # 0, or the restored count of a restart
        self.book = self._book()
        self.fields = FieldWriter(self.cs.fe, self.fields_path).__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.field_files += [p.name for p in self.fields.paths]
        self.fields.__exit__(*exc)

    @property
    def step(self) -> int:
        return self._step

    @property
    def t(self) -> float:
        return self.cs.mca.state.t

    def steps_left(self) -> int:
        if self.cs.conversions == 0:
            return max(0, self.n_steps - self._step)
        dt = self.cs.coupler.dt  # a grown zone may step shorter: count by time
        return max(0, int(math.ceil((self.end_time - self.t) / dt - 0.5)))

    def _fe_present(self, cs) -> set[str]:
        """The boundary groups the FE load log has columns for: those of the FE region, and
        with growth every support of the scene (a grown zone may take a group's last FE
        facets; the columns must not change during the run)."""
        present = set(cs.geo_fe.groups)
        if self.growth is not None:
            present |= {s.boundary for s in self.scene.supports}
        return present

    def _grow(self) -> bool:
        """Grow the zone where the triggers ask, carrying the records over; True if it grew."""
        from mca_fem.fem.output import FieldWriter
        from mca_fem.zone_growth import GrowthError, flag_cells, grow

        cells = flag_cells(self.cs, self.scene, self.growth,
                           interval=self.watch.interval(self.cs),
                           damaged=self.watch.damaged(self.cs))
        if cells.size == 0:
            return False
        try:
            new = grow(self.cs, self.scene, cells, self.out)
        except GrowthError as err:  # the state before the event, recorded and restartable
            self._record()
            raise Unstable(str(err), self.save_checkpoint(), status="stopped") from err
        loads, fe_loads = self.loads, self.fe_loads
        self.loads = LoadLog(new.mca, self.scene, new.groups, new.totals, new.projectiles,
                             every_group=True)
        self.fe_loads = FemLoads(new.fe, self.scene, present=self._fe_present(new))
        self.loads.rows, self.fe_loads.rows = loads.rows, fe_loads.rows
        self.field_files += [p.name for p in self.fields.paths]
        self.fields.__exit__(None, None, None)
        self.cs, self.substeps = new, new.coupler.k
        # records every energy_every automaton steps, as before (element groups may step
        # another k once the zone has grown)
        self.record_every = max(1, self.scene.output.energy_every // new.coupler.k)
        self.fields = FieldWriter(new.fe, self.out / f"fields-grow{new.conversions}")
        self.fields.__enter__()
        return True

    def _book(self) -> dict[str, float]:
        from mca_fem.coupled_run import coupled_book

        return coupled_book(self.cs, self.initial)

    def _unstable(self, why: str) -> Unstable:
        from mca_fem.coupled_run import save_coupled_checkpoint

        return Unstable(f"coupled run unstable at FE step {self._step} (t = {self.t:.6g} s): "
                        f"{why}", save_coupled_checkpoint(self.cs, self.out,
                                                          f"unstable-step{self._step}"))

    def advance(self, k: int) -> None:
        """``k`` FE steps; with growth one at a time, the growth triggers checked after each
        where :meth:`~mca_fem.runner.growth_watch.GrowthWatch.due` says (after a growth the
        chunk keeps its automaton steps, so the records stay every ``energy_every`` of them,
        and ends at the end time: a grown zone may step another k)."""
        if self.growth is None:
            self._steps(k)
            return
        while k > 0:
            self._steps(1)
            k -= 1
            k_old = self.cs.coupler.k
            if self.watch.due(self.cs, self.scene) and self._grow():
                # the chunk's automaton steps left, in FE steps of the grown zone's k
                k = min(int(round(k * k_old / self.cs.coupler.k)), self.steps_left())

    def _steps(self, k: int) -> None:
        cp = self.cs.coupler
        for _ in range(k):  # checked after each FE step, before a kernel meets a runaway
            cp.step(1)
            self._step += 1
            why = cp.check_state()
            if why:
                raise self._unstable(f"{why} (dt = {cp.dt:.4g} s, k = {cp.k}, FE dt_crit = "
                                     f"{cp.fe.dt_crit:.4g} s)")
        # the rest of coupled_run.finite_state: the last check_state found the automata's
        # positions and velocities finite (on every rank), so the FE displacement is left
        if k < 1:
            from mca_fem.coupled_run import finite_state

            bad = not finite_state(self.cs)
        else:
            bad = any_rank(not np.isfinite(self.cs.fe.state.u.x.array).all())
        if bad:
            raise self._unstable("non-finite positions or velocities")

    def _record(self) -> tuple[float, float]:
        self.book = book = self._book()
        self.log.append(self._step, self.t, book)
        self.loads.record()
        self.fe_loads.record()
        scale = abs(self.initial) + abs(book["boundary"]) + abs(book["external"])
        rel = book["residual"] / scale if scale > 0 else 0.0
        self.max_residual = max(self.max_residual, abs(rel))
        return rel, scale

    def record(self) -> tuple[float, int]:
        from mca_fem.coupled_run import LayerCrackWarning, layer_cracks

        rel, scale = self._record()
        if scale > 0 and self.book["residual"] > 0.5 * scale:
            raise self._unstable(f"energy grew by {self.book['residual']:.3e} (balance scale "
                                 f"{scale:.3e})")
        self.range.check(self.cs.mca, self.comm)
        cracks = (self._layer_count(self.cs) if self.comm.size == 1
                  else layer_cracks(self.cs))
        if cracks and not self.layer_cracks:
            warnings.warn(f"a crack reached the handshake layer {self.cs.zone.layer!r} at "
                          f"t = {self.t:.4g} s ({cracks} broken pairs at automata tied to the "
                          f"FE); the layer stays coupled", LayerCrackWarning, stacklevel=2)
        self.layer_cracks = cracks
        return rel, broken_pairs(self.cs.mca)

    def record_first(self) -> None:
        self._record()
        self.series.write(self.cs.mca.snapshot())
        self.fields.write(self.cs.fe.state.t)

    def resume(self, resume) -> None:
        resume.coupled(self.cs, self.log, self.series, self.loads, self.fe_loads)

    def write_frame(self) -> None:
        self.series.write(self.cs.mca.snapshot())
        self.fields.write(self.cs.fe.state.t)

    def final_frame(self) -> None:
        return None  # the last step always writes its frame

    def flush(self) -> None:
        self.log.write()

    def save_checkpoint(self) -> str:
        from mca_fem.coupled_run import save_coupled_checkpoint

        from mca_fem.growth_restart import save_growth

        path = save_coupled_checkpoint(self.cs, self.out, "checkpoint")
        cs = self.cs
        save_growth(cs, Path(path), {"initial": self.initial, "record_every": self.record_every,
                                     "load_shift0": getattr(cs, "load_shift0", 0.0),
                                     "support_shift0": getattr(cs, "support_shift0", 0.0),
                                     "n_steps": self.n_steps})
        return path
