"""``mca-fem restart DIR``: continue a run that stopped early, to the result of the run that
never stopped (bit for bit on the same rank count; serial here).

A run of ``mca-fem run`` (:func:`mca_fem.run`) stopped by Ctrl-C or by
``stop_after_steps`` stops at an energy record and leaves in its folder what it takes to go on
(so does a coupled run whose zone cannot grow, status "stopped", recorded where it stopped: its
restart stops there again unless ``scene.toml`` is changed first, e.g. the support or the first zone):

* ``scene.toml`` -- the scene as a case file (:func:`mca_fem.case.dump_case`);
* ``summary.json`` -- the mode, the status and ``restart``: whether the run can be continued,
  why not, and the solver flags a checkpoint does not hold;
* the checkpoint -- ``checkpoint.npz`` (mode ``mca``: :meth:`MCASolver.save`), ``checkpoint/``
  (mode ``fem``: :func:`mca_fem.fem.output.save_checkpoint`; mode ``coupled``: ``automata.npz``,
  ``fe/`` and ``coupler.npz``, see :func:`mca_fem.coupled_run.save_coupled_checkpoint`).

A restart reads the scene back, builds the solvers with the run's own build functions (the
same automata, weights, supports, steps and subcycles), puts the checkpoint over them and
steps on with the same schedule of records and frames (the one loop of
:mod:`mca_fem.runner.loop`). What the checkpoints restore: the
automata state (with the carried constraint force of a coupled run in their forces), the
contact-search schedule, whether contacts have formed and the initial energy of the automata
(all in the automata's own checkpoint), the FE state, energy accounts
and energy history; on top of that a coupled run restores the FE acceleration with its carried
constraint force, the FE step count and the largest drift mismatch. The initial values of the
FE and coupled energy books are those of the freshly built solvers, taken before the restore.

The records go on where they stopped: the rows of ``energy.csv`` and ``loads.csv`` are read
back (the floats are written with ``repr``, so exactly) and new rows appended; the automata
VTU series continues in ``automata.pvd``; the FE fields go on in ``fields-restart<n>.bp``
(VTX files cannot be appended to). ``summary.json`` is rewritten at the end with the status
and ``restarts`` (how many times the run was continued); a completed restart removes the
checkpoint it started from.

Refused with exit code 2, writing nothing: a folder without a run of ``mca-fem run``, a
completed run, a run that went unstable (its checkpoint holds the blow-up; continuing repeats
it), a run whose scene has no case file, or one stopped inside a step (a second Ctrl-C).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

__all__ = ["RestartError", "Resume", "check_restartable", "restart", "add_arguments", "main"]

PROGRAM = "mca-fem restart"


class RestartError(ValueError):
    """A folder that holds no run that can be continued; the message says why."""


def _read_csv(path: Path, columns: list[str] | None = None) -> tuple[list[str], list[list[float]]]:
    """Header and rows of a CSV of floats written with ``repr`` (exact); ``columns``: the
    header it must have."""
    if not path.is_file():
        raise RestartError(f"{path} is missing: the stopped run's records cannot be continued")
    lines = path.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",") if lines else []
    if columns is not None and header != list(columns):
        raise RestartError(f"{path}: columns {header} differ from the rebuilt run's {columns}")
    return header, [[float(v) for v in ln.split(",")] for ln in lines[1:] if ln]


@dataclass
class Resume:
    """The continuation of the stopped run in ``folder``; the steppers of
    :mod:`mca_fem.runner.steppers` call :meth:`mca`, :meth:`fem` or :meth:`coupled` on the
    freshly built solvers, before they write anything.

    Attributes:
        folder: the run folder.
        summary: the stopped run's ``summary.json``.
        checkpoint: its checkpoint (file in mode mca, folder otherwise).
        count: the number of this restart (1 for the first).
        scene_text: a new ``scene.toml`` (another end time), written once the state is
            restored; None keeps the file.
    """

    folder: Path
    summary: dict
    checkpoint: Path
    count: int
    scene_text: str | None = None

    @property
    def fields_stem(self) -> str:
        """Stem of this restart's FE field files (``fields-restart<n>``)."""
        return f"fields-restart{self.count}"

    @property
    def fields(self) -> list[str]:
        """The FE field files written so far."""
        return list(self.summary.get("fields", []))

    # ------------------------------------------------------------------ the three modes

    def mca(self, solver, log, series, loads) -> None:
        """Restore an :class:`MCASolver` and the energy, load and frame records."""
        solver.restore(self.checkpoint)
        self._energy(log, solver.state.step)
        self._series(series)
        _, loads.rows = _read_csv(self.folder / "loads.csv", loads.columns)
        self._commit()

    def fem(self, solver, loads) -> None:
        """Restore an ExplicitSolver (state, energy accounts and history) and the load rows."""
        from mca_fem.fem.output import load_checkpoint

        load_checkpoint(solver, self.checkpoint)
        _, loads.rows = _read_csv(self.folder / "loads.csv", loads.columns)
        if not loads.rows or loads.rows[-1][0] != solver.state.t:
            raise RestartError(f"{self.folder / 'loads.csv'} does not end at the checkpoint's "
                               f"t = {solver.state.t!r} s")
        self._commit()

    def coupled(self, cs, log, series, loads, fe_loads) -> None:
        """Restore a :class:`mca_fem.coupled_run.CoupledScene`: automata, FE region, the
        multi-rate solver's carried FE constraint force and counters; and the records."""
        from mca_fem.coupled_run import coupler_file
        from mca_fem.fem.output import load_checkpoint

        cs.mca.restore(self.checkpoint / "automata.npz")
        load_checkpoint(cs.fe, self.checkpoint / "fe")
        path = self.checkpoint / coupler_file(cs.fe.model.mesh.comm)
        if not path.is_file():
            raise RestartError(f"{path} is missing: the coupled checkpoint is incomplete")
        a = cs.fe.state.a.x.array
        with np.load(path) as d:
            if d["a"].shape != a.shape:
                raise RestartError(f"{path}: FE acceleration of {d['a'].shape[0]} dofs, the "
                                   f"rebuilt FE region has {a.shape[0]}")
            a[:] = d["a"]  # free acceleration + the carried constraint force of the next kick
            cs.coupler.step_count = int(d["step_count"])
            cs.coupler.mismatch_drift = float(d["mismatch_drift"])
            cs.coupler.external_work = float(d["external_work"]) if "external_work" in d else 0.0
        cs.coupler.refresh_fine_forces()  # the fine element group's force of the loaded u
        self._energy(log, cs.coupler.step_count)
        self._series(series)
        # loads.csv: the automata's columns, then the FE's (their time column is not written)
        _, rows = _read_csv(self.folder / "loads.csv")
        na = len(loads.columns)
        if rows and len(rows[0]) != na + len(fe_loads.columns) - 1:
            raise RestartError(f"{self.folder / 'loads.csv'}: {len(rows[0])} columns, the "
                               f"rebuilt run writes {na + len(fe_loads.columns) - 1}")
        loads.rows = [r[:na] for r in rows]
        fe_loads.rows = [r[:1] + r[na:] for r in rows]
        self._commit()

    # ------------------------------------------------------------------ pieces

    def _energy(self, log, step: int) -> None:
        header, rows = _read_csv(self.folder / "energy.csv")
        if not rows or int(rows[-1][0]) != step:
            raise RestartError(f"{self.folder / 'energy.csv'} does not end at the checkpoint's "
                               f"step {step}")
        log.columns = header
        log.rows = [[int(r[0]), *r[1:]] for r in rows]

    def _series(self, series) -> None:
        from mca_fem.io.automata import read_pvd

        if not series.pvd_path.is_file():
            raise RestartError(f"{series.pvd_path} is missing: the VTU series cannot go on")
        series.entries = [(t, p.name) for t, p in read_pvd(series.pvd_path)]

    def _commit(self) -> None:
        from mca_fem.io.ranks import is_root

        if self.scene_text is not None and is_root():
            from mca_fem.io.atomic import atomic_write_text
            from mca_fem.runner.folder import SCENE_FILE

            atomic_write_text(self.folder / SCENE_FILE, self.scene_text)


# --------------------------------------------------------------------------- checks


def check_restartable(folder: str | Path) -> tuple[dict, Path]:
    """The stopped run's summary and its checkpoint path; RestartError (nothing written) when
    ``folder`` holds no run that can be continued."""
    from mca_fem.runner.api import MODES
    from mca_fem.runner.folder import PROGRAM as RUN_PROGRAM
    from mca_fem.runner.folder import SCENE_FILE, SUMMARY

    folder = Path(folder)
    if not folder.is_dir():
        raise RestartError(f"{folder} is not a folder")
    path = folder / SUMMARY
    if not path.is_file():
        raise RestartError(f"{folder} holds no run of '{RUN_PROGRAM}' (no {SUMMARY}); nothing "
                           "to restart")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise RestartError(f"{path} cannot be read ({err})") from None
    if not isinstance(summary, dict) or summary.get("program") != RUN_PROGRAM:
        raise RestartError(f"{path} is not the summary of a run of '{RUN_PROGRAM}'; nothing to "
                           "restart")
    status, mode = summary.get("status"), summary.get("mode")
    if status == "completed":
        raise RestartError(
            f"{folder}: the run completed (t = {summary.get('end_time_s', float('nan')):.6g} s "
            f"of {summary.get('requested_end_time_s', float('nan')):.6g} s); there is nothing "
            "to continue (a completed run keeps no checkpoint: run the scene again with a "
            "later end_time)")
    if status == "unstable":
        raise RestartError(f"{folder}: the run went unstable ({summary.get('message', '')}); "
                           "its checkpoint holds the blow-up and continuing would repeat it. "
                           "Run the scene again with a smaller mca.safety")
    if status not in ("interrupted", "stopped") or mode not in MODES:
        raise RestartError(f"{path}: status {status!r}, mode {mode!r}: not a stopped run")
    info = summary.get("restart")
    if not isinstance(info, dict):
        raise RestartError(f"{path} has no 'restart' entry (written by an mca-fem without "
                           "restart); the run cannot be continued")
    if not info.get("available"):
        raise RestartError(f"{folder}: this run cannot be restarted: {info.get('reason', '?')}")
    if not (folder / SCENE_FILE).is_file():
        raise RestartError(f"{folder / SCENE_FILE} is missing: the scene cannot be rebuilt")
    checkpoint = folder / str(info.get("checkpoint", ""))
    ranks = int(summary.get("ranks", 1))
    if not info.get("checkpoint") or not _checkpoint_exists(checkpoint, ranks):
        raise RestartError(f"{folder}: the checkpoint {info.get('checkpoint')!r} is missing")
    from mca_fem.io.ranks import world

    if world().size != ranks:
        raise RestartError(f"{folder}: the run used {ranks} MPI rank(s), this restart has "
                           f"{world().size}; its checkpoint holds one part per rank: restart it "
                           f"with {'mpiexec -n ' + str(ranks) + ' ' if ranks > 1 else ''}"
                           f"mca-fem restart (bit for bit on the same rank count)")
    return summary, checkpoint


def _checkpoint_exists(checkpoint: Path, ranks: int) -> bool:
    """A file or folder checkpoint, or (an mca-mode run on several ranks) its parts."""
    if checkpoint.exists():
        return True
    from mca_fem.io.ranks import rank_part

    return ranks > 1 and all(rank_part(checkpoint, r, ranks).is_file() for r in range(ranks))


# --------------------------------------------------------------------------- restart


def restart(folder: str | Path, *, progress: bool | None = None, end_time: float | None = None,
            stop_after_steps: int | None = None):
    """Continue the stopped run in ``folder`` to its end time (or ``end_time`` [s], later than
    the time reached); returns its :class:`mca_fem.runner.report.Result`.

    Args:
        folder: the run folder (see the module docstring).
        progress: live progress bar (default: the scene's ``output.progress``).
        end_time: a new end time [s] (written to ``scene.toml``); default the scene's.
        stop_after_steps: as in :func:`mca_fem.run`, counted from this restart.

    Raises:
        RestartError: ``folder`` holds no run that can be continued (nothing is written).
    """
    from mca_fem.case import dump_case, load_case
    from mca_fem.runner.api import execute
    from mca_fem.runner.control import RunControl, checked_stop
    from mca_fem.runner.folder import SCENE_FILE

    folder = Path(folder)
    summary, checkpoint = check_restartable(folder)
    stop = checked_stop(stop_after_steps)
    scene = load_case(folder / SCENE_FILE)
    text = None
    if end_time is not None:
        reached = float(summary.get("end_time_s", 0.0))
        if not (isinstance(end_time, (int, float)) and np.isfinite(end_time)
                and end_time > reached):
            raise RestartError(f"--end-time {end_time!r} s must be a time after the one the "
                               f"run reached, {reached:.6g} s")
        scene = replace(scene, end_time=float(end_time))
        text = dump_case(scene) + "\n"
    resume = Resume(folder, summary, checkpoint, int(summary.get("restarts", 0)) + 1, text)
    res = execute(scene, summary["mode"], folder, progress, RunControl(stop, "", resume))
    if res.status == "completed":  # the checkpoint it started from is stale now
        from mca_fem.io.ranks import rank_part, world

        comm = world()
        if checkpoint.is_dir():  # (every rank of an MPI run may get here)
            shutil.rmtree(checkpoint, ignore_errors=True)
        elif comm.size > 1:  # each rank its own part
            rank_part(checkpoint, comm.rank, comm.size).unlink(missing_ok=True)
        else:
            checkpoint.unlink(missing_ok=True)
    return res


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem restart``."""
    parser.add_argument("dir", type=Path, help="the folder of a run stopped early (Ctrl-C)")
    parser.add_argument("--end-time", type=float, default=None, metavar="T",
                        help="run to T [s] instead of the scene's end time (after the time "
                             "reached)")
    parser.add_argument("--no-progress", action="store_true", help="no live progress bar")
    parser.add_argument("--threads", type=int, default=None,
                        help="Numba threads (default: automatic, as for 'mca-fem run')")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem restart``; exit code 0 (completed), 1 (stopped early again), 2 (refused)."""
    from mca_fem.case import CaseError
    from mca_fem.io.ranks import say

    if args.threads is not None and args.threads < 1:
        say(f"{PROGRAM}: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    try:
        check_restartable(args.dir)  # refuse before importing the kernels
        from mca_fem.mca import threads

        threads.request(args.threads)
        res = restart(args.dir, progress=False if args.no_progress else None,
                      end_time=args.end_time)
    except (CaseError, ValueError, FileExistsError, NotImplementedError) as err:
        say(f"{PROGRAM}: {err}", file=sys.stderr)
        return 2
    s = res.summary
    say(f"{s['status']} (restart {s['restarts']}): {s['steps']} steps to t = "
          f"{s['end_time_s'] * 1e6:.3f} µs, {s['wall_s']:.1f} s for this part, "
          f"{s.get('broken_pairs', 0)} broken pairs, energy residual "
          f"{100 * s['residual_over_input']:+.3f} % of the input -> {res.out}")
    if s["message"]:
        say(f"  {s['message']}")
    return 0 if res.status == "completed" else 1
