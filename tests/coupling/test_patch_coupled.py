"""Patch test across a conforming layer: ghost forces of a uniform strain.

Setting: the conforming strip (FE nodes on automaton centres, α linear between lattice columns,
energy weighting, torque-balanced in-column pairs, rotations tied to ½ curl v). A uniform strain
of amplitude 1e-7 is put on every FE dof and automaton; the ghost force is the net generalized
force on each degree of freedom that is not on the outer boundary: F_FE + Nᵀ F_L + Rᵀ T_L on the
FE dofs (the overlap automata are slaved to them), F_i on the free automata. The outer boundary
(two zigzag rows top and bottom, where the automata have an incomplete neighbourhood or touch
one; the strip ends) is where the strain is imposed. Reference: 0 (a uniform strain is an
equilibrium). Tolerance: 1e-6 of S0·E·ε (docs/coupling.md). The odd part (F(+ε) − F(−ε))/2
removes the law's O(ε²) finite-deformation terms, leaving the linear ghost force.
"""

import numpy as np
import pytest

from mca_fem.coupling.scenes import StripLayout

from coupled_helpers import coupled_strip, set_affine

LAYOUT = StripLayout(radius=5e-4, rows=10, fe_left=6, layer=4, mca=6, fe_right=6)
AMP = 1e-7
STRAINS = {"xx": [[1, 0], [0, 0]], "yy": [[0, 0], [0, 1]], "shear": [[0, 1], [1, 0]],
           "mixed": [[1, 0.3], [0.3, -0.5]]}


def generalized_forces(cs, grad):
    fe, mca = cs.fe, cs.mca
    set_affine(cs, grad)
    ku = fe.state.u.x.petsc_vec.duplicate()
    fe.K.mult(fe.state.u.x.petsc_vec, ku)
    lm, idx = cs.constraint.layer, cs.constraint.layer.automata
    g_fe = -ku.array + lm.N.T @ mca.state.f[idx].ravel() + lm.R.T @ mca.state.trq[idx]
    g_mca = np.column_stack([mca.state.f, mca.state.trq / LAYOUT.radius])
    return g_fe, g_mca, -ku.array


def ghost(cs, grad):
    (fp, mp, f_only), (fm, mm, _) = generalized_forces(cs, grad), generalized_forces(cs, -grad)
    g_fe, g_mca = 0.5 * (fp - fm), 0.5 * (mp - mm)
    X = cs.fe.model.V.tabulate_dof_coordinates()[:, :2]
    x0 = np.asarray(cs.mca.model.x0)
    tol, top = 3.01 * LAYOUT.radius, LAYOUT.height - 3.01 * LAYOUT.radius
    xmax = LAYOUT.x(LAYOUT.n_cols - 1)
    inner_fe = (X[:, 1] > tol) & (X[:, 1] < top) & (X[:, 0] > 1e-9) & (X[:, 0] < xmax - 1e-9)
    inner_mca = (x0[:, 1] > tol) & (x0[:, 1] < top) & ~cs.weights.overlap
    mat = cs.mca.model.materials[0]
    scale = cs.mca.model.packing.contact_area * mat.E * AMP
    raw = np.abs(f_only.reshape(-1, 2)[inner_fe]).max() / scale
    return (np.abs(g_fe.reshape(-1, 2)[inner_fe]).max() / scale,
            np.abs(g_mca[inner_mca]).max() / scale, raw)


@pytest.mark.parametrize("case", sorted(STRAINS))
def test_ghost_forces_conforming_layer(case):
    cs = coupled_strip(LAYOUT)
    g_fe, g_mca, raw = ghost(cs, AMP * np.array(STRAINS[case], float))
    print(f"{case}: ghost FE+layer {g_fe:.2e}, MCA {g_mca:.2e} of S0 E eps "
          f"(largest single-region layer force {raw:.2e})")
    assert g_fe <= 1e-6 and g_mca <= 1e-6


def test_midpoint_weights_leave_a_ghost_torque():
    """Without the in-column balance the shear ghost is O(1e-2) (why the balance is there)."""
    cs = coupled_strip(LAYOUT, balance=False)
    g_fe, _, _ = ghost(cs, AMP * np.array(STRAINS["shear"], float))
    print(f"midpoint weights, shear: ghost {g_fe:.2e}")
    assert g_fe > 1e-3


def test_energy_floor_makes_ghost_forces():
    """Flooring the energy weights (not only the masses) breaks α + w = 1 at the edge rows."""
    cs = coupled_strip(LAYOUT, floor_energy=True, floor=1e-3)
    g_fe, g_mca, _ = ghost(cs, AMP * np.array(STRAINS["xx"], float))
    print(f"energy floor 1e-3: ghost FE+layer {g_fe:.2e}, MCA {g_mca:.2e}")
    assert max(g_fe, g_mca) > 1e-5
