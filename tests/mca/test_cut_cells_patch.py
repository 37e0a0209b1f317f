"""The patch tests and the free-surface test with cut cells (issue 18, item 2: "check the patch
tests and the free-surface test still hold"; mca_fem/mca/cut_cells.py, cut_body.py,
``fill_region(..., surface_fit="cut")``; docs/theory-mca.md, "Cut cells").

References: linear elasticity (Hooke's stress under an affine strain, plane strain
sigma_zz = lam tr eps) and the continuum uniaxial-stress state of a strip with free lateral
faces (sigma_xx = E eps / (1 - nu^2), sigma_zz = nu sigma_xx), as in tests/mca/test_patch.py and
tests/mca/test_free_surface.py, whose lattice-fill bounds these keep. Equilibrium is solved on
the kernels' own stiffness with the cut weights (mca_fem.mca.kernel_stiffness, sparse LU), the
stresses evaluated by the kernels (odd part of +-z: the geometry's quadratic terms cancel).

Measured (the figures each test prints; load 6-9 on 2 cores):
* patch, a holed plate whose hole and outer faces cut the cells (hex 871 and square 765
  automata, 132 and 140 of them cut), tension / shear / hydrostatic at nu = 0.3, every automaton
  beyond the two layers next to a cut or incomplete cell: Hooke's to <= 1.1e-8 of the largest
  component (bound 1e-6, test_patch's);
* free surface, hex strip 68 x 30 automata with both lateral faces cutting the rows (at 0.3 / 0.5
  and 0.5 / 0.8 of a row), nu = 0.3: every automaton >= 5 d from the true faces and >= 10 d from
  the loaded ends within 4.7e-5 / 1.9e-4 of sigma_xx (bound 5e-4, test_free_surface's; the
  lattice fill 1.5e-4 at >= 5 d); nearer the ends (>= 5 d from both; test_free_surface counts
  these too) 2.0e-4 / 7.9e-4 (bound 8e-3): where the prescribed ends force the continuum field
  onto a cut row, which carries its own (below), the corner is disturbed more than on the lattice.
  The cut rows themselves: sigma_xx +2.4 .. +5.6 %, sigma_yy up to 0.14 sigma_xx (a row cut to
  0.31 of its cell), sigma_eq (what the J2 return and the stress criteria read) -1.0 .. -6.7 %:
  the pressure term's per-automaton weight (docs).
"""

import numpy as np
import pytest
import scipy.sparse as sp

from mca_fem.materials import Material
from mca_fem.mca import analysis
from mca_fem.mca import cut_body as CC
from mca_fem.mca.packing import ball, box, difference, fill_region

R = 0.5e-3
AMP = 1e-7


def _solve(model, prescribed, z_prescribed):
    """Static equilibrium on the kernels' stiffness with the cut weights, then the kernels'
    stress at +-z (odd part). Returns (stress (N, 4), relative residual)."""
    z, res = CC.solve_static(model, prescribed, z_prescribed)
    sig = []
    for sign in (1.0, -1.0):
        solver = CC.cut_solver(model, dt=1e-12, dt_crit=1.0)
        analysis.impose(solver, sign * z)
        sig.append(solver.state.sig.copy())
    return 0.5 * (sig[0] - sig[1]), res


def _cut_front(model):
    """(N,) bool: the automata whose cell is cut, that miss a bond or hold a cut face."""
    pk, n = model.packing, model.n
    b = np.asarray(pk.pairs, np.int64)
    front = (np.asarray(model.wi) < 1.0) | (np.bincount(b.ravel(), minlength=n) < pk.n_c)
    part = np.asarray(pk.face_fraction) < 1.0
    front[b[part].ravel()] = True
    return front, b


def _grow(front, b, n):
    adj = sp.coo_matrix((np.ones(2 * len(b)), (np.r_[b[:, 0], b[:, 1]], np.r_[b[:, 1], b[:, 0]])),
                        shape=(n, n)).tocsr()
    return front | ((adj @ front.astype(float)) > 0)


def _hooke(eps, mat):
    tr = np.trace(eps)
    s = mat.lam * tr * np.eye(2) + 2 * mat.G * eps
    return np.array([s[0, 0], s[1, 1], s[0, 1], mat.lam * tr])


CASES = {"tension": np.diag([AMP, 0.0]), "shear": AMP * np.array([[0.0, 1.0], [1.0, 0.0]]),
         "hydrostatic": AMP * np.eye(2)}


@pytest.mark.parametrize("kind", ["hex", "square"])
def test_patch_with_cut_cells(kind):
    """An affine field on the cut automata and the two layers behind them (a holed plate whose
    hole and outer faces cut the cells): Hooke's stress inside, as on the lattice fill."""
    mat = Material(E=2e9, nu=0.3, rho=1500.0)
    lo, hi = np.array([-16e-3, -12e-3]), np.array([16e-3, 12e-3])
    region = difference(box(lo, hi), ball([0.4e-3, 0.3e-3], 4.6e-3))
    pk = fill_region(kind, R, region, lo - 2 * R, hi + 2 * R,
                     origin=[lo[0] - 0.3 * R, lo[1] - 0.45 * R], surface_fit="cut")
    model = CC.cut_model(pk, mat)
    front, b = _cut_front(model)
    prescribed = _grow(_grow(front, b, model.n), b, model.n)
    inner = ~prescribed
    worst = 0.0
    for case, eps in CASES.items():
        sig, res = _solve(model, prescribed, analysis.affine_dofs(model, eps))
        ref = _hooke(eps, mat)
        err = np.abs(sig[inner] - ref).max() / np.abs(ref).max()
        print(f"{kind} {case}: {model.n} automata, {int((model.wi < 1).sum())} cut, "
              f"{int(inner.sum())} solved beyond the cut layers: Hooke within {err:.1e}, "
              f"residual {res:.1e}")
        assert res <= 1e-10 and inner.sum() >= 100 and (model.wi < 1).sum() >= 50
        worst = max(worst, err)
    assert worst <= 1e-6


def _seq(s):
    """von Mises stress (N,) of the kernels' (xx, yy, xy, zz)."""
    sm = (s[:, 0] + s[:, 1] + s[:, 3]) / 3
    return np.sqrt(1.5 * ((s[:, 0] - sm) ** 2 + (s[:, 1] - sm) ** 2 + (s[:, 3] - sm) ** 2
                          + 2 * s[:, 2] ** 2))


@pytest.mark.parametrize("bottom,top", [(0.3, 0.5), (0.5, 0.8)])
def test_free_surface_with_cut_faces(bottom, top):
    """Uniaxial stress along a strip whose two free faces cut the rows at ``bottom`` / ``top``
    of a row: every automaton >= 5 d deep within test_free_surface's 5e-4 of sigma_xx."""
    nu = 0.3
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    row = np.sqrt(3.0) * R
    length = 67 * 2 * R
    lo, hi = np.array([0.0, -bottom * row]), np.array([length, (29 + top) * row])
    pk = fill_region("hex", R, box(lo, hi), lo - 2 * R, hi + 2 * R, origin=[0.0, 0.0],
                     surface_fit="cut")
    model = CC.cut_model(pk, mat)
    x0 = model.x0
    grad = np.diag([AMP, -nu / (1 - nu) * AMP])
    ends = np.minimum(x0[:, 0] - lo[0], hi[0] - x0[:, 0])
    prescribed = ends < 2.5 * 2 * R  # the two outermost layers at each end
    sig, res = _solve(model, prescribed, analysis.affine_dofs(model, grad))
    sxx = mat.E * AMP / (1 - nu ** 2)
    ref = np.array([sxx, 0.0, 0.0, nu * sxx])
    err = np.abs(sig - ref).max(axis=1) / sxx
    lateral = np.minimum(x0[:, 1] - lo[1], hi[1] - x0[:, 1])
    depth = np.minimum(lateral, ends) / (2 * R)
    deep = (lateral >= 5 * 2 * R) & (ends >= 10 * 2 * R)
    corner = (depth >= 5) & ~deep
    bins = np.arange(0, np.floor(depth.max()) + 1)
    curve = [(d, err[(depth >= d) & (depth < d + 1) & ~prescribed].max()) for d in bins
             if ((depth >= d) & (depth < d + 1) & ~prescribed).any()]
    print(f"cut faces at {bottom} / {top} of a row, {model.n} automata "
          f"({int((model.wi < 1).sum())} cut): max error by depth [d]: "
          + ", ".join(f"{d:.0f}: {e:.1e}" for d, e in curve))
    mid = ~prescribed & (ends > 15 * 2 * R)
    for name, y in (("bottom", x0[:, 1].min()), ("top", x0[:, 1].max())):
        m = mid & (np.abs(x0[:, 1] - y) < 1e-3 * R)
        print(f"  {name} row (cell fraction {model.wi[m].mean():.2f}): sigma_xx "
              f"{sig[m, 0].mean() / sxx - 1:+.4f}, sigma_yy {sig[m, 1].mean() / sxx:+.4f}, "
              f"sigma_eq {_seq(sig[m]).mean() / _seq(ref[None])[0] - 1:+.4f} of the continuum")
    far_ends = ~prescribed & (ends / (2 * R) >= 15)
    far_faces = ~prescribed & (lateral / (2 * R) >= 10)
    for name, sel, dd in (("lateral depth, ends >= 15 d", far_ends, lateral),
                          ("end distance, faces >= 10 d", far_faces, ends)):
        dd = dd / (2 * R)
        print(f"  by {name}: " + ", ".join(
            f"{d:.0f}: {err[sel & (dd >= d) & (dd < d + 1)].max():.1e}" for d in range(0, 15)
            if (sel & (dd >= d) & (dd < d + 1)).any()))
    print(f"  worst >= 5 d from the faces and >= 10 d from the ends: {err[deep].max():.2e} "
          f"(bound 5e-4); nearer the ends (>= 5 d from both) {err[corner].max():.2e}")
    assert res <= 1e-10 and deep.sum() >= 100 and (model.wi < 1).sum() >= 2 * 60
    assert err[deep].max() <= 5e-4 and err[corner].max() <= 8e-3
