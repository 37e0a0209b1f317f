"""Scalar pieces of the MCA law shared by the 2D and 3D kernels (Numba, inlined).

Notation (``docs/theory-mca.md``): pair strain ``e = (r - r0)/r0``; automaton mean strain
``ebar = (1/N_c) sum_j e_ij``; per side the "shear part" of the normal pair stress
``g = 2G (e - e_pl)`` (``e_pl`` the plastic pair strain), so that the deviatoric pair stress is
``s = g - 2G (dim/3) ebar`` and the side's normal stress ``sigma = g + lam dim ebar``.
The J2 return moves part of each side's normal strain into ``e_pl`` and part of its shear
traction into the plastic shear ``g_pl`` (``tau/2G + g_pl`` is the side's total shear strain).
"""

from __future__ import annotations

import math

from numba import njit

from mca_fem.mca import params as P


@njit(cache=True, inline="always")
def contact_stress(mod: float, e: float, es: float) -> float:
    """Normal stress [Pa] of one side of an unlinked pair in contact at pair strain e < 0.

    The P-wave modulus ``mod`` = lam + 2G is reached after a compression ``es`` (C1 onset):
    ``-mod e^2 / (2 es)`` for -es < e < 0, then ``mod (e + es/2)``; es = 0 gives ``mod e``.
    No share of the automaton pressure: the force stays continuous where the contact opens.
    """
    if e > -es:
        return -mod * e * e / (2.0 * es)
    return mod * (e + 0.5 * es)


@njit(cache=True, inline="always")
def contact_energy(mod: float, e: float, es: float) -> float:
    """Energy of one contact side per unit area and reference length [Pa]: half of
    the integral of :func:`contact_stress` from 0 to e, so that a pair stores
    ``area r0 (E_i + E_j)`` and its force is ``area (sigma_i + sigma_j) / 2``."""
    if e > -es:
        return -mod * e * e * e / (12.0 * es)
    d = e + 0.5 * es
    return 0.25 * mod * d * d + mod * es * es / 48.0


@njit(cache=True, inline="always")
def von_mises(sxx: float, syy: float, szz: float, syz: float, sxz: float, sxy: float) -> float:
    """Von Mises equivalent stress [Pa] of a symmetric 3x3 stress (any units, same out)."""
    m = (sxx + syy + szz) / 3.0
    dx, dy, dz = sxx - m, syy - m, szz - m
    return math.sqrt(1.5 * (dx * dx + dy * dy + dz * dz + 2.0 * (syz * syz + sxz * sxz + sxy * sxy)))


@njit(cache=True, inline="always")
def strain_calibration(dim: int, nu: float) -> float:
    """Factor c of the equivalent pair strain ``c sqrt((e - dim/3 ebar)^2 + gamma^2)``.

    Chosen so that the pair along the axis of a bar in uniaxial stress (3D) or in in-plane
    uniaxial stress under plane strain (2D) reaches the value of the axial strain: 3D
    ``3 / (2 (1 + nu))``, 2D plane strain ``3 (1 - nu) / (2 - nu)``. The axial pair is the most
    strained one in that state, so the bar breaks when its axial strain reaches eps_crit.
    The plastic part of the total measure is isochoric (nu = 1/2), for which both forms give 1
    (:func:`plastic_weight`).
    """
    if dim == 3:
        return 3.0 / (2.0 * (1.0 + nu))
    return 3.0 * (1.0 - nu) / (2.0 - nu)


@njit(cache=True, inline="always")
def plastic_weight(cal: float) -> float:
    """Weight ``1/c - 1`` of the mean plastic normal pair strain in the total measure.

    The total equivalent pair strain is ``|c E + P|`` (E the elastic, P the plastic part of the
    pair's deviatoric strain (normal, shear); c = :func:`strain_calibration`, and 1 for the
    isochoric plastic part). With the total normal part ``d = e - (dim/3) ebar_pair`` = E_n +
    P_n it is ``c sqrt((d + (1/c - 1) P_n)^2 + |tau_bar/2G + P_s/c|^2)``, which adds exact zeros
    to the elastic measure while P = 0 (bit-identical decisions for elastic materials).
    """
    return 1.0 / cal - 1.0


@njit(cache=True, inline="always")
def pair_breaks(
    crit: int,
    a: float,
    b: float,
    dim: int,
    nu: float,
    G: float,
    e: float,
    ebar_pair: float,
    tau_norm: float,
    sigma_n: float,
    seq_pair: float,
    sm_pair: float,
) -> bool:
    """Whether a linked pair switches to unlinked.

    Args:
        crit: criterion code (``params.CRIT_*``); a, b: its parameters.
        e: pair strain [-]; ebar_pair: mean of the two automata's mean strains [-].
        tau_norm: magnitude of the pair's mean shear traction [Pa]; sigma_n: pair normal
            stress (mean of the sides) [Pa], tension positive.
        seq_pair, sm_pair: means over the two automata of sigma_eq and sigma_m [Pa].
    Every input is symmetric in the two automata, so both sides of a pair decide alike.
    The strain criteria here are those of an elastic pair (both measures agree); the kernels
    evaluate them inline, the total one with the pair's plastic strains (:func:`plastic_weight`).
    """
    if crit == P.CRIT_STRAIN or crit == P.CRIT_STRAIN_ELASTIC:
        if e <= 0.0:
            return False
        dev = e - dim / 3.0 * ebar_pair
        gam = tau_norm / (2.0 * G)
        return strain_calibration(dim, nu) * math.sqrt(dev * dev + gam * gam) > a
    if crit == P.CRIT_STRESS:
        return sigma_n > 0.0 and seq_pair > a
    if crit == P.CRIT_DRUCKER_PRAGER:
        ratio = b / a
        return 0.5 * (ratio + 1.0) * seq_pair + 1.5 * (ratio - 1.0) * sm_pair > b
    return False


@njit(cache=True, inline="always")
def return_factor(seq_rel: float, eps_p: float, sigma_y: float, H: float, G: float, kinematic: bool):
    """J2 radial return of a (relative) equivalent stress; returns (c, d_eps_p).

    The deviatoric (relative) stress is reduced by the fraction ``c = 3G d_eps_p / seq_rel`` with
    ``d_eps_p = f / (3G + H)``, f the excess over the current yield stress
    (``sigma_y + H eps_p`` isotropic, ``sigma_y`` kinematic). c = 0 when elastic.
    """
    if sigma_y <= 0.0 or seq_rel <= 0.0:
        return 0.0, 0.0
    yield_now = sigma_y if kinematic else sigma_y + H * eps_p
    f = seq_rel - yield_now
    if f <= 0.0:
        return 0.0, 0.0
    d_eps = f / (3.0 * G + H)
    return 3.0 * G * d_eps / seq_rel, d_eps
