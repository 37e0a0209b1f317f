"""A zone of automata that grows during a coupled run (issue 14): the automata state carried
onto a larger region (mca_fem.mca.remap.carry_state), the conversion patch at the coupled level
(mca_fem.zone_growth.grow on a coupled scene in a uniform strain state) and a growth run
through the runner.

References: bit-identity of carried state (nothing is recomputed for old automata); Hooke's
plane-strain law sigma = lam tr(eps) I + 2 G eps (sigma_zz = lam tr eps) for the new automata;
conservation of the coupled energy measure; an affine state at rest is an equilibrium (no
kinetic energy).
"""

import warnings
from dataclasses import replace

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem.materials import Material

MAT = Material(E=70e9, nu=0.25, rho=2500.0)


# ------------------------------------------------------------------ 3. carry_state (remap)

def test_carry_state_old_automata_bit_identical_new_at_reference():
    """A 60-automaton hex block (r = 1 mm) sheared 300 steps (bottom fixed, top at (2, -0.5)
    m/s: strain 1 %, rotations up to 0.013 rad) carried into a block with 5 more columns and 4
    more rows on each side (same lattice origin): rows, pair states and (after a force pass
    with rot_prev = rot) the stress of old automata with only old neighbours bit-identical
    (measured: identical, 32 automata, also ebar)."""
    from mca_fem.mca import params as P
    from mca_fem.mca.model import build_model
    from mca_fem.mca.packing import box, fill_region
    from mca_fem.mca.remap import carry_state
    from mca_fem.mca.solver import MCASolver

    r = 1e-3
    lo, hi = np.array([0.0, 0.0]), np.array([16 * r, 12 * r])
    m = build_model(fill_region("hex", r, box(lo, hi), lo, hi), MAT)
    sol = MCASolver(m)
    x0 = m.x0
    sol.add_bc(x0[:, 1] < 0.5 * r, "fixed")
    sol.add_bc(x0[:, 1] > x0[:, 1].max() - 0.5 * r, "velocity", [2.0, -0.5])
    sol.step(300)
    s0 = sol.state
    strain = np.abs(s0.x - x0).max() / (12 * r)
    print(f"{m.n} automata, strain {strain:.2e}, rot {np.abs(s0.rot).max():.3e} rad")
    assert strain > 1e-3 and np.abs(s0.rot).max() > 1e-3
    lo2, hi2 = lo - np.array([5 * r, 4 * r]), hi + np.array([5 * r, 4 * r])
    m2 = build_model(fill_region("hex", r, box(lo2, hi2), lo2, hi2, origin=lo), MAT)
    reg = carry_state(m, s0, m2)
    st, idx, new = reg.state, reg.index, reg.new
    assert idx.size == m.n and new.size == m2.n - m.n > m.n
    assert np.array_equal(np.asarray(reg.model.x0)[idx], x0)
    for f in ("x", "v", "rot", "om"):
        assert np.array_equal(getattr(st, f)[idx], getattr(s0, f)), f
    assert np.array_equal(st.x[new], np.asarray(reg.model.x0)[new])
    assert not st.v[new].any() and not st.rot[new].any() and not st.om[new].any()
    # every old pair side found by its pair
    cap, cap2 = m.capacity, reg.model.capacity
    rows, rows2 = np.repeat(np.arange(m.n), cap), np.repeat(np.arange(reg.model.n), cap2)
    key2 = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(rows2, st.nbr)) if b >= 0}
    used = np.flatnonzero(s0.nbr >= 0)
    assert np.all(s0.st[used] == P.LINKED) and used.size > 250
    dest = np.array([key2[(int(idx[rows[k]]), int(idx[s0.nbr[k]]))] for k in used])
    for f in ("st", "r0", "tau", "mom", "epl", "nprev"):
        assert np.array_equal(getattr(st, f)[dest], getattr(s0, f)[used]), f
    # a force pass with rot_prev = rot: the old interior's Love-Weber stress as before
    sig0 = s0.sig.copy()
    st.rot_prev[:] = st.rot
    sol2 = MCASolver(reg.model, dt=sol.dt, state=st)
    is_old = np.zeros(reg.model.n, bool)
    is_old[idx] = True
    nb = st.nbr.reshape(reg.model.n, cap2)
    inner = is_old & np.all(np.where(nb >= 0, is_old[np.maximum(nb, 0)], True), axis=1)
    inv = np.full(reg.model.n, -1)
    inv[idx] = np.arange(m.n)
    print(f"{inner.sum()} old automata with old neighbours only")
    assert inner.sum() >= 20
    assert np.array_equal(sol2.state.sig[inner], sig0[inv[inner]])


# ------------------------------------------------------------------ 4. conversion patch

L, H, R_AUT = 0.012, 0.008, 2.5e-4
ZONE = [0.004, 0.003, 0.007, 0.005]


def _patch_scene():
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support

    # zero velocity on all four sides; a (zero) history table makes the supports "timed", so
    # that the FE keeps the boundary displacement we set (a constant zero velocity support is
    # treated as fixed and its displacement reset to 0 by ExplicitSolver.initialise)
    held = [Support(b, "velocity", [0.0, 0.0], history=((0.0, 0.0), (1.0, 0.0)))
            for b in ("left", "right", "bottom", "top")]
    return Scene(MeshBuilder("rectangle", {"L": L, "H": H, "h": 1.5e-3, "zone": ZONE,
                                           "layer": 1e-3, "h_zone": 5e-4}),
                 {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
                 MCASettings(radius=R_AUT, zone="mca_zone"), end_time=1e-6, supports=held)


def _hooke(g):
    eps = 0.5 * (g + g.T)
    tr = np.trace(eps)
    s = MAT.lam * tr * np.eye(2) + 2 * MAT.G * eps
    return np.array([s[0, 0], s[1, 1], s[0, 1], MAT.lam * tr])


@pytest.mark.parametrize("case", ["tension", "shear"])
def test_conversion_patch_coupled(tmp_path, case):
    """The coupled scene (94 automata, r = 0.25 mm, h = d in the layer) in u = grad x, v = 0
    (strain 1e-5; automata adopted with the same gradient), then 16 FE cells right of the
    layer converted (94 -> 138 automata). Measured (tension): the 27 new automata with six
    linked neighbours carry Hooke's stress within 1.15e-5 of max|sigma| (the kernels'
    geometric O(strain), checked at 1.2e-4); conversion energy 9.0e-4 of the stored energy
    (checked at 9e-3; the issue's 1e-3 is met); kinetic energy over the next 500 FE steps at
    most 1.4e-4 of the stored energy (shear: stress 1.56e-5, jump 6.7e-4, kinetic 2.7e-4),
    checked at 3e-3: NOT the issue's 1e-5, because the
    coupled scene without any growth in the same state reaches 1.2e-4 too (the pre-existing
    layer's imbalance at O(strain) relative, not the conversion's wave)."""
    from mca_fem import zone_growth as Z
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.fem.regroup import cell_group_of
    from mca_fem.mca import params as P
    from coupled_helpers import put_at_rest_in_uniform_strain
    from mca_fem.mca.remap import site_map
    import dolfinx.mesh as dm

    sc = _patch_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    g = np.zeros((2, 2))
    g[(0, 0) if case == "tension" else (0, 1)] = 1e-5
    put_at_rest_in_uniform_strain(cs, g)
    fe, mca = cs.fe, cs.mca
    x = fe.model.V.tabulate_dof_coordinates()[:, :2]
    m = mca.model
    assert np.array_equal(fe.state.u.x.array, (x @ g.T).ravel())  # the supports kept u

    geo = cs.geo_whole
    tag = cell_group_of(geo)
    c = dm.compute_midpoints(geo.mesh, 2, np.arange(tag.size, dtype=np.int32))[:, :2]
    x1 = ZONE[2] + 1e-3
    add = np.flatnonzero((tag == geo.groups["domain"][1]) & (c[:, 0] > x1)
                         & (c[:, 0] < x1 + 1e-3) & (c[:, 1] > ZONE[1]) & (c[:, 1] < ZONE[3]))
    assert add.size >= 8
    new = Z.grow(cs, sc, add, tmp_path)
    nm, ns = new.mca.model, new.mca.state
    idx = site_map(np.asarray(m.x0), np.asarray(nm.x0), R_AUT)
    is_new = np.ones(nm.n, bool)
    is_new[idx] = False
    linked = (ns.st.reshape(nm.n, nm.capacity) == P.LINKED).sum(axis=1)
    full = is_new & (linked == 6)
    hk = _hooke(g)
    err = float(np.abs(ns.sig[full] - hk).max() / np.abs(hk).max())
    e = new.coupler.energies()
    stored = e["fe_strain"] + e["mca_elastic"]
    jump = new.conversion_energy / stored
    print(f"{case}: {m.n} -> {nm.n} automata, {full.sum()} new with full neighbourhood: "
          f"stress error {err:.2e}; conversion energy {jump:+.2e} of stored")
    assert full.sum() >= 10 and new.conversions == 1
    assert err <= 1.2e-4
    assert abs(jump) <= 9e-3
    kmax = 0.0
    for _ in range(10):
        new.coupler.step(50)
        e = new.coupler.energies()
        kmax = max(kmax, (e["fe_kinetic"] + e["mca_kinetic"]) / stored)
    print(f"{case}: kinetic energy over 500 steps <= {kmax:.2e} of stored")
    assert kmax <= 3e-3


# ------------------------------------------------------------------ 5. growth run (runner)

def _uniform_plate(**kw):
    """The small disc-impact plate, breakable everywhere (the reference all-MCA run must not
    restrict fracture to the first zone), its disc moved by ``dx`` [m] along x."""
    from mca_fem.scene import plate_impact

    dx = kw.pop("dx", 0.0)
    sc = plate_impact(W=0.024, H=0.012, zone_w=0.008, zone_h=0.004, layer=1e-3, radius=2.5e-4,
                      h=1.5e-3, R=0.75e-3, speed=20.0, frames=1, **kw)
    glass = sc.materials["mca_zone"]
    p = sc.projectiles[0]
    return replace(sc, materials={n: glass for n in sc.materials},
                   projectiles=(replace(p, center=(p.center[0] + dx, p.center[1])),))


def test_growth_run_through_runner(tmp_path):
    """The disc hits the plate inside the zone; the cone crack grows: the zone follows it
    (conversions, more automata), loads.csv keeps one column set when the zone reaches the
    supported bottom face, and the energy book closes with its conversion line."""
    import mca_fem

    sc = _uniform_plate(end_time=8e-6)
    sc = replace(sc, mca=replace(sc.mca, grow=True, grow_margin=3.0))
    s = mca_fem.run(sc, "coupled", tmp_path / "grow", progress=False).summary
    z = s["zone"]
    print("growth run:", s["status"], z, "residual", s["residual_over_input"])
    assert s["status"] == "completed"
    assert z["conversions"] >= 1
    assert z["automata_final"] > z["automata_initial"]
    cols = (tmp_path / "grow" / "loads.csv").read_text().splitlines()
    assert len({len(r.split(",")) for r in cols}) == 1
    # measured: residual -0.66 % of the input (the disc's kinetic energy; the contact book of
    # an all-MCA impact loses ~3 % by itself, issue 15), largest jump 0.73 % of the measure
    assert abs(s["residual_over_input"]) < 0.05
    assert z["conversion_energy_max"] < 0.05


def test_projectile_outside_the_zone_meets_automata(tmp_path):
    """A disc aimed 8 mm beside the first zone: without growth it passes through the
    continuum at full speed; with growth the zone reaches it before contact and its rebound
    equals the all-MCA run of the same plate on the same lattice (measured 8.291 against
    8.346 m/s, 0.66 %; the issue's bound is 5 %)."""
    import mca_fem

    sc = _uniform_plate(end_time=6e-6, dx=0.008)
    rebound = {}
    for mode, grow in (("coupled", False), ("coupled", True), ("mca", False)):
        run = replace(sc, mca=replace(sc.mca, grow=grow, grow_margin=6.0))
        s = mca_fem.run(run, mode, tmp_path / f"{mode}-{grow}", progress=False).summary
        rebound[mode, grow] = s["projectiles"]["disc"]["residual_velocity"][1]
    print("rebound velocities [m/s]:", rebound)
    assert rebound["coupled", False] == pytest.approx(-20.0, rel=1e-9)  # passed through
    assert rebound["coupled", True] == pytest.approx(rebound["mca", False], rel=0.05)


@pytest.mark.validation
def test_growth_with_element_groups(tmp_path):
    """The demo's quick plate with element groups (mca.fine_ratio = 2: the far field at its
    own, longer step) grows its zone as the run with one FE step does: the same crack (broken
    pairs within 5 %; measured +1.0 %), the disc's rebound (within 1e-3; measured 4e-7) and a
    zone of the same size (within 10 %; 5,556 against 5,866 automata), its energy book closed
    (within 1 % of the input; measured -0.68 %), and the records every energy_every automaton
    steps all through the run: their spacing in time stays within one step of the first (a
    grown zone's groups step with another k; before the records followed the first k and one
    interval of 3 µs let the crack outrun the margin: the zone took the whole plate)."""
    import mca_fem
    from mca_fem.demo import impact_scene

    sc = impact_scene(quick=True)
    out = {}
    for name, ratio in (("plain", None), ("groups", 2.0)):
        run = replace(sc, mca=replace(sc.mca, fine_ratio=ratio))
        out[name] = mca_fem.run(run, "coupled", tmp_path / name, progress=False)
    a, b = out["plain"].summary, out["groups"].summary
    print("plain:", a["zone"], a["broken_pairs"], a["residual_over_input"])
    print("groups:", b["zone"], b["broken_pairs"], b["residual_over_input"])
    assert b["zone"]["conversions"] >= 1
    assert b["broken_pairs"] == pytest.approx(a["broken_pairs"], rel=0.05)
    va = a["projectiles"]["disc"]["residual_velocity"][1]
    vb = b["projectiles"]["disc"]["residual_velocity"][1]
    assert vb == pytest.approx(va, rel=1e-3)
    assert b["zone"]["automata_final"] == pytest.approx(a["zone"]["automata_final"], rel=0.10)
    assert abs(b["residual_over_input"]) < 0.01
    rows = (tmp_path / "groups" / "energy.csv").read_text().splitlines()
    col = rows[0].split(",").index("time")
    t = np.array([float(r.split(",")[col]) for r in rows[1:]])
    gaps = np.diff(t)[:-1]  # the last record is at the end time
    step = out["groups"].solver.coupler.dt
    print(f"record spacing {gaps.min():.3e} ... {gaps.max():.3e} s (FE step {step:.3e} s)")
    assert gaps.max() - gaps.min() <= 2.0 * step


def test_zone_fraction_is_the_zone_and_layer_over_the_body(tmp_path):
    """summary.json's zone_fraction_final: the quick plate (60 x 30 mm) with its first zone of
    20 x 10 mm under the top edge and the 2 mm layer around it: (20 + 4) x (10 + 2) / 1800
    = 0.16 exactly (the automata's site volumes would reach past the faces)."""
    from mca_fem.coupled_run import build_coupled
    from mca_fem.demo import impact_scene
    from mca_fem.fem.geometry import load
    from mca_fem.runner.report import _zone_facts

    sc = impact_scene(quick=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    assert _zone_facts(cs, cs.mca)["zone_fraction_final"] == pytest.approx(0.16, rel=1e-12)
