"""The continuum's strain judged by the automata's criterion (mca_fem.zone_strain): a probe of
lattice sites in the affine state of a uniaxial-stress strain is over ``fraction`` of its
strength exactly when the axial strain is over fraction x eps_crit (the strain criterion's
calibration: a uniaxial bar breaks at eps_crit; 2D hex plane strain and 3D simple cubic, the
lattices whose bar breaks at 1.000-1.003 eps_crit, tests/mca/test_yield_fracture.py)."""

import numpy as np
import pytest

from mca_fem.mca.response import Fracture
from mca_fem.materials import Material
from mca_fem.zone_strain import (BOUND_FACTOR, SECOND_ORDER, bond_directions, lattice_bound,
                                 probe_failing, strain_bound)
from mca_fem.mca.law import strain_calibration

GLASS = Material(E=70e9, nu=0.22, rho=2500.0, name="glass",
                 strength=Fracture("strain", eps_crit=1e-3))


def _uniaxial(dim: int, eps: float, nu: float) -> np.ndarray:
    g = np.zeros((dim, dim))
    g[0, 0] = eps
    lateral = -nu / (1 - nu) if dim == 2 else -nu  # plane strain / 3D uniaxial stress
    for k in range(1, dim):
        g[k, k] = lateral * eps
    return g


@pytest.mark.parametrize("kind,dim", [("hex", 2), ("sc", 3)])
def test_probe_flags_at_the_fraction_of_the_uniaxial_break_strain(kind, dim):
    fraction = 0.5
    limit = fraction * GLASS.strength.eps_crit
    factors = np.array([0.9, 0.97, 1.03, 1.1, 2.0])
    grads = np.stack([_uniaxial(dim, f * limit, GLASS.nu) for f in factors])
    hit = probe_failing([GLASS], np.zeros(len(factors), np.int64), grads, kind, 2.5e-4,
                        fraction)
    assert hit.tolist() == [False, False, True, True, True]


def test_probe_of_a_material_without_strength_is_never_flagged():
    elastic = Material(E=70e9, nu=0.22, rho=2500.0, name="elastic")
    g = _uniaxial(2, 1e-2, 0.22)[None]
    assert probe_failing([elastic], np.zeros(1, np.int64), g, "hex", 2.5e-4, 0.5).tolist() == [False]


@pytest.mark.parametrize("kind,dim", [("hex", 2), ("fcc", 3)])
def test_the_cheap_bound_never_skips_a_state_the_probe_flags(kind, dim):
    """Random strains (with rotations) around the threshold: every state the probe flags is
    above the bound's threshold, and the bound is not loose by more than its margin for the
    uniaxial state."""
    rng = np.random.default_rng(dim)
    fraction, limit = 0.5, 0.5 * GLASS.strength.eps_crit
    grads = rng.normal(size=(300, dim, dim)) * limit
    hit = probe_failing([GLASS], np.zeros(len(grads), np.int64), grads, kind, 2.5e-4, fraction)
    cal = strain_calibration(dim, GLASS.nu)
    passes = BOUND_FACTOR * cal * strain_bound(grads) > limit
    assert hit.sum() > 20 and (~hit).sum() > 20  # both cases occur
    assert not np.any(hit & ~passes)


@pytest.mark.parametrize("kind,dim", [("hex", 2), ("fcc", 3), ("sc", 3)])
def test_the_lattice_bound_never_skips_a_state_the_probe_flags(kind, dim):
    """Random gradients with rotations up to three times the strain, each scaled to the
    probe's own threshold (bisection on the scale: flagged above it, not below): there the
    kernels' measure (ε_crit) less the linear one over the lattice's bond directions is at most
    SECOND_ORDER ‖g‖² (measured <= 0.12 ‖g‖²), so the filter (linear measure plus that
    allowance reaching ε_crit) keeps every flagged state; and it is sharper than the spectral
    bound (prunes states that one keeps)."""
    rng = np.random.default_rng(10 + dim)
    n, eps = 64, GLASS.strength.eps_crit
    g = rng.normal(size=(n, dim, dim))
    rot = rng.normal(size=(n, dim, dim))
    g += (rot - np.swapaxes(rot, 1, 2)) * rng.uniform(0.0, 3.0, size=(n, 1, 1))
    dirs = bond_directions(kind, 2.5e-4, dim, [GLASS])
    cal = strain_calibration(dim, GLASS.nu)
    g /= (cal * lattice_bound(g, dirs) / eps)[:, None, None]  # linear measure = eps_crit
    lo, hi = np.full(n, 0.5), np.full(n, 2.0)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        hit = probe_failing([GLASS], np.zeros(n, np.int64), g * mid[:, None, None], kind,
                            2.5e-4, 1.0)
        hi, lo = np.where(hit, mid, hi), np.where(hit, lo, mid)
    breaks = hi < 2.0  # (compressed states do not break: the criterion is tensile)
    assert breaks.sum() > n // 3
    gs = g[breaks] * hi[breaks, None, None]  # flagged states just above the threshold
    excess = (eps - cal * lattice_bound(gs, dirs)) / (gs * gs).sum(axis=(1, 2))
    assert excess.max() <= 0.1 * SECOND_ORDER * 1.5  # the measured 0.12 with room
    keeps = cal * lattice_bound(gs, dirs) + SECOND_ORDER * (gs * gs).sum(axis=(1, 2)) \
        >= eps * (1.0 - 1e-9)
    assert keeps.all()
    # sharper than the spectral bound: of the states 3 % below the linear threshold, that
    # one (with its margin) keeps most, this filter only those of large rotation
    below = g * 0.97
    sharp = cal * lattice_bound(below, dirs) + SECOND_ORDER * (below * below).sum(
        axis=(1, 2)) >= eps * (1.0 - 1e-9)
    spectral = BOUND_FACTOR * cal * strain_bound(below) > eps
    assert spectral.mean() > 0.5 and sharp.mean() < 0.5 * spectral.mean()


def test_failing_cells_of_a_coupled_continuum_in_uniform_strain(tmp_path):
    """The trigger on a coupled scene: its continuum (P1, one strain per cell, from the cells'
    own nodes) in u = grad x. A uniaxial-stress strain 1.05 x fraction x eps_crit flags every
    continuum cell of the breakable material, 0.95 x none; an elastic continuum is never
    judged."""
    import warnings
    from dataclasses import replace

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support
    from mca_fem.zone_strain import failing_cells

    geo_b = MeshBuilder("rectangle", {"L": 0.012, "H": 0.008, "h": 1.5e-3,
                                      "zone": [0.004, 0.003, 0.007, 0.005], "layer": 1e-3,
                                      "h_zone": 5e-4})
    sc = Scene(geo_b, {"mca_zone": GLASS, "handshake": GLASS, "domain": GLASS},
               MCASettings(radius=2.5e-4, zone="mca_zone"), end_time=1e-6,
               supports=[Support("left")])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    fe = cs.fe
    x = fe.model.V.tabulate_dof_coordinates()[:, :2]
    ncell = cs.geo_fe.mesh.topology.index_map(2).size_local
    fraction = 0.5
    for factor, expected in ((1.05, ncell), (0.95, 0)):
        g = _uniaxial(2, factor * fraction * GLASS.strength.eps_crit, GLASS.nu)
        fe.state.u.x.array[:] = (x @ g.T).ravel()
        assert len(failing_cells(cs, sc, fraction)) == expected
    elastic = replace(sc, materials={n: replace(m, strength=None) for n, m in sc.materials.items()})
    assert len(failing_cells(cs, elastic, fraction)) == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_screen_keeps_every_cell_the_exact_test_keeps(dim):
    """The compiled Frobenius screen of failing_cells (zone_strain._screened) against numpy's
    gradients and norm (zone_strain._gradients, _frobenius_deviator) on 20,000 random P1 cells
    whose norms straddle their limits (half of them within 1e-13 relative of it, the rest within
    a factor 3; some cells of another criterion, limit inf): every cell the exact test keeps is
    kept, and the screen keeps no cell further than its 1e-9 margin below the limit."""
    from types import SimpleNamespace

    from mca_fem.zone_strain import _frobenius_deviator, _gradients, _screened

    rng = np.random.default_rng(7 + dim)
    n_nodes, cells = 4000, 20_000
    u = rng.standard_normal(n_nodes * dim) * 1e-6
    nodes = rng.integers(0, n_nodes, (cells, dim + 1)).astype(np.int32)
    grads = rng.standard_normal((cells, dim + 1, dim)) * 1e3
    fe = SimpleNamespace(model=SimpleNamespace(dim=dim),
                         state=SimpleNamespace(u=SimpleNamespace(x=SimpleNamespace(array=u))))
    norm = _frobenius_deviator(_gradients(fe, nodes, grads))
    limit = norm * np.where(rng.random(cells) < 0.5, 1.0 + rng.uniform(-1e-13, 1e-13, cells),
                            rng.uniform(1 / 3, 3.0, cells))
    limit[rng.random(cells) < 0.05] = np.inf
    kept = _screened(u, nodes, grads, limit)
    exact = np.flatnonzero(norm > limit)
    assert np.all(np.isin(exact, kept))
    assert np.all(norm[kept] > limit[kept] * (1.0 - 2e-9))
    assert exact.size > 1000 and np.isfinite(limit[kept]).all()
