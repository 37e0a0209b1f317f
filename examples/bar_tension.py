"""A glass bar pulled at constant speed, in ``mca`` mode: does the discrete body have Young's
modulus?

The scene (``mca_fem.scene.bar_in_tension``) is a 2D plane-strain bar [0, L] x [0, H] filled
with hexagonally packed automata. The automata within one radius of the gmsh boundary group
'left' are held; those of 'right' move at 0.5 m/s along x, ramped over four P-wave transits.
After ten transits the bar is in quasi-static equilibrium, and the slope of the reaction on
'right' against its displacement is the bar's stiffness E' A / L_free, with

* E' = E / (1 - nu^2): uniaxial in-plane stress under plane strain;
* A = rows * sqrt(3) r: the cross-section per unit thickness of the hex packing;
* L_free = L - r: the held automata are at x = 0 and x = r on alternate rows.

The closed form gives the ratio stiffness / (E' A / L_free) = 1. What the run gives differs by
two measured, explained parts:

* the dynamic error: the pull is ramped over 4 transits and the fit runs over the second half
  of a 10-transit run, so the elastic waves left by the ramp are still in the reaction:
  +0.47 % at r = 0.2 mm (+0.44 % at 0.1 mm) against the same bar pulled 4 x slower (ramp over
  16 transits, 40 transits), itself quasi-static to about 1e-4 (a 2 x slower run, ramp over
  8 transits, gives 1.0e-4 more);
* the discreteness of the body: the free surface rows are soft and the held ends stop the
  lateral contraction; quasi-static, the ratio is 0.978 at r = 0.2 mm (r/H = 0.05) and 0.991 at
  0.1 mm, first order in r/H.

Run ``python examples/bar_tension.py [--ci] [--out DIR]``. ``--ci`` runs the 24 x 4 mm bar of
726 automata twice (10 transits, then 4 x slower) and the bar of half-size automata (2,892; in
all about 6 s) and asserts: the dynamic error (the difference of the two coarse runs) below 1 %
(measured +0.47 %); the quasi-static coarse ratio within 3 % of 1 (measured -2.2 %); the fine
run within 1.5 % of 1 (measured -0.46 %: -0.9 % discreteness, +0.44 % dynamic) and at least
twice closer to 1 than the coarse one (measured 0.46 % against 1.74 %). Without ``--ci`` the
fine bar alone runs. The outputs (automata VTU/PVD series, energy.csv, loads.csv, summary.json
and the pictures) of the last run land in ``--out``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from mca_fem import run
from mca_fem.scene import bar_in_tension

#: CI bounds on the stiffness ratio (the closed form is 1; see the module docstring)
DYNAMIC_MAX = 0.01  # |10-transit run - 4 x slower run|, measured 0.0047
COARSE_STATIC_BAND = 0.03  # |slow coarse run - 1|, measured 0.022 (discreteness, r/H = 0.05)
FINE_BAND = 0.015  # |fine run - 1|, measured 0.0046 (0.9 % discreteness + 0.44 % dynamic)


def stiffness_ratio(res) -> float:
    """Slope of the reaction against the pull over the second half of the travel, over
    E' A / L_free (see the module docstring)."""
    model = res.solver.model
    r, mat = model.packing.radius, model.materials[0]
    rows = np.unique(np.round(model.x0[:, 1] / (math.sqrt(3) * r))).size
    length = float(np.ptp(model.x0[:, 0]))
    d, f = res.loads["right_disp_x"], -res.loads["right_force_x"]
    late = d > 0.5 * d.max()
    slope = np.polyfit(d[late], f[late], 1)[0]
    return float(slope / (mat.E / (1 - mat.nu**2) * rows * math.sqrt(3) * r / (length - r)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="small bar, assert the pinned figure")
    parser.add_argument("--out", type=Path, default=Path("results/examples/bar_tension"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)  # a small scene: one thread is fastest on a shared machine
    scenes = {"fine": bar_in_tension(radius=1e-4)}
    if args.ci:
        scenes = {"coarse": bar_in_tension(),
                  "coarse, 4 x slower": bar_in_tension(transits=40.0, ramp_transits=16.0),
                  **scenes}
    ratio = {}
    for name, scene in scenes.items():
        res = run(scene, out=args.out, overwrite=True, progress=not args.ci)
        ratio[name] = stiffness_ratio(res)
        s = res.summary
        print(f"{name}: {s['automata']} automata, {s['steps']} steps in {s['wall_s']:.1f} s; "
              f"stiffness / (E' A / L_free) = {ratio[name]:.4f} (closed form 1); energy "
              f"residual {s['residual_over_input']:+.1e} of the work put in")
        if args.ci:
            assert res.status == "completed", res.summary["message"]
    print(f"outputs in {res.out}")
    if args.ci:
        dynamic = ratio["coarse"] - ratio["coarse, 4 x slower"]
        static, fine = ratio["coarse, 4 x slower"] - 1, ratio["fine"] - 1
        print(f"dynamic error {dynamic:+.2%}, quasi-static coarse {static:+.2%}, fine {fine:+.2%}"
              f" (coarse {ratio['coarse'] - 1:+.2%})")
        assert abs(dynamic) < DYNAMIC_MAX, f"dynamic error {dynamic:+.4f}"
        assert abs(static) < COARSE_STATIC_BAND, f"quasi-static coarse ratio {1 + static:.4f}"
        assert abs(fine) < FINE_BAND, f"fine ratio {1 + fine:.4f}"
        assert abs(fine) < 0.5 * abs(ratio["coarse"] - 1), "no convergence to the closed form"


if __name__ == "__main__":
    main()
