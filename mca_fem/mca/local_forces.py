"""Numba kernels of the forces after a step's breaks, recomputed only on the rows they change.

After the pair switches of a force pass (:func:`mca_fem.mca.kernels2d.apply_breaks`, 3D
:func:`mca_fem.mca.kernels3d.apply_breaks`) the solver needs the forces of the new state for
the next opening kick (``MCASolver._forces_after_breaks``). A switch changes the slot state
(st, r0, epl, gpl, tau, mom, heal) of both sides of its pair, so the mean strain ebar (and in
2D the surface weights aw) of the automata holding a switched slot, set A, and through the
partner's ebar, aw, epl, tau and mom of a side the force rows of A and of their neighbours, set
D (a row reads no other automaton's data: ``_forces_row``). Every other row's mean strain,
forces, torques and clipped force are those the full pass would recompute, bit for bit: the
same positions, slots and per-row arithmetic (the full pass runs without the fracture check, so
it writes no st, heal, sig_m or sig_eq). Its energy correction ``h^2/2 (|F|^2 - |F_pre|^2)/M``
is then exactly 0 on those rows (finite inverse masses), and so is its sum there.

:func:`break_rows` collects A and D from the marks (BREAKING, HEALING) before the breaks are
applied; :func:`forces_rows_2d` / :func:`mca_fem.mca.kernels3d.forces_rows` then redo, row by row with the
kernels' own inlined row code (``_ebar_row``, ``_forces_row``), the mean strain of A and the
forces of D, add the walls' and balls' stored forces of those rows (as ``s.f += fwall``,
``s.f += fball.sum(axis=1)``, same order) and book the energy correction of those rows into
w_broken, in the order of the NumPy expressions of the full pass.

Numba's cache of :func:`forces_rows_2d` is stamped with this file only: after a change of
kernels2d's row functions it holds the old code until this file changes or the cache is
cleared (tests/mca/test_local_forces.py compares it with the full pass).
"""

from __future__ import annotations

from numba import njit

from mca_fem.mca import kernels2d
from mca_fem.mca import params as P

BREAKING = 3  # kernels2d.BREAKING, kernels3d.BREAKING

# kernels2d's inlined row functions of mean_strain and pair_forces, the same code bit for bit.
# Taken by name: kernels2d (edited elsewhere this session) has no public aliases for them yet.
_ebar_row_2d = getattr(kernels2d, "_ebar_row")
_forces_row_2d = getattr(kernels2d, "_forces_row")

__all__ = ["break_rows", "forces_rows_2d", "rigid_and_book", "square_sum"]


@njit(cache=True)
def break_rows(st, nbr, cap, flag, rows):
    """The rows a step's switches change, before they are applied.

    st (N*cap,) int8 slot states with this pass's marks (BREAKING or HEALING, both sides of a
    pair), nbr (N*cap,) int32; flag (N,) uint8 all 0 (scratch, left all 0); rows (N,) int64
    receives A (the automata holding a marked slot, in row order) in ``rows[:na]`` and then
    their neighbours over every used slot not in A, ``rows[na:nd]``. Returns (na, nd)."""
    n = flag.shape[0]
    na = 0
    for k in range(n * cap):
        s = st[k]
        if s == BREAKING or s == P.HEALING:
            i = k // cap
            if flag[i] == 0:
                flag[i] = 1
                rows[na] = i
                na += 1
    nd = na
    for a in range(na):
        i = rows[a]
        for k in range(i * cap, (i + 1) * cap):
            if st[k] == P.FREE:
                continue
            j = nbr[k]
            if flag[j] == 0:
                flag[j] = 1
                rows[nd] = j
                nd += 1
    for a in range(nd):
        flag[rows[a]] = 0
    return na, nd


@njit(cache=True, inline="always")
def square_sum(a, i):
    """``(a**2).sum(axis=1)[i]`` of a (N, c) array, NumPy's order (left to right)."""
    acc = a[i, 0] * a[i, 0]
    for d in range(1, a.shape[1]):
        acc += a[i, d] * a[i, d]
    return acc


@njit(cache=True, inline="always")
def rigid_and_book(i, f, t2, fpre, tpre, walls, fwall, twall, balls, fball, inv_m, inv_j,
                    constrained, hh, w_broken):
    """Row i's tail of the full pass: ``f += fwall``, ``trq += twall`` (walls), ``f +=
    fball.sum(axis=1)`` (balls), then ``w_broken += where(constrained, 0, hh * da)`` with
    ``da = (|f|^2 - fpre) inv_m + (|trq|^2 - tpre) inv_j`` (t2: trq as (N, n_rot))."""
    dim = f.shape[1]
    if walls:
        for d in range(dim):
            f[i, d] += fwall[i, d]
        for d in range(t2.shape[1]):
            t2[i, d] += twall[i, d]
    if balls:
        for d in range(dim):
            acc = fball[i, 0, d]
            for b in range(1, fball.shape[1]):
                acc += fball[i, b, d]
            f[i, d] += acc
    da = (square_sum(f, i) - fpre) * inv_m[i]
    da += (square_sum(t2, i) - tpre) * inv_j[i]
    w_broken[i] += 0.0 if constrained[i] else hh * da


@njit(cache=True)
def forces_rows_2d(rows, na, nd, x, x0, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom,
                   wp, cap, area, n_c, ebar, sig_m, sig_eq, f, trq, fclip, heal, aw, walls,
                   fwall, twall, balls, fball, inv_m, inv_j, constrained, hh, w_broken):
    """2D: ebar (and aw) of ``rows[:na]`` (A) as :func:`kernels2d.mean_strain`, then f (N,2),
    trq (N,), fclip (N,2) of ``rows[:nd]`` (D) as :func:`kernels2d.pair_forces` without the
    check, their stored wall (fwall (N,2), twall (N,)) and ball (fball (N,B,2)) forces when
    ``walls`` / ``balls``, and their energy correction ``hh (|F|^2 - |F_pre|^2)/M`` into
    w_broken (N,) [J/m] (hh = dt^2/8 [s^2]; none on a ``constrained`` automaton). x0: the
    mean strain's weight points (empty (0,2) with aw (0,): the plain mean strain)."""
    for a in range(na):
        i = rows[a]
        ebar[i] = _ebar_row_2d(i, x, x0, nbr, st, r0, cap, n_c, aw)
    t2 = trq.reshape((trq.shape[0], 1))
    tw = twall.reshape((twall.shape[0], 1))
    for a in range(nd):
        i = rows[a]
        fpre = square_sum(f, i)
        tpre = trq[i] * trq[i]
        _forces_row_2d(i, x, rad, mid, mat, wi, nbr, mir, st, r0, epl, gpl, tau, mom, wp, cap,
                       area, ebar, sig_m, sig_eq, f, trq, fclip, False, heal, 0.0, aw)
        rigid_and_book(i, f, t2, fpre, tpre, walls, fwall, tw, balls, fball, inv_m, inv_j,
                        constrained, hh, w_broken)
