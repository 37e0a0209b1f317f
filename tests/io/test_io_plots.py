"""PNG pictures: the damage map shows a damaged line as dark pixels on a light plate; the energy
plot takes the energy log's columns and rejects incomplete input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mca_fem.io.plots import plot_damage, plot_energy

R = 0.2e-3  # automaton radius [m]


def _plate() -> np.ndarray:
    """Hex lattice points of a 10 x 5 mm plate (N, 2) [m]."""
    i, j = np.meshgrid(np.arange(26), np.arange(15), indexing="ij")
    x = (2 * i + (j % 2)) * R
    y = j * math.sqrt(3) * R
    return np.column_stack([x.ravel(), y.ravel()])


def _dark_fraction(path) -> float:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    lum = img @ np.array([0.299, 0.587, 0.114])
    return float(np.mean(lum < 0.35))


def test_damage_map_shows_the_crack(tmp_path):
    pts = _plate()
    intact = plot_damage(pts, np.zeros(len(pts)), R, tmp_path / "intact.png", title="intact")
    crack = np.where(np.abs(pts[:, 1] - pts[:, 1].mean()) < 1.5 * R, 0.4, 0.0)
    cracked = plot_damage(pts, crack, np.full(len(pts), R), tmp_path / "cracked.png",
                          title="cracked", subtitle="a line of damaged automata")
    assert cracked.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the damaged line (2 rows of 15) adds well over a percent of dark pixels: axes and text are
    # the same in both pictures
    assert _dark_fraction(cracked) - _dark_fraction(intact) > 0.01


def test_energy_plot(tmp_path):
    t = np.linspace(0, 1e-5, 30)
    cols = {"time": t, "kinetic": t, "elastic": 2 * t, "broken": 0.5 * t, "boundary": 3.5 * t,
            "residual": 0 * t, "initial": 0 * t, "external": 0 * t}
    path = plot_energy(cols, tmp_path / "energy.png")
    assert path.stat().st_size > 10_000
    with pytest.raises(ValueError, match=r"lacks the columns \['residual'\]"):
        plot_energy({k: v for k, v in cols.items() if k != "residual"}, tmp_path / "e.png")


def test_damage_bad_input():
    with pytest.raises(ValueError, match="damage must have shape"):
        plot_damage(np.zeros((3, 2)), np.zeros(4), R, "x.png")
    with pytest.raises(ValueError, match="radius must be finite and > 0"):
        plot_damage(np.zeros((3, 2)), np.zeros(3), 0.0, "x.png")
