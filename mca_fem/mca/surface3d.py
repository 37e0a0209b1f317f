"""Stress of 3D automata with missing neighbours: the fit of :mod:`mca_fem.mca.surface` in 3D.

The Love--Weber sum ``M = sum_j q_j A sym(t_j (x) n_j)`` of an automaton with fewer than N_c
sides in the sum (linked pairs and compressed contacts) is divided in :mod:`mca_fem.mca.kernels3d`
by the full cell volume V, which counts every missing side as a zero-traction face in its own
direction. Here the stress is the symmetric S whose tractions ``S n_j`` fit the tractions of the
sides present in least squares (weights q_j A): ``sym(S F) = M`` with the fabric
``F = sum_j q_j A n_j (x) n_j``. In the eigenframe of F (eigenvalues f_a, floored at
``KAPPA V`` as in 2D) ``S_ab = M_ab / ((f_a + f_b)/2)``; a complete star (F = V I) gives the
plain average back, and any subset of sides whose tractions come from one tensor gives that
tensor exactly.

Where it is used (docs/theory-mca.md, "Surface automata", 3D): the kernels of
:mod:`mca_fem.mca.kernels3d` do not call it (their J2 return, sigma_m, sigma_eq and the stress
criteria read the plain sum over V); :func:`surface_stress_3d` evaluates it on a solver's
current state (the VTU output and the analysis of a static state). :func:`fabric_stress_3d` is
allocation-free and inlinable, for a side pass that has F and M at hand.

Component order of the kernels: xx, yy, zz, yz, xz, xy [Pa].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mca_fem.mca import params as P
from mca_fem.mca.surface import KAPPA

#: Jacobi sweeps of the 3 x 3 eigen-decomposition (converges quadratically; 6-8 suffice)
_SWEEPS = 12


@njit(cache=True, inline="always")
def _rot(a, q, p, r):
    """One Jacobi rotation zeroing a[p, r] of the symmetric 3 x 3 ``a``; q accumulates the
    eigenvectors (columns)."""
    apr = a[p, r]
    if apr == 0.0:
        return
    theta = (a[r, r] - a[p, p]) / (2.0 * apr)
    t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
    c = 1.0 / math.sqrt(t * t + 1.0)
    s = t * c
    for k in range(3):  # a <- J^T a J, J the rotation in the (p, r) plane
        akp = a[k, p]
        akr = a[k, r]
        a[k, p] = c * akp - s * akr
        a[k, r] = s * akp + c * akr
    for k in range(3):
        apk = a[p, k]
        ark = a[r, k]
        a[p, k] = c * apk - s * ark
        a[r, k] = s * apk + c * ark
    for k in range(3):
        qkp = q[k, p]
        qkr = q[k, r]
        q[k, p] = c * qkp - s * qkr
        q[k, r] = s * qkp + c * qkr


@njit(cache=True)
def fabric_stress_3d(fxx: float, fyy: float, fzz: float, fyz: float, fxz: float, fxy: float,
                     mxx: float, myy: float, mzz: float, myz: float, mxz: float, mxy: float,
                     v: float) -> tuple[float, float, float, float, float, float]:
    """Stress (xx, yy, zz, yz, xz, xy) [Pa] solving ``sym(S F) = M`` (module docstring).

    Args:
        fxx..fxy: fabric ``sum_j q_j A n_j n_j`` of the sides in the sum [m^3].
        mxx..mxy: Love--Weber sum ``sym(sum_j q_j A t_j n_j)`` [Pa m^3].
        v: cell volume V [m^3]; F's eigenvalues are floored at ``KAPPA * v``.
    """
    a = np.empty((3, 3))
    q = np.zeros((3, 3))
    a[0, 0], a[1, 1], a[2, 2] = fxx, fyy, fzz
    a[1, 2] = a[2, 1] = fyz
    a[0, 2] = a[2, 0] = fxz
    a[0, 1] = a[1, 0] = fxy
    for k in range(3):
        q[k, k] = 1.0
    scale = abs(fxx) + abs(fyy) + abs(fzz)
    for _ in range(_SWEEPS):
        off = abs(a[0, 1]) + abs(a[0, 2]) + abs(a[1, 2])
        if off <= 1e-16 * scale:
            break
        _rot(a, q, 0, 1)
        _rot(a, q, 0, 2)
        _rot(a, q, 1, 2)
    floor = KAPPA * v
    f0 = max(a[0, 0], floor)
    f1 = max(a[1, 1], floor)
    f2 = max(a[2, 2], floor)
    m = np.empty((3, 3))
    m[0, 0], m[1, 1], m[2, 2] = mxx, myy, mzz
    m[1, 2] = m[2, 1] = myz
    m[0, 2] = m[2, 0] = mxz
    m[0, 1] = m[1, 0] = mxy
    f = (f0, f1, f2)
    b = np.empty((3, 3))  # M in the eigenframe, divided by the mean eigenvalues
    for p in range(3):
        for r in range(p, 3):
            acc = 0.0
            for k in range(3):
                for kk in range(3):
                    acc += q[k, p] * m[k, kk] * q[kk, r]
            b[p, r] = b[r, p] = 2.0 * acc / (f[p] + f[r])
    out = np.empty(6)  # back: S = Q b Q^T, kernels' order
    for c, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))):
        acc = 0.0
        for p in range(3):
            for r in range(3):
                acc += q[i, p] * b[p, r] * q[j, r]
        out[c] = acc
    return out[0], out[1], out[2], out[3], out[4], out[5]


@njit(parallel=True, cache=True)
def fitted_stress_3d(x, rad, vol, nbr, st, r0, cap, area, n_c, sig, out):
    """Fitted stress ``out (N, 6)`` [Pa] from the kernels' plain stress ``sig (N, 6)`` (the sum
    over V): automata with fewer than ``n_c`` sides in the sum (linked, compressed contacts)
    take :func:`fabric_stress_3d` of their sides' fabric and ``M = V sig``; the others are
    copied. x (N, 3) [m], rad, vol (N,), per-slot nbr, st, r0 (N*cap,), area the packing's
    contact area per side [m^2] (the kernels' ``area``)."""
    n = x.shape[0]
    for i in prange(n):
        k0 = i * cap
        linked = 0
        for k in range(k0, k0 + cap):
            if st[k] == P.LINKED:
                linked += 1
        if linked >= n_c:  # a complete star of linked sides: the kernels' stress
            for c in range(6):
                out[i, c] = sig[i, c]
            continue
        ri = rad[i]
        fxx = fyy = fzz = fyz = fxz = fxy = 0.0
        present = 0
        for k in range(k0, k0 + cap):
            s = st[k]
            if s == P.FREE:
                continue
            j = nbr[k]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            if s == P.CONTACT and r >= r0[k]:
                continue  # open contact: not in the stress sum
            present += 1
            rj = rad[j]
            wq = r * (0.5 if rj == ri else ri / (ri + rj)) * area
            nx, ny, nz = dx / r, dy / r, dz / r
            fxx += wq * nx * nx
            fyy += wq * ny * ny
            fzz += wq * nz * nz
            fyz += wq * ny * nz
            fxz += wq * nx * nz
            fxy += wq * nx * ny
        if present >= n_c:
            for c in range(6):
                out[i, c] = sig[i, c]
            continue
        v = vol[i]
        sxx, syy, szz, syz, sxz, sxy = fabric_stress_3d(
            fxx, fyy, fzz, fyz, fxz, fxy, v * sig[i, 0], v * sig[i, 1], v * sig[i, 2],
            v * sig[i, 3], v * sig[i, 4], v * sig[i, 5], v)
        out[i, 0] = sxx
        out[i, 1] = syy
        out[i, 2] = szz
        out[i, 3] = syz
        out[i, 4] = sxz
        out[i, 5] = sxy


def surface_stress_3d(solver) -> np.ndarray:
    """The fitted stress (N, 6) [Pa] (xx, yy, zz, yz, xz, xy) of a 3D solver's current state
    (module docstring): the kernels' stress for complete stars, the fit for the others. Uses
    the stress the kernels last wrote (``state.sig``; for a yielding automaton that is the
    stress after its return map)."""
    m, s = solver.model, solver.state
    if m.dim != 3:
        raise ValueError(f"surface_stress_3d needs a 3D model, got dim = {m.dim}")
    r0 = getattr(s, "r0", None)
    if r0 is None:  # a gathered results view (parallel_results.snapshot) holds no r0: a
        # contact's rest length is r_i + r_j (the kernels' r0 of a lattice pair)
        cap = m.capacity
        j = np.maximum(np.asarray(s.nbr), 0)
        r0 = np.repeat(m.rad, cap) + m.rad[j]
    out = np.empty((m.n, 6))
    fitted_stress_3d(np.ascontiguousarray(s.x, dtype=np.float64), m.rad, m.vol, s.nbr, s.st,
                     r0, m.capacity, m.packing.contact_area, m.packing.n_c,
                     np.ascontiguousarray(s.sig, dtype=np.float64), out)
    return out


def invariants(sig: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean stress and von Mises stress (N,) [Pa] of 3D stresses (N, 6) (kernels' order)."""
    xx, yy, zz, yz, xz, xy = np.asarray(sig, dtype=np.float64).T
    sm = (xx + yy + zz) / 3.0
    seq = np.sqrt(0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2)
                  + 3.0 * (xy ** 2 + yz ** 2 + xz ** 2))
    return sm, seq
