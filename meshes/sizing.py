"""gmsh mesh-size fields: grade the FE mesh down towards the MCA zone / handshake layer.

The automata of diameter d need FE elements of size h ≈ d–2d at the handshake layer
(docs/fem.md, coupling.md), while the far field can be much coarser. ``threshold`` adds one
Distance + Threshold field pair; ``use_fields`` makes the minimum of several the background
size field.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import gmsh


def threshold(
    model: type[gmsh.model],
    entities: Sequence[tuple[int, int]],
    h_near: float,
    h_far: float,
    d_near: float = 0.0,
    d_far: float | None = None,
) -> int:
    """A size field grading from ``h_near`` at some entities to ``h_far`` away from them.

    Args:
        model: ``gmsh.model`` (after ``occ.synchronize()``).
        entities: gmsh (dim, tag) pairs of points (0), curves (1) or surfaces (2).
        h_near: element size [m] within distance ``d_near`` of the entities, > 0.
        h_far: element size [m] beyond ``d_far``, >= h_near.
        d_near: distance [m] up to which ``h_near`` holds.
        d_far: distance [m] from which ``h_far`` holds (default ``d_near + 10 h_far``).

    Returns:
        The gmsh tag of the Threshold field (pass it to :func:`use_fields`).
    """
    if not (0 < h_near <= h_far):
        raise ValueError(f"need 0 < h_near <= h_far, got h_near={h_near}, h_far={h_far}")
    d_far = d_near + 10.0 * h_far if d_far is None else d_far
    if d_far <= d_near:
        raise ValueError(f"need d_far > d_near, got d_near={d_near}, d_far={d_far}")
    f = model.mesh.field
    dist = f.add("Distance")
    for dim, key in {0: "PointsList", 1: "CurvesList", 2: "SurfacesList"}.items():
        tags = [t for (d, t) in entities if d == dim]
        if tags:
            f.setNumbers(dist, key, tags)
    f.setNumber(dist, "Sampling", 200)
    thr = f.add("Threshold")
    f.setNumber(thr, "InField", dist)
    f.setNumber(thr, "SizeMin", h_near)
    f.setNumber(thr, "SizeMax", h_far)
    f.setNumber(thr, "DistMin", d_near)
    f.setNumber(thr, "DistMax", d_far)
    return thr


def box_field(model: type[gmsh.model], lo: Sequence[float], hi: Sequence[float], h_in: float,
              h_out: float,
              thickness: float = 0.0) -> int:
    """A size field ``h_in`` inside the axis-aligned box [lo, hi] [m], ``h_out`` outside.

    ``thickness`` [m] is the width of the linear transition outside the box.
    """
    f = model.mesh.field
    b = f.add("Box")
    lo3, hi3 = list(lo) + [0.0] * (3 - len(lo)), list(hi) + [0.0] * (3 - len(hi))
    for key, val in zip(("XMin", "YMin", "ZMin", "XMax", "YMax", "ZMax"), lo3 + hi3):
        f.setNumber(b, key, val)
    f.setNumber(b, "VIn", h_in)
    f.setNumber(b, "VOut", h_out)
    f.setNumber(b, "Thickness", thickness)
    return b


#: gmsh's 3D meshing algorithms (``Mesh.Algorithm3D``) by name
ALGORITHMS_3D = {"delaunay": 1, "frontal": 4, "hxt": 10}


def algorithm_3d(name: str) -> int:
    """gmsh's number of the 3D algorithm ``name`` (a key of :data:`ALGORITHMS_3D`).

    ``"hxt"`` (gmsh's parallel Delaunay with its own optimiser) meshes issue 17's block in
    0.29 s CPU against 1.36 s for ``"delaunay"`` (gmsh's default), 35,212 against 41,014
    tetrahedra, with a larger smallest inradius (55 against 45 um) and minimum SICN (0.325
    against 0.291), a lower minimum gamma (0.239 against 0.300), tetrahedra 1-5 % longer in a
    Box field's fine region and an FE stable step 4.6 % shorter (docs/benchmarks.md, "3D
    set-up: gmsh and the pre-analysis"). ValueError for another name.
    """
    if name not in ALGORITHMS_3D:
        raise ValueError(f"algorithm3d must be one of {sorted(ALGORITHMS_3D)}, got {name!r}")
    return ALGORITHMS_3D[name]


def use_fields(model: type[gmsh.model], fields: Sequence[int]) -> int:
    """Make min(fields) the background size field and switch off the other size sources."""
    import gmsh

    mn = model.mesh.field.add("Min")
    model.mesh.field.setNumbers(mn, "FieldsList", list(fields))
    model.mesh.field.setAsBackgroundMesh(mn)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    return mn
