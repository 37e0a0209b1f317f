"""Other mesh formats → gmsh ``.msh`` (MSH 2.2) through meshio, keeping named groups.

Named cell sets (Abaqus ``*ELSET``, meshio ``cell_sets``) become physical groups of the
dimension of their cells; top-dimension cells in no set form the group 'domain'. Lower-dimension
cells that are in no set are dropped. An integer cell array ``gmsh:physical`` (from a ``.msh``
or a VTU written by meshio) is kept, its tags named 'group_<tag>' when no names are given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_DIM = {"line": 1, "triangle": 2, "tetra": 3, "line3": 1, "triangle6": 2, "tetra10": 3}


def to_msh(src: str | Path, dst: str | Path) -> Path:
    """Convert the mesh file ``src`` (any meshio format) to the gmsh file ``dst``.

    Raises:
        ValueError: ``src`` cannot be read, or has no triangle/tetrahedron cells.
    """
    import meshio

    src, dst = Path(src), Path(dst)
    try:
        m = meshio.read(src)
    except Exception as e:
        raise ValueError(f"{src}: meshio cannot read it ({type(e).__name__}: {e})") from e
    blocks = [(i, b) for i, b in enumerate(m.cells) if b.type in _DIM]
    if not blocks:
        raise ValueError(f"{src}: no triangle or tetrahedron cells (found "
                         f"{sorted({b.type for b in m.cells})})")
    tdim = max(_DIM[b.type] for _, b in blocks)
    tags, names = _tags(m, blocks, tdim)
    cells, phys = [], []
    for (i, b), t in zip(blocks, tags):
        keep = t > 0
        if np.any(keep):
            cells.append((b.type, b.data[keep]))
            phys.append(t[keep])
    pts = np.zeros((len(m.points), 3))
    pts[:, : m.points.shape[1]] = m.points
    field_data = {n: np.array([tag, dim]) for n, (tag, dim) in names.items()}
    out = meshio.Mesh(pts, cells, cell_data={"gmsh:physical": phys, "gmsh:geometrical": phys},
                      field_data=field_data)
    meshio.write(dst, out, file_format="gmsh22", binary=False)
    return dst


def _tags(m, blocks, tdim):
    """Per kept block an int array of physical tags (0 = none) and name -> (tag, dim)."""
    tags = [np.zeros(len(b.data), dtype=int) for _, b in blocks]
    names: dict[str, tuple[int, int]] = {}
    if "gmsh:physical" in m.cell_data:
        for k, (i, b) in enumerate(blocks):
            tags[k] = np.asarray(m.cell_data["gmsh:physical"][i], dtype=int)
        inv = {int(v[0]): (str(n), int(v[1])) for n, v in m.field_data.items()}
        for k, (i, b) in enumerate(blocks):
            for t in np.unique(tags[k][tags[k] > 0]):
                n, _ = inv.get(int(t), (f"group_{t}", None))
                names[n] = (int(t), _DIM[b.type])
    next_tag = max([t for t, _ in names.values()] + [0]) + 1
    for sname, per_block in m.cell_sets.items():
        for k, (i, b) in enumerate(blocks):
            idx = np.asarray(per_block[i], dtype=int) if i < len(per_block) else np.zeros(0, int)
            if len(idx) == 0:
                continue
            clean = sname.strip().replace(" ", "_")
            key = clean if clean not in names or names[clean][1] == _DIM[b.type] else \
                f"{clean}_{_DIM[b.type]}d"
            tag, _ = names.setdefault(key, (next_tag, _DIM[b.type]))
            next_tag = max(next_tag, tag + 1)
            tags[k][idx] = tag
    for k, (i, b) in enumerate(blocks):
        if _DIM[b.type] == tdim and np.any(tags[k] == 0):
            tag, _ = names.setdefault("domain", (next_tag, tdim))
            tags[k][tags[k] == 0] = tag
    return tags, names
