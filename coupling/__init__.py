"""The handshake layer between the continuum and the automata (installed as mca_fem.coupling)."""
