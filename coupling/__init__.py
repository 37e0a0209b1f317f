"""The handshake layer between the continuum and the automata (installed as mca_fem.coupling).

- :mod:`.layer`: energy weights α (FE, P1 field inside the integrals) and w = 1 − α (automata,
  pair sides), the mass floor, and the automaton → FE cell / shape-function map.
- :mod:`.constraint`: strong velocity + rotation compatibility, exact projection.
- :mod:`.stepper`: :class:`CoupledSolver`, the common-step coupled integrator and its energy book.
- :mod:`.scenes`: the conforming coupled strip used by tests and examples.

See docs/coupling.md.
"""

from .constraint import VelocityConstraint
from .layer import BoxZone, LayerMap, LayerWeights, apply_weights, build_layer_map, compute_weights
from .stepper import CoupledSolver, StepRecord

__all__ = ["BoxZone", "CoupledSolver", "LayerMap", "LayerWeights", "StepRecord",
           "VelocityConstraint", "apply_weights", "build_layer_map", "compute_weights"]
