"""The Numba thread policy (mca_fem.mca.threads) and thread-count independence of a run.

The policy is tested with the free-core count injected (deterministic). The kernels split their
loops by automaton (or by chunks of automata) and every automaton's sums run over its own slots
in a fixed order, with the reductions (marked sides) summed afterwards in a fixed order: a run
on 2 threads must therefore be bit-identical to one on 1 thread, including pair breaks.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from mca_fem.mca import threads as T


def test_policy_one_thread_when_the_other_core_is_busy():
    n = 100_000
    assert T.default_threads(n, free=2.0, cores=2) == 2  # quiet machine
    assert T.default_threads(n, free=1.0, cores=2) == 1  # the other core busy
    assert T.default_threads(n, free=1.7, cores=2) == 1  # the other core 30 % busy
    assert T.default_threads(n, free=1.8, cores=2) == 2  # ... 20 % busy
    assert T.default_threads(n, free=0.0, cores=2) == 1  # never below one
    assert T.default_threads(n, free=8.0, cores=4) == 4  # the pool caps it


def test_policy_scene_size():
    per = T.MIN_AUTOMATA_PER_THREAD
    assert T.default_threads(2 * per - 1, free=2.0, cores=2) == 1
    assert T.default_threads(2 * per, free=2.0, cores=2) == 2
    assert T.default_threads(3 * per, free=4.0, cores=4) == 3
    assert T.default_threads(None, free=2.0, cores=2) == 2  # size unknown: the free cores
    assert T.default_threads(10, free=2.0, cores=2) == 1


def test_choose_explicit_requests_win(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    assert T.choose(2, 10, free=0.0, cores=2) == 2  # --threads 2 on a tiny, busy scene
    assert T.choose(8, 10, free=0.0, cores=2) == 2  # at most the pool
    assert T.choose(None, 10**6, free=1.0, cores=2) == 1
    assert T.choose(None, 10**6, free=2.0, cores=2) == 2
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    assert T.choose(None, 10**6, free=2.0, cores=2) == 1  # the environment over the policy
    assert T.choose(2, 10**6, free=2.0, cores=2) == 2  # --threads over the environment
    with pytest.raises(ValueError, match="threads must be >= 1"):
        T.choose(0)
    with pytest.raises(ValueError, match="free must be"):
        T.default_threads(10, free=-1.0, cores=2)


def test_small_scene_does_not_sample_the_load(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)

    def boom(*a, **k):
        raise AssertionError("free_cores sampled for a scene too small for two threads")

    monkeypatch.setattr(T, "free_cores", boom)
    assert T.choose(None, 2 * T.MIN_AUTOMATA_PER_THREAD - 1, cores=2) == 1


def test_spin_limit_keeps_the_users_setting():
    env: dict = {}
    assert T.limit_spinning(env) and env["GOMP_SPINCOUNT"] == str(T.SPIN_COUNT)
    env = {"OMP_WAIT_POLICY": "active"}
    assert not T.limit_spinning(env) and "GOMP_SPINCOUNT" not in env
    env = {"GOMP_SPINCOUNT": "5"}
    assert T.limit_spinning(env) and env["GOMP_SPINCOUNT"] == "5"


def test_free_cores_within_the_affinity():
    free = T.free_cores(sample_s=0.05, refresh=True)
    import os

    assert 0.0 <= free <= len(os.sched_getaffinity(0)) + 1e-9


def _run(dim: int, nt: int) -> dict:
    from mca_fem.materials import Material
    from mca_fem.mca.response import Fracture
    from mca_fem.mca.scenes import block
    from mca_fem.mca.solver import MCASolver

    mat = Material(E=70e9, nu=0.22, rho=2500.0, strength=Fracture("strain", eps_crit=2e-3))
    model = block("hex" if dim == 2 else "fcc", (24, 24) if dim == 2 else (5, 5, 5), 1e-3, mat)
    before = numba.get_num_threads()
    numba.set_num_threads(nt)
    try:
        s = MCASolver(model)
        rng = np.random.default_rng(1)
        s.state.v[:] = 4.0 * rng.standard_normal(s.state.v.shape)  # strains ~1e-3: breaks
        broken = s.step(120)
        e = s.energies()
    finally:
        numba.set_num_threads(before)
    st = s.state
    return {"x": st.x.copy(), "v": st.v.copy(), "om": st.om.copy(), "rot": st.rot.copy(),
            "tau": st.tau.copy(), "st": st.st.copy(), "broken": broken,
            "energies": np.array([float(v) for v in e.values()])}


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="Numba pool of one thread")
@pytest.mark.parametrize("dim", [2, 3])
def test_two_threads_bit_identical_to_one(dim):
    one, two = _run(dim, 1), _run(dim, 2)
    assert one["broken"] > 0  # the run exercises the breaks and the contact search
    assert one["broken"] == two["broken"]
    for k in one:
        assert np.array_equal(one[k], two[k]), k


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="Numba pool of one thread")
def test_governor_follows_the_load():
    """Step times injected: two threads slower (the other core busy), then faster (quiet)."""
    now = [0.0]
    gov = T.Governor(2, 2, clock=lambda: now[0])
    before = numba.get_num_threads()
    per_step = {1: 1e-3, 2: 3e-3}  # busy: 2 threads 3x slower

    def window():  # one window of steps on the current count
        steps = int(T.WINDOW_S / per_step[gov.current]) + 1
        now[0] += steps * per_step[gov.current]
        return gov.update(steps, steps * per_step[gov.current])

    try:
        assert window() == 1  # 2 threads timed; one thread never: probed
        assert numba.get_num_threads() == 1
        assert window() == 1  # both timed: the faster kept
        seen = [window() for _ in range(30)]  # ~15 s on one thread
        assert seen.count(2) == 1  # one probe window of 2 threads after PROBE_EVERY_S ...
        assert seen[seen.index(2) + 1] == 1  # ... and back: still slower
        per_step[2] = 0.5e-3  # the other core became free
        seen = [window() for _ in range(30)]
        assert seen[-10:].count(2) >= 9  # two threads kept (one window may probe one thread)
        assert numba.get_num_threads() == gov.current
        while gov.current != 2:
            window()
        # small updates below a window change nothing
        assert gov.update(1, 1e-6) == 2
    finally:
        numba.set_num_threads(before)


def test_governor_only_when_automatic_and_large(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.setattr(T, "_auto", False)
    assert T.for_region(10**6) is None  # no automatic request: Numba's setting is kept
    monkeypatch.setattr(T, "_auto", True)
    monkeypatch.setattr(T, "free_cores", lambda *a, **k: 2.0)
    before = numba.get_num_threads()
    try:
        assert T.for_region(100) is None and numba.get_num_threads() == 1  # small: fixed
        if T.pool_cores() >= 2:
            gov = T.for_region(10**6)
            assert isinstance(gov, T.Governor) and gov.current == 2
            assert numba.get_num_threads() == 2
    finally:
        numba.set_num_threads(before)


def test_bench_work_ratio_is_the_cpu_time_of_the_pool_over_one_thread():
    """mca_threads.alternated's work_ratio_alternated: with a stand-in solver whose step burns
    ``threads`` ms of process CPU time (the work of a count that costs each thread as much as
    one thread's whole step), the work ratio is the pool's size, to the CPU timer's resolution
    (measured 0.2 %). CPU time, not wall time: the machine's load does not enter."""
    import time
    from types import SimpleNamespace

    from mca_fem.bench import mca_threads

    class Burner:
        model = SimpleNamespace(n=100)  # below the size rule: the default is one thread

        def step(self, n=1):
            for _ in range(n):
                c0 = time.process_time()
                while time.process_time() - c0 < 1e-3 * numba.get_num_threads():
                    pass

    pool = T.pool_cores()
    before = numba.get_num_threads()
    r = mca_threads.alternated(Burner(), steps=5, rounds=3)
    assert numba.get_num_threads() == before
    assert r["threads_default"] == 1
    assert abs(r["work_ratio_alternated"] - pool) < 0.02 * pool
