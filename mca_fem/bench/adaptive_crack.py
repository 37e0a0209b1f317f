"""A crack that runs out of its first zone, coupled with growth against all automata: the
Kalthoff–Winkler half plate of :mod:`mca_fem.bench.kalthoff` (steel breakable everywhere, in
both runs) with a first zone of 12 automaton diameters around the notch tip (the crack runs
~70 mm), one run in each mode, one after the other, one thread.

Figures (:func:`run_crack_case`; ``mca-fem bench adaptive`` reports them under ``strip_``
keys and ``crack_length_error``):

* ``crack_length_error``: the largest difference of the crack's reach from the notch tip
  (:func:`mca_fem.crack.crack_reach`) between the two runs **at equal times**
  (:func:`reach_difference`), over the all-MCA run's final reach, and the time of it
  (``crack_length_error_at_s``). Both runs record every ``RECORD_EVERY`` of their own steps;
  their steps differ (at r = 1 mm the coupled run steps at its layer's FE limit, 0.80 of the
  automata's step), so the records are compared at the same times, each run's reach
  interpolated between its records, not record by record (the k-th records of the two runs
  were 20 % apart in time at r = 1 mm, which read as a 32 % error: docs/coupling.md, "The
  Kalthoff–Winkler crack length"). ``record_interval_s`` is the longest interval between two
  records of either run and ``reach_step`` the largest growth of either run's reach between
  two records over the final reach: the interpolation's resolution;
* ``off_crack_pairs``: the broken pairs of each run (coupled, all-MCA) at the end that are
  not on the notch crack (damage elsewhere would count in the reach);
* ``path_distance_d``: the largest distance of a point of one run's notch-crack path from the
  other's, in automaton diameters;
* ``broken_pairs_error``, ``angle_deg`` (both runs), ``interface_band`` (damaged automata within
  2 d of the first zone's edge, coupled and all-MCA) and its ratio, the automata counts, the
  growth events and both wall times with their ratio (``speedup``).
"""

from __future__ import annotations

import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = ["first_zone", "run_crack_case", "path_distance", "reach_difference", "RECORD_EVERY"]

#: steps between two crack-length records, in each run (~0.5 µs at r = 0.5 mm: the crack, at
#: ~1 km/s, runs about a diameter between records)
RECORD_EVERY = 5


def first_zone(radius: float, diameters: float = 12.0) -> tuple[float, float, float, float]:
    """The first zone box (x0, y0, x1, y1) [m]: ``diameters`` automaton diameters wide, centred
    on the notch tip."""
    from mca_fem.bench.kalthoff import TIP

    half = diameters * radius
    return (TIP[0] - half, TIP[1] - half, TIP[0] + half, TIP[1] + half)


def path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance [m] of a point of either path (K, dim) from the other's points."""
    from scipy.spatial import cKDTree

    if a.shape[0] == 0 or b.shape[0] == 0:
        return float("inf")
    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def reach_difference(ref: np.ndarray, other: np.ndarray) -> tuple[float, float]:
    """The largest difference [m] between two runs' crack reach at equal times, and its time [s].

    Args:
        ref, other: (R, 2) and (Q, 2) series of (time [s], reach [m]), times increasing (a
            run's records; the two runs' records may be at different times).

    Returns:
        (max |reach_other(t) - reach_ref(t)| [m], the t [s] of it), over every record time of
        either series within the span both cover, each series interpolated linearly in time
        between its own records; (nan, nan) when the spans do not overlap.
    """
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    for name, s in (("ref", ref), ("other", other)):
        if s.ndim != 2 or s.shape[1] != 2 or s.shape[0] == 0:
            raise ValueError(f"{name} must be a non-empty (R, 2) array of (time [s], reach [m]), "
                             f"got shape {s.shape}")
        if np.any(np.diff(s[:, 0]) <= 0):
            raise ValueError(f"{name}'s times must increase")
    lo, hi = max(ref[0, 0], other[0, 0]), min(ref[-1, 0], other[-1, 0])
    t = np.union1d(ref[:, 0], other[:, 0])
    t = t[(t >= lo) & (t <= hi)]
    if t.size == 0:
        return float("nan"), float("nan")
    diff = np.abs(np.interp(t, other[:, 0], other[:, 1]) - np.interp(t, ref[:, 0], ref[:, 1]))
    k = int(np.argmax(diff))
    return float(diff[k]), float(t[k])


def _run(radius: float, mode: str, out: Path):
    """One run of the plate with the crack's reach at every record: (result, (R, 2) [s, m])."""
    from mca_fem.bench import kalthoff as kw
    from mca_fem.crack import crack_reach
    from mca_fem.runner.api import run

    series: list[tuple[float, float]] = []
    if mode == "mca":
        sc = kw.scene(radius)

        def note(solver):
            series.append((solver.state.t, crack_reach(solver.model, solver.state, kw.TIP)))
    else:
        sc = kw.scene(radius, 0.0, first_zone(radius))
        steel = sc.materials["mca_zone"]
        sc = replace(sc, materials={n: steel for n in sc.materials},
                     mca=replace(sc.mca, grow=True))

        def note(cs):
            m = cs.mca
            series.append((m.state.t, crack_reach(m.model, m.state, kw.TIP, cs.n_body)))
    sc = replace(sc, output=replace(sc.output, energy_every=RECORD_EVERY))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zone-growth and scene notes
        res = run(sc, mode, out, progress=False, on_record=note)
    if res.status != "completed":
        raise RuntimeError(f"the {mode} run of the crack case ended {res.status}: "
                           f"{res.summary.get('message')}")
    return res, np.array(series)


def _notch_crack(solver, n_body: int, radius: float) -> tuple[dict, int]:
    """The notch crack's report (path, angle) of the body automata, and the broken pairs that
    are not on it."""
    from mca_fem.bench import kalthoff as kw
    from mca_fem.crack import bond_linked, crack_report

    m = solver.model
    b = np.asarray(m.bonds)
    body = (b[:, 0] < n_body) & (b[:, 1] < n_body)
    rep = crack_report(np.asarray(m.x0), b[body], ~bond_linked(m, solver.state)[body], radius,
                       kw.TIP, (1.0, 0.0), start_radii=kw.START_RADII)
    crack = rep["notch_crack"] or {"path_m": [], "angle_deg": None, "pairs": 0}
    return crack, int(rep["broken_pairs"] - crack["pairs"])


def run_crack_case(radius: float = 0.5e-3) -> dict:
    """Both runs at automaton radius ``radius`` [m] and their figures (module docstring)."""
    from mca_fem.bench.damage_measures import band_count

    d = 2.0 * radius
    walls = {}
    with tempfile.TemporaryDirectory(prefix="mca-fem-crack-") as tmp:
        t0 = time.perf_counter()
        ref, s_ref = _run(radius, "mca", Path(tmp) / "mca")
        walls["mca"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        cpl, s_cpl = _run(radius, "coupled", Path(tmp) / "coupled")
        walls["coupled"] = time.perf_counter() - t0
    cs = cpl.solver
    crack_m, off_m = _notch_crack(ref.solver, ref.solver.model.n, radius)
    crack_c, off_c = _notch_crack(cs.mca, cs.n_body, radius)
    final = float(s_ref[-1, 1]) if len(s_ref) else 0.0
    diff, at = reach_difference(s_ref, s_cpl) if len(s_ref) and len(s_cpl) else (np.nan,) * 2
    length_err = diff / final if final > 0 else float("nan")
    many = [s for s in (s_ref, s_cpl) if len(s) > 1]
    interval = max((float(np.diff(s[:, 0]).max()) for s in many), default=float("nan"))
    step = max((float(np.diff(s[:, 1]).max()) for s in many), default=float("nan"))
    edge = cs.zone_outline_initial
    hc = cs.mca.damage()[: cs.n_body] > 0
    band_c = band_count(np.asarray(cs.mca.model.x0)[: cs.n_body], hc, edge, 2 * d)
    band_m = band_count(np.asarray(ref.solver.model.x0), ref.solver.damage() > 0, edge, 2 * d)
    nb_m, nb_c = ref.summary["broken_pairs"], cpl.summary["broken_pairs"]
    z = cpl.summary["zone"]
    return {"radius_m": radius, "automata_mca": int(ref.summary["automata"]),
            "automata_initial": int(z["automata_initial"]),
            "automata_final": int(z["automata_final"]), "conversions": int(z["conversions"]),
            "wall_mca_s": walls["mca"], "wall_coupled_s": walls["coupled"],
            "speedup": walls["mca"] / walls["coupled"],
            "crack_length_error": length_err, "crack_length_error_at_s": at,
            "final_reach_m": final, "record_interval_s": interval,
            "reach_step": step / final if final > 0 else float("nan"),
            "off_crack_pairs": [off_c, off_m],
            "path_distance_d": path_distance(np.asarray(crack_m["path_m"]),
                                             np.asarray(crack_c["path_m"])) / d,
            "broken_pairs": [int(nb_c), int(nb_m)],
            "broken_pairs_error": (nb_c - nb_m) / nb_m if nb_m else float("nan"),
            "angle_deg": [crack_c["angle_deg"], crack_m["angle_deg"]],
            "interface_band": [band_c, band_m],
            "interface_band_ratio": band_c / band_m if band_m else float("nan")}
