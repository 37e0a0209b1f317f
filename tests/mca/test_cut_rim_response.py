"""The response that follows from the stress at a cut-cell rim: the equivalent stress that the J2
return and the stress-based strength criteria read, and the J2 return itself (issue 18, item 2;
``fill_region(..., surface_fit="cut")``, mca_fem/bench/hole_stress.py; docs/theory-mca.md, "Cut
cells", and docs/validation.md, "Stress at a curved free surface").

Reference: Kirsch's plane-strain field of a plate with a hole (a = 30 mm, remote tension s along
x; sigma_zz = nu (sigma_xx + sigma_yy)), its von Mises stress at the automata centres; rim as in
test_surface_stress_cut (centres within one diameter of the edge, +-10 deg of the net section,
each automaton weighted by its cell fraction).

Measured (the figures each test prints; load 6-9 on 2 cores):
* rim von Mises stress over Kirsch's, cut cells: r = 0.25 mm 0.956-0.968 over the four lattice
  shifts (validation; bound 5 %, the issue's); r = 0.5 mm 0.940-0.979, below 0.95 at the shifts
  1/4 (top, 0.944) and 1/2 (0.945 / 0.940): a strict xfail at 5 %. The hoop stress there is
  0.991-1.033: the cut rows carry a radial stress of +0.05-0.08 of the hoop stress where Kirsch
  has +0.007-0.017 (the pressure term's per-automaton weight, docs);
* J2, perfectly plastic, sigma_y = 0.7 x Kirsch's peak von Mises stress, the solved elastic
  state imposed (r = 0.5 mm, half-row shift): an automaton yields exactly when its own elastic
  von Mises stress exceeds sigma_y (0 mismatches), the yielded ones lie on the yield surface to
  4.4e-16, none yields where Kirsch's is below 0.95 sigma_y, and the plastic zone (cell fractions
  summed) is 0.983 of the continuum's elastic-predictor zone (bound 10 %);
* the "stress" criterion, sigma_crit = 0.7 x the same peak, the same state: 564 pairs break in
  that pass against the continuum's 556 (+1.4 %, bound 10 %), each with its automata's mean von
  Mises stress above sigma_crit, none where Kirsch's is below 0.95 sigma_crit. (At 0.8 and 0.9 x
  the peak: 238 against 259, 14 against 83: the low von Mises stress of the cut rows delays the
  first breaks at the rim, as it delays yield.)
* the first break (one pass per value, the criterion bisected) over the continuum's load (the
  edge reaching sigma_crit, or its hoop strain eps_crit): "strain" 0.860 at r = 0.5 mm, half-row
  shift (cut cells 0.81-0.86 over both sizes and four shifts, the lattice fill 0.75-0.83): a
  strict xfail at 5 %; "stress" 1.054 there (0.92-1.05).
"""

import numpy as np
import pytest

from mca_fem.bench import hole_stress as H
from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import cut_body as CC

NU = 0.3


def _mises(sxx, syy, sxy, szz):
    sm = (sxx + syy + szz) / 3
    return np.sqrt(1.5 * ((sxx - sm) ** 2 + (syy - sm) ** 2 + (szz - sm) ** 2 + 2 * sxy ** 2))


def _fields(sol):
    """von Mises stress (N,) of the automata (kernels' stress) and of Kirsch at their centres."""
    s, ref = sol["sig"], sol["ref"]
    return (_mises(s[:, 0], s[:, 1], s[:, 2], s[:, 3]),
            _mises(ref[:, 0], ref[:, 1], ref[:, 2], NU * (ref[:, 0] + ref[:, 1])))


def _rim_mises(sol):
    """(top, bottom): the rim's weighted mean von Mises stress over Kirsch's [-]."""
    x0, r, w = sol["model"].x0, sol["model"].rad[0], sol["weight"]
    seq, seq_ref = _fields(sol)
    dist = np.hypot(x0[:, 0], x0[:, 1])
    th = np.degrees(np.arctan2(x0[:, 1], x0[:, 0]))
    out = []
    for side in (1, -1):
        sel = (dist - sol["hole"] < 2 * r) & (np.abs(th - side * 90.0) <= 10.0)
        out.append(float((w[sel] * seq[sel]).sum() / (w[sel] * seq_ref[sel]).sum()))
    return tuple(out)


@pytest.fixture(scope="module")
def half_row():
    """r = 0.5 mm, the lattice shifted by half a row, cut cells."""
    return H.solve_hole(0.5e-3, 0.5, surface_fit="cut")


def test_j2_return_at_the_cut_rim(half_row):
    """The solved elastic state imposed on a J2 body of the same cut cells: the automata yield
    where their own stress exceeds sigma_y, onto the yield surface, and the plastic zone is the
    continuum's."""
    sol = half_row
    model, solved, w = sol["model"], sol["solved"], sol["weight"]
    seq, seq_ref = _fields(sol)
    sy = 0.7 * 3 * H.REMOTE * np.sqrt(1 - NU + NU * NU)  # 0.7 x Kirsch's peak at the rim
    mat = Material(E=model.materials[0].E, nu=NU, rho=1000.0, yield_stress=sy)
    solver = CC.cut_solver(CC.cut_model(model.packing, mat, c_moment=0.25), dt=1e-12,
                           dt_crit=1.0)
    analysis.impose(solver, sol["z"])
    st = solver.state
    yielded = (st.eps_p > 0) & solved
    own = (seq > sy) & solved
    zone, zone_ref = float(w[yielded].sum()), float(w[(seq_ref > sy) & solved].sum())
    wrong = int((yielded & (seq_ref < 0.95 * sy)).sum())
    surface = float(np.abs(st.sig_eq[yielded] / sy - 1).max())
    print(f"yielded {int(yielded.sum())} automata (own elastic stress above sigma_y: "
          f"{int(own.sum())}, mismatches {int((yielded != own).sum())}); on the yield surface to "
          f"{surface:.1e}; plastic zone {zone:.1f} against the continuum's {zone_ref:.1f} cells "
          f"({zone / zone_ref:.3f}); yielded where Kirsch < 0.95 sigma_y: {wrong}")
    assert yielded.sum() >= 100
    assert np.array_equal(yielded, own) and surface <= 1e-12
    assert abs(zone / zone_ref - 1) <= 0.10 and wrong == 0


def _pair_normal_stress(b, x0, s3):
    """n . sigma . n (P,) of each bond (P, 2) with the mean of its two automata's stress."""
    n = x0[b[:, 1]] - x0[b[:, 0]]
    n /= np.linalg.norm(n, axis=1)[:, None]
    sm = 0.5 * (s3[b[:, 0]] + s3[b[:, 1]])
    return sm[:, 0] * n[:, 0] ** 2 + sm[:, 1] * n[:, 1] ** 2 + 2 * sm[:, 2] * n[:, 0] * n[:, 1]


def test_stress_criterion_at_the_cut_rim(half_row):
    """The solved elastic state imposed on a body of the same cut cells with the "stress"
    criterion (sigma_crit = 0.7 x Kirsch's peak von Mises stress): the pairs that break in that
    pass are pairs whose automata's mean von Mises stress exceeds sigma_crit, none where the
    continuum's is below 0.95 sigma_crit, and their number is the continuum's (pairs in tension
    whose two centres' mean Kirsch von Mises stress exceeds sigma_crit)."""
    from mca_fem.mca.response import Fracture

    sol = half_row
    model, solved = sol["model"], sol["solved"]
    _, seq_ref = _fields(sol)
    sc = 0.7 * 3 * H.REMOTE * np.sqrt(1 - NU + NU * NU)
    mat = Material(E=model.materials[0].E, nu=NU, rho=1000.0,
                   strength=Fracture("stress", sigma_crit=sc))
    k, cap, nbr, st = _imposed_breaks(model, mat, sol["z"])
    broken = np.unique(np.sort(np.column_stack([k // cap, nbr[k]]), axis=1), axis=0)
    b = np.sort(np.asarray(model.bonds, np.int64), axis=1)
    inner = solved[b[:, 0]] & solved[b[:, 1]]
    gone = np.isin(b[:, 0] * model.n + b[:, 1], broken[:, 0] * model.n + broken[:, 1]) & inner
    own = 0.5 * (st.sig_eq[b[:, 0]] + st.sig_eq[b[:, 1]])
    ref = 0.5 * (seq_ref[b[:, 0]] + seq_ref[b[:, 1]])
    expected = inner & (ref > sc) & (_pair_normal_stress(b, model.x0, sol["ref"]) > 0)
    wrong = int((gone & (ref < 0.95 * sc)).sum())
    print(f"broken {int(gone.sum())} pairs, the continuum's {int(expected.sum())} "
          f"({gone.sum() / expected.sum():.3f}); broken with their own mean sigma_eq <= "
          f"sigma_crit: {int((gone & (own <= sc)).sum())}; where Kirsch < 0.95 sigma_crit: {wrong}")
    assert gone.sum() >= 100 and not np.any(gone & (own <= sc))
    assert abs(gone.sum() / expected.sum() - 1) <= 0.10 and wrong == 0


def _imposed_breaks(model, mat, z):
    """One force pass of the cut model of ``model``'s packing in ``mat`` with the solved state
    ``z`` imposed: the slots it unlinked (k,), the capacity, the neighbours before the pass (S,)
    and the solver's state."""
    from mca_fem.mca import params as P

    solver = CC.cut_solver(CC.cut_model(model.packing, mat, c_moment=0.25), dt=1e-12,
                           dt_crit=1.0)
    st, cap = solver.state, solver.model.capacity
    linked, nbr = st.st == P.LINKED, st.nbr.copy()
    analysis.impose(solver, z)
    return np.flatnonzero(linked & (st.st != P.LINKED)), cap, nbr, st


def _first_break_load(sol, kind, passes=14):
    """The remote load at which the first pair of the solved region breaks, over the
    continuum's [-]: the criterion's critical value bisected (one force pass each, the solved
    elastic state imposed) in units of its value at the hole edge on the net section (Kirsch,
    plane strain: the hoop stress 3s there is a uniaxial stress, so "strain" breaks the
    continuum when its hoop strain (1 - nu^2) 3s/E reaches eps_crit, the bar's calibration)."""
    from mca_fem.mca.response import Fracture

    model, solved = sol["model"], sol["solved"]
    e_mod = model.materials[0].E
    edge = {"strain": (1 - NU * NU) * 3 * H.REMOTE / e_mod,
            "stress": 3 * H.REMOTE * np.sqrt(1 - NU + NU * NU)}[kind]
    lo, hi = 0.5, 1.5  # the critical value over the edge's: breaks at lo, none at hi
    for _ in range(passes):
        mid = 0.5 * (lo + hi)
        crit = (Fracture("strain", eps_crit=mid * edge) if kind == "strain"
                else Fracture("stress", sigma_crit=mid * edge))
        mat = Material(E=e_mod, nu=NU, rho=1000.0, strength=crit)
        k, cap, nbr, _ = _imposed_breaks(model, mat, sol["z"])
        if np.any(solved[k // cap] & solved[nbr[k]]):
            lo = mid
        else:
            hi = mid
    return 2.0 / (lo + hi)


@pytest.mark.xfail(strict=True, reason="issue 18 item 2: with the strain criterion the first pair "
                   "at the cut rim breaks at 0.86 of the continuum's load (r = 0.5 mm, half-row "
                   "shift; cut cells 0.81-0.86 at both sizes, the lattice fill 0.75-0.83): the "
                   "most stretched rim pairs carry 1.16 (cut) and 1.19 (lattice) times the edge's "
                   "hoop strain, docs/theory-mca.md 'Cut cells'")
def test_strain_criterion_onset_within_five_percent(half_row):
    """The first break at the rim with the strain criterion, against the continuum's (the edge's
    hoop strain reaching eps_crit): within the issue's 5 %."""
    onset = _first_break_load(half_row, "strain")
    print(f"r 0.5 mm shift 0.5: first strain break at {onset:.3f} of the continuum's load "
          f"(stress criterion {_first_break_load(half_row, 'stress'):.3f})")
    assert abs(onset - 1) <= 0.05


@pytest.mark.xfail(strict=True, reason="issue 18 item 2: at r = 0.5 mm the cut rim's von Mises "
                   "stress is 0.945 / 0.940 of Kirsch's at the half-row shift (hoop 0.993): the "
                   "pressure term's per-automaton weight leaves a radial stress in the cut rows "
                   "(kernels2d change, docs/theory-mca.md 'Cut cells')")
def test_rim_mises_within_five_percent_coarse(half_row):
    top, bottom = _rim_mises(half_row)
    print(f"r 0.5 mm shift 0.5: rim von Mises / Kirsch top {top:.3f} bottom {bottom:.3f}")
    assert abs(top - 1) <= 0.05 and abs(bottom - 1) <= 0.05


@pytest.mark.validation
@pytest.mark.parametrize("shift", [0.0, 0.25, 0.5, 0.75])
def test_rim_mises_within_five_percent_fine(shift):
    """r = 0.25 mm: the rim's von Mises stress (what J2 and the stress criteria read) within
    the issue's 5 % at every lattice shift, top and bottom within 5 % of each other."""
    top, bottom = _rim_mises(H.solve_hole(0.25e-3, shift, surface_fit="cut"))
    asym = abs(top - bottom) / (0.5 * (top + bottom))
    print(f"r 0.25 mm shift {shift}: rim von Mises / Kirsch top {top:.3f} bottom {bottom:.3f} "
          f"asymmetry {asym:.3f}")
    assert abs(top - 1) <= 0.05 and abs(bottom - 1) <= 0.05 and asym <= 0.05
