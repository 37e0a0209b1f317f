"""Checks of a gmsh model before it goes to dolfinx (run on the reading rank only).

Each returns nothing or raises ``ValueError`` naming the source and what was expected.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import gmsh

# gmsh element types of linear/quadratic simplices: 2 = tri3, 9 = tri6, 4 = tet4, 11 = tet10
SIMPLEX_TYPES = {2: (2, 9), 3: (4, 11)}


def model_dimension(model: type[gmsh.model], source: str) -> int:
    """Topological dimension of the mesh (highest dimension that has elements)."""
    dims = [d for d in (3, 2, 1) if len(model.mesh.getElements(d)[0]) > 0]
    if not dims or dims[0] == 1:
        raise ValueError(f"{source}: no 2D or 3D elements in the mesh (found dimensions {dims})")
    return dims[0]


def check_physical_groups(model: type[gmsh.model], tdim: int, source: str) -> None:
    """Every cell is in exactly one named cell group; groups have names."""
    groups = model.getPhysicalGroups()
    if not any(d == tdim for d, _ in groups):
        raise ValueError(
            f"{source}: no physical group of dimension {tdim} (cells); found groups "
            f"{_names(model)}. Tag the cells, e.g. a group 'domain' (docs/physical-groups.md)."
        )
    unnamed = [(d, t) for d, t in groups if not model.getPhysicalName(d, t)]
    if unnamed:
        raise ValueError(f"{source}: physical groups without a name: {unnamed}")
    tagged: list[int] = []
    for _, t in [(d, t) for d, t in groups if d == tdim]:
        for e in model.getEntitiesForPhysicalGroup(tdim, t):
            for tags in model.mesh.getElements(tdim, e)[1]:
                tagged.extend(tags.tolist())
    _, all_tags, _ = model.mesh.getElements(tdim)
    n_all = sum(len(a) for a in all_tags)
    if len(tagged) != n_all or len(set(tagged)) != n_all:
        raise ValueError(
            f"{source}: every cell must belong to exactly one cell group; {n_all} cells, "
            f"{len(set(tagged))} tagged, {len(tagged) - len(set(tagged))} tagged twice "
            f"(groups {_names(model)})"
        )


def check_cell_types(model: type[gmsh.model], tdim: int, source: str) -> None:
    """One simplex cell type (triangles or tetrahedra, linear or quadratic), no mixed types."""
    types = [int(t) for t in model.mesh.getElements(tdim)[0]]
    if len(types) != 1 or types[0] not in SIMPLEX_TYPES[tdim]:
        names = [model.mesh.getElementProperties(t)[0] for t in types]
        raise ValueError(
            f"{source}: expected one simplex cell type in {tdim}D "
            f"(triangles or tetrahedra), found {names}"
        )


def check_planar(model: type[gmsh.model], tdim: int, source: str) -> None:
    """A 2D mesh must lie in the plane z = 0 (plane strain/stress solids, not shells)."""
    if tdim != 2:
        return
    x = model.mesh.getNodes()[1].reshape(-1, 3)
    size = max(np.ptp(x[:, 0]), np.ptp(x[:, 1]), 1e-300)
    if np.max(np.abs(x[:, 2])) > 1e-9 * size:
        raise ValueError(
            f"{source}: a 2D mesh must lie in the plane z = 0; found |z| up to "
            f"{np.max(np.abs(x[:, 2])):.3g} (a surface in 3D is not a plane solid)"
        )


def check_cell_volumes(model: type[gmsh.model], tdim: int, source: str) -> None:
    """No zero-volume cells and no cells inverted against the majority orientation."""
    etype = int(model.mesh.getElements(tdim)[0][0])
    _, conn = model.mesh.getElementsByType(etype)
    node_tags, x, _ = model.mesh.getNodes()
    index = np.zeros(int(node_tags.max()) + 1, dtype=np.int64)
    index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
    nper = model.mesh.getElementProperties(etype)[3]
    cells = index[conn.astype(np.int64).reshape(-1, nper)[:, : tdim + 1]]
    x = x.reshape(-1, 3)[:, :tdim]
    edges = x[cells[:, 1:]] - x[cells[:, :1]]  # (ncells, tdim, tdim)
    vol = np.linalg.det(edges)
    scale = np.mean(np.abs(vol))
    zero = np.abs(vol) <= 1e-12 * scale
    if np.any(zero):
        raise ValueError(f"{source}: {int(zero.sum())} cell(s) of zero volume"
                         f"{_where(x, cells, zero)}")
    sign = np.sign(np.sum(np.sign(vol)))
    if sign == 0 or np.any(np.sign(vol) != sign):
        bad = np.sign(vol) != sign if sign != 0 else np.sign(vol) < 0
        n_bad = int(bad.sum()) if sign != 0 else len(vol) // 2
        raise ValueError(f"{source}: {n_bad} inverted cell(s) (negative Jacobian determinant)"
                         f"{_where(x, cells, bad)}")


def _where(x: np.ndarray, cells: np.ndarray, bad: np.ndarray, first: int = 3) -> str:
    """', centred at (..), (..), ...': the centroids [m] of the first ``first`` cells of
    ``bad`` (mask over ``cells``, (ncells, tdim + 1) node indices into ``x``)."""
    idx = np.flatnonzero(bad)
    centres = x[cells[idx[:first]]].mean(axis=1)
    text = ", ".join("(" + ", ".join(f"{v:.6g}" for v in c) + ")" for c in centres)
    more = f" and {idx.size - first} more" if idx.size > first else ""
    return f", centred at {text}{more} [m]"


def _names(model) -> list[str]:
    return [f"{model.getPhysicalName(d, t)} (dim {d})" for d, t in model.getPhysicalGroups()]


def check_all(model: type[gmsh.model], source: str) -> int:
    """Run all checks; return the topological dimension."""
    tdim = model_dimension(model, source)
    check_cell_types(model, tdim, source)
    check_planar(model, tdim, source)
    check_physical_groups(model, tdim, source)
    check_cell_volumes(model, tdim, source)
    return tdim
