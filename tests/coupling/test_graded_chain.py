"""Why the far field steps at 0.7 (not 0.9) of its limit with element groups: the impulse
multi-rate method on a 1D P1 bar (lumped masses), the model problem of
:mod:`mca_fem.coupling.graded` without automata, stepped by the library's element-group schedule
(:func:`mca_fem.coupling.graded.impulse_step`) at the library's default far-field safety
(:data:`mca_fem.coupling.graded.COARSE_SAFETY`).

Bar: 400 fine elements (h = 1) then coarse elements (h = 4), either joined abruptly or through a
geometric grading (×1.2 per element); E = ρ = 1 (c = 1). Fine elements (h < 3.5) kick at δ, the
rest at Δ = k δ, every node drifts at δ. A smooth compression pulse (Gaussian, width 20) runs
from the coarse part into the fine part; after 300 time units it is inside the fine part, whose
step is far below its limit, so the plain energy ½ vᵀMv + ½ uᵀKu there measures what the
crossing did. Reference: the initial energy (the pulse's).

Measured: abrupt joint, far field at 0.9 of its limit, k = 8: +9.2 % (energy made at the joint:
the coarse element with one node on the fine clock is less stable than alone); at 0.7: +0.08 %;
graded joint at 0.9: +0.11 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.coupling import graded


def _bar(grading: float | None, h_fine: float = 1.0, h_coarse: float = 4.0, n_fine: int = 400,
         n_coarse: int = 200) -> np.ndarray:
    """Node coordinates (n,) of the bar: fine part x ≤ 0, coarse part beyond."""
    sizes = []
    if grading:
        h = h_fine
        while h < h_coarse:
            h = min(h_coarse, h * grading)
            sizes.append(h)
    right = np.cumsum(sizes + [h_coarse] * n_coarse)
    return np.concatenate([np.arange(-n_fine, 1) * h_fine, right])


def _energy_change(x: np.ndarray, k: int, coarse_safety: float, fine_below: float = 3.5,
                   end: float = 300.0) -> float:
    """Relative energy change of the pulse crossing from the coarse into the fine part."""
    L = np.diff(x)
    m = np.zeros(x.size)
    m[:-1] += 0.5 * L
    m[1:] += 0.5 * L
    stiff = 1.0 / L
    fine = L < fine_below

    def accel(u: np.ndarray, group: np.ndarray) -> np.ndarray:
        e = (u[1:] - u[:-1]) * stiff * group
        f = np.zeros(x.size)
        f[:-1] += e
        f[1:] -= e
        return f / m

    dt = coarse_safety * L[~fine].min()  # Δt_crit of a lumped 1D element: h / c
    d = dt / k
    assert d <= 0.9 * L[fine].min()
    v = -np.exp(-(((x - 150.0) / 20.0) ** 2))  # heading to −x
    u = np.concatenate([[0.0], np.cumsum(v[1:] * L)])  # strain = v / c: a left-going wave
    u -= u[-1]

    def energy() -> float:
        return 0.5 * float(np.sum(m * v * v)) + 0.5 * float(np.sum(stiff * np.diff(u) ** 2))

    e0 = energy()
    a_f, a_c, t = accel(u, fine), accel(u, ~fine), 0.0
    while t < end:
        a_c, a_f = graded.impulse_step(u, v, a_c, a_f, dt, k, lambda w: accel(w, ~fine),
                                       lambda w: accel(w, fine))
        t += dt
    return energy() / e0 - 1.0


@pytest.mark.parametrize("grading, safety, low, high", [
    (None, 0.9, 0.05, 1.0),     # abrupt joint at 0.9: energy made (measured +9.2 %)
    (None, graded.COARSE_SAFETY, -2e-3, 2e-3),  # the default 0.7 (measured +8.0e-4)
    (1.2, 0.9, -3e-3, 3e-3),    # a graded joint (measured +1.1e-3)
])
def test_far_field_safety_at_a_group_joint(grading, safety, low, high):
    change = _energy_change(_bar(grading), 8, safety)
    print(f"grading {grading}, far field at {safety}: energy change {change:+.3e}")
    assert low <= change <= high
