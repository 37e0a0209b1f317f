"""Pictures of a 3D run that need no ParaView (PNG, Agg): a section through the impact point
(automata cut by the plane as discs coloured by damage, FE tetrahedra cut by the plane
coloured by von Mises stress) and a view of the damaged automata with the FE stress beside
them.

The functions take plain arrays (node coordinates, tetrahedra, displacements, automaton
centres), so tests and scripts call them without a solver. Lengths are drawn in mm, stresses
in MPa.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from mca_fem.io.plots import pyplot, save_figure

__all__ = ["cell_von_mises_3d", "section_polygons", "plot_section_3d", "plot_damaged_3d",
           "section_axis", "write_pictures_3d"]

_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def cell_von_mises_3d(points: np.ndarray, tets: np.ndarray, u: np.ndarray, E: float,
                      nu: float) -> np.ndarray:
    """Von Mises stress (C,) [Pa] of P1 tetrahedra of an isotropic elastic material.

    Args:
        points: (n, 3) node coordinates [m]; tets (C, 4) node indices; u (n, 3) nodal
            displacements [m]; E [Pa], nu [-].
    """
    x = np.asarray(points, float)[tets]  # (C, 4, 3)
    J = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]], axis=2)
    ginv = np.linalg.inv(J)  # rows: grad λ1..λ3
    grads = np.concatenate([-ginv.sum(axis=1, keepdims=True), ginv], axis=1)  # (C, 4, 3)
    du = np.einsum("cad,cak->cdk", np.asarray(u, float)[tets], grads)
    eps = 0.5 * (du + np.transpose(du, (0, 2, 1)))
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    tr = np.trace(eps, axis1=1, axis2=2)
    sig = 2 * mu * eps + (lam * tr)[:, None, None] * np.eye(3)
    dev = sig - (np.trace(sig, axis1=1, axis2=2) / 3.0)[:, None, None] * np.eye(3)
    return np.sqrt(1.5 * np.einsum("cij,cij->c", dev, dev))


def section_axis(velocity: np.ndarray | None) -> int:
    """The normal axis (0, 1 or 2) of the section plane: z, unless the impact moves mostly
    along z (then x), so that the plane holds the impact direction."""
    if velocity is None:
        return 2
    return 0 if int(np.argmax(np.abs(np.asarray(velocity, float)))) == 2 else 2


def section_polygons(points: np.ndarray, tets: np.ndarray, axis: int, level: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The cut of tetrahedra by the plane x[axis] = level [m]: (the cut cells (K,), their
    polygons (K, 4, 2) [m] in the plane's two other coordinates, a triangle's fourth corner
    repeating its third), corners ordered around the polygon."""
    x = np.asarray(points, float)[tets]  # (C, 4, 3)
    s = x[:, :, axis] - level
    span = float(np.ptp(x[:, :, axis])) if x.size else 1.0
    # a node on the plane goes to one side (a cut through it stays a proper polygon)
    s = np.where(np.abs(s) <= 1e-12 * span, 1e-12 * span, s)
    a, b = s[:, _EDGES[:, 0]], s[:, _EDGES[:, 1]]  # (C, 6)
    cut = a * b < 0
    cells = np.flatnonzero(cut.sum(axis=1) >= 3)
    if cells.size == 0:
        return cells, np.zeros((0, 4, 2))
    keep = [k for k in range(3) if k != axis]
    xa, xb = x[cells][:, _EDGES[:, 0]], x[cells][:, _EDGES[:, 1]]  # (K, 6, 3)
    sa, sb = a[cells], b[cells]
    t = np.divide(sa, sa - sb, out=np.zeros_like(sa), where=(sa - sb) != 0)
    p = (xa + t[:, :, None] * (xb - xa))[:, :, keep]  # (K, 6, 2)
    m = cut[cells]
    centre = (p * m[:, :, None]).sum(axis=1) / m.sum(axis=1)[:, None]
    ang = np.arctan2(p[:, :, 1] - centre[:, None, 1], p[:, :, 0] - centre[:, None, 0])
    ang = np.where(m, ang, np.inf)  # the edges not cut go last
    order = np.argsort(ang, axis=1)[:, :4]
    poly = np.take_along_axis(p, order[:, :, None], axis=1)
    three = m.sum(axis=1) == 3
    poly[three, 3] = poly[three, 2]
    return cells, poly


def _heading(title: str, subtitle: str | None) -> str:
    return "\n".join(textwrap.wrap(title, 70) + (textwrap.wrap(subtitle, 80) if subtitle
                                                 else []))


def plot_section_3d(points: np.ndarray, damage: np.ndarray, radius: np.ndarray | float,
                    path: str | Path, *, centre: np.ndarray, axis: int = 2,
                    fe: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                    title: str = "Section", subtitle: str | None = None) -> Path:
    """A section of a 3D run through ``centre`` [m] normal to ``axis``: the automata the plane
    cuts, drawn as discs of their cut radius √(r² − δ²) coloured by damage, over the FE
    tetrahedra the plane cuts coloured by von Mises stress.

    Args:
        points: (N, 3) automaton centres [m]; damage (N,) [-] in [0, 1]; radius (N,) or
            scalar [m].
        path: PNG to write (atomically).
        centre: (3,) a point of the plane [m]; axis: its normal (0, 1, 2).
        fe: (node coordinates (n, 3) [m], tetrahedra (C, 4), von Mises (C,) [Pa]) or None.
    """
    from matplotlib.collections import EllipseCollection, PolyCollection

    p = np.asarray(points, float)
    d = np.asarray(damage, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if d.shape != (p.shape[0],):
        raise ValueError(f"damage must have shape ({p.shape[0]},), got {d.shape}")
    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    r = np.broadcast_to(np.asarray(radius, float), d.shape)
    level = float(np.asarray(centre, float)[axis])
    keep = [k for k in range(3) if k != axis]
    delta = p[:, axis] - level
    on = np.abs(delta) < r
    rc = np.sqrt(np.maximum(r[on] ** 2 - delta[on] ** 2, 0.0)) * 1e3
    xy = p[on][:, keep] * 1e3
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9.0, 6.0), dpi=130)
    lo, hi = (xy.min(axis=0), xy.max(axis=0)) if xy.size else (np.zeros(2), np.ones(2))
    if fe is not None:
        nodes, tets, vm = fe
        cells, poly = section_polygons(nodes, tets, axis, level)
        if cells.size:
            s = np.asarray(vm, float)[cells] / 1e6
            pc = PolyCollection(poly * 1e3, array=s, cmap="viridis", edgecolors="none")
            pc.set_clim(0.0, max(float(np.percentile(s, 99.5)), 1e-12))
            ax.add_collection(pc)
            cb = fig.colorbar(pc, ax=ax, shrink=0.8, pad=0.01, extend="max")
            cb.set_label("FE region: von Mises stress [MPa]")
            flat = poly.reshape(-1, 2) * 1e3
            lo, hi = np.minimum(lo, flat.min(axis=0)), np.maximum(hi, flat.max(axis=0))
    order = np.argsort(d[on], kind="stable")
    coll = EllipseCollection(2 * rc[order], 2 * rc[order], np.zeros(order.size), units="xy",
                             offsets=xy[order], offset_transform=ax.transData,
                             cmap="inferno_r", linewidths=0)
    coll.set_array(d[on][order])
    coll.set_clim(0.0, max(float(d.max(initial=0.0)), 0.05))
    ax.add_collection(coll)
    cb2 = fig.colorbar(coll, ax=ax, shrink=0.8, pad=0.02)
    cb2.set_label("automata: damage [-]")
    pad = 2 * float(r.max(initial=0.0)) * 1e3
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    names = "xyz"
    ax.set_xlabel(f"{names[keep[0]]} [mm]")
    ax.set_ylabel(f"{names[keep[1]]} [mm]")
    ax.set_title(_heading(f"{title}: section {names[axis]} = {level * 1e3:.3g} mm", subtitle),
                 fontsize=10.5)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def plot_damaged_3d(points: np.ndarray, damage: np.ndarray, path: str | Path, *,
                    fe: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                    title: str = "Damaged automata", subtitle: str | None = None) -> Path:
    """A 3D view of the damaged automata (damage > 0, coloured by it; the others as a faint
    cloud) and, beside it, the FE cells coloured by von Mises stress (the most stressed 20 %
    of the cells, at their centres).

    Args:
        points: (N, 3) automaton centres [m]; damage (N,) [-].
        path: PNG to write (atomically).
        fe: (node coordinates (n, 3) [m], tetrahedra (C, 4), von Mises (C,) [Pa]) or None.
    """
    p = np.asarray(points, float)
    d = np.asarray(damage, float)
    if p.ndim != 2 or p.shape[1] != 3 or d.shape != (p.shape[0],):
        raise ValueError(f"points must be (N, 3) and damage (N,), got {p.shape} and {d.shape}")
    plt = pyplot()
    panels = 2 if fe is not None else 1
    fig = plt.figure(figsize=(6.5 * panels, 6.0), dpi=130)
    ax = fig.add_subplot(1, panels, 1, projection="3d")
    mm = p * 1e3
    hit = d > 0
    step = max(1, int(np.count_nonzero(~hit) // 4000))  # a sparse cloud of the intact ones
    rest = mm[~hit][::step]
    ax.scatter(rest[:, 0], rest[:, 2], rest[:, 1], s=1, c="0.8", alpha=0.15, depthshade=False)
    sc = ax.scatter(mm[hit, 0], mm[hit, 2], mm[hit, 1], s=6, c=d[hit], cmap="inferno_r",
                    vmin=0.0, vmax=max(float(d.max(initial=0.0)), 0.05), depthshade=False)
    cb = fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.08)
    cb.set_label("damage [-]")
    for a in (ax,):
        a.set_xlabel("x [mm]")
        a.set_ylabel("z [mm]")
        a.set_zlabel("y [mm]")
    ax.set_title(_heading(f"{title}: {int(hit.sum())} damaged automata", subtitle),
                 fontsize=9.5)
    if fe is not None:
        nodes, tets, vm = fe
        centres = np.asarray(nodes, float)[tets].mean(axis=1) * 1e3
        s = np.asarray(vm, float) / 1e6
        top = s >= np.percentile(s, 80.0) if s.size else np.zeros(0, bool)
        ax2 = fig.add_subplot(1, 2, 2, projection="3d")
        sc2 = ax2.scatter(centres[top, 0], centres[top, 2], centres[top, 1], s=4, c=s[top],
                          cmap="viridis", depthshade=False)
        cb2 = fig.colorbar(sc2, ax=ax2, shrink=0.6, pad=0.08)
        cb2.set_label("FE von Mises stress [MPa]")
        ax2.set_xlabel("x [mm]")
        ax2.set_ylabel("z [mm]")
        ax2.set_zlabel("y [mm]")
        ax2.set_title("FE region: the most stressed 20 % of the cells", fontsize=9.5)
        lo = np.minimum(mm.min(axis=0), centres.min(axis=0))
        hi = np.maximum(mm.max(axis=0), centres.max(axis=0))
        for a in (ax, ax2):
            a.set_xlim(lo[0], hi[0])
            a.set_ylim(lo[2], hi[2])
            a.set_zlim(lo[1], hi[1])
            a.set_box_aspect((hi - lo)[[0, 2, 1]] + 1e-9)
    else:
        ax.set_box_aspect(np.ptp(mm, axis=0)[[0, 2, 1]] + 1e-9)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def write_pictures_3d(points: np.ndarray, damage: np.ndarray, radius: np.ndarray | float,
                      out: str | Path, *, impact: np.ndarray | None = None,
                      velocity: np.ndarray | None = None,
                      fe: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                      title: str = "3D run", subtitle: str | None = None) -> list[Path]:
    """``section.png`` (:func:`plot_section_3d`) and ``damage.png`` (:func:`plot_damaged_3d`)
    of a 3D run in the folder ``out``. The section goes through ``impact`` [m] (e.g. the first
    projectile's or impactor's start; None: the centroid of the damaged automata, or of all)
    normal to :func:`section_axis` of ``velocity`` [m/s] (the impact's direction). Arguments
    otherwise as :func:`plot_section_3d`. Returns the paths written."""
    out = Path(out)
    p = np.asarray(points, float)
    d = np.asarray(damage, float)
    if impact is None:
        hit = d > 0
        impact = p[hit].mean(axis=0) if hit.any() else p.mean(axis=0)
    centre = np.asarray(impact, float)
    axis = section_axis(velocity)
    return [plot_section_3d(p, d, radius, out / "section.png", centre=centre, axis=axis, fe=fe,
                            title=title, subtitle=subtitle),
            plot_damaged_3d(p, d, out / "damage.png", fe=fe, title=title, subtitle=subtitle)]
