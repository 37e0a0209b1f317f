"""gmsh builders of the standard scenes (installed as ``mca_fem.meshes``).

Physical-group names are the contract between a scene and the solver: see
``docs/physical-groups.md``.
"""

from .scenes import (box, cantilever, kalthoff_winkler_half, plate_with_hole, rectangle,
                     strip_with_hole)
from .sizing import box_field, threshold, use_fields
from .specimens import disc, notched_beam

__all__ = [
    "box", "box_field", "cantilever", "disc", "kalthoff_winkler_half", "notched_beam",
    "plate_with_hole",
    "rectangle",
    "strip_with_hole", "threshold", "use_fields",
]
