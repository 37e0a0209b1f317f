"""Patch test across a non-conforming handshake layer in 3D (issue #5): the ghost forces of a
uniform strain with tetrahedra in the layer, gmsh size h = 2.5 d in zone and layer (the layer
cells' mean longest edge is 3.7 d), d = 2r, and the quadrature-consistent weights
(:mod:`mca_fem.coupling.consistency`, solved by sparse Cholesky in 3D).

Configuration (``nonconforming_helpers.build_3d``: the pieces of ``build_coupled``): a glass
cube of 12 mm (FE size 3 mm far away), the MCA zone a 2.3 x 2.6 x 2.3 mm box whose faces lie
off the FCC lattice's planes, the handshake box ring around it 5 d wide, r = 0.25 mm; 4,620
automata, 958 FE nodes.

Ghost force: a uniform strain (the six unit strains, amplitude 1e-7) on every FE node and
automaton; the largest net generalized force on an FE node (−K u plus the slaved automata's
forces and torques carried by Nᵀ, Rᵀ) or on a free automaton of the zone (force, torque / r),
odd part (F(ε) − F(−ε))/2. Left out: FE nodes on the cube's faces. Scale: E ε A, the force of
one pair side at that strain (A = √2 r², FCC).

Reference 0; target (issue #5) ≤ 1e-3 with a quadrature-consistent weighting. Measured with
the consistent rule: ≤ 1.0e-6 on the FE nodes, ≤ 1e-7 on the automata (the solve stops at
1e-6), asserted ≤ 1e-5; weights −0.24 … 1.02 (asserted ≥ −1), change 2.9 % rms. Beside it, the
midpoint weights: 0.26–0.65 on the FE nodes (asserted > 1e-2: why the rule is needed).
Uniform-strain energy: W(ε)|Ω| to ≤ 1e-6 with the consistent weights. Validation: the coupled
stiffness stays positive definite; a sweep over h and the layer width.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from nonconforming_helpers import (AMP, STRAINS_3D, affine_state, build_3d, couple,
                                   ghost_3d)

RULES = ("midpoint", "consistent")
SIDE = 0.012  # the cube [m]


def _energy_error(cfg, grad: np.ndarray) -> float:
    """Stored energy of the uniform strain ``grad`` (both regions) / (W(ε) |Ω|) − 1."""
    mu, lam = cfg.fe.model.lame()
    affine_state(cfg, grad)
    u = cfg.fe.state.u.x.petsc_vec
    ku = u.duplicate()
    cfg.fe.K.mult(u, ku)
    energy = 0.5 * u.dot(ku) + cfg.mca.stored_energy()
    w = 0.5 * lam * np.trace(grad) ** 2 + mu * (grad * grad).sum()
    return energy / (w * SIDE**3) - 1.0


@pytest.fixture(scope="module")
def figures():
    """{rule: {"ghost": {case: (FE, MCA)}, "energy": {case: error}, "weights": LayerWeights,
    "seconds": time of compute_weights + apply}}, and the configuration."""
    cfg = build_3d()
    out = {}
    for rule in RULES:
        t = time.perf_counter()
        w, lm = couple(cfg, rule)
        seconds = time.perf_counter() - t
        out[rule] = {"ghost": {c: ghost_3d(cfg, w, lm, c) for c in STRAINS_3D},
                     "energy": {c: _energy_error(cfg, AMP * g) for c, g in STRAINS_3D.items()},
                     "weights": w, "seconds": seconds}
    return out, cfg


@pytest.mark.parametrize("case", list(STRAINS_3D))
def test_ghost_forces_nonconforming_3d(figures, case):
    table, cfg = figures
    row = {rule: table[rule]["ghost"][case] for rule in RULES}
    print(f"3D box (mean longest edge {cfg.h_over_d:.2f} d), {case}: ghost FE/MCA "
          + ", ".join(f"{r} {a:.2e}/{b:.2e}" for r, (a, b) in row.items()) + " of E eps A")
    assert table["consistent"]["weights"].report.applied
    assert max(row["consistent"]) <= 1e-5
    assert max(row["midpoint"]) > 1e-2


def test_consistent_weights_3d_stay_in_range(figures):
    """The correction is small and bounded: weights ≥ −1 (measured −0.24 … 1.02), change
    2.9 % rms; the mass weights, α and the zone's own weights (1) are the midpoint rule's."""
    table, cfg = figures
    mid, con = table["midpoint"]["weights"], table["consistent"]["weights"]
    rep = con.report
    print(f"3D: consistent weights {rep.w_min:+.3f} … {rep.w_max:.3f}, change "
          f"{rep.change_rms:.4f} rms ({rep.change_max:.3f} max), {rep.rows} rows, "
          f"{rep.unknowns} unknowns, linearised ghost {rep.ghost_before:.2e} -> "
          f"{rep.ghost_after:.1e}; weights in {table['consistent']['seconds']:.1f} s "
          f"(midpoint {table['midpoint']['seconds']:.1f} s)")
    assert rep.applied and rep.w_min >= -1.0 and rep.change_rms <= 0.1
    nbr = cfg.mca.state.nbr
    n = con.overlap.size
    owner = np.repeat(np.arange(n), nbr.size // n)
    both_free = (nbr >= 0) & ~con.overlap[owner] & ~con.overlap[np.maximum(nbr, 0)]
    assert np.array_equal(mid.wm, con.wm) and np.array_equal(mid.alpha, con.alpha)
    assert np.all(con.wp[both_free] == 1.0) and np.all(con.wi[~con.overlap] == 1.0)


def test_uniform_strain_energy_is_counted_once_3d(figures):
    """With no ghost force the stored energy of a uniform strain is W(ε) |Ω| (the zone lies
    inside the cube). Tolerance 1e-6 with the consistent weights; the midpoint weights miss it
    by more than 1e-5 (printed)."""
    table, _ = figures
    err = {(r, c): v for r in RULES for c, v in table[r]["energy"].items()}
    print("3D E / (W |Omega|) - 1: " + ", ".join(f"{r} {c} {v:+.1e}"
                                                 for (r, c), v in err.items()))
    assert max(abs(v) for (r, _), v in err.items() if r == "consistent") <= 1e-6
    assert max(abs(v) for (r, _), v in err.items() if r == "midpoint") > 1e-5


@pytest.mark.validation
def test_coupled_stiffness_3d_stays_positive_definite():
    """The coupled stiffness on the system's own degrees of freedom (FE node components, free
    automata's translations and rotations · r) with the consistent weights: 6 rigid modes at 0,
    the rest > 0; the lowest non-rigid eigenvalue within 1 % of the midpoint weights'."""
    from nonconforming_helpers import generalized_stiffness

    cfg = build_3d()
    low = {}
    for rule in RULES:
        w, _ = couple(cfg, rule)
        ev = np.linalg.eigvalsh(generalized_stiffness(cfg, w))
        ev /= np.abs(ev).max()
        assert np.all(np.abs(ev[:6]) < 1e-10) and ev[6] > 0
        low[rule] = ev[6]
    print(f"3D: lowest non-rigid eigenvalue / largest: midpoint {low['midpoint']:.5e}, "
          f"consistent {low['consistent']:.5e} (weights down to {w.report.w_min:+.3f})")
    assert low["consistent"] == pytest.approx(low["midpoint"], rel=0.01)


@pytest.mark.validation
@pytest.mark.parametrize("h_over_d, layer_d, side", [(2.0, 5.0, 0.012), (3.0, 5.0, 0.012),
                                                     (2.5, 8.0, 0.016)])
def test_ghost_sweep_3d(h_over_d, layer_d, side):
    """Midpoint against consistent weights at other FE sizes and a wider layer (largest ghost
    over the six strains, FE and automata). Where applied (h ≥ 2d) the consistent rule reaches
    ≤ 1e-4 (measured: 2.2e-5 at h = 2d, where nearly dependent rows slow the iterated solve;
    ≤ 1e-6 at 2.5d and 3d, and at 2.5d with W = 8d)."""
    cfg = build_3d(h_over_d=h_over_d, layer_d=layer_d, L=side)
    worst = {}
    for rule in RULES:
        w, lm = couple(cfg, rule)
        worst[rule] = max(max(ghost_3d(cfg, w, lm, c)) for c in STRAINS_3D)
    rep = w.report
    print(f"\n3D h/d {h_over_d:3.1f} (edge {cfg.h_over_d:.2f}) W {layer_d:2.0f}d: midpoint "
          f"{worst['midpoint']:.2e}, consistent {worst['consistent']:.2e} (applied "
          f"{rep.applied}, {rep.rows} rows / {rep.unknowns} unknowns, change "
          f"{rep.change_rms:.3f} rms, w {rep.w_min:+.2f} … {rep.w_max:.2f})")
    assert rep.applied and worst["consistent"] <= 1e-4 and rep.w_min >= -1.0
    assert worst["midpoint"] > 1e-2
