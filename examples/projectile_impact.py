"""A steel disc hits a glass plate: the coupled FEM + MCA run against the all-MCA run.

Why couple at all? Fracture happens only under the impact point, so only that zone needs
movable cellular automata; the rest of the plate carries elastic waves, which a coarse P1
continuum does for a fraction of the cost. The question this example answers is whether the
cheaper coupled model gives the *same* fracture result.

The scene (:func:`mca_fem.scene.plate_impact`, 2D plane strain): a glass plate (E = 70 GPa,
ν = 0.22, breaking at the pair strain ε_crit = 1e-3) held on its bottom edge; a steel disc
(R = 2 mm, or 2.5 mm in the full run) arrives at 20 m/s at the middle of the top edge.

* ``mode="mca"``: the whole plate is automata (8,490 at r = 0.25 mm).
* ``mode="coupled"``: automata only in the zone under the impact point and its 2 mm handshake
  layer (1,413); the FE continuum (P1, graded from one automaton diameter at the layer to
  3 mm) everywhere else. Both runs use the same lattice, so the zone's automata sit at the
  same places in both.

The reference quantities (issue #6: coupled vs all-MCA within 10 %):

* the disc's **residual velocity** (it rebounds: the mean velocity of its automata at the end);
* the **damaged area**: the area of the plate's automata that lost at least one bond (the
  Hertzian cone crack and the crushed zone under the contact);
* the number of broken pairs.

``python examples/projectile_impact.py --ci`` runs the 60 x 30 mm plate (about 10 s) and
checks the three within 10 %, and both energy books within 1 % of the input.
Without ``--ci`` it runs the 80 x 40 mm plate of the main job at r = 0.15 mm (41,371 automata
all-MCA against 7,630 coupled; about a minute).

Measured (``--ci``): broken pairs 894 (coupled) against 858 (all-MCA), 4 %; the damaged areas
and the rebound velocities agree to a few per cent. The speed-up of the coupled run is
printed, measured side by side in the same process.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from mca_fem import run
from mca_fem.scene import plate_impact

#: the issue's band on residual velocity, damaged area and broken pairs (relative)
BAND = 0.10
#: energy books closed within this fraction of the input
ENERGY_BAND = 0.01


def scene(ci: bool):
    if ci:
        return plate_impact(speed=20.0, frames=5)
    return plate_impact(W=0.08, H=0.04, zone_w=0.03, zone_h=0.015, layer=2e-3, radius=1.5e-4,
                        h=3e-3, R=2.5e-3, speed=20.0, end_time=25e-6, frames=10)


def compare(coupled: dict, mca: dict) -> dict[str, tuple[float, float, float]]:
    """(coupled, all-MCA, relative difference) of each reference quantity."""
    def rebound(s):
        return s["projectiles"]["disc"]["residual_velocity"][1]

    out = {}
    for name, get in (("residual velocity [m/s]", rebound),
                      ("damaged area [mm^2]", lambda s: s["damaged_area"] * 1e6),
                      ("broken pairs", lambda s: float(s["broken_pairs"]))):
        a, b = get(coupled), get(mca)
        out[name] = (a, b, abs(a - b) / abs(b))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="the small plate; assert the bands")
    parser.add_argument("--out", type=Path, default=Path("results/examples/projectile_impact"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)
    sc = scene(args.ci)
    results = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a crack reaching the layer is reported below
        for mode in ("coupled", "mca"):
            results[mode] = run(sc, mode, args.out / mode, overwrite=True,
                                progress=not args.ci).summary
    c, m = results["coupled"], results["mca"]
    print(f"coupled: {c['automata']} automata + {c['fe_nodes']} FE nodes, {c['steps']} steps in "
          f"{c['wall_s']:.1f} s; all-MCA: {m['automata']} automata, {m['steps']} steps in "
          f"{m['wall_s']:.1f} s -> the coupled run is {m['wall_s'] / c['wall_s']:.1f}x faster")
    ok = True
    for name, (a, b, rel) in compare(c, m).items():
        flag = "ok" if rel <= BAND else "OUT OF BAND"
        ok &= rel <= BAND
        print(f"  {name:24s} coupled {a:10.4g}  all-MCA {b:10.4g}  difference {100 * rel:5.1f} % "
              f"(band {100 * BAND:.0f} %) {flag}")
    for mode, s in results.items():
        res = s["residual_over_input"]
        ok &= abs(res) <= ENERGY_BAND
        print(f"  {mode}: energy residual {100 * res:+.2f} % of the input "
              f"(band {100 * ENERGY_BAND:.0f} %)")
    if c.get("layer_broken_pairs"):
        print(f"  note: {c['layer_broken_pairs']} broken pairs touch the handshake layer")
    print(f"outputs in {args.out}/coupled and {args.out}/mca")
    if args.ci and not ok:
        print("projectile_impact: a figure left its band", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
