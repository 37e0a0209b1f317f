"""Pictures of a run that need no ParaView: a damage map and the energy history (PNG, Agg).

Both functions take plain arrays (so tests and scripts can call them without a solver) and
label everything with units: lengths in mm, times in µs, energies in the unit given
(J/m for 2D runs, per metre of thickness; J in 3D).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from mca_fem.io.atomic import atomic_path

__all__ = ["plot_damage", "plot_energy", "DISSIPATED"]

DISSIPATED = ("broken", "plastic", "friction", "clipped", "absorbed")
"""Energy-book terms that leave the stored + kinetic energy for good."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=fig.dpi, format="png")
    return path


def plot_damage(points: np.ndarray, damage: np.ndarray, radius: np.ndarray | float,
                path: str | Path, *, title: str = "Damage", subtitle: str | None = None,
                vmax: float | None = None) -> Path:
    """Map of 2D automata drawn as discs of their true radius, coloured by damage.

    Args:
        points: (N, 2) or (N, 3) current centres [m]; only x and y are drawn.
        damage: (N,) fraction of each automaton's initial bonds that are broken [-], in [0, 1].
        radius: (N,) or scalar automaton radius [m].
        path: PNG to write (atomically).
        title, subtitle: heading; the subtitle (e.g. time and broken-pair count) goes below it.
        vmax: top of the colour scale (default: the largest damage, at least 0.05), so a crack,
            whose faces lose 1/3 to 1/2 of their bonds, stands out dark on an intact plate.
    """
    from matplotlib.collections import EllipseCollection

    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(damage, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (N, 2) or (N, 3), got {p.shape}")
    if d.shape != (p.shape[0],):
        raise ValueError(f"damage must have shape ({p.shape[0]},), got {d.shape}")
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), d.shape)
    if not np.all(np.isfinite(r) & (r > 0)):
        raise ValueError("radius must be finite and > 0 [m]")
    xy = p[:, :2] * 1e3  # mm
    top = float(vmax) if vmax is not None else max(float(d.max(initial=0.0)), 0.05)
    plt = _pyplot()
    span = np.ptp(xy, axis=0) + 4 * r.max() * 1e3
    aspect = float(span[1] / max(span[0], 1e-30))
    fig, ax = plt.subplots(figsize=(9.0, max(2.5, min(9.0, 7.5 * aspect + 1.2))), dpi=130)
    order = np.argsort(d, kind="stable")  # damaged automata drawn last, on top
    coll = EllipseCollection(2e3 * r[order], 2e3 * r[order], np.zeros(d.size), units="xy",
                             offsets=xy[order], offset_transform=ax.transData, cmap="inferno_r",
                             linewidths=0)
    coll.set_array(d[order])
    coll.set_clim(0.0, top)
    ax.add_collection(coll)
    pad = 2 * r.max() * 1e3
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    heading = "\n".join(textwrap.wrap(title, 80) + (textwrap.wrap(subtitle, 90) if subtitle
                                                      else []))
    ax.set_title(heading, fontsize=10.5)
    cb = fig.colorbar(coll, ax=ax, shrink=0.85, extend="max" if d.max(initial=0) > top else
                      "neither")
    cb.set_label("damage: fraction of initial bonds broken [-]")
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_energy(energy: dict[str, np.ndarray], path: str | Path, *, energy_unit: str = "J/m",
                title: str = "Energy balance") -> Path:
    """Energy history: work put in, kinetic, stored, dissipated terms; the balance residual.

    Args:
        energy: columns of an energy log (see :class:`mca_fem.io.energy.EnergyLog`,
            :func:`~mca_fem.io.energy.read_energy_csv`): ``time`` [s] and the terms of
            ``MCASolver.energies()`` (R,) each [energy_unit].
        path: PNG to write (atomically).
        energy_unit: unit label of the energies ("J/m" in 2D, "J" in 3D).

    The lower panel shows the residual in per cent of the largest energy put in so far
    (initial energy plus boundary and external work).
    """
    need = ("time", "kinetic", "elastic", "boundary", "residual")
    missing = [k for k in need if k not in energy]
    if missing:
        raise ValueError(f"energy lacks the columns {missing} (has {sorted(energy)})")
    t = np.asarray(energy["time"], dtype=np.float64) * 1e6  # µs
    col = {k: np.asarray(v, dtype=np.float64) for k, v in energy.items()}
    zero = np.zeros_like(t)
    dissipated = sum((col.get(k, zero) for k in DISSIPATED), zero)
    put_in = col.get("initial", zero) + col["boundary"] + col.get("external", zero)
    plt = _pyplot()
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8.0, 6.5), dpi=130, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    ax.plot(t, put_in, "k-", lw=2.0, label="work put in (boundary + external + initial)")
    ax.plot(t, col["kinetic"], label="kinetic")
    ax.plot(t, col["elastic"], label="elastic (stored in pairs)")
    ax.plot(t, col["kinetic"] + col["elastic"] + dissipated, "C2-.", lw=1.2,
            label="kinetic + elastic + dissipated")
    ax.plot(t, dissipated, "--", label="dissipated (sum)")
    for k in DISSIPATED:
        if k in col and np.any(col[k] != 0):
            ax.plot(t, col[k], ":", lw=1.2, label=f"  {k}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel(f"energy [{energy_unit}]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="best")
    scale = np.maximum(np.maximum.accumulate(np.abs(put_in)), 1e-300)
    axr.plot(t, 100.0 * col["residual"] / scale, "C3-")
    axr.axhline(0.0, color="k", lw=0.8)
    axr.set_ylabel("residual / max input [%]")
    axr.set_xlabel("time [µs]")
    axr.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)
