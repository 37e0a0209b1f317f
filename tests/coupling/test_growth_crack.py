"""A crack that runs out of its first zone: the zone grows ahead of it and the crack runs as in
the all-automata run of the same plate on the same lattice (issue 14, "a crack across the old
layer").

Scene: the Kalthoff–Winkler half plate of :mod:`mca_fem.bench.kalthoff` at r = 0.5 mm (the
steel breakable everywhere in both runs), coupled with a first zone of 12 × 12 mm around the
notch tip (12 diameters; the crack runs ~70 mm) and growth on, against the all-MCA run.
References: the all-MCA run. Measures (d = 2r):

* the notch crack's path (:func:`mca_fem.crack.crack_report`): every point of one run's path
  within 2 d of the other's (the issue's bound);
* the crack's reach from the tip against time, at every record: within 5 % of the final reach
  (the issue's 5 %);
* broken pairs within 10 % (the issue's bound), the crack angle the same;
* no interface artefact: damaged automata within 2 d of the first zone's edge at most
  1.2 × the all-MCA run's (the issue's bound).
"""

from __future__ import annotations

import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

R = 0.5e-3
FIRST_ZONE = (0.044, 0.019, 0.056, 0.031)  # around the tip (0.05, 0.025) [m]


def _reach(model, state, n_body: int, tip: np.ndarray) -> float:
    """The largest distance [m] of a broken initial pair of the body from the notch tip."""
    from mca_fem.crack import bond_linked

    b = np.asarray(model.bonds)
    keep = ~bond_linked(model, state) & (b[:, 0] < n_body) & (b[:, 1] < n_body)
    if not keep.any():
        return 0.0
    x0 = np.asarray(model.x0)
    mid = 0.5 * (x0[b[keep, 0]] + x0[b[keep, 1]])
    return float(np.linalg.norm(mid - tip, axis=1).max())


def _run(mode: str, monkeypatch, out: Path):
    """One run with the crack's reach recorded at every record: (result, [(t, reach)])."""
    from mca_fem.bench import kalthoff as kw
    from mca_fem.runner import steppers
    from mca_fem.runner.api import run

    tip = np.asarray(kw.TIP)
    series: list[tuple[float, float]] = []
    if mode == "mca":
        cls, region = steppers.MCAStepper, (lambda s: (s.solver, s.solver.model.n))
        sc = kw.scene(R)
    else:
        cls, region = steppers.CoupledStepper, (lambda s: (s.cs.mca, s.cs.n_body))
        sc = kw.scene(R, 0.0, FIRST_ZONE)
        steel = sc.materials["mca_zone"]
        sc = replace(sc, materials={n: steel for n in sc.materials},
                     mca=replace(sc.mca, grow=True))
    real = cls.record

    def record(self):
        result = real(self)
        m, n_body = region(self)
        series.append((m.state.t, _reach(m.model, m.state, n_body, tip)))
        return result

    monkeypatch.setattr(cls, "record", record)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(sc, mode, out, progress=False)
    assert res.status == "completed"
    return res, np.array(series)


def _path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance [m] of a point of either path (K, 2) from the other path's points."""
    from scipy.spatial import cKDTree

    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


@pytest.mark.validation
def test_crack_runs_out_of_the_first_zone_as_all_mca(monkeypatch):
    from mca_fem.bench import kalthoff as kw
    from mca_fem.bench.adaptive import band_count
    from mca_fem.crack import bond_linked, crack_report

    d = 2.0 * R
    with tempfile.TemporaryDirectory() as tmp:
        ref, s_ref = _run("mca", monkeypatch, Path(tmp) / "mca")
        monkeypatch.undo()
        cpl, s_cpl = _run("coupled", monkeypatch, Path(tmp) / "coupled")
    cs = cpl.solver
    z = cpl.summary["zone"]
    reports = {}
    for name, solver, n_body in (("mca", ref.solver, ref.solver.model.n),
                                 ("coupled", cs.mca, cs.n_body)):
        m = solver.model
        b = np.asarray(m.bonds)
        body = (b[:, 0] < n_body) & (b[:, 1] < n_body)
        rep = crack_report(np.asarray(m.x0), b[body], ~bond_linked(m, solver.state)[body], R,
                           kw.TIP, (1.0, 0.0), start_radii=kw.START_RADII)
        reports[name] = rep
    crack_m, crack_c = reports["mca"]["notch_crack"], reports["coupled"]["notch_crack"]
    path = _path_distance(np.asarray(crack_m["path_m"]), np.asarray(crack_c["path_m"]))
    n = min(len(s_ref), len(s_cpl))
    assert np.allclose(s_ref[:n, 0], s_cpl[:n, 0], rtol=0.01)  # records at the same times
    final = s_ref[-1, 1]
    reach_err = float(np.abs(s_cpl[:n, 1] - s_ref[:n, 1]).max() / final)
    broken_err = (cpl.summary["broken_pairs"] - ref.summary["broken_pairs"]) / \
        ref.summary["broken_pairs"]
    n_body = cs.n_body
    hc = cs.mca.damage()[:n_body] > 0
    hm = ref.solver.damage() > 0
    edge = cs.zone_outline_initial
    band_c = band_count(np.asarray(cs.mca.model.x0)[:n_body], hc, edge, 2 * d)
    band_m = band_count(np.asarray(ref.solver.model.x0), hm, edge, 2 * d)
    print(f"\nzone {z['automata_initial']} -> {z['automata_final']} automata in "
          f"{z['conversions']} events (all-MCA {ref.summary['automata']}); path distance "
          f"{path / d:.2f} d; reach error {100 * reach_err:.1f} % of {1e3 * final:.1f} mm; "
          f"broken pairs {cpl.summary['broken_pairs']} / {ref.summary['broken_pairs']} "
          f"({100 * broken_err:+.1f} %); angle {crack_c['angle_deg']:.1f} / "
          f"{crack_m['angle_deg']:.1f} deg; band {band_c} / {band_m}")
    assert z["conversions"] >= 1 and z["automata_final"] > 4 * z["automata_initial"]
    assert final > 0.05  # the crack ran far out of the 12 mm first zone
    assert path <= 2.0 * d
    assert reach_err <= 0.05
    assert abs(broken_err) <= 0.10
    assert crack_c["angle_deg"] == pytest.approx(crack_m["angle_deg"], abs=5.0)
    assert band_c <= 1.2 * band_m
