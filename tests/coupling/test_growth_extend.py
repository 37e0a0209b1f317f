"""A growth event extends the automata model by the grown zone's new sites (issue 14, item 2)
instead of filling the zone again: the old automata in their order, the new sites behind them,
the projectiles' block last (mca_fem.runner.automata_setup.extended_body_model).

Reference: the old path itself (the whole grown zone filled again, zone_growth.EXTEND =
False, the state matched by site, mca_fem.mca.remap.site_map): the same sites bit for bit,
materials, masses, bonds and surface flags up to the permutation; the same carried state
(positions, velocities, rotations, slot states by pair) bit for bit; after 40 FE steps the
same motion up to round-off (the automata's order changes the order of the pair sums).
"""

import warnings
from dataclasses import replace

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest


def _plate():
    """The small disc-impact plate of test_zone_growth, breakable everywhere."""
    from mca_fem.scene import plate_impact

    sc = plate_impact(W=0.024, H=0.012, zone_w=0.008, zone_h=0.004, layer=1e-3, radius=2.5e-4,
                      h=1.5e-3, R=0.75e-3, speed=20.0, frames=1, end_time=4e-6)
    glass = sc.materials["mca_zone"]
    return replace(sc, materials={n: glass for n in sc.materials})


def _running(sc, tmp_path, steps):
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    cs.coupler.step(steps)
    return cs


def _grown(cs, sc, add, tmp_path, extend: bool):
    from mca_fem import zone_growth as Z

    keep = Z.EXTEND
    Z.EXTEND = extend
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return Z.grow(cs, sc, add, tmp_path)
    finally:
        Z.EXTEND = keep


def _pair_set(bonds, perm=None):
    b = np.asarray(bonds, np.int64)
    if perm is not None:
        b = np.sort(perm[b], axis=1)
    return set(map(tuple, b.tolist()))


@pytest.fixture(scope="module")
def event(tmp_path_factory):
    """A running plate (60 FE steps: the disc near the plate, the FE moving) grown by the
    cells right of its zone (refined on the way: the layer moves into coarser cells), once by
    extension and once by the fill."""
    from conversion_helpers import block

    tmp = tmp_path_factory.mktemp("extend")
    sc = _plate()
    cs = _running(sc, tmp, 60)
    x0, x1 = 0.012 + 0.004, 0.012 + 0.004 + 3e-3
    add = block(cs, sc.mca.zone, [x0, 0.007], [x1, 0.012])
    assert add.size >= 4
    ext = _grown(cs, sc, add, tmp, True)
    fill = _grown(cs, sc, add, tmp, False)
    return sc, cs, ext, fill


def test_extended_model_is_the_fill_reordered(event):
    """The same sites, materials, masses, surface flags and bonds as the fill; the old body
    automata first with their sites bit for bit, the projectile last as it was."""
    from mca_fem.mca.remap import site_map

    sc, cs, ext, fill = event
    old, me, mf = cs.mca.model, ext.mca.model, fill.mca.model
    assert ext.growth_build.sites is not None and fill.growth_build.sites is None
    nb_old, n_proj = cs.n_body, old.n - cs.n_body
    assert me.n == mf.n > old.n and ext.n_body == fill.n_body
    xe, xf = np.asarray(me.x0), np.asarray(mf.x0)
    assert np.array_equal(xe[:nb_old], np.asarray(old.x0)[:nb_old])  # bit for bit
    assert np.array_equal(xe[me.n - n_proj:], np.asarray(old.x0)[nb_old:])
    for name, idx in ext.projectiles.index.items():
        assert np.array_equal(xe[idx], xf[fill.projectiles.index[name]])
    perm = site_map(xe, xf, sc.mca.radius)  # ext automaton i is fill automaton perm[i]
    assert np.array_equal(xf[perm], xe)  # the same sites, bit for bit
    assert np.array_equal(mf.mid[perm], me.mid)
    assert np.array_equal(mf.mass[perm], me.mass) and np.array_equal(mf.inertia[perm],
                                                                     me.inertia)
    assert np.array_equal(mf.packing.surface[perm], me.packing.surface)
    assert _pair_set(me.bonds, perm) == _pair_set(mf.bonds)
    assert me.capacity == mf.capacity and me.materials == mf.materials
    # bonds sorted as a fill's neighbour search gives them (the restart searches them again)
    from mca_fem.mca.pair_search import neighbour_pairs

    again = neighbour_pairs(xe, 2.0 * sc.mca.radius * 1.001)
    assert np.array_equal(np.asarray(me.bonds, np.int64), again)


def test_extended_state_is_the_carried_fill_state(event):
    """Right after the event the state of every automaton is the fill's (positions,
    velocities, rotations and every pair's slot state bit for bit; the weights to
    round-off); 40 FE steps on, the same motion within 1e-12 of the displacements' scale and
    the same coupled energy within 1e-13 (measured 1.1e-13 and 4.3e-15: the pair sums' order
    only)."""
    from mca_fem.mca.remap import site_map

    sc, cs, ext, fill = event
    se, sf = ext.mca.state, fill.mca.state
    perm = site_map(np.asarray(ext.mca.model.x0), np.asarray(fill.mca.model.x0),
                    sc.mca.radius)
    for name in ("x", "v", "rot", "omega"):
        if hasattr(se, name):
            assert np.array_equal(getattr(sf, name)[perm], getattr(se, name)), name
    cap = ext.mca.model.capacity
    assert fill.mca.model.capacity == cap
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)

    def sides(model_state, relabel):
        nbr = model_state.nbr.reshape(-1, cap)
        rows, slots = np.nonzero(nbr >= 0)
        a, b = relabel[rows], relabel[nbr[rows, slots]]
        order = np.lexsort((b, a))
        return (rows * cap + slots)[order], a[order], b[order]

    ie, ae, be = sides(se, np.arange(perm.size))
    if_, af, bf = sides(sf, inv)
    assert np.array_equal(ae, af) and np.array_equal(be, bf)
    for name in ("st", "r0", "epl", "tau"):
        a, b = getattr(se, name), getattr(sf, name)
        if a.shape[0]:
            assert np.array_equal(a[ie], b[if_]), name
    we, wf = ext.mca.model.wi, fill.mca.model.wi[perm]
    assert np.abs(we - wf).max() <= 1e-12
    x_ref = np.asarray(ext.mca.model.x0)
    from mca_fem import zone_growth as Z

    e0 = Z._coupled_energy(ext)
    assert abs(e0 - Z._coupled_energy(fill)) <= 1e-12 * abs(e0)
    ext.coupler.step(40)
    fill.coupler.step(40)
    u_scale = np.abs(se.x - x_ref).max()
    dx = np.abs(sf.x[perm] - se.x).max() / u_scale
    de = abs(Z._coupled_energy(ext) - Z._coupled_energy(fill)) / abs(Z._coupled_energy(fill))
    print(f"after 40 FE steps: positions {dx:.2e} of the displacement scale "
          f"{u_scale:.3e} m apart, coupled energy {de:.2e}")
    assert dx <= 1e-12 and de <= 1e-13


def test_extension_refused_off_the_lattice(event):
    """A model on another lattice (shifted by r/2, or of another radius) is not extended
    (None: the caller fills the zone again); the running model is."""
    from mca_fem.runner.automata_setup import extended_body_model

    sc, cs, ext, fill = event
    c, geo = sc.mca, ext.geo_whole
    names = [c.zone, c.layer]
    layer = sc.materials[c.layer]
    mats = {c.zone: sc.materials[c.zone],
            c.layer: layer if c.layer_breakable else layer.with_(strength=None)}
    old = cs.mca.model
    assert extended_body_model(sc, geo, names, mats, old, cs.n_body, cs.projectiles) is not None
    pk = old.packing
    shifted = replace(old, packing=replace(pk, points=np.asarray(pk.points) + 0.5 * c.radius))
    assert extended_body_model(sc, geo, names, mats, shifted, cs.n_body, cs.projectiles) is None
    other = replace(old, packing=replace(pk, radius=0.9 * pk.radius))
    assert extended_body_model(sc, geo, names, mats, other, cs.n_body, cs.projectiles) is None
    glass = sc.materials[c.zone]
    softer = {c.zone: glass.with_(E=0.5 * glass.E), c.layer: mats[c.layer]}
    assert extended_body_model(sc, geo, names, softer, old, cs.n_body, cs.projectiles) is None
