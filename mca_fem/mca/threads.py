"""Numba threads of a run: how many, and how a waiting thread waits (issue 19).

Why a second thread lost on a machine whose other core is busy: Numba's threading layer here is
``omp`` (GNU libgomp; ``tbb`` is not installed, ``workqueue`` is the fallback). A libgomp thread
that reaches a fork-join first spins for ``GOMP_SPINCOUNT`` iterations (300,000 when
``OMP_WAIT_POLICY`` is unset: milliseconds) before it sleeps. With a third process on the two
cores, the spinning thread burns the time slice the thread it waits for needs, so each of the
4 (2D) or 5 (3D) fork-joins of a step costs a scheduler slice instead of microseconds (other
core busy: 2D lattice of 20,201 automata 4-7x, 3D cube of 5,324 8-12x slower on 2 threads than
on one). The slow "FE step" of a coupled run was its MCA part: the FE code (PETSc, dolfinx)
starts no OpenMP team, and an FE step timed between MCA steps was not slower on 2 threads.

The policy here:

* :func:`limit_spinning`: ``GOMP_SPINCOUNT`` = :data:`SPIN_COUNT` in the environment before
  libgomp is loaded (it reads it once, at load; an explicit ``GOMP_SPINCOUNT`` or
  ``OMP_WAIT_POLICY`` of the user is kept). A waiting thread then sleeps after microseconds and
  a descheduled thread gets the waiting thread's core (same cases: 0.8-0.9 of one thread's
  step time). Done when this module is imported (by :mod:`mca_fem.mca`, before any kernel).
* :func:`default_threads` (pure, deterministic): one thread per :data:`MIN_AUTOMATA_PER_THREAD`
  automata, at most the cores that are free (:func:`free_cores`: idle time of the cores this
  process may run on, sampled over :data:`SAMPLE_S`; a core counts when idle for
  :data:`FREE_IDLE` of the sample) and the cores of the Numba pool.
* :func:`choose` / :func:`apply`: an explicit request (``--threads``) wins, then an explicit
  ``NUMBA_NUM_THREADS`` in the environment, then :func:`default_threads`. The entry points
  (``mca-fem run``, ``demo``, ``restart``; ``mca_fem.run`` inside :func:`automatic`)
  call :func:`request`; :func:`for_region` (every :class:`~mca_fem.mca.solver.MCASolver` at
  construction) then applies the size rule once the region's automata are known and returns
  a :class:`Governor` that follows the load during the run, only after an automatic request:
  a Python user's own ``numba.set_num_threads`` with ``MCASolver`` alone is never overridden.
  :class:`~mca_fem.mca.parallel.ParallelMCASolver` applies the policy per rank itself, with
  the cores of the node shared among its ranks.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager

__all__ = ["FREE_IDLE", "MIN_AUTOMATA_PER_THREAD", "PROBE_EVERY_S", "SAMPLE_S", "SPIN_COUNT",
           "WINDOW_S", "Governor", "apply", "automatic", "choose", "default_threads",
           "for_region", "free_cores", "limit_spinning", "pool_cores", "request",
           "spinning_limited"]

# iterations a waiting libgomp thread spins before it sleeps (GOMP_SPINCOUNT). 2D 20,201
# automata, 2 threads over 1 with the other core busy: 300 -> 1.01-1.06, 1,000 -> 0.94-1.11,
# 3,000 -> 1.05-1.28, libgomp's 300,000 -> 1.6-12; quiet speed-up 1.82-1.93 (300,000: 1.91-1.95)
SPIN_COUNT = 300
MIN_AUTOMATA_PER_THREAD = 10_000  # automata a thread must have for a second one to pay
FREE_IDLE = 0.75  # a core is free when it was idle for this fraction of the sample
SAMPLE_S = 0.1  # length of the idle-time sample [s]

_auto = False  # an entry point asked for the automatic count (request(None))
_requested = False  # an entry point made a request (explicit or automatic)
_free_cache: float | None = None


def _gomp_loaded() -> bool:
    try:
        with open("/proc/self/maps") as fh:
            return any("libgomp" in line for line in fh)
    except OSError:
        return False


def limit_spinning(environ: dict | None = None) -> bool:
    """Set ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` in ``environ`` (default ``os.environ``)
    unless the user set ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY``; returns True when a spin
    limit of ours or the user's is in the environment. Effective only before libgomp is loaded
    (:func:`spinning_limited` says whether it was)."""
    env = os.environ if environ is None else environ
    if "GOMP_SPINCOUNT" not in env and "OMP_WAIT_POLICY" not in env:
        env["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    return "GOMP_SPINCOUNT" in env or env.get("OMP_WAIT_POLICY", "").lower() == "passive"


_LIMITED_AT_IMPORT = (not _gomp_loaded()) and limit_spinning()


def spinning_limited() -> bool:
    """True when libgomp was loaded (or will be) with a short or passive wait."""
    return _LIMITED_AT_IMPORT


def pool_cores() -> int:
    """Cores a run may use: those of this process's CPU affinity, at most Numba's pool size
    (``NUMBA_NUM_THREADS``, default the CPU count)."""
    import numba

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(int(cores or 1), int(numba.config.NUMBA_NUM_THREADS)))


def _cpu_times() -> dict[int, tuple[int, int]]:
    """cpu index -> (idle, total) jiffies from /proc/stat."""
    out = {}
    with open("/proc/stat") as fh:
        for line in fh:
            if line.startswith("cpu") and line[3].isdigit():
                name, *vals = line.split()
                v = [int(x) for x in vals[:8]]  # user nice system idle iowait irq softirq steal
                out[int(name[3:])] = (v[3] + v[4], sum(v))
    return out


def free_cores(sample_s: float = SAMPLE_S, refresh: bool = False) -> float:
    """Idle cores among this process's CPU affinity [cores]: the idle fraction of each over a
    ``sample_s`` [s] sample, summed (this process sleeps meanwhile, so its own threads do not
    count). Measured once per process (``refresh`` measures again). Without /proc/stat:
    the affinity count minus the 1-minute load average, at least 0."""
    global _free_cache
    if _free_cache is not None and not refresh:
        return _free_cache
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    try:
        a = _cpu_times()
        time.sleep(sample_s)
        b = _cpu_times()
        free = 0.0
        for c, (idle1, tot1) in b.items():
            if (cpus is None or c in cpus) and c in a and tot1 > a[c][1]:
                free += (idle1 - a[c][0]) / (tot1 - a[c][1])
    except (OSError, ValueError, IndexError):
        n = len(cpus) if cpus else (os.cpu_count() or 1)
        free = max(0.0, n - os.getloadavg()[0])
    _free_cache = free
    return free


def default_threads(n_automata: int | None, free: float, cores: int) -> int:
    """The default thread count (>= 1): at most ``cores`` (the pool), the free cores
    (``free`` [cores], a core counting when idle for :data:`FREE_IDLE` of the time:
    ``int(free + 1 - FREE_IDLE)``) and one per :data:`MIN_AUTOMATA_PER_THREAD` of the
    ``n_automata`` automata (None: size not known, no size limit)."""
    if cores < 1:
        raise ValueError(f"cores must be >= 1, got {cores!r}")
    if not free >= 0:
        raise ValueError(f"free must be a number of cores >= 0, got {free!r}")
    t = min(cores, int(free + 1.0 - FREE_IDLE + 1e-9))
    if n_automata is not None:
        if n_automata < 0:
            raise ValueError(f"n_automata must be >= 0, got {n_automata!r}")
        t = min(t, n_automata // MIN_AUTOMATA_PER_THREAD)
    return max(1, t)


def _env_threads() -> int | None:
    v = os.environ.get("NUMBA_NUM_THREADS")
    try:
        return int(v) if v else None
    except ValueError:
        return None


def choose(requested: int | None, n_automata: int | None = None, *,
           free: float | None = None, cores: int | None = None) -> int:
    """The thread count of a run: ``requested`` (``--threads``; at most the pool), else an
    explicit ``NUMBA_NUM_THREADS``, else :func:`default_threads` of ``n_automata`` with the
    ``free`` cores (default :func:`free_cores`, only measured when the size allows more than
    one thread) and the ``cores`` of the pool (default :func:`pool_cores`)."""
    cores = pool_cores() if cores is None else int(cores)
    if requested is not None:
        if int(requested) < 1:
            raise ValueError(f"threads must be >= 1, got {requested!r}")
        return min(int(requested), cores)
    env = _env_threads()
    if env is not None:
        return max(1, min(env, cores))
    if cores == 1 or (n_automata is not None and n_automata < 2 * MIN_AUTOMATA_PER_THREAD):
        return 1
    return default_threads(n_automata, free_cores() if free is None else free, cores)


def apply(requested: int | None, n_automata: int | None = None) -> int:
    """:func:`choose` and set it (``numba.set_num_threads``, the calling thread); returns it."""
    import numba

    nt = choose(requested, n_automata)
    numba.set_num_threads(nt)
    return nt


def request(requested: int | None) -> int:
    """An entry point's ``--threads`` (None: automatic); returns the count set now.

    Explicit: set (at most the pool) and kept for the whole run. Automatic: one thread until a
    region is built (the size is not known yet), then :func:`for_region` sets the policy's
    count (:func:`choose`) for its automata."""
    global _auto, _requested
    _auto, _requested = requested is None, True
    return apply(requested, 0 if requested is None else None)


@contextmanager
def automatic():
    """Context of a run started from Python (``mca_fem.run``): the automatic count inside
    unless an entry point already made a request in this process (``mca-fem run --threads``
    wins); on exit the previous mode and Numba thread count come back."""
    global _auto
    if _requested:
        yield
        return
    import numba

    before = numba.get_num_threads()
    _auto = True
    apply(None, 0)
    try:
        yield
    finally:
        _auto = False
        numba.set_num_threads(before)


def for_region(n_automata: int) -> Governor | None:
    """After an automatic :func:`request`: set the count for a region of ``n_automata``
    automata and return its :class:`Governor` when more than one thread may pay (None when
    the count is fixed: one thread, or a request that was not automatic)."""
    if not _auto:
        return None
    nt = apply(None, n_automata)
    if _env_threads() is not None or pool_cores() < 2 or n_automata < 2 * MIN_AUTOMATA_PER_THREAD:
        return None
    return Governor(nt, max(2, min(pool_cores(), n_automata // MIN_AUTOMATA_PER_THREAD)))


WINDOW_S = 0.5  # wall time of one measured window of steps [s]
PROBE_EVERY_S = 10.0  # the count not in use is timed again after this long [s]


class Governor:
    """The thread count of one region during a run, following the machine's load (the
    results do not depend on the count: the kernels are bit-identical on any count).

    Steps are timed in windows of :data:`WINDOW_S` on the count in use; the other count (one
    thread, or ``many``) is timed for one window when its figure is older than
    :data:`PROBE_EVERY_S`, and the faster per step is kept. A core that became busy after the
    start thus costs at most one window per probe interval (~5 %) instead of the whole run.

    Args:
        start: the count to begin with (the policy's choice).
        many: the count tried against one thread (>= 2).
        clock: the wall clock [s] (tests inject one).
    """

    def __init__(self, start: int, many: int, clock=time.perf_counter):
        self.counts = (1, int(many))
        self.current = 1 if start <= 1 else int(many)
        self._clock = clock
        self._per_step: dict[int, float] = {}
        self._measured_at: dict[int, float] = {}
        self._steps = 0
        self._time = 0.0

    def update(self, steps: int, seconds: float) -> int:
        """Book ``steps`` steps done in ``seconds`` [s] on :attr:`current`; returns the count
        for the next steps (and sets it when it changes)."""
        self._steps += steps
        self._time += seconds
        if self._time < WINDOW_S:
            return self.current
        now = self._clock()
        self._per_step[self.current] = self._time / self._steps
        self._measured_at[self.current] = now
        self._steps, self._time = 0, 0.0
        other = self.counts[1] if self.current == 1 else 1
        if now - self._measured_at.get(other, -float("inf")) > PROBE_EVERY_S:
            nxt = other  # probe: time the other count for one window
        else:
            nxt = min(self.counts, key=lambda c: self._per_step[c])
        if nxt != self.current:
            import numba

            numba.set_num_threads(nxt)
            self.current = nxt
        return nxt
