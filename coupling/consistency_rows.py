"""The rows of the consistent weights' system (2) (:mod:`.consistency`): the generalized
components it constrains, those it leaves out (the body's own surface), and how many of them
an assembly would touch, counted without forming its products.

Rows: the FE node components (through the slaving map Pᵀ: a slaved automaton's force and
torque / r onto the nodes of its cell) and the free automata's forces and torques / r, per
basis strain; left out are the body's surface nodes (exterior facets other than the zone
interface, and the cells of slaved automata that miss a neighbour outside the FE mesh) and
the free automata that are not deep inside the zone.

The count (:func:`touched_rows`). A row of (2) exists where the product Pᵀ B (B: the pairs'
and automata's columns per unit weight of the unknowns, :func:`.consistency.affine_columns`)
has an entry that is not zero; scipy's sparse product (``csr_matmat``) drops the entries whose
sum is exactly 0.0, so the count is a question of values, not of structure alone (an exact
zero: a lattice bond along x under the strain ε_xx has no shear and no torque, its y rows
are 0.0). :func:`touched_rows` forms every entry's sum as ``csr_matmat`` does, in the same
order (Pᵀ's row entries in storage order, 0 + Σ v · b) and tests it against 0, without
building B_pair's matrix, the products, their kept columns or the stacked system: the count
is exact (``tests/coupling/test_consistency_rows.py``: equal to the assembled system's rows
on the box, hole and main-job layers). A system found too tall by it is never assembled.

Shapes: automata N, pairs P, nd = dim + nrot rows per automaton; Pᵀ (n_gen, N·nd) CSR.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from mca_fem.mca import params as P

from .cells import barycentric

__all__ = ["auto_diagonal", "pair_ends", "touched_rows", "slaving_map", "surface_nodes",
           "deep_automata", "body_surface"]


def pair_ends(i: np.ndarray, j: np.ndarray, n_a: int) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """The pairs (P,) at each automaton: CSR (offsets (N+1,), pair (2P,), side (2P,): 0 where
    the automaton is the pair's i, 1 where it is its j)."""
    ends = np.concatenate([i, j])
    order = np.argsort(ends, kind="stable")
    off = np.zeros(n_a + 1, np.int64)
    np.cumsum(np.bincount(ends, minlength=n_a), out=off[1:])
    return off, order % i.size, order // i.size


@numba.njit(cache=True)
def auto_diagonal(off, pair, side, fi, fj, nd):  # pragma: no cover - compiled
    """B_auto's entries (N, nd) on each automaton's own rows and column: its pressure term
    summed over its pairs, +f_i where it is the pair's i (ascending pair), then −f_j where it
    is the pair's j, from the first term on (the order in which scipy's COO → CSR sums them
    when a row holds at most 16 entries: its row sort is then an insertion sort, stable;
    :func:`touched_rows`). Rows nd > dim (torques): 0."""
    n_a, dim = off.size - 1, fi.shape[1]
    out = np.zeros((n_a, nd))
    for a in range(n_a):
        for c in range(dim):
            x = 0.0
            for q in range(off[a], off[a + 1]):
                p = pair[q]
                v = fi[p, c] if side[q] == 0 else -fj[p, c]
                x = v if q == off[a] else x + v
            out[a, c] = x
    return out


@numba.njit(cache=True)
def _touched(pt_ptr, pt_idx, pt_val, rows, nd, end_off, end_pair, end_side, pi, pj, keep_p,
             pdata, diag, cross, keep_a, out):  # pragma: no cover - compiled
    """out[t]: row rows[t] of Pᵀ [B_pair, B_auto] has a kept entry ≠ 0 (csr_matmat's sums).
    Pᵀ's rows hold sorted indices, so an automaton's entries are contiguous: the sum of a pair
    column is final once both its automata's entries of the row are in, and the first final
    pair sum ≠ 0 decides the row (most rows); only a row without one gets B_auto's sums."""
    npair, n_a = keep_p.size, keep_a.size
    dim = cross.shape[2]
    sum_p, sum_a = np.zeros(npair), np.zeros(n_a)
    seen_p, seen_a = np.zeros(npair, np.bool_), np.zeros(n_a, np.bool_)
    list_p, list_a = np.empty(npair, np.int64), np.empty(n_a, np.int64)
    here = np.full(n_a, -1, np.int64)  # row stamp: the automaton has entries in the row
    done = np.full(n_a, -1, np.int64)  # row stamp: its entries are all in
    for t in range(rows.size):
        r = rows[t]
        for jj in range(pt_ptr[r], pt_ptr[r + 1]):
            here[pt_idx[jj] // nd] = t
        lp = 0
        hit = False
        jj = pt_ptr[r]
        while jj < pt_ptr[r + 1] and not hit:
            a = pt_idx[jj] // nd
            while jj < pt_ptr[r + 1] and pt_idx[jj] // nd == a:  # automaton a's entries
                c = pt_idx[jj] - a * nd
                v = pt_val[jj]
                for q in range(end_off[a], end_off[a + 1]):
                    p = end_pair[q]
                    if keep_p[p]:
                        sum_p[p] += v * pdata[p, end_side[q], c]
                        if not seen_p[p]:
                            seen_p[p] = True
                            list_p[lp] = p
                            lp += 1
                jj += 1
            done[a] = t
            for q in range(end_off[a], end_off[a + 1]):
                p = end_pair[q]
                b = pj[p] if end_side[q] == 0 else pi[p]  # the pair's other automaton
                if keep_p[p] and (here[b] != t or done[b] == t) and sum_p[p] != 0.0:
                    hit = True
                    break
        for q in range(lp):
            p = list_p[q]
            sum_p[p] = 0.0
            seen_p[p] = False
        if not hit:  # every pair sum is 0.0: B_auto's
            la = 0
            for jj in range(pt_ptr[r], pt_ptr[r + 1]):
                k = pt_idx[jj]
                v = pt_val[jj]
                a = k // nd
                c = k - a * nd
                if c >= dim:  # B_auto has no torque rows
                    continue
                if keep_a[a]:
                    sum_a[a] += v * diag[a, c]
                    if not seen_a[a]:
                        seen_a[a] = True
                        list_a[la] = a
                        la += 1
                for q in range(end_off[a], end_off[a + 1]):
                    p = end_pair[q]
                    b = pj[p] if end_side[q] == 0 else pi[p]
                    if keep_a[b]:
                        sum_a[b] += v * cross[p, end_side[q], c]
                        if not seen_a[b]:
                            seen_a[b] = True
                            list_a[la] = b
                            la += 1
            for q in range(la):
                col = list_a[q]
                hit = hit or sum_a[col] != 0.0
                sum_a[col] = 0.0
                seen_a[col] = False
        out[t] = hit


def touched_rows(PT: sp.csr_matrix, rows: np.ndarray, nd: int, pairs: tuple,
                 ends: tuple[np.ndarray, np.ndarray, np.ndarray], keep_p: np.ndarray,
                 pdata: np.ndarray, fi: np.ndarray, fj: np.ndarray, keep_a: np.ndarray,
                 Ba: sp.csr_matrix | None = None) -> np.ndarray:
    """Which of Pᵀ's ``rows`` (R,) have an entry that is not zero in the kept columns of
    Pᵀ B_pair (``keep_p`` (P,) bool) or of Pᵀ B_auto (``keep_a`` (N,) bool): bool (R,), as
    the rows of scipy's products (module docstring).

    Args:
        PT (n_gen, N·nd) CSR: the slaving map's transpose.
        pairs: (i, j, ...) of the pairs; ends: their :func:`pair_ends`.
        pdata (P, 2, nd): B_pair's column p (:func:`.consistency.affine_columns`): its entries
            on automaton i's rows (``[:, 0]``) and on j's (``[:, 1]``).
        fi, fj (P, dim): the pressure terms of i and j on pair p (B_auto's entries).
        Ba: B_auto (N·nd, N) CSR as scipy builds it, where its own-row sums are taken from
            (None: :func:`auto_diagonal`, which sums them in scipy's order when no automaton
            has more than 8 pairs, a row then holding at most 16 entries; else ``Ba`` is
            needed: its row sort is not stable beyond 16).
    """
    i, j = np.ascontiguousarray(pairs[0], np.int64), np.ascontiguousarray(pairs[1], np.int64)
    n_a, dim = keep_a.size, fi.shape[1]
    if Ba is None:
        if np.diff(ends[0]).max(initial=0) > 8:
            raise ValueError("touched_rows: an automaton has more than 8 pairs; pass Ba "
                             "(scipy's sums of its rows are then in an unstable order)")
        diag = auto_diagonal(ends[0], ends[1], ends[2], fi, fj, nd)
    else:
        diag = np.zeros((n_a, nd))
        own = np.repeat(np.arange(n_a), dim) * nd + np.tile(np.arange(dim), n_a)
        diag[:, :dim] = np.asarray(Ba[own, np.repeat(np.arange(n_a), dim)]).reshape(n_a, dim)
    cross = np.empty((i.size, 2, dim))  # on i's rows in column j: +f_j; on j's in column i: −f_i
    cross[:, 0], cross[:, 1] = fj, -fi
    if not PT.has_sorted_indices:  # (the kernel reads an automaton's entries as a block)
        raise ValueError("touched_rows: PT must hold sorted indices (a transposed CSR does)")
    out = np.zeros(rows.size, np.bool_)
    if rows.size:
        _touched(PT.indptr, PT.indices, PT.data, np.ascontiguousarray(rows, np.int64), nd,
                 *ends, i, j, np.ascontiguousarray(keep_p), np.ascontiguousarray(pdata), diag,
                 cross, np.ascontiguousarray(keep_a), out)
    return out


# --------------------------------------------------------------------------- the rows left out


def _outside(mesh, points: np.ndarray) -> np.ndarray:
    """Points (N, dim) [m] that no cell holds: bool (N,), ``locate_cells(mesh, points) < 0``
    exactly (a point is located in a cell iff some cell collides with it) without scoring
    the candidates; the count of dolfinx's tree, no tree built: :func:`.cells.candidate_cells`."""
    from .cells import candidate_cells

    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    pts = np.zeros((len(points), 3))
    pts[:, : points.shape[1]] = points
    off, _ = candidate_cells(mesh, pts, np.arange(imap.size_local + imap.num_ghosts,
                                                  dtype=np.int32), 0.0)
    return np.diff(off) == 0


def slaving_map(space, mesh, x0, overlap, cells, rscale) -> tuple[sp.csr_matrix, int, np.ndarray]:
    """Pᵀ-ready map (N·nd, n_gen) of the automata's forces and torques/r onto the generalized
    degrees of freedom: FE nodes · dim (slaved automata: N_I, ½ curl rows), then nd per free
    automaton. Returns (map, number of FE rows, free automata)."""
    n_a, dim = x0.shape
    nrot = 1 if dim == 2 else 3
    nd = dim + nrot
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    nfe = nnode * dim
    sl = np.flatnonzero(overlap)
    free = np.flatnonzero(~overlap)
    vals, grads = barycentric(mesh, cells[sl], x0[sl])
    nodes = space.dofmap.list[cells[sl]]  # (L, nv)
    nv = nodes.shape[1]
    a_rep = np.repeat(sl, nv)
    rows, cols, data = [], [], []
    for c in range(dim):
        rows.append(a_rep * nd + c)
        cols.append(nodes.ravel() * dim + c)
        data.append(vals.ravel())
    terms = [(0, 0, 1, 1.0), (0, 1, 0, -1.0)] if dim == 2 else [
        (0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 2, 0, 1.0), (1, 0, 2, -1.0),
        (2, 0, 1, 1.0), (2, 1, 0, -1.0)]
    for comp, jd, kd, sign in terms:  # ω_comp = ½ Σ sign ∂_j v_k; the torque row holds T / r
        rows.append(a_rep * nd + dim + comp)
        cols.append(nodes.ravel() * dim + kd)
        data.append(0.5 * sign * grads[:, :, jd].ravel() / rscale)
    fr = np.arange(free.size)
    for c in range(nd):
        rows.append(free * nd + c)
        cols.append(nfe + fr * nd + c)
        data.append(np.ones(free.size))
    Pm = sp.csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n_a * nd, nfe + free.size * nd))
    return Pm, nfe, free


def surface_nodes(space, mesh, alpha, tol: float = 1e-9) -> np.ndarray:
    """FE nodes (bool (n_nodes,)) on exterior facets of the FE mesh other than the zone
    interface (where every node of the facet has α = 0, to ``tol``): the body's own surface."""
    import dolfinx.mesh as dm

    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    facets = dm.exterior_facet_indices(mesh.topology)
    nnode = space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts
    out = np.zeros(nnode, bool)
    if facets.size == 0:
        return out
    # facet -> nodes through a cell: the dofs of the cell's vertices on the facet
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    mesh.topology.create_connectivity(tdim, tdim - 1)
    c2f = mesh.topology.connectivity(tdim, tdim - 1).array.reshape(-1, tdim + 1)
    cell = f2c.array[f2c.offsets[facets]]
    local = np.argmax(c2f[cell] == facets[:, None], axis=1)  # facet k is opposite vertex k
    dofs = space.dofmap.list[cell]  # (F, nv)
    keep = np.arange(tdim + 1)[None, :] != local[:, None]
    fn = dofs[keep].reshape(len(facets), tdim)
    interface = (alpha[fn] <= tol).all(axis=1)
    out[fn[~interface].ravel()] = True
    return out


def deep_automata(mca_model, mca_state) -> np.ndarray:
    """Automata (bool (N,)) with a full lattice neighbourhood whose neighbours have one too."""
    cap, n_c = mca_model.capacity, mca_model.packing.n_c
    st = mca_state.st.reshape(mca_model.n, cap)
    nbr = mca_state.nbr.reshape(mca_model.n, cap)
    linked = st == P.LINKED
    full = linked.sum(axis=1) >= n_c
    return full & np.where(linked, full[np.maximum(nbr, 0)], True).all(axis=1)


def body_surface(mesh, mca_model, mca_state, pairs) -> np.ndarray:
    """Automata (bool (N,)) on the body's own surface: a lattice neighbour is missing and its
    place lies outside the FE mesh (inside the mesh it is the layer's outer edge, where the
    continuum takes over; the zone itself is filled). The lattice directions are those of the
    bonds; a place counts as missing when no bond of the automaton points within 10° of it."""
    i, j = pairs[0], pairs[1]
    x0 = np.asarray(mca_model.x0)
    n_a, dim = x0.shape
    cap, n_c = mca_model.capacity, mca_model.packing.n_c
    st = mca_state.st.reshape(n_a, cap)
    incomplete = np.flatnonzero((st == P.LINKED).sum(axis=1) < n_c)
    out = np.zeros(n_a, bool)
    if incomplete.size == 0 or i.size == 0:
        return out
    bond = x0[j] - x0[i]
    blen = np.linalg.norm(bond, axis=1)
    length = float(np.median(blen))
    unit = bond / blen[:, None]
    both = np.vstack([unit, -unit])
    key = np.round(both * 8.0).astype(np.int64) + 8  # the lattice's bond directions, ±
    # one integer per rounded direction, in the rows' lexicographic order (np.unique over
    # rows, axis=0, took 61 ms a call on the main job's layer; this the same first rows)
    code = key @ (17 ** np.arange(dim - 1, -1, -1, dtype=np.int64))
    dirs = both[np.unique(code, return_index=True)[1]]
    # per incomplete automaton: which directions have a bond
    # (only the bonds of incomplete automata are looked at: the others' rows are not read)
    own = np.zeros((n_a, len(dirs)), bool)
    is_inc = np.zeros(n_a, bool)
    is_inc[incomplete] = True
    for side, sign in ((i, 1.0), (j, -1.0)):
        near = np.flatnonzero(is_inc[side])
        su = sign * unit[near]
        hit = np.argmax(su @ dirs.T, axis=1)
        ok = (su * dirs[hit]).sum(axis=1) > np.cos(np.radians(10.0))
        own[side[near[ok]], hit[ok]] = True
    a_idx, d_idx = np.nonzero(~own[incomplete])
    if a_idx.size == 0:
        return out
    a_idx = incomplete[a_idx]
    places = x0[a_idx] + length * dirs[d_idx]
    outside = _outside(mesh, places)
    out[a_idx[outside]] = True
    return out


