"""How far the zone grows ahead of a crack: never less than the distance a crack can run to
the next check, at the Rayleigh speed (the limit speed of a running crack in a brittle solid)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from mca_fem.scene import plate_impact
from mca_fem.zone_growth import GrowthSettings, crack_margin, rayleigh_speed


#: c_R / c_S of an isotropic solid (Achenbach, Wave Propagation in Elastic Solids, 1973,
#: fig. 5.2 / the tabulated roots; Viktorov 1967): ν -> ratio
RAYLEIGH_TABLE = {0.0: 0.8741, 0.25: 0.9194, 0.3333: 0.9325, 0.5: 0.9553}


@pytest.mark.parametrize("nu", sorted(RAYLEIGH_TABLE))
def test_rayleigh_speed_against_the_table(nu):
    class M:
        E, rho = 70e9, 2500.0
    M.nu = nu
    c_s = math.sqrt(M.E / (2 * (1 + nu) * M.rho))
    assert rayleigh_speed(M) / c_s == pytest.approx(RAYLEIGH_TABLE[nu], abs=2e-4)


def test_crack_cannot_outrun_the_zone_between_checks():
    sc = plate_impact()  # the zone's glass is breakable
    s = GrowthSettings()
    d = 2 * sc.mca.radius
    c_r = rayleigh_speed(sc.materials["mca_zone"])
    for interval in (1e-8, 3e-7, 1e-6):
        m = crack_margin(sc, s, interval)
        assert m >= s.margin
        # the zone's new edge lies beyond the trigger distance plus two checks' run
        assert m * d >= s.crack_distance * d + 2 * c_r * interval * (1 - 1e-12)
    assert crack_margin(sc, s, 0.0) == s.margin
    elastic = {n: replace(m, strength=None) for n, m in sc.materials.items()}
    assert crack_margin(replace(sc, materials=elastic), s, 1e-6) == s.margin
    assert np.isfinite(crack_margin(sc, s, 1e-6))
