"""The growth checks skipped where the continuum strain trigger cannot fire
(:meth:`mca_fem.runner.growth_watch.GrowthWatch.quiet_until`, the continuum at rest).

On the small disc-impact plate (breakable everywhere, growth on) the watch skips the fixed
cadence's checks until the disc's waves, at the fastest P-wave speed, can have reached the
layer. Against the brute-force full check at every FE step of that window: it never flags a
cell, the run equals the run of the fixed cadence (no check skipped) bit for bit, and the
window ends before the continuum holds 1 % of the trigger's strain (a wrong bound, too long,
fails this) but not before 0.4 of that time (a vacuous bound fails it).
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import replace

import numpy as np

import mca_fem
from mca_fem.runner.growth_watch import GrowthWatch


def _plate():
    """The plate of tests/coupling/test_growth_cadence.py, 5 µs."""
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.024, H=0.012, zone_w=0.008, zone_h=0.004, layer=1e-3, radius=2.5e-4,
                      h=1.5e-3, R=0.75e-3, speed=20.0, frames=1, end_time=5e-6)
    glass = sc.materials["mca_zone"]
    return replace(sc, materials={n: glass for n in sc.materials},
                   mca=replace(sc.mca, grow=True))


def _run(sc, out):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = mca_fem.run(sc, "coupled", out, progress=False)
    assert res.status == "completed"
    return res.summary, hashlib.md5((out / "energy.csv").read_bytes()).hexdigest()


def test_skipped_checks_match_the_brute_force_check(tmp_path, monkeypatch):
    from mca_fem.zone_growth import flag_cells
    from mca_fem.zone_strain import failing_cells

    sc = _plate()
    log = {"quiet": [], "flagged": 0, "strained": None, "watch": None}
    due = GrowthWatch.due

    def spy(self, cs, scene):
        answer = due(self, cs, scene)
        log["watch"] = self
        t = float(cs.mca.state.t)
        quiet = t < self._quiet or self._continuum_at_rest(cs)
        if quiet:  # the brute-force check at this FE step: nothing may be flagged
            log["quiet"].append(t)
            log["flagged"] += int(flag_cells(cs, scene, self.settings,
                                             interval=self.interval(cs)).size)
        if log["strained"] is None and failing_cells(
                cs, scene, 0.01 * self.settings.fe_fraction).shape[0]:
            log["strained"] = t  # the continuum first holds 1 % of the trigger's strain
        return answer

    monkeypatch.setattr(GrowthWatch, "due", spy)
    s_bound, md5_bound = _run(sc, tmp_path / "bound")
    watch = log["watch"]
    monkeypatch.setattr(GrowthWatch, "due", due)
    # the fixed cadence: no check skipped
    monkeypatch.setattr(GrowthWatch, "quiet_until", lambda self, cs, scene, first: -np.inf)
    monkeypatch.setattr(GrowthWatch, "_continuum_at_rest", staticmethod(lambda cs: False))
    s_fixed, md5_fixed = _run(sc, tmp_path / "fixed")
    end = max(log["quiet"])
    print(f"skipped {watch.skipped} checks, quiet window to {end * 1e6:.3f} us, the continuum "
          f"at 1 % of the trigger's strain from {log['strained'] * 1e6:.3f} us; events "
          f"{s_bound['zone']['conversions']}, broken pairs {s_bound['broken_pairs']}")
    assert watch.skipped >= 3 and len(log["quiet"]) >= 30
    assert log["flagged"] == 0
    assert md5_bound == md5_fixed and s_bound["broken_pairs"] == s_fixed["broken_pairs"]
    assert s_bound["zone"] == {**s_fixed["zone"], "growth_wall_s": s_bound["zone"]["growth_wall_s"]}
    assert log["strained"] is not None and 0.4 * log["strained"] <= end < log["strained"]
