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

Run ``python examples/bar_tension.py [--ci] [--out DIR]``. ``--ci`` runs the 24 x 4 mm bar of
726 automata (about 3 s) and asserts the stiffness ratio (0.983); without it the automata are
half the size (2,892 automata, about 5 s; ratio 0.995: the end effect shrinks with r/H). The
outputs (automata VTU/PVD series, energy.csv, loads.csv, summary.json and the pictures) land
in ``--out``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from mca_fem import run
from mca_fem.scene import bar_in_tension

#: the CI figure: stiffness over E' A / L_free; measured 0.983 (the held ends also stop the
#: lateral contraction, the free surfaces are a little soft)
PINNED, BAND = 0.983, 0.015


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
    scene = bar_in_tension() if args.ci else bar_in_tension(radius=1e-4)
    res = run(scene, out=args.out, overwrite=True, progress=not args.ci)
    ratio = stiffness_ratio(res)
    s = res.summary
    print(f"{s['automata']} automata, {s['steps']} steps in {s['wall_s']:.1f} s; stiffness / "
          f"(E' A / L_free) = {ratio:.4f}; energy residual {s['residual_over_input']:+.1e} of "
          f"the work put in; outputs in {res.out}")
    if args.ci:
        assert res.status == "completed", res.summary["message"]
        assert abs(ratio - PINNED) < BAND, f"stiffness ratio {ratio:.4f} not in {PINNED} ± {BAND}"


if __name__ == "__main__":
    main()
