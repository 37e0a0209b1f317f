"""The crack-length measure of the Kalthoff–Winkler crack case (mca_fem/bench/adaptive_crack.py)
on constructed cases whose answer is known, and the quick case against its all-MCA run.

The measure (``crack_length_error``) compares the two runs' crack reach at **equal times**
(:func:`reach_difference`): the runs step at different steps, so their k-th records are at
different times. The constructed crack histories below have a closed-form reach; the first
reproduces the two runs' record spacings at r = 1 mm (1.05 and 0.842 µs), where a
record-by-record comparison reads as 32 % what is one crack.
"""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.bench.adaptive_crack import reach_difference

V = 1.0e3  # crack speed [m/s]
T0, T1 = 25e-6, 90e-6  # the crack starts at T0 and is followed to T1 [s]


def _records(dt: float, start: float = 0.0) -> np.ndarray:
    """Record times [s] every ``dt`` up to T1 (a run's records, every k of its own steps)."""
    return np.arange(start + dt, T1 + 0.5 * dt, dt)


def _linear(t: np.ndarray, delay: float = 0.0) -> np.ndarray:
    """A crack running at V from T0 + delay (no clip: linear at every time) [m]."""
    return V * (t - T0 - delay)


def test_same_crack_at_different_record_times_differs_by_nothing():
    """One crack (reach linear in time) recorded by two runs whose steps differ by 0.8: at
    equal times the reaches agree to rounding; compared record by record (the former measure)
    they differ by V × 0.2 t_k, a fifth of the reach at the last common record."""
    ta, tb = _records(1.0532e-6), _records(0.8417e-6)  # the r = 1 mm runs' record spacing
    a = np.c_[ta, _linear(ta)]
    b = np.c_[tb, _linear(tb)]
    diff, _ = reach_difference(a, b)
    final = a[-1, 1]
    assert diff <= 1e-12 * final
    n = min(len(a), len(b))
    by_index = np.abs(a[:n, 1] - b[:n, 1]).max()
    assert by_index == pytest.approx(V * (ta[n - 1] - tb[n - 1]), rel=1e-9)
    assert by_index / final > 0.15


@pytest.mark.parametrize("delay", [0.3e-6, 2.0e-6, -1.5e-6])
def test_a_delayed_crack_differs_by_speed_times_delay(delay):
    """The other run's crack starts ``delay`` later (earlier when negative): at equal times
    its reach is short by V × delay at every time (interpolation is exact on a line), so the
    measure is V |delay| to rounding, at any record spacing."""
    ta, tb = _records(1.0532e-6), _records(0.8417e-6, start=0.13e-6)
    a = np.c_[ta, _linear(ta)]
    b = np.c_[tb, _linear(tb, delay)]
    diff, _ = reach_difference(a, b)
    assert diff == pytest.approx(V * abs(delay), rel=1e-9)
    assert reach_difference(b, a)[0] == pytest.approx(diff, rel=1e-12)


def test_a_lattice_crack_arrested_for_a_while():
    """A lattice crack (the reach grows in steps of one pair spacing a = r = 0.5 mm, at V on
    average) that arrests for 3 µs at 45 mm in the other run (as the r = 0.5 mm runs do, at
    different places): the reaches differ by V × 3 µs = 3 mm after the arrest, read within
    one pair spacing plus the interpolation over a record interval (records every 0.53 µs);
    the time found is the arrest's end."""
    a_step, arrest_at, arrest = 0.5e-3, 45e-3, 3e-6

    def staircase(t, pause):
        run = np.maximum(t - T0, 0.0)
        t_arrest = arrest_at / V
        run = np.where(run > t_arrest, np.maximum(run - pause, t_arrest), run)
        return a_step * np.floor(V * run / a_step)

    ta, tb = _records(0.5265e-6), _records(0.5245e-6)
    a = np.c_[ta, staircase(ta, 0.0)]
    b = np.c_[tb, staircase(tb, arrest)]
    diff, at = reach_difference(a, b)
    tol = a_step + V * 0.5265e-6
    assert diff == pytest.approx(V * arrest, abs=tol)
    assert at == pytest.approx(T0 + arrest_at / V + arrest, abs=0.6e-6)


def test_reach_difference_refuses_bad_series():
    good = np.c_[_records(1e-6), _linear(_records(1e-6))]
    with pytest.raises(ValueError, match="ref must be a non-empty"):
        reach_difference(good[:, :1], good)
    with pytest.raises(ValueError, match="other's times must increase"):
        reach_difference(good, good[::-1])
    late = good.copy()
    late[:, 0] += 1.0  # no common span
    assert np.isnan(reach_difference(good, late)[0])


def test_crack_reach_of_a_cut_lattice():
    """``mca_fem.crack.crack_reach`` on a hexagonal lattice with the pairs unlinked whose
    midpoint lies within 0.6 r of a 30 r cut from the tip at 60°, and one pair broken ~100 r
    away (beyond the first ``n_body`` automata): the reach is the cut's
    length within r over the body, and that pair's distance over all automata."""
    import math

    from mca_fem.crack import crack_reach
    from mca_fem.materials import Material
    from mca_fem.mca import params as P
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.state import initial_state

    r, size = 1e-3, 0.1
    pk = fill_region("hex", r, box([0.0, 0.0], [size, size]), [0.0, 0.0], [size, size])
    model = build_model(pk, Material(E=70e9, nu=0.22, rho=2500.0))
    tip = np.array([0.03, 0.02])
    u = np.array([math.cos(math.radians(60.0)), math.sin(math.radians(60.0))])
    x0, b = np.asarray(model.x0), np.asarray(model.bonds)
    mid = 0.5 * (x0[b[:, 0]] + x0[b[:, 1]])
    s = (mid - tip) @ u
    off = np.abs((mid - tip) @ np.array([-u[1], u[0]]))
    cut = (s >= 0) & (s <= 30 * r) & (off <= 0.6 * r)
    # the pair whose lower automaton index is the highest (the lattice's last row, ~100 r
    # from the tip); the body is the automata below that index, as projectiles come last
    k = int(np.argmax(b.min(axis=1)))
    n_body = int(b[k].min())
    assert not (b[cut] >= n_body).any()
    st = initial_state(model)
    assert crack_reach(model, st, tip) == 0.0
    rows = np.repeat(np.arange(model.n), model.capacity)
    keys = np.minimum(rows, st.nbr) * model.n + np.maximum(rows, st.nbr)
    gone = b[cut | (np.arange(len(b)) == k)]
    st.st[(st.nbr >= 0) & np.isin(keys, gone[:, 0] * model.n + gone[:, 1])] = P.CONTACT
    assert crack_reach(model, st, tip, n_body) == pytest.approx(30 * r, abs=r)
    assert crack_reach(model, st, tip) == pytest.approx(np.linalg.norm(mid[k] - tip), rel=1e-12)


@pytest.mark.validation
def test_quick_crack_case_within_the_issue_bounds():
    """The quick case (r = 1 mm, 2,879 automata all-MCA; about a minute): against the all-MCA
    run on the same lattice, the crack's reach at equal times within 5 % of the final reach
    (issue 14; measured 2.9 %, the arrest before the edge), path within 2 d, broken pairs
    within 10 %, the damage all on the notch crack, records at most 1.2 µs apart (a crack at
    ~1 km/s runs about a diameter between them)."""
    from mca_fem.bench.adaptive_crack import run_crack_case

    f = run_crack_case(1e-3)
    print("\n", f)
    assert f["final_reach_m"] > 0.05
    assert f["record_interval_s"] <= 1.2e-6
    assert f["off_crack_pairs"] == [0, 0]
    assert f["crack_length_error"] <= 0.05
    assert f["path_distance_d"] <= 2.0
    assert abs(f["broken_pairs_error"]) <= 0.10
