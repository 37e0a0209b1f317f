"""The mesh of the automatic first zone (:mod:`mca_fem.zone_auto`): the scene's geometry meshed
again by gmsh around the zone, its cells put into the zone and layer groups, and the pictures.

Size field: a gmsh ``PostView`` background field on the scene's own mesh, whose nodal values
are ``h_fine`` (``mca.auto_h_over_d`` automaton diameters) within the zone, the layer and one
cell beyond (so that no cell that reaches into the layer interpolates a coarser size there),
growing by :data:`GRADING` per unit distance beyond, and never coarser than the scene's mesh at
the node (the mean edge of its cells there): away from the zone the new mesh is the scene's
own. The pre-analysis' mesh (:func:`coarse_mesh`) is the same geometry at one uniform size.

Groups: a cell whose centre lies in the zone (:meth:`FirstZone.distance` ≤ 0) is ``auto_zone``,
with every other cell whose vertices all lie on zone cells (its FE nodes would carry no
weight); a cell with a vertex closer than the layer width to the zone's edge is
``auto_layer``, so that the continuum's cells are at least the width away and the layer
separates the zone from them everywhere.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from mca_fem.fem.geometry import Geometry

__all__ = ["AUTO_ZONE", "AUTO_LAYER", "ZoneRegion", "GRADING", "node_sizes", "remesh",
           "coarse_mesh", "auto_groups", "cell_volumes", "write_outputs"]

#: the cell groups of the automatic zone and its layer
AUTO_ZONE, AUTO_LAYER = "auto_zone", "auto_layer"


class ZoneRegion(Protocol):
    """A region of space (:class:`mca_fem.zone_auto.FirstZone`)."""

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance [m] of the points (N, dim) to the region's edge (≤ 0 inside)."""

#: the element size grows by this much per metre away from the layer [-]
GRADING = 0.5
#: gmsh's other size sources, off while the size field meshes (then restored)
_OPTIONS = ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints",
            "Mesh.MeshSizeFromCurvature")
#: gmsh's 3D algorithm of the new meshes (``Mesh.Algorithm3D``, restored after): 1, gmsh's
#: Delaunay, whatever the scene's builder set. HXT (10) meshes the quick 3D plate's zone 2.9x
#: faster (0.47 against 1.34 s CPU) but on this PostView field its zone's and layer's
#: tetrahedra are 6 % longer (0.871 against 0.821 mm) and its FE stable step 7 % shorter
#: (4.27e-8 against 4.60e-8 s), the coarse mesh's 2 % (docs/benchmarks.md, "3D set-up: gmsh
#: and the pre-analysis (2026-12-25, session 13)")
ALGORITHM_3D = 1


def _edges(geo: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """(mean, longest) edge (C,) [m] of every cell."""
    cx = geo.mesh.geometry.x[geo.mesh.geometry.dofmaps[0]][:, :, : geo.dim]
    nv = cx.shape[1]
    e = np.array([np.linalg.norm(cx[:, a] - cx[:, b], axis=1) for a in range(nv)
                  for b in range(a)])
    return e.mean(axis=0), e.max(axis=0)


def node_sizes(geo: Geometry, zone: ZoneRegion, h_fine: float, width: float) -> np.ndarray:
    """The element size [m] (n,) wanted at the geometry nodes of the scene's own mesh ``geo``
    (module docstring): ``h_fine`` [m] in the zone and its layer of ``width`` [m]."""
    x = geo.mesh.geometry.x[:, : geo.dim]
    cells = geo.mesh.geometry.dofmaps[0]
    mean, longest = _edges(geo)
    nv = cells.shape[1]
    own = np.full(x.shape[0], np.inf)
    np.minimum.at(own, cells.ravel(), np.repeat(mean, nv))
    pad = np.zeros(x.shape[0])
    np.maximum.at(pad, cells.ravel(), np.repeat(longest, nv))
    beyond = np.maximum(zone.distance(x) - width - pad, 0.0)
    return np.minimum(own, h_fine + GRADING * beyond)


def remesh(source, geo: Geometry, zone: ZoneRegion, h_fine: float, width: float) -> Geometry:
    """The scene's geometry ``source`` (a builder or a ``.geo`` path) meshed again by gmsh with
    the size field of :func:`node_sizes` on the scene's own mesh ``geo`` (serial). ValueError
    for a builder that makes its own mesh (the field could not act)."""
    return _sized_mesh(source, geo, node_sizes(geo, zone, h_fine, width),
                       "meshed again around the automatic zone")


def coarse_mesh(source, geo: Geometry, h: float) -> Geometry:
    """The scene's geometry ``source`` meshed by gmsh at the uniform element size ``h`` [m]
    (the pre-analysis' mesh; ``geo``: the scene's own mesh, which carries the size field)."""
    n = geo.mesh.geometry.x.shape[0]
    return _sized_mesh(source, geo, np.full(n, float(h)), f"meshed at h = {h:.3g} m")


def _sized_mesh(source, geo: Geometry, sizes: np.ndarray, what: str) -> Geometry:
    """``source`` meshed with the element sizes [m] ``sizes`` (n,) at the geometry nodes of
    ``geo``, linear in its cells (a gmsh PostView background field)."""
    from mca_fem.fem.geometry import load

    cells = geo.mesh.geometry.dofmaps[0]
    cx = geo.mesh.geometry.x[cells]  # (C, nv, 3)
    data = np.concatenate([np.transpose(cx, (0, 2, 1)).reshape(len(cells), -1),
                           sizes[cells]], axis=1).ravel().tolist()
    kind = "ST" if geo.dim == 2 else "SS"
    name = getattr(source, "__qualname__", None) or str(source)

    def build(model) -> None:
        import gmsh

        if callable(source):
            source(model)
        else:
            gmsh.merge(str(source))
        model.occ.synchronize()
        if any(len(model.mesh.getElements(d)[0]) for d in (2, 3)):
            if callable(source):
                raise ValueError(f"{name}: mca.zone = \"auto\" meshes the geometry again with "
                                 f"its own size field, but this builder makes its mesh itself")
            model.mesh.clear()
        view = gmsh.view.add("mca_fem: automatic zone sizes")
        saved = {k: gmsh.option.getNumber(k) for k in _OPTIONS + ("Mesh.Algorithm3D",)}
        try:
            gmsh.option.setNumber("Mesh.Algorithm3D", ALGORITHM_3D)
            gmsh.view.addListData(view, kind, len(cells), data)
            field = model.mesh.field.add("PostView")
            model.mesh.field.setNumber(field, "ViewTag", view)
            model.mesh.field.setAsBackgroundMesh(field)
            for k in _OPTIONS:
                gmsh.option.setNumber(k, 0)
            model.mesh.generate(3 if model.getEntities(3) else 2)
        finally:
            for k, v in saved.items():
                gmsh.option.setNumber(k, v)
            gmsh.view.remove(view)

    build.__qualname__ = f"{name} ({what})"
    return load(build, geo.comm)


def cell_volumes(geo: Geometry) -> np.ndarray:
    """Area (2D) or volume (3D) (C,) [m², m³] of every cell."""
    cx = geo.mesh.geometry.x[geo.mesh.geometry.dofmaps[0]][:, :, : geo.dim]
    jac = cx[:, 1:] - cx[:, :1]
    return np.abs(np.linalg.det(jac)) / (2.0 if geo.dim == 2 else 6.0)


def auto_groups(geo: Geometry, zone: ZoneRegion, width: float, materials: dict
                ) -> tuple[Geometry, object, dict]:
    """``geo`` with the cell groups ``auto_zone`` and ``auto_layer`` (module docstring; ``width``
    [m] the layer's), the material they take (that of the cell groups they were cut from,
    which must agree; ``materials``: the scene's by group) and their counts. ValueError when
    the groups exist already, the zone takes the whole body or leaves it no continuum, or the
    materials differ."""
    import dolfinx.mesh as dm

    from mca_fem.fem.regroup import cell_group_of, with_cell_groups

    dim = geo.dim
    for name in (AUTO_ZONE, AUTO_LAYER):
        if name in geo.groups:
            raise ValueError(f"mca.zone = \"auto\": {geo.source} has a group {name!r} already; "
                             f"the automatic zone's groups take that name")
    ncell = geo.mesh.topology.index_map(dim).size_local
    cells = geo.mesh.geometry.dofmaps[0][:ncell]
    centres = dm.compute_midpoints(geo.mesh, dim, np.arange(ncell, dtype=np.int32))[:, :dim]
    in_zone = zone.distance(centres) <= 0.0
    from mca_fem.zone_growth import close_pockets

    close_pockets(cells, geo.mesh.geometry.x.shape[0], in_zone)  # cells all on zone cells join
    close = zone.distance(geo.mesh.geometry.x[:, :dim]) < width
    in_layer = ~in_zone & close[cells].any(axis=1)
    rest = ~in_zone & ~in_layer
    if not in_zone.any():
        raise ValueError(f"mca.zone = \"auto\": the first zone holds no cell centre of "
                         f"{geo.source}; lower mca.auto_threshold or raise mca.auto_margin")
    if not rest.any():
        raise ValueError(f"mca.zone = \"auto\": the first zone and its layer take the whole "
                         f"body ({int(in_zone.sum())} zone and {int(in_layer.sum())} layer "
                         f"cells of {ncell}), no continuum is left: run the scene in mode "
                         f"'mca', or raise mca.auto_threshold")
    tag = cell_group_of(geo)[:ncell]
    names = {t: n for n, (d, t) in geo.groups.items() if d == dim}
    taken = sorted({names[t] for t in np.unique(tag[in_zone | in_layer])})
    mats = {n: materials[n] for n in taken}
    first = mats[taken[0]]
    if any(m != first for m in mats.values()):
        raise ValueError(f"mca.zone = \"auto\": the first zone and its layer cross the cell "
                         f"groups {taken} of different materials "
                         f"({ {n: m.name for n, m in mats.items()} }); the automatic zone takes "
                         f"one material: name a zone cell group instead")
    top = max([t for d, t in geo.groups.values() if d == dim], default=0)
    groups = {**geo.groups, AUTO_ZONE: (dim, top + 1), AUTO_LAYER: (dim, top + 2)}
    grouped = with_cell_groups(replace(geo, groups=groups),
                               {AUTO_ZONE: np.flatnonzero(in_zone),
                                AUTO_LAYER: np.flatnonzero(in_layer)})
    vol = cell_volumes(geo)[:ncell]
    counts = {"cells": int(ncell), "zone_cells": int(in_zone.sum()),
              "layer_cells": int(in_layer.sum()),
              "zone_fraction_initial": float(vol[in_zone | in_layer].sum() / vol.sum()),
              "zone_only_fraction_initial": float(vol[in_zone].sum() / vol.sum())}
    return grouped, first, counts


def _cell_fields(fine: Geometry, coarse: Geometry, pre: Any) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """(indicator (C,) of the pre-analysis cell holding each new cell's centre, zone code (C,):
    0 continuum, 1 layer, 2 zone)."""
    import dolfinx.mesh as dm

    from mca_fem.coupling.cells import locate_cells

    dim = fine.dim
    ncell = fine.mesh.topology.index_map(dim).size_local
    centres = dm.compute_midpoints(fine.mesh, dim, np.arange(ncell, dtype=np.int32))[:, :dim]
    host = locate_cells(coarse.mesh, centres)
    indicator = np.where(host >= 0, pre.indicator[np.maximum(host, 0)], 0.0)
    code = np.zeros(ncell, np.int32)
    code[fine.entities(AUTO_LAYER)[1]] = 1
    code[fine.entities(AUTO_ZONE)[1]] = 2
    return indicator, code


def write_outputs(out: Path, fine: Geometry, coarse: Geometry, pre: Any, scene
                  ) -> list[str]:
    """``zone_auto.png`` and ``zone_auto.vtu`` in ``out`` (module docstring of
    :mod:`mca_fem.zone_auto`) from the new mesh ``fine``, the pre-analysis mesh ``coarse`` and
    its :class:`~mca_fem.zone_auto.PreAnalysis` ``pre``; returns the files' names."""
    import meshio

    from mca_fem.io.atomic import atomic_path

    indicator, code = _cell_fields(fine, coarse, pre)
    cells = fine.mesh.geometry.dofmaps[0][: code.size]
    x = fine.mesh.geometry.x
    mesh = meshio.Mesh(x, [("triangle" if fine.dim == 2 else "tetra", cells)],
                       cell_data={"indicator": [indicator], "zone": [code.astype(float)]})
    vtu = out / "zone_auto.vtu"
    with atomic_path(vtu) as tmp:
        meshio.write(os.fspath(tmp), mesh, file_format="vtu")
    _picture(out / "zone_auto.png", fine, indicator, code, pre, scene)
    return ["zone_auto.png", "zone_auto.vtu"]


def _picture(path: Path, fine: Geometry, indicator: np.ndarray, code: np.ndarray,
             pre: Any, scene) -> None:
    """The peak indicator on the new mesh with the zone's and the layer's edges (2D), or the
    indicator, the zone and the layer of the cells two sections through the zone's centre cut
(normal to z and to y; 3D)."""
    from mca_fem.coupling.zones import interface_facets
    from mca_fem.io.plots import pyplot, save_figure

    plt = pyplot()
    dim = fine.dim
    x = fine.mesh.geometry.x[:, :dim] * 1e3
    cells = fine.mesh.geometry.dofmaps[0][: code.size]
    top = max(float(indicator.max(initial=0.0)), scene.mca.auto_threshold, 1e-12)
    c = scene.mca
    sub = (f"peak indicator of the pre-analysis ({pre.steps} FE steps on "
           f"{pre.indicator.size} cells), threshold {c.auto_threshold:g}; zone "
           f"{int((code == 2).sum())} and layer {int((code == 1).sum())} of {code.size} cells")
    if dim == 2:
        lo, hi = x.min(axis=0), x.max(axis=0)
        aspect = float((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-30))
        fig, ax = plt.subplots(figsize=(10.0, max(3.0, min(9.0, 8.0 * aspect + 1.5))), dpi=130)
        tpc = ax.tripcolor(x[:, 0], x[:, 1], cells, facecolors=indicator, cmap="magma_r",
                           vmin=0.0, vmax=top, edgecolors="none")
        ax.triplot(x[:, 0], x[:, 1], cells, color="0.55", linewidth=0.1)
        from matplotlib.collections import LineCollection

        rest = [n for n, (d, _) in fine.groups.items() if d == dim
                and n not in (AUTO_ZONE, AUTO_LAYER)]
        for facets, colour, label in (
                (interface_facets(fine, [AUTO_ZONE], [AUTO_LAYER]), "tab:blue", "zone edge"),
                (interface_facets(fine, [AUTO_LAYER], rest), "tab:green", "layer edge")):
            ax.add_collection(LineCollection(facets * 1e3, colors=colour, linewidths=1.2,
                                             label=label))
        if len(pre.contact_sites):
            s = pre.contact_sites * 1e3
            ax.plot(s[:, 0], s[:, 1], "x", color="tab:red", markersize=5,
                    label="contact sites")
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.legend(loc="lower right", fontsize=8, framealpha=0.6)
        axes = [ax]
    else:
        import dolfinx.mesh as dm

        mid = dm.compute_midpoints(fine.mesh, dim, np.arange(code.size, dtype=np.int32)) * 1e3
        size = np.cbrt(6.0 * cell_volumes(fine)[: code.size]) * 1e3  # a cell's edge [mm]
        inner = code > 0
        centre = np.median(mid[code == 2] if (code == 2).any() else mid, axis=0)
        fig, axes = plt.subplots(1, 2, figsize=(12.0, 5.5), dpi=110)
        # two sections through the zone's centre: the cells a plane normal to z (to y) cuts
        for ax, (a, b), n in zip(axes, ((0, 1), (0, 2)), (2, 1)):
            cut = np.abs(mid[:, n] - centre[n]) < 0.5 * size
            order = np.flatnonzero(cut)[np.argsort(indicator[cut], kind="stable")]
            tpc = ax.scatter(mid[order, a], mid[order, b], c=indicator[order], s=4,
                             cmap="magma_r", vmin=0.0, vmax=top)
            z = cut & (code == 2)
            ax.scatter(mid[z, a], mid[z, b], s=0.8, color="tab:blue", label="zone cells")
            lay = cut & inner & (code == 1)
            ax.scatter(mid[lay, a], mid[lay, b], s=0.8, color="tab:green", label="layer cells")
            ax.set_title(f"section {'xyz'[n]} = {centre[n]:.2f} mm", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlabel("xyz"[a] + " [mm]")
            ax.set_ylabel("xyz"[b] + " [mm]")
        axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{scene.name}: the automatic first zone\n{sub}", fontsize=9)
    fig.colorbar(tpc, ax=axes, shrink=0.8, pad=0.01,
                 label="peak indicator (strain over the automata's strength) [-]")
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)
