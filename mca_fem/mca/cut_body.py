"""Model, state, stable step and solver of a cut-cell packing (:mod:`mca_fem.mca.cut_cells`,
``fill_region(..., surface_fit="cut")``; docs/theory-mca.md, "Cut cells").

The weights of the cut cells are the coupling's (coupling.md): ``model.wi`` the cell fractions
(the pressure term and its energy), ``model.wm`` the mass fractions, the state's per-slot
``wp`` the face fractions (the pair's normal, shear and moment forces and their energy). The
linear reference of :mod:`mca_fem.mca.linear` knows no weights: the stable step is that of the
kernels' own operator with the weights (:mod:`mca_fem.mca.kernel_stiffness`; 0.92 of the
lattice's on the test's holed plate, 0.84 on the bench's, with ``min_fraction`` 0.2). A coupled
region sets its own weights and would replace these: not supported there.
"""

from __future__ import annotations

import numpy as np

from mca_fem.mca.packing import CutPacking

__all__ = ["cut_model", "pair_weights", "cut_state", "cut_time_step", "cut_solver"]


def cut_model(packing: CutPacking, materials, mid: np.ndarray | None = None,
              c_moment: float = 0.25, **kw):
    """:func:`~mca_fem.mca.model.build_model` of a cut packing with its weights: ``wi`` the
    cell fractions, ``wm`` the mass fractions (the pair weights live in the state:
    :func:`cut_state`). ``kw``: build_model's other arguments."""
    from mca_fem.mca.model import build_model

    if not isinstance(packing, CutPacking):
        raise ValueError("cut_model takes the packing of fill_region(..., surface_fit='cut')")
    model = build_model(packing, materials, mid=mid, c_moment=c_moment, **kw)
    model.wi = np.array(packing.cell_fraction, float)
    model.wm = np.array(packing.mass_fraction, float)
    return model


def pair_weights(model, nbr: np.ndarray) -> np.ndarray:
    """The slots' pair weights (N*cap,) [-] of a cut model: the face fraction of each slot's
    pair (slots ``nbr`` (N*cap,), -1 free: weight 1)."""
    pk = model.packing
    n, cap = model.n, model.capacity
    w = np.ones(n * cap)
    used = np.flatnonzero(nbr >= 0)
    i = used // cap
    j = nbr[used].astype(np.int64)
    key = np.minimum(i, j) * n + np.maximum(i, j)
    b = np.asarray(pk.pairs, np.int64)
    bkey = b[:, 0] * n + b[:, 1]
    pos = np.searchsorted(bkey, key)
    ok = (pos < len(bkey)) & (bkey[np.minimum(pos, len(bkey) - 1)] == key)
    w[used[ok]] = pk.face_fraction[pos[ok]]
    return w


def cut_state(model):
    """The unstressed state of a cut model (:func:`~mca_fem.mca.state.initial_state`) with its
    pair weights in ``wp``."""
    from mca_fem.mca.state import hold_pair_weights, initial_state

    s = initial_state(model)
    hold_pair_weights(s)[:] = pair_weights(model, s.nbr)
    return s


def cut_time_step(model) -> float:
    """The stable step [s] of a cut model: the leapfrog limit of the kernels' own operator with
    the weights (:func:`mca_fem.mca.kernel_stiffness.fitted_time_step`), no safety factor."""
    from mca_fem.mca.kernel_stiffness import fitted_time_step, kernel_stiffness

    k = kernel_stiffness(model, pair_weights=pair_weights(model, cut_state(model).nbr))
    return fitted_time_step(model, k)


def cut_solver(model, dt: float | None = None, dt_crit: float | None = None, **kw):
    """An :class:`~mca_fem.mca.solver.MCASolver` of a cut model: its state with the pair
    weights, its stable step (:func:`cut_time_step` unless ``dt_crit`` is given). ``kw``: the
    solver's other arguments (safety, contacts, ...)."""
    from mca_fem.mca.solver import MCASolver

    if dt_crit is None:
        dt_crit = cut_time_step(model)
    return MCASolver(model, dt=dt, dt_crit=dt_crit, state=cut_state(model), **kw)


def solve_static(model, prescribed: np.ndarray, z_prescribed: np.ndarray
                 ) -> tuple[np.ndarray, float]:
    """Static equilibrium of a cut model (:func:`mca_fem.mca.analysis.solve_equilibrium`'s
    job with the weights): the kernels' stiffness with the pair weights, sparse LU (it need not
    be symmetric). ``prescribed`` (N,) bool: automata whose dofs (x, y, rotation) are held at
    ``z_prescribed`` (3N,) [m, m, rad; the dof order of kernel_stiffness]. Returns the solved
    dofs z (3N,) and the relative residual of the free rows [-]."""
    import scipy.sparse.linalg as spla

    from mca_fem.mca.kernel_stiffness import kernel_stiffness

    k = kernel_stiffness(model, pair_weights=pair_weights(model, cut_state(model).nbr))
    fixed = np.concatenate([np.repeat(prescribed, 2), prescribed])
    free = ~fixed
    kii = k[free][:, free].tocsc()
    rhs = -(k[free][:, fixed] @ z_prescribed[fixed])
    z = z_prescribed.copy()
    z[free] = spla.spsolve(kii, rhs)
    res = np.linalg.norm(kii @ z[free] - rhs) / max(np.linalg.norm(rhs), 1e-300)
    return z, float(res)
