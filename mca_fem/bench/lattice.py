"""The MCA benchmark lattices, shared by ``bench mca``, its MPI child
(:mod:`mca_fem.bench.mca_mpi`) and ``bench scaling``.

* 2D: ``cells`` x ``cells`` cells of the LAMMPS ``lattice hex`` (the LAMMPS BPM anchor);
* 3D: ``cells``^3 conventional FCC cubes, half-open (4 automata per cube);

bonded, of a steel-like material with the strain fracture criterion evaluated on every pair and
never met, and excited by small random velocities and spins (:func:`excite`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mca_fem.materials import Material
    from mca_fem.mca.model import MCAModel

RADIUS = 1e-3  # automaton radius of the benchmark lattices [m]
STARTUP_CELLS = {2: 10, 3: 3}  # the tiny model of warm-ups and --startup-only [cells per side]


def bench_material() -> Material:
    """Steel-like material (E = 190 GPa, nu = 0.3, rho = 8000 kg/m^3) with the strain
    criterion at eps_crit = 1: evaluated on every pair every step, never met."""
    from mca_fem.materials import Material
    from mca_fem.mca.response import Fracture

    return Material(E=190e9, nu=0.3, rho=8000.0, name="bench steel",
                    strength=Fracture("strain", eps_crit=1.0))


def bench_model(dim: int, cells: int) -> MCAModel:
    """The benchmark lattice as a bonded :class:`~mca_fem.mca.model.MCAModel` (c_moment
    default), automaton radius :data:`RADIUS`.

    2D: ``cells`` x ``cells`` cells of the LAMMPS ``lattice hex`` (a x sqrt(3) a, two sites
    each, a = 2r) with the sites on the far faces: (cells+1)^2 + cells^2 automata, 80,401 for
    200. 3D: ``cells``^3 conventional FCC cubes (edge 2 sqrt(2) r),
    half-open so that every cube holds 4 automata: 5,324 for 11.
    """
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.scenes import block

    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if not (isinstance(cells, int) and cells >= 1):
        raise ValueError(f"cells must be an integer >= 1, got {cells!r}")
    if dim == 2:  # scenes.block counts hex rows (sqrt(3) r high): two per LAMMPS cell
        return block("hex", (cells, 2 * cells), RADIUS, bench_material())
    edge = (cells - 0.25) * 2.0 * math.sqrt(2.0) * RADIUS  # last plane of sites at cells - 1/2
    lo, hi = [0.0] * 3, [edge] * 3
    return build_model(fill_region("fcc", RADIUS, box(lo, hi), lo, hi), bench_material())


def excite(solver, seed: int = 0) -> None:
    """Small random velocities and spins (strain ~1e-5), in place on ``solver.state``: every
    term of the law is active. ``v`` (N, dim) [m/s] normal with deviation 1e-5 c_p, ``om``
    [rad/s] with deviation 1e-5 c_p / :data:`RADIUS`; ``seed`` of the generator."""
    import numpy as np

    rng = np.random.default_rng(seed)
    s, m = solver.state, solver.model
    v = 1e-5 * m.materials[0].c_p
    # in place (the same numbers as ``v * rng.standard_normal(shape)``): no (N, dim) temporaries
    # in the peak memory that ``bench mca`` measures
    rng.standard_normal(out=s.v)
    s.v *= v
    rng.standard_normal(out=s.om)
    s.om *= v / RADIUS


def motion_grows(model, dt: float, steps: int = 3000, seed: int = 1) -> bool:
    """True when small random motion (:func:`excite`) of ``model`` stepped at ``dt`` [s] for
    ``steps`` steps grows: the elastic + kinetic energy after them is not finite or above 1.01
    of its value after 20 settling steps (no contacts; the dynamics as the reference of a
    stable step, tests/mca/test_lattice_limit.py)."""
    import numpy as np

    from mca_fem.mca.solver import MCASolver

    s = MCASolver(model, dt=dt, allow_unsafe=True, contacts=False)
    excite(s, seed)
    s.step(20)
    e0 = s.energies()["kinetic"] + s.energies()["elastic"]
    s.step(steps)
    e1 = s.energies()["kinetic"] + s.energies()["elastic"]
    return not (np.isfinite(e1) and e1 < 1.01 * e0)
