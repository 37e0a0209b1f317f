"""The automata's stable step of a grown zone (mca_fem.coupled_run.grown_mca_limit).

A zone of one material keeps its first zone's limit at every growth event: the lattice's limit
does not depend on the zone's extent. A zone whose bonds join two materials of different
elastic constants takes its own eigen-solve, whose limit falls as the interface grows
(docs/theory-mca.md, "Several materials"): the reference is the dynamics (small random motion
stable at the returned step, blown up at the first zone's limit where that was the lattice's).
"""

from __future__ import annotations

import numpy as np

from mca_fem.coupled_run import grown_mca_limit
from mca_fem.bench.lattice import motion_grows
from mca_fem.materials import Material
from mca_fem.mca import packing as P
from mca_fem.mca.lattice_limit import lattice_time_step
from mca_fem.mca.model import build_model
from mca_fem.mca.time_step import model_critical_time_step

R = 2.5e-4
GLASS = Material(E=70e9, nu=0.22, rho=2500.0)
STEEL = Material(E=210e9, nu=0.3, rho=7800.0)


def _block(cells: int = 30) -> P.Packing:
    lo, hi = np.zeros(2), np.full(2, cells * R)
    return P.fill_region("hex", R, P.box(lo, hi), lo, hi)


def test_one_material_zone_keeps_its_limit():
    model = build_model(_block(), GLASS)
    limit = lattice_time_step("hex", [GLASS], model.c_moment, R)
    assert grown_mca_limit(model, limit) == limit  # no new solve, the same bits


def test_bonded_two_material_zone_takes_its_own_smaller_limit():
    pk = _block()
    mixed = build_model(pk, [GLASS, STEEL], mid=(pk.points[:, 1] > 15 * R).astype(np.int32))
    first = lattice_time_step("hex", [GLASS, STEEL], mixed.c_moment, R)  # a one-material start
    dt = grown_mca_limit(mixed, first)
    assert dt == model_critical_time_step(mixed) < first
    assert not motion_grows(mixed, dt)
    assert motion_grows(mixed, first)
    assert grown_mca_limit(mixed, 0.5 * dt) == 0.5 * dt  # a smaller carried limit is kept
