"""A zone of automata that grows during a 3D coupled run (issue 14 item 4): the conversion
patch on FCC automata in a tetrahedral box, the refusal of a zone that would take the whole
body, and a steel sphere hitting a glass block coupled with a small first zone and growth
against the all-MCA run of the same block on the same lattice, and cut and restarted after
growth (validation).

References: Hooke's law sigma = lam tr(eps) I + 2 G eps for the new automata of a uniform
strain state; the closed form W(eps)|body| of the stored energy before and after the
conversion; the uniform motion of a body in a uniform strain (no wave: docs/coupling.md,
"Conversion accuracy"); the all-MCA run of the same scene (broken pairs, the sphere's
rebound).
"""

import warnings

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem.materials import Material

MAT = Material(E=70e9, nu=0.25, rho=2500.0)
R_AUT = 2.5e-4
ZONE = [0.0025, 0.0025, 0.001, 0.0055, 0.0055, 0.003]  # x0, y0, z0, x1, y1, z1 [m]


def _patch_scene():
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support

    # zero velocity on all six faces; a (zero) history table makes the supports "timed", so
    # that the FE keeps the boundary displacement set by the test
    held = [Support(b, "velocity", [0.0, 0.0, 0.0], history=((0.0, 0.0), (1.0, 0.0)))
            for b in ("left", "right", "bottom", "top", "back", "front")]
    geo = MeshBuilder("box", {"Lx": 0.008, "Ly": 0.008, "Lz": 0.004, "h": 0.001, "zone": ZONE,
                              "layer": 0.001, "h_zone": 2 * R_AUT})
    return Scene(geo, {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
                 MCASettings(radius=R_AUT, zone="mca_zone", packing="fcc"), end_time=1e-6,
                 supports=held)


def _hooke(g):
    """Voigt stress (xx, yy, zz, yz, xz, xy) [Pa] of the displacement gradient g (3, 3)."""
    eps = 0.5 * (g + g.T)
    s = MAT.lam * np.trace(eps) * np.eye(3) + 2 * MAT.G * eps
    return np.array([s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1]])


def _voigt(g):
    eps = 0.5 * (g + g.T)
    return np.array([eps[0, 0], eps[1, 1], eps[2, 2], eps[1, 2], eps[0, 2], eps[0, 1]])


@pytest.mark.parametrize("case", ["tension", "shear"])
def test_conversion_patch_coupled_3d(tmp_path, case):
    """The small 3D coupled scene (8 x 8 x 4 mm, FCC, r = 0.25 mm, tetrahedra of 2 r in zone
    and layer (h/d = 1: the layer keeps the midpoint weights, its ghost 0.63 E eps A), 1 mm
    away) in u = grad x, v = 0 (strain 1e-5; automata adopted with the same gradient), then the
    old layer's cells right of the zone (x in 1 mm beyond it, y and z over the zone's span)
    converted. References: Hooke's law, the closed form W(eps)|box|, rest (no wave).

    Measured (tension / shear): 1,176 -> 1,573 automata, the 171 new with twelve linked
    neighbours carry Hooke's stress within 1.33e-5 / 1.56e-5 of max|sigma| (the kernels'
    geometric O(strain); checked at 1.2e-4); the stored energy against the closed form
    -4.4e-3 / -4.2e-4 before, -7.9e-3 / -2.5e-3 after (the midpoint weights' own error, which
    moves with the layer; checked at 3e-2); conversion energy -3.6e-3 / -2.1e-3 of the stored
    energy (checked at 3e-2); wave (kinetic energy, both regions) over 200 FE steps 3.3e-4 /
    1.2e-4 of the stored energy (checked at 3e-3), where the same scene without conversion
    reaches 1.9e-4 / 8.2e-5: the midpoint layer's ghost forces, larger for the larger layer
    (with the consistent weights, test below: 6e-7 and -2e-5 of the total).

    Before (the block 1 mm beyond the old layer): the grown zone reached the box's face
    x = 8 mm, whose continuum nodes a support held at u = grad x: 18 new automata there with 8
    of their 12 neighbours, a free surface with 0.41 of the bulk's energy, conversion energy
    -1.28e-2 of the stored (the moved midpoint layer -0.44 % -> -1.69 % against the closed
    form)."""
    from conversion_helpers import block, new_full, stored, wave_energy
    from coupled_helpers import put_at_rest_in_uniform_strain
    from mca_fem import zone_growth as Z
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    sc = _patch_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    g = np.zeros((3, 3))
    g[(0, 0) if case == "tension" else (0, 1)] = 1e-5
    put_at_rest_in_uniform_strain(cs, g)
    fe = cs.fe
    x = fe.model.V.tabulate_dof_coordinates()[:, :3]
    assert np.array_equal(fe.state.u.x.array, (x @ g.T).ravel())  # the supports kept u
    weights = np.array([1, 1, 1, 2, 2, 2])
    exact = 0.5 * float(np.sum(_hooke(g) * weights * _voigt(g))) * 0.008 * 0.008 * 0.004
    before = stored(cs) / exact - 1.0
    add = block(cs, "mca_zone", [ZONE[3], ZONE[1], ZONE[2]], [ZONE[3] + 1e-3, ZONE[4], ZONE[5]])
    assert add.size >= 8
    new = Z.grow(cs, sc, add, tmp_path)
    assert new.conversions == 1
    full = new_full(cs, new, R_AUT, 12)
    hk = _hooke(g)
    err = float(np.abs(new.mca.state.sig[full] - hk).max() / np.abs(hk).max())
    e_stored = stored(new)
    after = e_stored / exact - 1.0
    jump = new.conversion_energy / e_stored
    print(f"\n3D {case}: {cs.mca.model.n} -> {new.mca.model.n} automata, {full.sum()} new with "
          f"full neighbourhood: stress error {err:.2e}; conversion energy {jump:+.2e} of "
          f"stored; stored energy against the closed form {before:+.2e} before, {after:+.2e} "
          f"after")
    wave = 0.0
    for _ in range(4):
        new.coupler.step(50)
        wave = max(wave, wave_energy(new, np.zeros(3)) / e_stored)
    print(f"3D {case}: wave over 200 steps <= {wave:.2e} of stored")
    assert full.sum() >= 10 and new.conversions == 1
    assert err <= 1.2e-4
    assert abs(jump) <= 3e-2
    assert abs(before) <= 3e-2 and abs(after) <= 3e-2
    assert wave <= 3e-3


# a 14 x 11 x 11 mm box, zone a 2.5 mm cube in its middle, layer 2 mm (4 d) of gmsh
# tetrahedra of 1.25 mm (2.5 d: the consistent weights apply, coupling/consistency.py), the
# same size further out
BIG = (0.014, 0.011, 0.011)
BIG_ZONE = [0.00425, 0.00425, 0.00425, 0.00675, 0.00675, 0.00675]
V0 = np.array([0.3, -0.2, 0.1])  # the body's uniform velocity [m/s]


def _big_patch_scene():
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support

    held = [Support(b, "velocity", list(V0), history=((0.0, 1.0), (1.0, 1.0)))
            for b in ("left", "right", "bottom", "top", "back", "front")]
    geo = MeshBuilder("box", {"Lx": BIG[0], "Ly": BIG[1], "Lz": BIG[2], "h": 1.25e-3,
                              "zone": BIG_ZONE, "layer": 2e-3, "h_zone": 1.25e-3})
    return Scene(geo, {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
                 MCASettings(radius=R_AUT, zone="mca_zone", packing="fcc"), end_time=1e-6,
                 supports=held)


@pytest.mark.validation
@pytest.mark.parametrize("case", ["tension", "shear"])
def test_conversion_patch_consistent_layer_3d(tmp_path, monkeypatch, case):
    """The conversion patch where the 3D layer keeps its consistent weights before and after
    (tetrahedra of 2.5 d; the moved layer's size limit raised to 6 d so that no refinement
    makes cells the consistent rule cannot weight: with the default 3 d the layer's
    tetrahedra, mean 2.5 d but longest edges above 3 d, are refined, the new layer falls back
    to the midpoint weights, and the conversion energy is -1.3e-3 of the stored energy, the
    wave 1.4e-5, measured). The box in u = grad x (strain 1e-5) translating at
    v0 = (0.3, -0.2, 0.1) m/s, the 1.25 mm of cells right of the zone converted at once.
    References: Hooke's law, the closed form W(eps)|box|, the uniform motion (no wave).
    Measured (tension / shear): 2,916 -> 4,828 automata, the 1,057 new with twelve linked
    neighbours carry Hooke's stress within 1.33e-5 / 1.56e-5 of max|sigma| (checked at
    1.2e-4); the stored energy against the closed form +1.9e-7 / +1.0e-8 before, -2.2e-7 /
    +3.2e-7 after (checked at 4e-6); conversion energy -1.9e-5 / -1.9e-5 of the total
    (-8.0e-4 / -2.4e-3 of the stored: the translation's energy of the mass the layer's mass
    weights miss, as in 2D; -2.2e-5 before the floor's mass was moved to the other overlap
    automata, coupling/consistency_mass.py), checked at 3e-4 (the issue's 1e-3 is met); wave (kinetic energy relative to
    v0) over 200 FE steps 6.0e-7 / 4.1e-7 of the stored energy, checked at 6e-6 (the issue's
    1e-5 is met).
    65-115 s at load 12-14."""
    from conversion_helpers import block, new_full, stored, uniform_motion, wave_energy
    from mca_fem import zone_growth as Z
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    monkeypatch.setattr(Z, "LAYER_H_OVER_D", 6.0)
    sc = _big_patch_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    g = np.zeros((3, 3))
    g[(0, 0) if case == "tension" else (0, 1)] = 1e-5
    uniform_motion(cs, g, V0)
    weights = np.array([1, 1, 1, 2, 2, 2])
    exact = 0.5 * float(np.sum(_hooke(g) * weights * _voigt(g))) * BIG[0] * BIG[1] * BIG[2]
    before = stored(cs) / exact - 1.0
    z = BIG_ZONE
    add = block(cs, "mca_zone", [z[3], z[1], z[2]], [z[3] + 1.25e-3, z[4], z[5]])
    assert add.size >= 8
    total_before = Z._coupled_energy(cs)
    new = Z.grow(cs, sc, add, tmp_path)
    assert new.conversions == 1 and new.refinements == 0
    assert cs.coupler.weights.report.applied and new.coupler.weights.report.applied
    full = new_full(cs, new, R_AUT, 12)
    hk = _hooke(g)
    err = float(np.abs(new.mca.state.sig[full] - hk).max() / np.abs(hk).max())
    e_stored = stored(new)
    after = e_stored / exact - 1.0
    jump = new.conversion_energy / total_before
    print(f"\n3D {case}: {cs.mca.model.n} -> {new.mca.model.n} automata, {full.sum()} new with "
          f"full neighbourhood: stress error {err:.2e}; stored against the closed form "
          f"{before:+.2e} before, {after:+.2e} after; conversion energy {jump:+.2e} of the "
          f"total ({new.conversion_energy / e_stored:+.2e} of the stored)")
    wave = 0.0
    for _ in range(8):
        new.coupler.step(25)
        wave = max(wave, wave_energy(new, V0) / e_stored)
    print(f"3D {case}: wave over 200 steps <= {wave:.2e} of stored")
    assert full.sum() >= 10
    assert err <= 1.2e-4
    assert abs(before) <= 4e-6 and abs(after) <= 4e-6
    assert abs(jump) <= 3e-4
    assert wave <= 6e-6


def test_zone_that_would_take_the_whole_body_is_refused(tmp_path):
    """Every continuum and layer cell flagged: no cell would be left for the layer; growth
    stops with a GrowthError that says so (the runner then stops with a checkpoint)."""
    from mca_fem import zone_growth as Z
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.fem.regroup import cell_group_of

    sc = _patch_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    geo = cs.geo_whole
    rest = np.flatnonzero(cell_group_of(geo) != geo.groups["mca_zone"][1])
    with pytest.raises(Z.GrowthError, match="whole body .* no cell is left for the handshake"):
        Z.grow(cs, sc, rest, tmp_path)


# ------------------------------------------------------------------ sphere on a glass block

def sphere_block(grow: bool = True, zone: float = 1e-3):
    """A 10 x 5 x 10 mm glass block (eps_crit 3e-3, breakable everywhere) held on 'bottom'
    (y = 0), hit at the middle of 'top' by a steel sphere (R = 1 mm, 43 FCC automata) at
    60 m/s; automata r = 0.25 mm (FCC, 6,308 in the all-MCA block), first zone
    2 zone x zone x 2 zone [m] under the impact point with a 1 mm layer, tetrahedra of 2 r
    there and 2.5 mm away; energy records (the growth checks) every 5 FE steps; 5 µs."""
    from mca_fem.scene import (MCASettings, MeshBuilder, Output, Projectile, Scene, Support,
                               glass, steel)

    L, H, r, R = 0.010, 0.005, R_AUT, 1e-3
    c = 0.5 * L
    geo = MeshBuilder("box", {"Lx": L, "Ly": H, "Lz": L, "h": 0.0025,
                              "zone": [c - zone, H - zone, c - zone, c + zone, H, c + zone],
                              "layer": 0.001, "h_zone": 2 * r})
    mat = glass(3e-3)
    ball = Projectile([c, H + R + 1.1 * r, c], R, [0.0, -60.0, 0.0], steel(), "ball")
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=r, zone="mca_zone", packing="fcc", grow=grow,
                             grow_margin=3.0, grow_crack_distance=2.0),
                 end_time=5e-6, supports=[Support("bottom")], projectiles=[ball],
                 output=Output(frames=1, energy_every=5, progress=False),
                 name="sphere on a glass block")


@pytest.mark.validation
def test_sphere_impact_with_growth_against_all_mca(tmp_path):
    """The sphere on the block (first zone 3 x 1.5 x 3 mm), coupled with growth against the
    all-MCA run of the same block on the same lattice: broken pairs within the issue's 10 %,
    the sphere's rebound within 0.5 %. The all-MCA reference steps at 0.6 of its stable step,
    where its broken pairs have converged in the step (298 at the default 0.9, 256 at 0.733
    and at 0.6); the coupled run steps at 0.9 of its weighted layer's FE limit (3.73e-8 s).
    Measured (contact events with hysteresis, zone_reach.contact_growth_radius): coupled
    729 -> 4,343 automata in 2 conversions, 267 broken pairs against 256 (+4.3 %), rebound
    49.611 against 49.655 m/s (-0.09 %); docs/coupling.md."""
    from dataclasses import replace

    import mca_fem

    res = {}
    for mode in ("coupled", "mca"):
        sc = sphere_block(zone=1.5e-3)
        if mode == "mca":
            sc = replace(sc, mca=replace(sc.mca, safety=0.6))
        res[mode] = mca_fem.run(sc, mode, tmp_path / mode, progress=False).summary
    c, m = res["coupled"], res["mca"]
    z = c["zone"]
    vc = c["projectiles"]["ball"]["residual_velocity"][1]
    vm = m["projectiles"]["ball"]["residual_velocity"][1]
    print(f"\n3D sphere: coupled {z['automata_initial']} -> {z['automata_final']} automata, "
          f"{z['conversions']} conversions, {c['broken_pairs']} broken pairs against "
          f"{m['broken_pairs']}, rebound {vc:.4f} against {vm:.4f} m/s; residual "
          f"{c['residual_over_input']:+.2e}, jump max {z['conversion_energy_max']:.2e}")
    assert c["status"] == "completed" and z["conversions"] >= 1
    assert z["automata_final"] < m["automata"]
    assert vm > 0 and vc == pytest.approx(vm, rel=5e-3)
    assert m["broken_pairs"] > 50
    assert c["broken_pairs"] == pytest.approx(m["broken_pairs"], rel=0.10)
    assert abs(c["residual_over_input"]) < 0.05


@pytest.mark.validation
def test_sphere_impact_with_growth_restarts_bit_for_bit(tmp_path):
    """The sphere on the block with growth (4.7 µs), cut after its first growth event and
    restarted from the checkpoint (mca_fem.growth_restart replays the events on the first
    tetrahedral mesh): the restart grows the zone through the remaining event and ends with
    the uninterrupted run's positions, velocities, spins, FE displacements and energy.csv.
    Records every FE step put the cut after the first event (a run stops at a record): with
    contact events with hysteresis (zone_reach.contact_growth_radius) measured 1 event at the
    cut, 2 after the restart and uninterrupted (before the hysteresis every cell the sphere
    brought within the trigger radius was an event of its own: 31)."""
    from dataclasses import replace

    from mca_fem import run
    from mca_fem.restart import restart

    sc = sphere_block()
    sc = replace(sc, end_time=4.7e-6, output=replace(sc.output, energy_every=1))
    ref = run(sc, "coupled", tmp_path / "ref", progress=False)
    first = run(sc, "coupled", tmp_path / "cut", progress=False, stop_after_steps=1)
    assert first.status == "interrupted" and first.summary["zone"]["conversions"] >= 1
    assert (tmp_path / "cut" / "checkpoint" / "growth.npz").exists()
    final = restart(tmp_path / "cut", progress=False)
    events = [r.summary["zone"]["conversions"] for r in (first, final, ref)]
    print("\n3D growth events at the cut, after the restart, uninterrupted:", events)
    assert events[0] < events[1] == events[2]
    a, b = ref.solver, final.solver
    for f in ("x", "v", "om"):
        assert np.array_equal(getattr(a.mca.state, f), getattr(b.mca.state, f)), f
    assert np.array_equal(a.fe.state.u.x.array, b.fe.state.u.x.array)
    assert ((tmp_path / "ref" / "energy.csv").read_text()
            == (tmp_path / "cut" / "energy.csv").read_text())
