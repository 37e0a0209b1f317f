"""Mass weights of the overlap automata that keep the layer's mass and its moments.

The overlap automata's mass weight is ``wm_i = max(1 − α_h(x_i), ε)`` (:func:`mca_fem.coupling.
layer.compute_weights`): the floor ε keeps the automata on the layer's FE-side edge (where
1 − α = 0) massive enough to be tied to the FE, but it adds ε m_i of mass there that the
continuum also carries. A body moving at v0 then has a coupled mass M = ρ|Ω| + ΔM, and a
conversion that changes the number of floored automata changes the coupled kinetic energy by
½ ΔM v0²: a real change of the discrete system's energy and momentum (the energy book records
it correctly), caused by the weights.

:func:`floor_compensated` removes the floor's added mass and its first and second moments from
the overlap automata not on the floor, by the smallest relative change of their weights:

    Σ_i m_i δ_i p_k(x_i) = −Σ_i m_i (wm_i − w_i) p_k(x_i),  p_k ∈ {1, x, y, x², xy, y²}
    (3D: 1, x, y, z and the six products),  δ = D Aᵀ (A D Aᵀ)⁻¹ b,  D = diag(wm_i),

over the unfloored overlap automata (coordinates centred and scaled by their spread; the 6 or 10
constraints are one dense solve). The weighted automata then carry exactly the mass, centre of
mass and second moments of 1 − α_h sampled at their sites, so the coupled mass and inertia of a
rigid motion are those of the unfloored partition: on a conforming layout (FE nodes on the
automaton centres) ρ|Ω| and ρ ∫ x ⊗ x exactly (the FE's lumped masses at the nodes are the
automata's), on a non-conforming one up to the lattice's quadrature of 1 − α_h (docs/coupling.md,
"Conversion patch at the issue's tolerances").

The energy weights are not touched (no ghost force changes); a uniform translation carries no
inertial force, so the change only acts through accelerations (relative size of the change:
ε N_floored / N_overlap, ~1e-4).
"""

from __future__ import annotations

import numpy as np

__all__ = ["floor_compensated", "moment_basis"]


def moment_basis(x: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """The monomials up to degree 2 of the scaled coordinates (x − centre)/scale:
    (K, N) with K = 6 (2D) or 10 (3D); rows 1, the coordinates, then their products."""
    y = (np.asarray(x, float) - centre) / scale
    dim = y.shape[1]
    rows = [np.ones(y.shape[0])] + [y[:, a] for a in range(dim)]
    rows += [y[:, a] * y[:, b] for a in range(dim) for b in range(a, dim)]
    return np.array(rows)


def floor_compensated(wm: np.ndarray, w: np.ndarray, mass: np.ndarray, x0: np.ndarray,
                      overlap: np.ndarray) -> np.ndarray:
    """Mass weights (N,) with the floor's extra mass and moments taken from the other overlap
    automata (module text).

    Args:
        wm (N,): the floored mass weights (``max(w, floor)`` in the overlap).
        w (N,): the unfloored weights 1 − α_h(x_i).
        mass (N,): the automata's masses [kg; kg/m in 2D].
        x0 (N, dim): reference positions [m].
        overlap (N,) bool: automata inside the FE mesh.
    Returns:
        the compensated weights (a new array; ``wm`` itself when nothing is floored or too few
        automata are free to take the change, fewer than 4 per constraint).
    """
    wm = np.asarray(wm, float)
    extra = np.where(overlap, wm - w, 0.0)
    floored = extra > 0.0
    if not floored.any():
        return wm
    take = overlap & ~floored & (wm > 0.0)
    x = np.asarray(x0, float)
    idx = np.flatnonzero(take)
    centre = x[idx].mean(axis=0) if idx.size else np.zeros(x.shape[1])
    scale = float(np.abs(x[idx] - centre).max()) if idx.size else 1.0
    basis_take = moment_basis(x[idx], centre, scale)
    if idx.size < 4 * basis_take.shape[0]:
        return wm
    b = -(moment_basis(x[floored], centre, scale) * (mass[floored] * extra[floored])).sum(axis=1)
    a = basis_take * mass[idx]  # (K, n): the moments of a unit change of each weight
    d = wm[idx]
    lam = np.linalg.solve((a * d) @ a.T, b)
    out = wm.copy()
    out[idx] += d * (a.T @ lam)
    return out
