"""The coupled solver's per-step state check in one Numba pass (issue #17): instead of five
NumPy reductions (an einsum for |v|², its max, three ``isfinite(...).all()`` over x, v and the
FE velocity, each with its own temporary array), one loop that stops at the first non-finite
number. Measured per call on the Kalthoff–Winkler plate's coupled scene (3,237 automata,
5,508 FE dofs, one thread, load 8): 31 µs (NumPy) against docs/benchmarks.md's figure."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def max_speed2_finite(x: np.ndarray, v: np.ndarray, fe_v: np.ndarray) -> float:
    """max_i |v_i|² [m²/s²] over the automata, or −1.0 when a position x (N, dim) [m], an
    automaton velocity v (N, dim) [m/s] or an FE velocity fe_v (ndof,) [m/s] is not finite
    (NaN or ±inf). 0.0 without automata."""
    n, dim = v.shape
    best = 0.0
    for i in range(n):
        s = 0.0
        for c in range(dim):
            vc = v[i, c]
            s += vc * vc
            if not math.isfinite(x[i, c]):
                return -1.0
        if not math.isfinite(s):  # a NaN or inf component makes the sum non-finite
            return -1.0
        if s > best:
            best = s
    for j in range(fe_v.size):
        if not math.isfinite(fe_v[j]):
            return -1.0
    return best
