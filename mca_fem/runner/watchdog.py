"""The MPI watchdog of a run: no rank waits forever, and an error on one rank is an error on all.

Under ``mpiexec`` a rank that raises while the others wait in a collective, or ranks that
part into different collectives, would hang the job at 100 % CPU with no message. A run
(:func:`mca_fem.runner.api.execute`) is therefore watched:

* **timeout**: a thread per rank holds the deadline of the current *stage* (``set-up``, then
  each output interval of the stepping loop, :func:`stage`). When a stage runs longer than
  ``MCA_FEM_WATCHDOG_S`` seconds (default 600; 0 switches the watchdog off), that rank prints
  the stage, its rank, the limit and its Python stack to stderr, tells the other ranks'
  watchdogs (which print their own stage and stack), and aborts the job (``MPI_Abort``) two
  seconds later, so every rank ends with a message naming its stage instead of hanging. The
  main thread only writes the stage's name and start time; the thread wakes once a second
  (or at a tenth of a short limit), probes for the others' message, and is joined when the
  run returns.
* **errors**: an exception leaving the run on some rank is agreed through a non-blocking
  barrier on the watchdog's own communicator (a duplicate of the run's, so it never meets the
  run's collectives). When every rank raises within ``MCA_FEM_ERROR_GRACE_S`` seconds (default
  30), every rank raises the lowest failing rank's error (same type and message,
  :func:`mca_fem.io.collective.raise_together`); when some rank does not (it waits in a
  collective the failing rank never reaches), the failing rank prints its error and aborts the
  job.

A serial run is not watched (nothing to wait for); ``Ctrl-C`` (``KeyboardInterrupt``) passes
through untouched.
"""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time

__all__ = ["ENV_GRACE", "ENV_TIMEOUT", "Watchdog", "grace_s", "stage", "timeout_s", "watched"]

#: environment variables: the limit per stage and the grace for agreeing on an error [s]
ENV_TIMEOUT, ENV_GRACE = "MCA_FEM_WATCHDOG_S", "MCA_FEM_ERROR_GRACE_S"
DEFAULT_TIMEOUT_S, DEFAULT_GRACE_S = 600.0, 30.0
_TAG = 7415  # the watchdogs' messages on their own communicator

_active: list[Watchdog] = []


def _seconds(name: str, default: float) -> float:
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{name} must be a number of seconds, got {raw!r}") from None
    if not value >= 0:
        raise ValueError(f"{name} must be >= 0 seconds (0: off), got {raw!r}")
    return value


def timeout_s() -> float:
    """The limit per stage [s] (``MCA_FEM_WATCHDOG_S``; 0: no limit)."""
    return _seconds(ENV_TIMEOUT, DEFAULT_TIMEOUT_S)


def grace_s() -> float:
    """How long a failing rank waits for the others to fail too [s] (``MCA_FEM_ERROR_GRACE_S``)."""
    return _seconds(ENV_GRACE, DEFAULT_GRACE_S)


def stage(name: str) -> None:
    """Name the stage the run enters and restart its clock (no-op outside a watched run)."""
    if _active:
        _active[-1].stage(name)


class Watchdog:
    """The watchdog of one run on ``comm`` (module docstring); a context manager, entered and
    left by every rank together. ``timeout`` [s] per stage (0: none), ``grace`` [s]."""

    def __init__(self, comm, first_stage: str = "set-up", timeout: float | None = None,
                 grace: float | None = None):
        self.comm = comm
        self.timeout = timeout_s() if timeout is None else float(timeout)
        self.grace = grace_s() if grace is None else float(grace)
        self.name, self.started = first_stage, time.monotonic()
        self._agree = None
        self._stop = threading.Event()
        self._thread = None

    # -- stages ------------------------------------------------------------------------------
    def stage(self, name: str) -> None:
        """Enter stage ``name``: its clock starts now."""
        self.name, self.started = name, time.monotonic()

    def _watch(self) -> None:
        from mpi4py import MPI

        poll = min(1.0, max(0.05, self.timeout / 10))
        comm = self._agree
        while not self._stop.wait(poll):
            name, started = self.name, self.started
            if comm.Iprobe(source=MPI.ANY_SOURCE, tag=_TAG):  # another rank timed out
                who = comm.recv(source=MPI.ANY_SOURCE, tag=_TAG)
                self._where(f"rank {who} ends the job (a stage there has not finished); this "
                            f"rank is in stage '{name}' since {time.monotonic() - started:.0f} s")
                continue
            if time.monotonic() - started > self.timeout:
                for other in range(comm.size):  # every rank prints its own stage and stack
                    if other != comm.rank:
                        comm.isend(comm.rank, dest=other, tag=_TAG)
                self._where(f"stage '{name}' has not finished after {self.timeout:g} s")
                time.sleep(min(2.0, 4 * poll))  # time for the others to print theirs
                self._abort(f"stage '{name}' has not finished after {self.timeout:g} s "
                            f"({ENV_TIMEOUT}); the ranks are taken to wait for each other",
                            code=3)

    def _where(self, message: str) -> None:
        sys.stderr.write(f"mca-fem: rank {self.comm.rank} of {self.comm.size}: {message}; "
                         "its Python stack:\n")
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()

    def _abort(self, message: str, code: int) -> None:
        sys.stderr.write(f"mca-fem: rank {self.comm.rank} of {self.comm.size}: {message}; "
                         "aborting every rank\n")
        sys.stderr.flush()
        self.comm.Abort(code)

    # -- the run -----------------------------------------------------------------------------
    def __enter__(self) -> Watchdog:
        if self.comm.size > 1:
            self._agree = self.comm.Dup()
            if self.timeout > 0:
                self._thread = threading.Thread(target=self._watch, name="mca-fem watchdog",
                                                daemon=True)
                self._thread.start()
        _active.append(self)
        return self

    def __exit__(self, kind, error, tb) -> bool:
        _active.remove(self)
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        agree, self._agree = self._agree, None
        if agree is None:
            return False
        try:
            if isinstance(error, Exception):
                self._agree_on(agree, error)
        finally:
            agree.Free()
        return False

    def _agree_on(self, agree, error: Exception) -> None:
        """Every rank failed within the grace: raise the lowest failing rank's error on all;
        else this rank prints its error and aborts the job."""
        from mca_fem.io.collective import raise_together

        request = agree.Ibarrier()
        until = time.monotonic() + self.grace
        while not request.Test():
            if time.monotonic() > until:
                self._abort(f"{type(error).__name__}: {error} (during '{self.name}'; the other "
                            f"ranks did not reach an error within {self.grace:g} s, "
                            f"{ENV_GRACE})", code=2)
            time.sleep(0.01)
        try:
            raise_together(agree, error)
        except Exception as agreed:
            if agreed is error:  # this rank's own error: it leaves the run as it came
                return
            raise


def watched(comm, first_stage: str = "set-up") -> Watchdog:
    """The :class:`Watchdog` of a run on ``comm`` (``with watched(comm): ...``)."""
    return Watchdog(comm, first_stage)
