"""The 3D side pass (geometry and side rows) is compiled with LLVM fast-math flags
(``kernels3d.FASTMATH``: fused multiply-adds, reciprocals, reassociation). It must give the
IEEE-strict compile of the same Python source (the reference here) to round-off, forces
included, and its mean strain must stay that of ``mean_strain`` bit for bit (the forces after a
break use the latter).

The round-off scale: the slip of a side is the tangent part of a difference of nearly parallel
arm vectors (|slip| ~ 1e-5 r here), so a rounding of 1e-16 r moves the traction increment by
~1e-11 relative, and the mean strain (r - r0)/r0 ~ 1e-5 likewise. Measured here (relative to
the largest entry): tau 1.5e-11, sig 1.2e-11, ebar 2.0e-11, f 9.1e-12, trq 1.5e-12, mom
2.4e-16, nprev 3.1e-16.
"""

import numpy as np
from numba import njit

from mca_fem.bench.lattice import bench_model, excite
from mca_fem.mca import kernels3d as K
from mca_fem.mca.solver import MCASolver

SLOT = ("tau", "mom", "nprev", "gpl", "epl", "sig", "ebar", "f", "trq", "fclip", "st", "sig_m",
        "sig_eq", "w_friction", "w_plastic", "eps_p", "back")


def _state():
    solver = MCASolver(bench_model(3, 4))
    excite(solver)
    solver.step(20)
    return solver


def _passes(solver, geometry_chunk, sides_chunk):
    """One side pass (with the given chunk functions) and one force pass from copies of the
    solver's state; returns the arrays they wrote."""
    s, m = solver.state, solver.model
    cap, area, n_c = m.capacity, m.packing.contact_area, m.packing.n_c
    a = {k: getattr(s, k).copy() for k in SLOT}
    dq = np.empty((m.n, 5))
    K.dq_rows(np.arange(m.n), s.rot, s.rot_prev, dq)
    geo = np.empty((m.n * cap, 5))
    geometry_chunk(0, m.n, s.x, s.nbr, a["st"], s.r0, cap, n_c, a["ebar"], geo)
    sides_chunk(0, m.n, s.x, m.rad, m.vol, m.mid, m.mat, s.nbr, a["st"], s.r0, a["epl"],
                a["gpl"], a["tau"], a["mom"], a["nprev"], cap, area, a["ebar"], a["back"],
                a["eps_p"], a["sig"], a["sig_m"], a["sig_eq"], a["w_plastic"], a["w_friction"], dq,
                geo)
    K.pair_forces(s.x, m.rad, m.mid, m.mat, m.wi, s.nbr, s.mir, a["st"], s.r0, a["epl"],
                  a["gpl"], a["tau"], a["mom"], s.wp, cap, area, a["ebar"], a["sig_m"],
                  a["sig_eq"], a["f"], a["trq"], a["fclip"], True, s.heal, 1e-9)
    return a


def test_fastmath_side_pass_matches_strict_compile_to_round_off():
    solver = _state()
    fast = _passes(solver, K._geometry_chunk, K._sides_chunk)
    strict = _passes(solver, njit(K._geometry_chunk.py_func), njit(K._sides_chunk.py_func))
    tol = {"tau": 1.5e-10, "sig": 1.2e-10, "f": 9e-11, "trq": 1.5e-11, "mom": 2.5e-15,
           "ebar": 2e-10, "nprev": 3e-15}  # ~10x measured
    for name, t in tol.items():
        a, b = fast[name], strict[name]
        err = np.abs(a - b).max() / np.abs(b).max()
        assert err <= t, f"{name}: {err:.2e} > {t:.0e}"
    assert np.array_equal(fast["st"], strict["st"])


def test_side_pass_mean_strain_is_mean_strain_bit_for_bit():
    solver = _state()
    s, m = solver.state, solver.model
    solver.compute_forces()  # the side pass's ebar
    ref = np.empty(m.n)
    K.mean_strain(s.x, s.nbr, s.st, s.r0, m.capacity, m.packing.n_c, ref)
    assert np.abs(ref).max() > 1e-7  # the state is strained
    assert np.array_equal(s.ebar, ref)
