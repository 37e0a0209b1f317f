"""mca-fem: coupled finite-element + movable cellular automata (MCA) solver for impact and fracture.

Sub-packages:
    mca_fem.mca       the discrete region (automata, pair law, Numba kernels)
    mca_fem.fem       the continuum region (dolfinx explicit elastodynamics, static elasticity)
    mca_fem.coupling  the handshake layer between them (source folder ``coupling/``)
    mca_fem.meshes    gmsh builders of the standard scenes (source folder ``meshes/``)
"""

from mca_fem.materials import Material

__all__ = ["Material"]
__version__ = "0.1.0"
