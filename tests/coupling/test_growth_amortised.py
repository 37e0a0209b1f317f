"""An event's widened margins (:func:`mca_fem.zone_growth.widened`): the smallest disc of
continuum cells around a trigger that reaches the target measure, never past the cap; the
layer's cells (already automata) do not count."""

import math

import numpy as np
import pytest

from mca_fem.zone_growth import GrowthSettings, widened


def _grid(n: int = 100):
    """Unit cells of an n x n grid: their centres (C, 2) and measures (C,)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    centres = np.column_stack([i.ravel() + 0.5, j.ravel() + 0.5])
    return centres, np.ones(centres.shape[0])


def test_the_smallest_disc_that_reaches_the_target():
    centres, measure = _grid()
    q = np.linalg.norm(centres - [50.0, 50.0], axis=1) / 2.0  # a trigger of radius 2
    near = np.flatnonzero(q <= 1.0)
    continuum = np.ones(q.size, bool)
    target = math.pi * 15.0**2  # a disc of radius 15 (s = 7.5)
    out = widened(q, measure, continuum, near, target, cap=1e9)
    area = measure[out].sum()
    assert area >= target
    s = q[out].max()
    assert area - measure[q == s].sum() < target  # without its outer ring it falls short
    assert set(near) <= set(out)
    assert np.array_equal(out, np.flatnonzero(q <= s))  # a disc: every cell within s
    # the disc's radius: π (2 s)² = target within one cell's half diagonal (1/√2)
    assert 2.0 * s == pytest.approx(15.0, abs=1.0 / math.sqrt(2.0))


def test_the_cap_is_never_passed_and_layer_cells_do_not_count():
    centres, measure = _grid()
    q = np.linalg.norm(centres - [50.0, 50.0], axis=1)
    near = np.flatnonzero(q <= 1.0)
    continuum = np.ones(q.size, bool)
    out = widened(q, measure, continuum, near, target=5000.0, cap=700.0)
    assert 600.0 < measure[out].sum() <= 700.0
    # every other column is layer: only the continuum half counts, the disc is √2 wider
    layer = (np.floor(centres[:, 0]).astype(int) % 2) == 0
    out_l = widened(q, measure, ~layer, near, target=400.0, cap=1e9)
    assert measure[out_l][~layer[out_l]].sum() >= 400.0
    assert q[out_l].max() == pytest.approx(math.sqrt(800.0 / math.pi), abs=1.0)
    # nothing but layer cells: the base cells alone
    assert np.array_equal(widened(q, measure, np.zeros(q.size, bool), near, 400.0, 1e9), near)


def test_amortise_setting_is_checked():
    assert GrowthSettings().amortise == 0.25
    with pytest.raises(ValueError, match="amortise"):
        GrowthSettings(amortise=0.0)
