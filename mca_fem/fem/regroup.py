"""Cell groups moved between cells: the same mesh with some cells given another cell group
(a growing automata zone takes continuum cells into its group and the handshake layer's).

Only the cell tags change: the mesh, its facet and point groups and every group name stay, so
everything built by name from the result (the FE region, the automata fill, the layer's weights)
sees the new partition of the same body.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry

__all__ = ["cell_group_of", "with_cell_groups"]


def cell_group_of(geo: Geometry) -> np.ndarray:
    """The cell tag of every local cell (owned then ghosts) (C,) int32; −1 for untagged cells."""
    tdim = geo.dim
    imap = geo.mesh.topology.index_map(tdim)
    tag = np.full(imap.size_local + imap.num_ghosts, -1, np.int32)
    tag[geo.cell_tags.indices] = geo.cell_tags.values
    return tag


def with_cell_groups(geo: Geometry, moves: dict[str, np.ndarray]) -> Geometry:
    """``geo`` with the local cells ``moves[name]`` (int arrays of local cell indices) put into
    the cell group ``name`` (which must exist); later entries of ``moves`` win where they
    overlap. Raises ValueError naming an unknown or non-cell group."""
    import dolfinx.mesh as dm

    tdim = geo.dim
    tag = cell_group_of(geo)
    for name, cells in moves.items():
        if name not in geo.groups or geo.groups[name][0] != tdim:
            raise ValueError(f"{geo.source}: {name!r} is not a cell group of the mesh (it has "
                             f"{geo.describe_groups()})")
        tag[np.asarray(cells, np.int64)] = geo.groups[name][1]
    keep = np.flatnonzero(tag >= 0).astype(np.int32)
    tags = dm.meshtags(geo.mesh, tdim, keep, tag[keep])
    return replace(geo, cell_tags=tags)
