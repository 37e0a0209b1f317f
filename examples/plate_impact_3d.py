"""A steel sphere hits a glass plate in 3D, the plate written without any zone: the coupled run
finds its own zone of automata (``mca.zone = "auto"``) and is checked against the all-MCA run
of the same plate.

The scene (:func:`mca_fem.bench.adaptive_large3d.plate3d_scene`): a glass plate (E = 70 GPa,
ν = 0.22, ε_crit = 3e-3, breakable everywhere) held on its bottom face, a steel sphere of
R = 1 mm at 60 m/s onto the middle of its top face, FCC automata of r = 0.25 mm, 5 µs. The
scene names only the body (one cell group, ``domain``), its support and the projectile, no
zone group. In mode ``coupled`` the run first

1. runs the plate as one P1 continuum on a coarse mesh, the sphere a rigid ball acting on its
   boundary by contact (the *pre-analysis*), judging each tetrahedron's strain by the glass
   automata's own strength criterion and keeping its peak over time;
2. takes as its first zone every cell whose peak passed the strength, plus every point within
   six automaton diameters of the sphere's path (the contact margin), with a handshake layer
   of four diameters around it;
3. meshes the plate again with gmsh, tetrahedra of one automaton diameter in the zone and the
   layer, graded to the coarse size away from them (``zone_auto.png``: two sections with the
   indicator, the zone and the layer; ``zone_auto.vtu`` for ParaView);
4. runs coupled on that mesh with the zone growing when damage, contact or strain near its
   layer (``mca.grow``).

Mode ``mca`` fills the whole plate with automata on the same lattice. Both runs step at 0.6 of
their stable step (3D fracture's broken pairs converge there; examples/sphere_impact_3d.py).
Both write ``section.png`` (a section through the impact point: automata coloured by damage,
FE cells by stress) and ``damage.png`` (the damaged automata in 3D).

Reference quantities: the broken pairs (the cone crack's surface), the sphere's rebound
velocity, and the damage overlap (the all-MCA run's damaged lattice sites that are damaged in
the coupled run too).

``python examples/plate_impact_3d.py`` runs the 20 x 4 x 20 mm plate (the quick plate of
``mca-fem bench adaptive``; measured 2026-12-25: 19,549 automata all-MCA, coupled 6,274, no
conversion, broken pairs 809 against 803, +0.75 %, rebound 42.71 against 42.63 m/s, +0.17 %,
damage overlap 0.90; docs/benchmarks.md "Large plate in 3D"). ``--ci`` runs a 14 x 3 x 14 mm
plate and checks the broken pairs within the issue's 10 % of the all-MCA run's.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from mca_fem import run
from mca_fem.bench.adaptive_compare import compare
from mca_fem.bench.adaptive_large3d import QUICK, plate3d_scene

#: the issue's band on the broken pairs (relative)
BAND = 0.10
#: the --ci plate: side, thickness, automaton radius [m]
CI_PLATE = (0.014, 0.003, 2.5e-4)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="the small plate; assert the band")
    parser.add_argument("--out", type=Path, default=Path("results/examples/plate_impact_3d"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)
    scene = plate3d_scene(*(CI_PLATE if args.ci else QUICK))
    results = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zone-growth notes
        for mode in ("coupled", "mca"):
            results[mode] = run(scene, mode, args.out / mode, overwrite=True,
                                progress=not args.ci)
    f = compare(results["coupled"], results["mca"])
    c, m = results["coupled"].summary, results["mca"].summary
    z = c["zone_auto"]
    print(f"{scene.name}: first zone {100 * z['zone_fraction_initial']:.1f} % of the plate "
          f"(pre-analysis: peak indicator {z['indicator_max']:g}, {z['flagged_cells']} cells "
          f"over the strength, {z['contact_sites']} contact sites); coupled "
          f"{f['automata_initial']} -> {f['automata_final']} automata in {f['conversions']} "
          f"conversions, {c['setup_s'] + c['wall_s']:.1f} s; all-MCA {f['automata_mca']} "
          f"automata, {m['setup_s'] + m['wall_s']:.1f} s")
    ok = abs(f["broken_pairs_error"]) <= BAND
    print(f"  broken pairs: coupled {f['broken_pairs']}, all-MCA {f['broken_pairs_mca']}, "
          f"{100 * f['broken_pairs_error']:+.1f} % (band {100 * BAND:.0f} %) "
          f"{'ok' if ok else 'OUT OF BAND'}")
    print(f"  rebound {100 * f['rebound_error']:+.2f} %, damage overlap "
          f"{f['damage_overlap']:.3f}")
    print(f"pictures: {args.out}/coupled/zone_auto.png, {args.out}/<coupled|mca>/section.png "
          f"and damage.png")
    if args.ci and not ok:
        print("plate_impact_3d: the broken pairs left their band", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
