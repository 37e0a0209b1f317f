"""A projectile meets an unbreakable coupled body through the automata's contact pairs: the
contact search runs whenever the scene has projectiles, not only when a material can break
(without it the disc passed through the zone at its full speed)."""

from dataclasses import replace

import mca_fem
from mca_fem.scene import plate_impact


def test_disc_rebounds_from_an_unbreakable_plate(tmp_path):
    sc = plate_impact(speed=20.0, frames=1, end_time=10e-6)
    elastic = sc.materials["handshake"]  # the plate's glass without a strength
    assert elastic.strength is None
    sc = replace(sc, materials={n: elastic for n in sc.materials})
    s = mca_fem.run(sc, "coupled", tmp_path / "run", progress=False).summary
    vx, vy = s["projectiles"]["disc"]["residual_velocity"]
    print("disc after 10 us:", vx, vy, "residual", s["residual_over_input"])
    assert s["status"] == "completed" and s["broken_pairs"] == 0
    # it came in at -20 m/s: now it moves up (measured +10.3 m/s at 10 us; an elastic rebound
    # gives the plate the energy of its waves), and the book closes with the contact
    assert vy > 0.25 * 20.0
    assert abs(s["residual_over_input"]) < 0.01
