"""Pictures of a run that need no ParaView: a damage map and the energy history (PNG, Agg).

Both functions take plain arrays (so tests and scripts can call them without a solver) and
label everything with units: lengths in mm, times in µs, energies in the unit given
(J/m for 2D runs, per metre of thickness; J in 3D).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Sequence

import numpy as np

from mca_fem.io.atomic import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_damage", "plot_energy", "plot_coupled", "cell_stress_2d",
           "cell_von_mises_2d", "DISSIPATED", "pyplot", "save_figure"]

DISSIPATED = ("broken", "plastic", "friction", "clipped", "absorbed")
"""Energy-book terms that leave the stored + kinetic energy for good."""


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (forced: no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG at its own dpi to ``path``, atomically (a temporary file renamed
    into place: no half-written picture). Returns ``path`` as a Path. Does not close ``fig``."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=fig.dpi, format="png")
    return path


def _draw_automata(ax, xy_mm: np.ndarray, damage: np.ndarray, r_mm: np.ndarray, top: float):
    """Automata as discs of their radius (mm) coloured by damage, damaged ones on top;
    returns the collection (for its colour bar)."""
    from matplotlib.collections import EllipseCollection

    order = np.argsort(damage, kind="stable")  # damaged automata drawn last, on top
    coll = EllipseCollection(2 * r_mm[order], 2 * r_mm[order], np.zeros(damage.size),
                             units="xy", offsets=xy_mm[order], offset_transform=ax.transData,
                             cmap="inferno_r", linewidths=0)
    coll.set_array(damage[order])
    coll.set_clim(0.0, top)
    ax.add_collection(coll)
    return coll


def _frame(ax, lo: np.ndarray, hi: np.ndarray, pad: float, title: str,
           subtitle: str | None) -> None:
    """Limits [lo − pad, hi + pad] (mm), equal aspect, axis labels and the wrapped heading."""
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    heading = "\n".join(textwrap.wrap(title, 80) + (textwrap.wrap(subtitle, 90) if subtitle
                                                       else []))
    ax.set_title(heading, fontsize=10.5)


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
    plt = pyplot()
    span = np.ptp(xy, axis=0) + 4 * r.max() * 1e3
    aspect = float(span[1] / max(span[0], 1e-30))
    fig, ax = plt.subplots(figsize=(9.0, max(2.5, min(9.0, 7.5 * aspect + 1.2))), dpi=130)
    coll = _draw_automata(ax, xy, d, 1e3 * r, top)
    _frame(ax, xy.min(axis=0), xy.max(axis=0), 2 * r.max() * 1e3, title, subtitle)
    cb = fig.colorbar(coll, ax=ax, shrink=0.85, extend="max" if d.max(initial=0) > top else
                      "neither")
    cb.set_label("damage: fraction of initial bonds broken [-]")
    fig.tight_layout()
    try:
        return save_figure(fig, path)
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
    plt = pyplot()
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8.0, 6.5), dpi=130, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    ax.plot(t, put_in, "k-", lw=2.0, label="work put in (boundary + external + initial)")
    ax.plot(t, col["kinetic"], label="kinetic")
    ax.plot(t, col["elastic"], label="elastic (stored in pairs)")
    contact = col.get("contact", zero)  # mode fem: the rigid bodies' contact, its own line
    if np.any(contact != 0):
        ax.plot(t, contact, label="contact (stored)")
    ax.plot(t, col["kinetic"] + col["elastic"] + contact + dissipated, "C2-.", lw=1.2,
            label="kinetic + elastic + dissipated" + (" + contact" if np.any(contact) else ""))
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
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def cell_stress_2d(points: np.ndarray, triangles: np.ndarray, u: np.ndarray, E: float,
                   nu: float) -> tuple[np.ndarray, ...]:
    """Stress (sxx, syy, sxy, szz) (C,) each [Pa] of P1 triangles under plane strain.

    Args:
        points: (n, 2) node coordinates [m]; triangles (C, 3) node indices; u (n, 2) nodal
            displacements [m]; E [Pa], nu [-].
    """
    x = points[triangles]  # (C, 3, 2)
    J = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=2)  # columns
    ginv = np.linalg.inv(J)  # rows: grad λ1, grad λ2
    grads = np.concatenate([-ginv.sum(axis=1, keepdims=True), ginv], axis=1)  # (C, 3, 2)
    du = np.einsum("cad,cak->cdk", u[triangles], grads)  # du_d / dx_k
    exx, eyy, exy = du[:, 0, 0], du[:, 1, 1], 0.5 * (du[:, 0, 1] + du[:, 1, 0])
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    tr = exx + eyy
    sxx, syy, sxy = lam * tr + 2 * mu * exx, lam * tr + 2 * mu * eyy, 2 * mu * exy
    return sxx, syy, sxy, lam * tr


def cell_von_mises_2d(points: np.ndarray, triangles: np.ndarray, u: np.ndarray, E: float,
                      nu: float) -> np.ndarray:
    """Von Mises stress (C,) [Pa] of P1 triangles under plane strain (see
    :func:`cell_stress_2d` for the arguments)."""
    sxx, syy, sxy, szz = cell_stress_2d(points, triangles, u, E, nu)
    return np.sqrt(0.5 * ((sxx - syy) ** 2 + (syy - szz) ** 2 + (szz - sxx) ** 2) + 3 * sxy**2)


def plot_coupled(fe_points: np.ndarray, triangles: np.ndarray, cell_stress: np.ndarray,
                 points: np.ndarray, damage: np.ndarray, radius: np.ndarray | float,
                 path: str | Path, *, title: str = "Coupled run", subtitle: str | None = None,
                 outlines: Sequence[tuple[np.ndarray, str]] = ()) -> Path:
    """A coupled 2D run in one picture: the FE region coloured by von Mises stress, the automata
    on top as discs of their radius coloured by damage.

    Args:
        fe_points: (n, 2) FE node coordinates [m]; triangles (C, 3); cell_stress (C,) [Pa].
        points: (N, 2|3) automaton centres [m]; damage (N,) [-]; radius (N,) or scalar [m].
        path: PNG to write (atomically).
        outlines: (segments (F, 2, 2) [m], label) pairs drawn as lines with a legend (the
            first and the final zone of a growing zone).
    """
    plt = pyplot()
    xy_fe = np.asarray(fe_points)[:, :2] * 1e3
    p = np.asarray(points)[:, :2] * 1e3
    d = np.asarray(damage, float)
    r = np.broadcast_to(np.asarray(radius, float), d.shape) * 1e3
    lo = np.minimum(xy_fe.min(axis=0), p.min(axis=0))
    hi = np.maximum(xy_fe.max(axis=0), p.max(axis=0))
    aspect = float((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-30))
    fig, ax = plt.subplots(figsize=(10.0, max(3.0, min(9.0, 8.0 * aspect + 1.5))), dpi=130)
    vm = np.asarray(cell_stress) / 1e6
    top = max(float(np.percentile(vm, 99.5)) if vm.size else 1.0, 1e-12)
    tpc = ax.tripcolor(xy_fe[:, 0], xy_fe[:, 1], triangles, facecolors=vm, cmap="viridis",
                       vmin=0.0, vmax=top, edgecolors="none")
    coll = _draw_automata(ax, p, d, r, max(float(d.max(initial=0.0)), 0.05))
    _frame(ax, lo, hi, 2 * float(r.max(initial=0.0)), title, subtitle)
    if outlines:
        from matplotlib.collections import LineCollection

        for (segments, label), style in zip(outlines, (("tab:blue", "--"), ("red", "-"))):
            ax.add_collection(LineCollection(np.asarray(segments)[:, :, :2] * 1e3,
                                             colors=style[0], linestyles=style[1],
                                             linewidths=1.0, label=label))
        ax.legend(loc="lower right", fontsize=8, framealpha=0.6)
    cb1 = fig.colorbar(tpc, ax=ax, shrink=0.8, pad=0.01, extend="max")
    cb1.set_label("FE region: von Mises stress [MPa]")
    cb2 = fig.colorbar(coll, ax=ax, shrink=0.8, pad=0.02)
    cb2.set_label("automata: damage [-]")
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)
