"""A zone of automata that grows during a coupled run (issue 14): the automata state carried
onto a larger region (mca_fem.mca.remap.carry_state), the conversion patch at the coupled level
(mca_fem.zone_growth.grow on a coupled scene in a uniform strain state) and a growth run
through the runner.

References: bit-identity of carried state (nothing is recomputed for old automata); Hooke's
plane-strain law sigma = lam tr(eps) I + 2 G eps (sigma_zz = lam tr eps) for the new automata;
the closed form W(eps)|body| of the stored energy before and after the conversion; the
uniform motion of a body in a uniform strain (no wave: docs/coupling.md, "Conversion
accuracy").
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

# A 18 x 14 mm plate, zone 3 x 2 mm, layer 2 mm (4 d) of gmsh triangles of 1 mm (h/d = 2, where
# the layer's consistent weights apply, coupling/consistency.py), 1.5 mm (3 d) further out: the
# grown layer stays within the size limit (no refinement) and neither layer touches the plate's
# edges (docs/coupling.md, "Conversion accuracy")
L, H, R_AUT = 0.018, 0.014, 2.5e-4
ZONE = [0.005, 0.006, 0.008, 0.008]
LAYER = 2e-3
V0 = np.array([0.3, -0.2])  # the body's uniform velocity [m/s]


def _patch_scene(v0=V0):
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support

    # every edge moves at v0 (a history table makes the supports "timed": the FE keeps the
    # boundary displacement the test sets, u = grad x, and moves it at v0)
    held = [Support(b, "velocity", list(v0), history=((0.0, 1.0), (1.0, 1.0)))
            for b in ("left", "right", "bottom", "top")]
    return Scene(MeshBuilder("rectangle", {"L": L, "H": H, "h": 1.5e-3, "zone": ZONE,
                                           "layer": LAYER, "h_zone": 1e-3}),
                 {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
                 MCASettings(radius=R_AUT, zone="mca_zone"), end_time=1e-6, supports=held)


def _hooke(g):
    eps = 0.5 * (g + g.T)
    tr = np.trace(eps)
    s = MAT.lam * tr * np.eye(2) + 2 * MAT.G * eps
    return np.array([s[0, 0], s[1, 1], s[0, 1], MAT.lam * tr])


def _closed_form(g):
    """Stored energy W(eps) |plate| [J/m] of the uniform strain (plane strain)."""
    eps = 0.5 * (g + g.T)
    s = _hooke(g)
    return 0.5 * (s[0] * eps[0, 0] + s[1] * eps[1, 1] + 2 * s[2] * eps[0, 1]) * L * H


def _stress_voigt(g):
    """(N, 4) Hooke stress (xx, yy, xy, zz) [Pa] of displacement gradients g (N, 2, 2)."""
    eps = 0.5 * (g + np.swapaxes(g, 1, 2))
    tr = eps[:, 0, 0] + eps[:, 1, 1]
    return np.column_stack([MAT.lam * tr + 2 * MAT.G * eps[:, 0, 0],
                            MAT.lam * tr + 2 * MAT.G * eps[:, 1, 1], 2 * MAT.G * eps[:, 0, 1],
                            MAT.lam * tr])


@pytest.mark.parametrize("case", ["tension", "shear"])
@pytest.mark.parametrize("before_steps", [0, 50])
def test_conversion_patch_coupled(tmp_path, case, before_steps):
    """The coupled plate (203 automata, r = 0.25 mm, layer h/d = 2 with its consistent weights)
    in u = grad x (strain 1e-5) translating at v0 = (0.3, -0.2) m/s (automata adopted with the
    same state); after 0 or 50 FE steps the 2 x 2 mm of cells right of the zone (a block of the
    layer and beyond) converted: 203 -> 295 automata, the new layer as fine as the size limit
    allows without refinement; then 500 FE steps.

    References: the continuum's stress averaged over each new automaton's Voronoi cell (the
    old P1 field, cell-wise constant, at 12 x 36 points of the hexagon; at step 0 Hooke's law
    of grad), the closed form W(eps)|plate|, the uniform motion v0 (no wave). Measured
    (tension / shear):

    - the 57 new automata with six linked neighbours carry the continuum's stress within
      1.15e-5 / 1.56e-5 of max|sigma| at step 0 (the kernels' geometric O(strain); the three
      references agree to 1e-14), checked at 1.2e-4. At step 50 (mid-run) within 8.3e-4 /
      6.3e-4 of the cell average, checked at the issue's 1e-3; 7.4e-4 / 7.0e-4 of the mean over
      the six pairs' midpoints (checked at 7e-3); 1.8e-3 / 1.2e-3 of the stress in the FE cell
      holding the centre (checked at 2e-2). The cell average is the reference: the Love-Weber
      stress is a mean over the automaton's cell of its pair forces, and its pairs carry the
      continuum's displacement differences to the neighbours' sites, i.e. the strain along
      each pair, not at the centre; the P1 stress after 50 steps (the plate's own motion: the
      small zone's automata, whose rows the consistent weights leave out, move at up to
      4e-4 m/s) differs between the centre's cell and the cell average by up to 1.7e-3 /
      8.8e-4;
    - the stored energy against the closed form +1.0e-7 / +3.4e-9 before, +1.6e-7 / +2.4e-9
      after at step 0 (checked at 2e-6; the stored part of the conversion 6e-8, checked at
      1e-6), +5.3e-6 / +1.0e-5 after at step 50 (the motion's share; checked at 1e-4);
    - the conversion energy +8.0e-5 / +8.1e-5 of the total (3.2e-3 / 9.5e-3 of the stored):
      the translation's kinetic energy of the mass the layer's mass weights miss: with the
      floor's mass moved (coupling/consistency_mass.py) the coupled mass is -1.50e-4 of
      rho |plate| before, -6.7e-5 after (the lattice's sampling of 1 - alpha over zone and
      layer; the floor had offset +1.2e-5 of it, the jump was 7.4e-5 / 7.6e-5), 1/2 dM v0^2 =
      8.1e-5 of the total; checked at 7e-4 (the issue's 1e-3 is met; on a conforming layout
      the mass is exact and the jump 1e-14, tests/coupling/test_conversion_patch.py);
    - the wave (kinetic energy relative to v0, both regions) over the 500 steps at most
      1.7e-6 / 2.3e-6 of the stored energy at step 0, 2.9e-6 / 2.3e-6 at step 50, checked at
      the issue's 1e-5; the same plate without conversion reaches 1.8e-6 / 1.7e-6 by itself.
    """
    from conversion_helpers import (block, continuum_stresses, new_full, stored,
                                    uniform_motion, wave_energy)
    from mca_fem import zone_growth as Z
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    sc = _patch_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    g = np.zeros((2, 2))
    g[(0, 0) if case == "tension" else (0, 1)] = 1e-5
    uniform_motion(cs, g, V0)
    exact = _closed_form(g)
    before = stored(cs) / exact - 1.0
    w_before = 0.0
    for _ in range(before_steps // 25):
        cs.coupler.step(25)
        w_before = max(w_before, wave_energy(cs, V0) / exact)
    add = block(cs, "mca_zone", [ZONE[2], ZONE[1]], [ZONE[2] + 2e-3, ZONE[3]])
    assert add.size >= 8
    total_before = Z._coupled_energy(cs)
    new = Z.grow(cs, sc, add, tmp_path)
    assert new.conversions == 1 and new.refinements == 0
    # the premise: both layers with the consistent weights, the grown automata off the edges
    assert cs.coupler.weights.report.applied and new.coupler.weights.report.applied
    x0 = np.asarray(new.mca.model.x0)
    assert x0.min() > 2 * R_AUT and np.all(x0.max(axis=0) < np.array([L, H]) - 2 * R_AUT)
    ns = new.mca.state
    full = new_full(cs, new, R_AUT, 6)
    ref = continuum_stresses(cs, new, full, MAT, R_AUT)
    scale = np.abs(_hooke(g)).max()
    errs = {k: float(np.abs(ns.sig[full] - v).max() / scale) for k, v in ref.items()}
    err, err_mid, err_cell = errs["centre"], errs["pairs"], errs["cell"]
    spread = float(np.abs(ref["centre"] - ref["cell"]).max() / scale)
    e_stored = stored(new)
    after = e_stored / exact - 1.0
    jump = new.conversion_energy / total_before
    print(f"{case}, step {before_steps}: {cs.mca.model.n} -> {new.mca.model.n} automata, "
          f"{full.sum()} new with full neighbourhood: stress against the continuum's "
          f"{err:.2e} at the centre's cell, {err_mid:.2e} at the pairs' midpoints, "
          f"{err_cell:.2e} over the automaton's cell (centre against cell {spread:.2e}); "
          f"stored against the closed form {before:+.2e} before, {after:+.2e} "
          f"after; conversion energy {jump:+.2e} of the total "
          f"({new.conversion_energy / e_stored:+.2e} of the stored)")
    wave = 0.0
    for _ in range(20):
        new.coupler.step(25)
        wave = max(wave, wave_energy(new, V0) / e_stored)
    print(f"{case}, step {before_steps}: wave over 500 steps <= {wave:.2e} of stored (before "
          f"the conversion {w_before:.2e})")
    assert full.sum() >= 10
    assert abs(before) <= 2e-6
    if before_steps == 0:
        assert err_cell <= 1.2e-4 and err <= 1.2e-4
        assert abs(after) <= 2e-6 and abs(after - before) <= 1e-6
    else:
        assert err_cell <= 1e-3 and err_mid <= 7e-3 and err <= 2e-2
        assert abs(after) <= 1e-4
    assert abs(jump) <= 7e-4
    assert wave <= 1e-5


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
    pairs within 5 %; measured -1.7 %), the disc's rebound (within 5e-3; measured +1.1e-3: the
    two runs grow in 5 and 7 events at other steps, and the disc meets other zones) and a zone
    of the same size within 10 % (measured 4,950 against 5,164 automata, -4.1 %, with events
    sized by the crack's reach, zone_reach; -10.1 % with the events widened to a quarter of the
    zone), its energy book closed (within 1 % of the input; measured -0.57 %), and the
    records every energy_every automaton steps all through the run: their spacing in time
    stays within one step of the first (a grown zone's groups step with another k; before the
    records followed the first k and one interval of 3 µs let the crack outrun the margin: the
    zone took the whole plate)."""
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
    assert vb == pytest.approx(va, rel=5e-3)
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
