"""Stress of automata with missing neighbours (free surfaces, crack faces, region edges).

The Love--Weber average ``sigma V = sum_j q_j A (t_j (x) n_j)`` (t_j the traction of side j) is
exact for a complete neighbour star, whose fabric ``F = sum_j q_j A n_j (x) n_j`` is ``V I``.
An automaton with missing neighbours keeps the same sum but divides by the full cell volume: the
missing sides count as faces of zero traction in *their own* directions, which a free surface
does not have (a flat hexagonal face misses the bonds at 60 and 120 deg, whose faces carry the
surface-parallel stress in the continuum). Its stress is then diluted: 17-25 % of the hoop
stress at the rim of a hole (docs/theory-mca.md, "Surface automata").

Here the stress of such an automaton is the symmetric tensor S whose tractions S n_j best fit
(least squares, weights q_j A) the tractions of the sides it has:
``min_S sum_j q_j A |S n_j - t_j|^2``, whose normal equations are ``sym(S F) = M`` with
``M = sym(sum_j q_j A t_j (x) n_j)`` (the Love--Weber sum itself). In the eigenframe of F this
is ``S_ab = M_ab / ((f_a + f_b)/2)``. A complete star gives back the Love--Weber stress; any
neighbour subset whose tractions come from one tensor gives that tensor exactly. Directions in
which the automaton has (almost) no side -- a chain, a corner automaton -- are not determined by
its tractions: the eigenvalues of F are floored at ``KAPPA * V``, i.e. such a direction counts
as a traction-free face as in the plain average.

Numba helpers, inlined into the side pass of :mod:`mca_fem.mca.kernels2d`. The 3D counterpart
(``sym(S F) = M`` in the eigenframe of the 3 x 3 fabric) is :mod:`mca_fem.mca.surface3d`.
"""

from __future__ import annotations

import math

from numba import njit

#: floor of the fabric's eigenvalues, fraction of the cell volume V (a complete star: 1)
KAPPA = 0.1


@njit(cache=True, inline="always")
def fabric_stress_2d(fxx: float, fyy: float, fxy: float, mxx: float, myy: float, mxy: float,
                     v: float) -> tuple[float, float, float]:
    """In-plane stress (sxx, syy, sxy) [Pa] solving ``sym(S F) = M`` (module docstring).

    Args:
        fxx, fyy, fxy: fabric ``sum_j q_j A n_j n_j`` of the sides present [m^2 per m in 2D].
        mxx, myy, mxy: Love--Weber sum ``sym(sum_j q_j A t_j n_j)`` [Pa m^2 per m].
        v: cell volume V [m^2 per m]; F's eigenvalues are floored at ``KAPPA * v``.
    """
    h = 0.5 * (fxx - fyy)
    rr = math.sqrt(h * h + fxy * fxy)
    mean = 0.5 * (fxx + fyy)
    if rr > 0.0:
        c2 = h / rr
        s2 = fxy / rr
    else:
        c2 = 1.0
        s2 = 0.0
    c = math.sqrt(max(0.0, 0.5 * (1.0 + c2)))  # eigenvector (c, s) of the larger eigenvalue
    s = math.sqrt(max(0.0, 0.5 * (1.0 - c2)))
    if s2 < 0.0:
        s = -s
    floor = KAPPA * v
    f1 = max(mean + rr, floor)
    f2 = max(mean - rr, floor)
    cc, ss, cs = c * c, s * s, c * s
    m11 = cc * mxx + ss * myy + 2.0 * cs * mxy
    m22 = ss * mxx + cc * myy - 2.0 * cs * mxy
    m12 = cs * (myy - mxx) + (cc - ss) * mxy
    a11 = m11 / f1
    a22 = m22 / f2
    a12 = 2.0 * m12 / (f1 + f2)
    sxx = cc * a11 + ss * a22 - 2.0 * cs * a12
    syy = ss * a11 + cc * a22 + 2.0 * cs * a12
    sxy = cs * (a11 - a22) + (cc - ss) * a12
    return sxx, syy, sxy


@njit(cache=True, inline="always")
def plane_strain_zz(sxx: float, syy: float, zoff: float, lam: float, g: float) -> float:
    """Out-of-plane stress [Pa] of an automaton whose in-plane stress is (sxx, syy): plane
    strain with the plastic offset ``zoff = -2G eps_p,zz`` [Pa] (volume-preserving flow):
    ``tr eps = (sxx + syy + zoff) / (2 (lam + G))``, ``szz = lam tr eps + zoff``. For a complete
    star it equals the kernels' ``lam dim ebar + zoff``; with missing neighbours it replaces the
    mean strain ebar, which counts missing sides as unstrained."""
    return lam * (sxx + syy + zoff) / (2.0 * (lam + g)) + zoff
