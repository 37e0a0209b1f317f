"""The `box` builder's size transition beyond the layer (issue 17: the set-up of the 3D block).

A transition of 2 h (a size gradient of about 0.5, the set-up bench's block) against the
builder's default 5 h, on the quick sphere-on-block geometry (12 x 6 x 12 mm, zone
4 x 2 x 4 mm, layer 1.25 mm, tetrahedra of 0.5 mm in zone and layer, 1.5 mm away).
Reference: the 5 h mesh of the same geometry. The zone's and the layer's tetrahedra keep
their size (median longest edge within 2 %; measured 0.2 and 0.4 %), the FE stable step of
the whole mesh (dolfinx/SLEPc's largest eigenvalue of the lumped system) stays the zone's and
layer's, not a sliver's of the faster grading (ratio >= 0.98; measured 0.9997), and the mesh
holds fewer cells (17,219 -> 12,273).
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


def _mesh(transition):
    from mca_fem.coupling.cells import cell_sizes
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import load

    geo = load(meshes.box(L, T, L, H, zone=ZONE, layer=LAYER, h_zone=HZ, transition=transition))
    edges = {g: float(np.median(cell_sizes(geo.mesh, geo.entities(g)[1])))
             for g in ("mca_zone", "handshake")}
    dt = ExplicitSolver(ElasticModel.create(geo, GLASS)).dt_crit
    return geo.mesh.topology.index_map(3).size_global, edges, dt


def test_faster_grading_keeps_zone_layer_and_stable_step():
    n_old, e_old, dt_old = _mesh(None)
    n_new, e_new, dt_new = _mesh(2 * H)
    print(f"\ncells {n_old} -> {n_new}; edges {e_old} -> {e_new}; dt {dt_old:.4e} -> "
          f"{dt_new:.4e}")
    assert n_new < 0.85 * n_old
    for g in e_old:
        assert abs(e_new[g] / e_old[g] - 1.0) < 0.02, (g, e_old[g], e_new[g])
    assert dt_new >= 0.98 * dt_old


def test_transition_must_be_positive():
    with pytest.raises(ValueError, match="transition"):
        meshes.box(L, T, L, H, zone=ZONE, layer=LAYER, h_zone=HZ, transition=0.0)
