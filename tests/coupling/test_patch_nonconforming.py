"""Patch test across a non-conforming handshake layer (issue #5): the ghost forces of a uniform
strain when the layer lies on an unstructured gmsh mesh, FE size h = 2.5 d in zone and layer
(gmsh size; the layer's mean longest edge is 2.8 d), d = 2r the automaton diameter.

Configurations (``nonconforming_helpers``: the pieces of ``build_coupled``, glass, plane
strain, r = 0.25 mm, layer 5 d wide):

* 'box': 30 x 20 mm plate, MCA zone a 9.8 x 7.1 mm box whose edges lie off the lattice's rows
  and columns, the handshake ring around it (a linear ramp with kinks at the ring's corners);
* 'hole': 30 x 30 mm plate with a 6 mm hole, MCA zone the ring 3 < ρ < 6.5 mm, the handshake
  ring around it (a radial ramp: its kinks cannot lie on lattice rows).

Ghost force: a uniform strain (xx, yy, shear, mixed; amplitude 1e-7) imposed on every FE node
and automaton; the largest net generalized force on an FE node (−K u plus the slaved automata's
forces and torques carried by Nᵀ, Rᵀ) or on a free automaton of the zone (force, torque / r),
odd part (F(ε) − F(−ε))/2, which removes the law's O(ε²) terms. Left out: FE nodes on the
plate's outer edges and zone automata within one ring of the hole's surface (an affine state is
not an equilibrium there). Scale: E ε A, the force of one pair side at that strain (A = S0 =
2r/√3 per unit thickness, the contact area).

Target (issue #5): ≤ 1e-3 with a quadrature-consistent weighting. Measured with the consistent
rule (:mod:`mca_fem.coupling.consistency`): ≤ 9e-7 (its solve stops at 1e-6; the kernels'
round-off at ε = 1e-7 is ~2e-7), asserted ≤ 1e-5. Beside it, measured and printed: midpoint
weights 0.07–0.24 (asserted > 1e-2, the reason for the rule), exact bond means ('segment')
0.08–0.26. Validation: the coupled stiffness stays positive definite with the consistent
weights (some below 0), and a sweep over h/d = 1 … 4 and layer widths 5 d, 10 d.
"""

from __future__ import annotations

import numpy as np
import pytest

from nonconforming_helpers import AMP, GLASS, STRAINS, affine_state, build, couple, ghost

RULES = ("midpoint", "segment", "consistent")


@pytest.fixture(scope="module")
def figures():
    """({kind: {rule: {case: (FE ghost, MCA ghost)}}}, {(kind, rule): LayerWeights},
    {kind: slot neighbours (N·cap,)})."""
    out, weights, nbrs = {}, {}, {}
    for kind in ("box", "hole"):
        cfg = build(kind)
        out[kind] = {"h_over_d": cfg.h_over_d}
        nbrs[kind] = cfg.mca.state.nbr.copy()
        for rule in RULES:
            w, lm = couple(cfg, rule)
            out[kind][rule] = {case: ghost(cfg, w, lm, case) for case in STRAINS}
            weights[kind, rule] = w
    return out, weights, nbrs


@pytest.mark.parametrize("kind", ["box", "hole"])
@pytest.mark.parametrize("case", sorted(STRAINS))
def test_ghost_forces_nonconforming(figures, kind, case):
    table, weights, _ = figures
    row = {rule: table[kind][rule][case] for rule in RULES}
    print(f"{kind} (mean longest edge {table[kind]['h_over_d']:.2f} d), {case}: ghost FE/MCA "
          + ", ".join(f"{r} {a:.2e}/{b:.2e}" for r, (a, b) in row.items()) + " of E eps A")
    assert weights[kind, "consistent"].report.applied
    assert max(row["consistent"]) <= 1e-5
    assert max(row["midpoint"]) > 1e-2


def test_uniform_strain_energy_is_counted_once():
    """With no ghost force the stored energy of a uniform strain is ½ Σ f·u over the outer
    edges only, i.e. W(ε) |Ω| (box: the zone is inside the plate): the energy weights are a
    partition of unity in the integrated sense. Measured: consistent ≤ 3e-8, midpoint
    −0.6…−1.5e-3; asserted ≤ 1e-6 and > 1e-4."""
    cfg = build("box")
    mu, lam = cfg.fe.model.lame()
    area = 0.03 * 0.02
    err = {}
    for rule in ("midpoint", "consistent"):
        couple(cfg, rule)
        for case, g in STRAINS.items():
            grad = AMP * np.array(g, float)
            affine_state(cfg, grad)
            u = cfg.fe.state.u.x.petsc_vec
            ku = u.duplicate()
            cfg.fe.K.mult(u, ku)
            energy = 0.5 * u.dot(ku) + cfg.mca.stored_energy()
            w = 0.5 * lam * np.trace(grad) ** 2 + mu * (grad * grad).sum()
            err[rule, case] = energy / (w * area) - 1.0
    print("E / (W |Omega|) - 1: " + ", ".join(f"{r} {c} {v:+.1e}" for (r, c), v in err.items()))
    assert max(abs(v) for (r, _), v in err.items() if r == "consistent") <= 1e-6
    assert min(abs(v) for (r, _), v in err.items() if r == "midpoint") > 1e-4


def test_weights_kept_where_the_design_needs_them(figures):
    """The consistent rule changes only the layer's energy weights: the mass weights
    1 − α_h(x_i) (floored in the overlap), α, and the zone's own pairs and automata (w = 1)
    are the midpoint rule's."""
    _, weights, nbrs = figures
    for kind in ("box", "hole"):
        mid, con = weights[kind, "midpoint"], weights[kind, "consistent"]
        nbr = nbrs[kind]
        n = con.overlap.size
        owner = np.repeat(np.arange(n), nbr.size // n)
        both_free = (nbr >= 0) & ~con.overlap[owner] & ~con.overlap[np.maximum(nbr, 0)]
        assert np.array_equal(mid.wm, con.wm) and np.array_equal(mid.alpha, con.alpha)
        assert np.array_equal(con.wp[both_free], mid.wp[both_free])
        assert np.all(con.wi[~con.overlap] == 1.0)
        assert np.all(con.wp[both_free] == 1.0)
        rep = con.report
        print(f"{kind}: consistent weights {rep.w_min:+.3f} … {rep.w_max:.3f}, change "
              f"{rep.change_rms:.3f} rms ({rep.change_max:.3f} max), {rep.rows} rows, "
              f"{rep.unknowns} unknowns, ghost {rep.ghost_before:.2e} -> {rep.ghost_after:.1e}")


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_model_matches_the_kernels(dim):
    """The linearised columns of (1) (:func:`affine_columns`) against the MCA kernels' forces
    and torques for random pair and pressure weights (odd part at ε = 1e-7). Reference: the
    kernels; tolerance 1e-6 of the largest force (measured 1.2e-8 in 2D, 8e-9 in 3D: the
    kernels' round-off at that strain)."""
    from mca_fem.coupling.consistency import affine_columns, linked_pairs
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.solver import MCASolver
    from mca_fem.mca.state import hold_pair_weights

    rng = np.random.default_rng(5)
    r = 2.5e-4
    hi = np.full(dim, 12 * r if dim == 2 else 6 * r)
    kind = "hex" if dim == 2 else "fcc"
    mca = MCASolver(build_model(fill_region(kind, r, box(np.zeros(dim), hi), np.zeros(dim), hi),
                                GLASS))
    m, s = mca.model, mca.state
    pairs = linked_pairs(m, s)
    w_pair = rng.uniform(0.2, 1.0, pairs[0].size)
    hold_pair_weights(s)  # a 3D state holds wp only once weighted (mca.state)
    s.wp[pairs[2]] = w_pair
    s.wp[pairs[3]] = w_pair
    m.wi = rng.uniform(0.2, 1.0, m.n)
    mca.refresh_weights()
    ref = {n: getattr(s, n).copy() for n in ("tau", "mom", "nprev")}
    g = rng.normal(size=(dim, dim))
    grad = AMP * (g + g.T) / np.abs(g + g.T).max()

    def kernel(sign):
        for n, v in ref.items():
            getattr(s, n)[:] = v
        s.x[:] = m.x0 + m.x0 @ (sign * grad).T
        mca._forces()
        trq = s.trq.reshape(m.n, -1) / r
        return np.column_stack([s.f, trq])

    want = 0.5 * (kernel(1.0) - kernel(-1.0))
    Bp, Ba = affine_columns(m, pairs, grad)
    got = (Bp @ w_pair + Ba @ m.wi).reshape(m.n, -1)
    err = np.abs(got - want).max() / np.abs(want).max()
    print(f"{dim}D: linear model vs kernels {err:.1e} of the largest force")
    assert err <= 1e-6


def test_segment_mean_is_exact():
    """The bond mean of a P1 field (:func:`segment_mean`): a globally linear field gives its
    midpoint value; segments along mesh edges give the mean of the two nodal values (no piece
    counted twice); other bonds agree with 20,000-point sampling inside the mesh. Tolerance
    1e-12 and 1e-7 (the sampling's error)."""
    from mca_fem.coupling.segment import segment_mean
    from mca_fem.coupling.layer import interpolate_p1, locate_cells

    cfg = build("hole")
    space, mesh = cfg.fe.model.alpha.function_space, cfg.fe.model.mesh
    X = space.tabulate_dof_coordinates()[:, :2]
    alpha = cfg.zone.nodal_alpha(cfg.fe.model)
    x0 = np.asarray(cfg.mca.model.x0)
    inside = locate_cells(mesh, x0) >= 0
    rng = np.random.default_rng(1)
    a = x0[inside][rng.choice(inside.sum(), 300)]
    b = a + 5e-4 * np.column_stack([np.cos(t := rng.uniform(0, 2 * np.pi, 300)), np.sin(t)])
    tt = (np.arange(20_000) + 0.5) / 20_000
    probe = (a[:, None] + tt[None, ::100, None] * (b - a)[:, None]).reshape(-1, 2)
    keep = (locate_cells(mesh, probe) >= 0).reshape(len(a), -1).all(axis=1)  # inside the mesh
    a, b = a[keep], b[keep]
    linear = 3.0 + X @ np.array([200.0, -50.0])
    mid = 0.5 * (a + b)
    err_lin = np.abs(segment_mean(space, mesh, linear, a, b) - (3.0 + mid @ [200.0, -50.0]))
    assert err_lin.max() <= 1e-12
    edges = space.dofmap.list[:40][:, :2]
    along = segment_mean(space, mesh, alpha, X[edges[:, 0]], X[edges[:, 1]])
    assert np.abs(along - alpha[edges].mean(axis=1)).max() <= 1e-12
    exact = segment_mean(space, mesh, alpha, a[:50], b[:50])
    for k, value in enumerate(exact):
        pts = a[k] + tt[:, None] * (b[k] - a[k])
        sampled = interpolate_p1(space, mesh, locate_cells(mesh, pts), pts, alpha).mean()
        assert abs(value - sampled) <= 1e-7


def test_conforming_strip_keeps_the_midpoint_weights():
    """On the conforming strip (h = d) the rows outnumber the unknowns: the consistent rule is
    not applied and returns the midpoint weights exactly, so the conforming patch test
    (test_patch_coupled.py, ghost ≤ 1e-6 with the in-column balance) is unchanged."""
    from coupled_helpers import coupled_strip
    from test_patch_coupled import LAYOUT

    from mca_fem.coupling.layer import compute_weights

    cs = coupled_strip(LAYOUT)
    fe, mca = cs.fe, cs.mca
    mid = compute_weights(fe.model, mca.model, mca.state, LAYOUT.zone(), pair_rule="midpoint")
    con = compute_weights(fe.model, mca.model, mca.state, LAYOUT.zone(), pair_rule="consistent")
    assert not con.report.applied and con.report.rows > con.report.unknowns
    assert np.array_equal(mid.wp, con.wp) and np.array_equal(mid.wi, con.wi)


@pytest.mark.validation
@pytest.mark.parametrize("kind", ["box", "hole"])
def test_coupled_stiffness_stays_positive_definite(kind):
    """The consistent weights go below 0 on the outermost automata (where the FE carries the
    energy): the coupled stiffness on the system's own degrees of freedom must still have only
    the 3 rigid modes at 0 and the rest > 0. Reference: the midpoint weights' spectrum; the
    lowest non-rigid eigenvalue within 1 % of it (measured 0.06 %)."""
    from nonconforming_helpers import generalized_stiffness

    cfg = build(kind)
    low = {}
    for rule in ("midpoint", "consistent"):
        w, _ = couple(cfg, rule)
        ev = np.linalg.eigvalsh(generalized_stiffness(cfg, w))
        ev /= np.abs(ev).max()
        assert np.all(np.abs(ev[:3]) < 1e-10) and ev[3] > 0
        low[rule] = ev[3]
    print(f"{kind}: lowest non-rigid eigenvalue / largest: midpoint {low['midpoint']:.5e}, "
          f"consistent {low['consistent']:.5e} (weights down to {w.report.w_min:+.3f})")
    assert low["consistent"] == pytest.approx(low["midpoint"], rel=0.01)


@pytest.mark.validation
def test_ghost_sweep_h_over_d_and_width():
    """Midpoint against consistent weights for h/d = 1, 2, 2.5, 4 and layers 5 d and 10 d wide
    (largest ghost over the four strains, FE and automata). The consistent rule applies from
    h/d = 2 on and reaches ≤ 1e-4 there (measured ≤ 1e-5: the solve's stop); at h/d = 1 (rows
    outnumber the unknowns) it keeps the midpoint weights. Midpoint figures fall as 1/width."""
    lines = []
    for kind in ("box", "hole"):
        for h_over_d in (1.0, 2.0, 2.5, 4.0):
            for layer_d in (5.0, 10.0):
                cfg = build(kind, h_over_d=h_over_d, layer_d=layer_d)
                worst = {}
                for rule in ("midpoint", "consistent"):
                    w, lm = couple(cfg, rule)
                    worst[rule] = max(max(ghost(cfg, w, lm, c)) for c in STRAINS)
                rep = w.report
                lines.append(f"{kind:4s} h/d {h_over_d:3.1f} (edge {cfg.h_over_d:.2f}) "
                             f"W {layer_d:2.0f}d: midpoint {worst['midpoint']:.2e}, consistent "
                             f"{worst['consistent']:.2e} (applied {rep.applied}, change "
                             f"{rep.change_rms:.3f} rms, w >= {rep.w_min:+.2f})")
                if h_over_d >= 2.0:
                    assert rep.applied and worst["consistent"] <= 1e-4
                else:
                    assert not rep.applied
                    assert worst["consistent"] == pytest.approx(worst["midpoint"], rel=1e-9)
    print("\n" + "\n".join(lines))
