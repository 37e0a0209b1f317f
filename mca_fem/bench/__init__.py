"""mca_fem/bench."""
