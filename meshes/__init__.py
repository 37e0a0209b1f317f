"""gmsh builders of the standard scenes (installed as mca_fem.meshes)."""
