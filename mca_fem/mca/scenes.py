"""Builders of standard MCA test bodies, shared by tests, benchmarks and examples."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.model import MCAModel, build_model
from mca_fem.mca.packing import box, fill_region

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: lattice spacing of each packing kind along the box axes, in radii
_SPACING = {"hex": (2.0, math.sqrt(3.0)), "square": (2.0, 2.0), "sc": (2.0, 2.0, 2.0),
            "fcc": (2 * math.sqrt(2.0),) * 3, "hcp": (2.0, math.sqrt(3.0), 2 * math.sqrt(8 / 3))}


def block(kind: str, cells: tuple[int, ...], radius: float, material: Material,
          c_moment: float = 0.25, rotation: ArrayLike | float | None = None,
          **kw: Any) -> MCAModel:
    """A box centred at the origin of ``cells`` lattice cells per axis (hex: rows of 2r by sqrt(3) r; FCC: cubes of
    2 sqrt(2) r), lattice points on both faces included, as a bonded model.

    Args:
        kind: packing kind ("hex", "square", "sc", "fcc", "hcp").
        cells: cells per axis (dim,).
        radius: automaton radius [m].
        rotation: optional lattice rotation (2D angle [rad] or 3x3 matrix), the box stays
            axis-aligned.
    """
    sp = np.asarray(_SPACING[kind]) * radius
    if len(cells) != len(sp):
        raise ValueError(f"cells must have {len(sp)} entries for a {kind!r} packing, got {cells}")
    half = 0.5 * np.asarray(cells) * sp + 1e-9 * radius
    upper, lower = half, -half
    pk = fill_region(kind, radius, box(lower, upper), lower, upper, rotation=rotation)
    return build_model(pk, material, c_moment=c_moment, **kw)
