"""The J2 return of automata with fewer than N_c linked sides is solved on the stress the next
force pass computes from the sides (kernels2d._partial_return, issue 18 item 5).

A 2D hex block cut along its mid-plane (the pairs crossing it set to contacts: compressed
contacts are in the stress sum but elastic, so the return cannot move their share of the
stress) is loaded by an affine strain to about 12 yield strains in 20 passes and then held at
rest (positions frozen) for 200 passes. Independent references: a body at rest does no plastic
work, so eps_p and the booked plastic work must stay constant to round-off; the booked plastic
work of every automaton (the drop of its stored energy at fixed geometry) never decreases; the
stress written by the return is the stress the next pass computes from the sides.

Measured (cut block): eps_p growth of the first hold pass 3.3e-19, of the next 199 passes 0, plastic
work change 0 (the code before: +1e-4 per pass, about one yield strain per step, eps_p reaching
185 eps_y, the stored energy falling at rest); smallest per-pass increment of an automaton's
plastic work 0.0; written vs recomputed stress of the automata with contacts 1.5e-15 sigma_y
(before: 0.13 sigma_y). Uncut block (free faces only; the code before passes this as well, the
fitted surface stress being consistent with the scaled sides unless the fabric is floored):
surface automata 0 growth, 3e-15 sigma_y. The full-star (bulk) automata, whose return is
unchanged, settle in the first hold pass by up to 5e-9 and creep by 2e-11 in all over the next
199 passes at ~2e-3 strain: the finite-strain fabric of the Love--Weber sum is not V I.
"""

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

E, NU, EY = 2e11, 0.3, 1e-4
SY = EY * E


def run(cut: bool, grad, load: int = 20, hold: int = 200):
    mat = Material(E=E, nu=NU, rho=7800.0, yield_stress=SY, hardening=0.0)
    model = block("hex", (8, 7), 1e-3, mat)
    sv = MCASolver(model, dt=1e-12)
    s, cap = sv.state, model.capacity
    if cut:
        y = model.x0[:, 1]
        ymid = 0.5 * (y.min() + y.max()) + 1e-6
        for k in np.flatnonzero(s.st == P.LINKED):
            if (y[k // cap] - ymid) * (y[s.nbr[k]] - ymid) < 0.0:
                s.st[k] = P.CONTACT
        assert (s.st == P.CONTACT).sum() > 0
    grad = np.asarray(grad)
    out = {"dw_min": np.inf}
    for step in range(1, load + hold + 1):
        s.rot_prev[:] = s.rot
        s.x[:] = model.x0 + model.x0 @ (min(step, load) / load * grad).T
        w0 = s.w_plastic.copy()
        sv._forces()
        out["dw_min"] = min(out["dw_min"], float((s.w_plastic - w0).min()))
        if step == load:
            out["eps_p"], out["w_p"], out["sig"] = s.eps_p.copy(), s.w_plastic.copy(), s.sig.copy()
        if step == load + 1:
            out["sig_next"] = s.sig.copy()
            out["first_deps"] = s.eps_p - out["eps_p"]
            eps1, w1 = s.eps_p.copy(), s.w_plastic.copy()
    out["hold_deps"] = np.abs(s.eps_p - eps1)
    out["hold_dw"] = np.abs(s.w_plastic - w1)
    out["partial"] = (s.st.reshape(-1, cap) == P.LINKED).sum(1) < model.packing.n_c
    out["contact"] = (s.st.reshape(-1, cap) == P.CONTACT).any(1)
    out["s"] = s
    return out


GRAD = [[3 * EY, 6 * EY], [0.0, -12 * EY]]


def test_contacts_in_sum_no_plastic_flow_at_rest():
    r = run(True, GRAD)
    assert r["eps_p"].max() > 5 * EY  # the load yields the block
    assert r["eps_p"][r["contact"]].max() > 5 * EY  # ... and the automata with contacts
    assert np.abs(r["first_deps"][r["partial"]]).max() < 5e-18
    assert r["hold_deps"].sum() < 5e-18
    assert r["hold_dw"].sum() < 1e-15  # [J/m]; plastic work of the block ~5.8 J/m
    assert r["dw_min"] >= -1e-15
    dsig = np.abs(r["sig_next"] - r["sig"])[r["contact"]].max()
    assert dsig < 4e-14 * SY


def test_free_surface_no_plastic_flow_at_rest():
    r = run(False, [[20 * EY, 10 * EY], [0.0, -20 * EY]])
    assert r["eps_p"][r["partial"]].max() > 5 * EY
    assert np.abs(r["first_deps"][r["partial"]]).max() < 5e-18
    dsig = np.abs(r["sig_next"] - r["sig"])[r["partial"]].max()
    assert dsig < 4e-14 * SY
    assert r["hold_deps"][r["partial"]].sum() < 5e-18
    assert r["hold_dw"][r["partial"]].sum() < 1e-15
    assert r["dw_min"] >= -1e-15
