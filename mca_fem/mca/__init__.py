"""mca_fem/mca."""
