"""mca_fem/io."""
