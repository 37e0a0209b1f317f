"""A run that leaves the range the automata's laws are valid for says so
(:mod:`mca_fem.mca.validity`): one :class:`RangeWarning` per kind, listed in summary.json.

References (measured on the disc impact of :func:`mca_fem.scene.plate_impact`):
- at 20 m/s nothing is warned; the demo's scene reaches at most 0.18 of a limit (contact
  overlap 0.018 r; step strain 0.002; stress 0.39 GPa);
- at 5,000 m/s the plate sees a step strain of about 0.45 (22 x the limit), contacts overlapping
  by 1.5 r and 25 GPa in the automata: all three kinds are warned, each once, in ``mca`` and
  in ``coupled`` mode.
"""

from __future__ import annotations

import warnings

import pytest

from mca_fem import run
from mca_fem.mca.validity import KINDS, RangeWarning
from mca_fem.scene import plate_impact

PREFIX = {"step strain": "the automata move too far per step",
          "contact overlap": "contacts overlap by",
          "stress": "automaton stress up to"}


def _small(speed: float, end_time: float):
    return plate_impact(W=0.012, H=0.006, zone_w=0.006, zone_h=0.003, R=1e-3, speed=speed,
                        end_time=end_time, frames=2, energy_every=10)


def _run(scene, mode, out):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run(scene, mode, out, progress=False)
    return res, [w for w in caught if issubclass(w.category, RangeWarning)]


@pytest.mark.parametrize("mode", ["mca", "coupled"])
def test_a_5000_m_s_projectile_is_warned_once_per_kind(tmp_path, mode):
    res, caught = _run(_small(5000.0, 1.5e-6), mode, tmp_path / "o")
    assert res.status == "completed"
    listed = res.summary["warnings"]
    for kind in KINDS:
        mine = [m for m in listed if m.startswith(PREFIX[kind])]
        assert len(mine) == 1, (kind, listed)
    assert len(caught) == len(KINDS)  # one warning per kind, not one per record point


def test_a_20_m_s_impact_is_not_warned(tmp_path):
    res, caught = _run(_small(20.0, 4e-6), "mca", tmp_path / "o")
    assert res.status == "completed"
    assert not caught and res.summary["warnings"] == []
