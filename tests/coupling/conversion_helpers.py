"""Shared pieces of the conversion patch tests (tests/coupling/test_zone_growth*.py): a coupled
scene in a uniform strain translating at a uniform velocity, the block of cells to convert, and
the measures taken after the conversion.

The measures (docs/coupling.md, "Conversion accuracy"):

- the **wave**: the kinetic energy ½ m |v − v0|² + ½ J ω² of both regions (their own weighted
  masses) relative to the uniform motion v0, over the stored energy. Not the energy book's
  half-step measure ½ m (v² − h² a²): at rest in a uniform strain the layer's FE part and its
  automata each carry forces the constraint balances, so that measure is −½ h² Σ m a² ≠ 0
  without any motion;
- the **stored energy against the closed form** W(ε) |Ω| = ½ σ(ε):ε |Ω| (2D per unit
  thickness), before and after the conversion.
"""

from __future__ import annotations

import numpy as np


def uniform_motion(cs, grad: np.ndarray, v0: np.ndarray) -> None:
    """A built coupled scene in u = grad x, v = v0 on both regions (the automata adopt the same
    gradient and velocity: strain, rotation, pair state, no spin); its constraint initialised."""
    from mca_fem.mca.conversion import adopt_affine_state

    dim = grad.shape[0]
    fe, mca = cs.fe, cs.mca
    x = fe.model.V.tabulate_dof_coordinates()[:, :dim]
    fe.state.u.x.array[:] = (x @ grad.T).ravel()
    fe.state.v.x.array[:] = np.tile(v0, x.shape[0])
    with fe.previous_velocity.localForm() as pv:
        pv.array[:] = np.tile(v0, x.shape[0])
    m = mca.model
    adopt_affine_state(mca, np.arange(m.n), m.x0 @ grad.T, v0, grad, 0.0)
    cs.coupler.initialise()


def wave_energy(cs, v0: np.ndarray) -> float:
    """Kinetic energy [J; J/m in 2D] of both regions relative to the uniform velocity v0."""
    fe, s = cs.fe, cs.mca.state
    dv = fe.state.v.x.array - np.tile(v0, fe.mass.size // v0.size)
    k_fe = 0.5 * float(np.sum(fe.mass * dv * dv))
    saved = s.v.copy()
    s.v[:] = saved - v0
    try:
        k_mca = cs.mca.kinetic_energy(half_step=False)
    finally:
        s.v[:] = saved
    return k_fe + k_mca


def stored(cs) -> float:
    """Stored energy of both regions [J; J/m in 2D]."""
    e = cs.coupler.energies()
    return e["fe_strain"] + e["mca_elastic"]


def block(cs, zone_name: str, lo, hi) -> np.ndarray:
    """Local cells of the whole mesh outside the zone whose midpoints lie in the box [lo, hi]."""
    import dolfinx.mesh as dm

    from mca_fem.fem.regroup import cell_group_of

    geo = cs.geo_whole
    tag = cell_group_of(geo)
    c = dm.compute_midpoints(geo.mesh, geo.dim, np.arange(tag.size, dtype=np.int32))[:, :geo.dim]
    inside = np.all((c > np.asarray(lo)) & (c < np.asarray(hi)), axis=1)
    return np.flatnonzero((tag != geo.groups[zone_name][1]) & inside)


def new_full(cs_old, cs_new, radius: float, n_links: int) -> np.ndarray:
    """Mask (N_new,) of the new automata with ``n_links`` linked neighbours."""
    from mca_fem.mca import params as P
    from mca_fem.mca.remap import site_map

    m, nm, ns = cs_old.mca.model, cs_new.mca.model, cs_new.mca.state
    idx = site_map(np.asarray(m.x0), np.asarray(nm.x0), radius)
    is_new = np.ones(nm.n, bool)
    is_new[idx] = False
    linked = (ns.st.reshape(nm.n, nm.capacity) == P.LINKED).sum(axis=1)
    return is_new & (linked == n_links)
