"""A steel sphere hits a glass block in 3D: a coupled run whose zone grows with the damage,
against the all-MCA run of the same block.

The 3D form of ``projectile_impact.py``. Only the material under the contact breaks, so the
coupled run starts with automata in a small box under the impact point (3 × 1.5 × 3 mm, with
a 1 mm handshake layer) and lets the zone grow during the run (``mca.grow``,
docs/coupling.md "A zone that grows during the run"): whenever damage nears the layer, the
sphere is about to touch a continuum face, or the continuum's strain nears the glass's
strength by the automata's own criterion, the cells there become automata (on the same FCC
lattice as the automata already there), the tetrahedra the moved layer would sit in are
refined by dolfinx first, and the coupled scene is rebuilt with the state carried over.

The scene (:func:`scene`): a glass block (E = 70 GPa, ν = 0.22, ε_crit = 3e-3) of 10 × 5 ×
10 mm held on its bottom face (y = 0), a steel sphere (R = 1 mm) at 60 m/s onto the middle of
its top face, automata r = 0.25 mm (6,308 in the all-MCA block), tetrahedra of one automaton
diameter in the zone and the layer, 2.5 mm away; 5 µs.

Reference quantities (issue 14: coupled with growth against all-MCA within 10 %): the
sphere's rebound velocity and the broken pairs. Both runs write ``section.png`` (a section
through the impact point: automata cut by the plane coloured by damage, the FE tetrahedra
coloured by von Mises stress) and ``damage.png`` (the damaged automata in 3D, the most
stressed FE cells beside them).

The all-MCA reference runs at ``MCA_REFERENCE_SAFETY`` = 0.6 of its stable step, where its
broken pairs have converged in the step: 298 at the default 0.9, 256 at 0.733 and at 0.6 (the
rebound the same). At 0.9 the reference is itself 16 % off. The coupled run keeps the
default: its step is 0.9 of the weighted layer's FE limit (3.73e-8 s, 0.733 of the automata's
own limit), and it matched the unconverged 298 only while its first build stepped above that
limit (at 4.58e-8 s, before the build checked it).

``python examples/sphere_impact_3d.py --ci`` runs it (under a minute on one thread) and
checks both figures within 10 % and both energy books within 1 % of the input. Measured:
729 → 5,571 automata in 21 conversions, 249 broken pairs against 256 (−2.7 %), rebound
49.56 against 49.65 m/s (−0.2 %), energy residuals −0.12 % and −0.07 % of the input. The coupled run is
slower here (13–27 s against 2–4 s all-MCA at load 3–5): a block this small ends with most of
its volume in automata, and the rebuild of the whole 3D scene at each of the conversions is
not incremental. With a 2 × 1 × 2 mm first zone the
broken pairs fall 9 % short (docs/coupling.md). Larger blocks (the issue's ≥ 100,000-automata
plate) are not run here yet.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
import warnings
from pathlib import Path

from mca_fem import run
from mca_fem.scene import (MCASettings, MeshBuilder, Output, Projectile, Scene, Support, glass,
                           steel)

#: the issue's band on the rebound velocity and the broken pairs (relative)
BAND = 0.10
#: energy books closed within this fraction of the input
ENERGY_BAND = 0.01
#: the all-MCA reference's step as a fraction of its stable step: its broken pairs converged
#: (module docstring)
MCA_REFERENCE_SAFETY = 0.6


def scene(radius: float = 2.5e-4) -> Scene:
    """The sphere on the block (module docstring); ``radius``: the automata's [m]."""
    size = 1.0
    L, H, R, zone = 0.010 * size, 0.005 * size, 1e-3 * size, 1.5e-3 * size
    c = 0.5 * L
    geo = MeshBuilder("box", {"Lx": L, "Ly": H, "Lz": L, "h": 0.0025 * size,
                              "zone": [c - zone, H - zone, c - zone, c + zone, H, c + zone],
                              "layer": 0.001, "h_zone": 2 * radius})
    mat = glass(3e-3)
    ball = Projectile([c, H + R + 1.1 * radius, c], R, [0.0, -60.0, 0.0], steel(), "ball")
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=radius, zone="mca_zone", packing="fcc", grow=True,
                             grow_margin=3.0, grow_crack_distance=2.0),
                 end_time=5e-6 * size, supports=[Support("bottom")], projectiles=[ball],
                 output=Output(frames=5, energy_every=5), name="sphere on a glass block")


def compare(coupled: dict, mca: dict) -> dict[str, tuple[float, float, float]]:
    """(coupled, all-MCA, relative difference) of each reference quantity."""
    def rebound(s):
        return s["projectiles"]["ball"]["residual_velocity"][1]

    out = {}
    for name, get in (("rebound velocity [m/s]", rebound),
                      ("broken pairs", lambda s: float(s["broken_pairs"]))):
        a, b = get(coupled), get(mca)
        out[name] = (a, b, abs(a - b) / abs(b))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="quiet; assert the bands")
    parser.add_argument("--out", type=Path, default=Path("results/examples/sphere_impact_3d"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)
    sc = scene()
    results = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a crack reaching the layer: the zone grows past it
        for mode in ("coupled", "mca"):
            run_sc = sc if mode == "coupled" else replace(
                sc, mca=replace(sc.mca, safety=MCA_REFERENCE_SAFETY))
            results[mode] = run(run_sc, mode, args.out / mode, overwrite=True,
                                progress=not args.ci).summary
    c, m = results["coupled"], results["mca"]
    z = c["zone"]
    print(f"coupled: {z['automata_initial']} -> {z['automata_final']} automata in "
          f"{z['conversions']} conversions, {c['fe_nodes']} FE nodes, {c['wall_s']:.1f} s; "
          f"all-MCA: {m['automata']} automata, {m['wall_s']:.1f} s")
    ok = True
    for name, (a, b, rel) in compare(c, m).items():
        ok &= rel <= BAND
        print(f"  {name:24s} coupled {a:10.4g}  all-MCA {b:10.4g}  difference {100 * rel:5.1f} % "
              f"(band {100 * BAND:.0f} %) {'ok' if rel <= BAND else 'OUT OF BAND'}")
    for mode, s in results.items():
        res = s["residual_over_input"]
        ok &= abs(res) <= ENERGY_BAND
        print(f"  {mode}: energy residual {100 * res:+.2f} % of the input "
              f"(band {100 * ENERGY_BAND:.0f} %)")
    print(f"pictures: {args.out}/<coupled|mca>/section.png and damage.png")
    if args.ci and not ok:
        print("sphere_impact_3d: a figure left its band", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
