"""Clean stops of a run and what a run needs beyond its scene.

A run stops cleanly at a record point: after the first Ctrl-C (a second one stops at once), or
once ``stop_after_steps`` steps of this call are done. :class:`RunControl` carries that limit,
why the run cannot be restarted, and the continuation of a stopped run
(:class:`mca_fem.restart.Resume`); :func:`restart_fields` writes the restart entry of
``summary.json``.
"""

from __future__ import annotations

import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Stop", "Unstable", "Stopper", "RunControl", "checked_stop", "restart_fields"]


class Stop(Exception):
    """A clean stop at a record point (Ctrl-C or ``stop_after_steps``); the message says why."""


class Unstable(Exception):
    """A run that cannot go on: it went unstable (``status`` "unstable"), or a step it needs
    cannot be taken ("stopped": a zone that cannot grow); ``checkpoint``: where its state was
    saved (or None)."""

    def __init__(self, message: str, checkpoint: str | None, status: str = "unstable"):
        super().__init__(message)
        self.checkpoint, self.status = checkpoint, status


class Stopper:
    """Stops a run at a record point: after the first Ctrl-C (a second one raises
    KeyboardInterrupt at once, as without this), or once ``limit`` steps of this call are done.
    Use as a context manager around the stepping (it owns SIGINT in the main thread there).
    ``comm``: the MPI communicator of a distributed region, whose ranks must stop together."""

    def __init__(self, limit: int | None, step0: int, comm=None):
        self.limit, self.step0, self.requested = limit, step0, False
        self.comm = comm if comm is not None and comm.size > 1 else None
        self._previous, self._installed = None, False

    def __enter__(self) -> "Stopper":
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
        :class:`Stop` when a stop is due and the run is not ``finished``."""
        if finished:
            return
        if self.comm is not None:  # a Ctrl-C seen by any rank stops all of them here
            from mpi4py import MPI

            self.requested = self.comm.allreduce(self.requested, op=MPI.LOR)
        if self.requested:
            raise Stop(f"stopped by Ctrl-C at t = {t:.6g} s")
        if self.limit is not None and step - self.step0 >= self.limit:
            raise Stop(f"stopped after {step - self.step0} steps (stop_after_steps = "
                       f"{self.limit}) at t = {t:.6g} s")


def checked_stop(stop_after_steps: int | None) -> int | None:
    """``stop_after_steps`` checked: an integer >= 1 or None (ValueError otherwise)."""
    if stop_after_steps is not None and (isinstance(stop_after_steps, bool) or not isinstance(
            stop_after_steps, int) or stop_after_steps < 1):
        raise ValueError(f"stop_after_steps must be an integer >= 1 or None, got "
                         f"{stop_after_steps!r}")
    return stop_after_steps


@dataclass
class RunControl:
    """What a run needs beyond its scene (set by :func:`mca_fem.run` and
    :mod:`mca_fem.restart`).

    Attributes:
        stop_after_steps: stop cleanly after this many steps of this call (None: run on).
        restart_note: why the run cannot be restarted ("" when it can).
        resume: the :class:`mca_fem.restart.Resume` of a continued run (None: a new run).
        on_record: called with the run's current solver after every record (None: nothing;
            :func:`mca_fem.run`).
    """

    stop_after_steps: int | None = None
    restart_note: str = ""
    resume: object | None = None
    on_record: object | None = None

    def stopper(self, step0: int, comm=None) -> Stopper:
        """The :class:`Stopper` of this call, counting steps from ``step0``."""
        return Stopper(self.stop_after_steps, step0, comm)


def restart_fields(facts: dict, control: RunControl) -> dict:
    """``restart`` (available or not and why; what a restart needs) and ``restarts`` (how
    many times this run was continued) for summary.json. ``facts``: the loop's ``status``,
    ``clean`` and ``checkpoint``."""
    if facts["status"] == "completed":
        why = "the run completed"
    elif facts["status"] == "unstable":
        why = ("the run went unstable: continuing from its checkpoint repeats the blow-up; run "
               "the scene again with a smaller mca.safety")
    elif facts["status"] == "stopped" and not facts["checkpoint"]:
        why = f"the run stopped: {facts['message']}; no checkpoint was written"
    elif control.restart_note:
        why = control.restart_note
    elif not facts["clean"] or not facts["checkpoint"]:
        why = ("stopped at once by a second Ctrl-C (or an exception inside a step): the "
               "checkpoint may hold part of a step")
    else:
        why = ""
    info = {"available": not why, "reason": why}
    if not why:
        info.update(scene="scene.toml", checkpoint=Path(facts["checkpoint"]).name)
    return {"restart": info, "restarts": 0 if control.resume is None else control.resume.count}
