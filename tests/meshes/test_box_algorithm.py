"""The `box` builder's 3D algorithm (``algorithm3d``: gmsh's HXT for issue 17's block set-up).

On the quick sphere-on-block geometry (12 x 6 x 12 mm, zone 4 x 2 x 4 mm, layer 1.25 mm,
tetrahedra of 0.5 mm in zone and layer, 1.5 mm away, a 2 h transition: the set-up bench's
block), HXT against gmsh's default Delaunay as the reference: the zone's and the layer's
tetrahedra keep the size asked (median longest edge within 5 % of Delaunay's; measured +1.1 %
and +2.6 %), the FE stable step of the whole mesh (dolfinx/SLEPc's largest eigenvalue of the
lumped system) within 5 % (measured 0.968 x), and the mesh is another one (10,510 against
12,273 cells). The option is gmsh's session option: a later box without it meshes as before.
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem import meshes
from mca_fem.materials import Material

GLASS = Material(E=70e9, nu=0.22, rho=2500.0)
L, T, H, HZ, ZW, ZH, LAYER = 0.012, 0.006, 1.5e-3, 5e-4, 0.004, 0.002, 1.25e-3
ZONE = [L / 2 - ZW / 2, T - ZH, L / 2 - ZW / 2, L / 2 + ZW / 2, T, L / 2 + ZW / 2]


def _mesh(algorithm3d):
    from mca_fem.coupling.cells import cell_sizes
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import load

    geo = load(meshes.box(L, T, L, H, zone=ZONE, layer=LAYER, h_zone=HZ, transition=2 * H,
                          algorithm3d=algorithm3d))
    edges = {g: float(np.median(cell_sizes(geo.mesh, geo.entities(g)[1])))
             for g in ("mca_zone", "handshake")}
    dt = ExplicitSolver(ElasticModel.create(geo, GLASS)).dt_crit
    return geo.mesh.topology.index_map(3).size_global, edges, dt


def test_hxt_keeps_zone_layer_sizes_and_stable_step():
    n_ref, e_ref, dt_ref = _mesh("delaunay")
    n_hxt, e_hxt, dt_hxt = _mesh("hxt")
    n_again, e_again, _ = _mesh(None)  # gmsh's own default again after an HXT mesh
    print(f"\ncells {n_ref} -> {n_hxt}; edges {e_ref} -> {e_hxt}; dt {dt_ref:.4e} -> "
          f"{dt_hxt:.4e} ({dt_hxt / dt_ref:.4f})")
    assert n_hxt != n_ref, "the algorithm did not change the mesh"
    for g in e_ref:
        assert abs(e_hxt[g] / e_ref[g] - 1.0) < 0.05, (g, e_ref[g], e_hxt[g])
    assert abs(dt_hxt / dt_ref - 1.0) < 0.05
    assert n_again == n_ref and e_again == e_ref


def test_unknown_algorithm_is_refused():
    with pytest.raises(ValueError, match="algorithm3d"):
        meshes.box(L, T, L, H, zone=ZONE, layer=LAYER, h_zone=HZ, algorithm3d="netgen")
