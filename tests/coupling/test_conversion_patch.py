"""The conversion patch on a conforming layout (issue 14: FE nodes on the automaton centres),
translating and spinning (docs/coupling.md, "Conversion patch at the issue's tolerances").

The layout: the scene's hexagonal lattice (r = 0.25 mm) triangulated by its own equilateral
triangles (h = d), 18.25 x 13.9 mm, the zone 3 x 2 mm in the middle, a 2 mm (4 d) layer
(conversion_helpers.hex_lattice_geometry); a coupled scene built on it (build_coupled), the
whole body in u = grad x (tension or simple shear), then 0 or 50 FE steps, then the 2 x 2 mm of
cells right of the zone converted (mca_fem.zone_growth.grow: 201 -> 241 automata), then 500
FE steps.

On this layout the consistency system of the layer's energy weights (coupling/consistency.py)
has more rows than unknowns (1,341 for 704: every FE node is an automaton with its pairs), which
its count rule (MAX_ROW_RATIO, 2D: 1.0) refuses before trying; the rows are dependent and the
system is met (ghost 4.7e-2 -> 2.1e-7 of E A eps, weights in [-7e-7, 1]). The tests lift the
count (monkeypatch) so that the layer is ghost-free; with the midpoint weights the same plate
after 50 steps matches the continuum's stress only to 3.8e-4 / 1.8e-3 (the layer's own wave).

References: the continuum's stress averaged over each new automaton's Voronoi cell
(conversion_helpers.continuum_stresses; on this layout the centre, pair-midpoint and cell
references agree to 1e-7 of max|sigma|), Hooke's law, the closed form of the stored energy,
the rigid motion (no wave), the mass rho |mesh|.
"""

import warnings

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

from mca_fem.materials import Material

MAT = Material(E=70e9, nu=0.25, rho=2500.0)
R = 2.5e-4
NX, NY = 37, 33
L, H = 2 * R * (NX - 1) + R, np.sqrt(3.0) * R * (NY - 1)  # the nodes' bounding box [m]
ZONE = [0.0065, 0.0055, 0.0095, 0.0075]
WIDTH = 2e-3
BLOCK = ([ZONE[2], ZONE[1]], [ZONE[2] + 2e-3, ZONE[3]])
AMP = 1e-7  # strain: the kernels' geometric O(strain) term stays at 1e-7 of the stress
V0 = np.array([0.3, -0.2])  # [m/s]
OMEGA = 20.0  # [rad/s]


def _scene(supports, formulation="linear"):
    from mca_fem.scene import MCASettings, MeshBuilder, Scene
    from mca_fem.scene_parts import FEMSettings

    # the builder is not used: the scene is built on hex_lattice_geometry
    return Scene(MeshBuilder("rectangle", {"L": L, "H": H, "h": 1e-3}),
                 {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
                 MCASettings(radius=R, zone="mca_zone"), end_time=1e-6, supports=supports,
                 fem=FEMSettings(formulation=formulation))


def _build(sc, tmp_path, monkeypatch):
    from conversion_helpers import hex_lattice_geometry
    from mca_fem.coupled_run import build_coupled
    from mca_fem.coupling import consistency

    monkeypatch.setitem(consistency.MAX_ROW_RATIO, 2, 3.0)
    geo = hex_lattice_geometry(R, NX, NY, ZONE, WIDTH)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, geo, tmp_path)
    rep = cs.coupler.weights.report
    assert rep.applied and rep.ghost_after <= 1e-6  # the premise: a ghost-free layer
    return cs


def _grad(case):
    g = np.zeros((2, 2))
    g[(0, 0) if case == "tension" else (0, 1)] = AMP
    return g


def _area(cs):
    import dolfinx.fem as dfem
    import ufl

    return dfem.assemble_scalar(dfem.form(1.0 * ufl.dx(domain=cs.geo_whole.mesh)))


def _coupled_mass(cs):
    m = cs.mca.model
    return float((m.mass * m.wm).sum()) + float(cs.fe.mass.reshape(-1, 2)[:, 0].sum())


@pytest.mark.parametrize("case", ["tension", "shear"])
@pytest.mark.parametrize("before_steps", [0, 50])
def test_conversion_patch_conforming(tmp_path, monkeypatch, case, before_steps):
    """The body translating at v0 = (0.3, -0.2) m/s (every boundary node driven at v0),
    converted at step 0 or 50. Measured (tension / shear):

    - the 23 new automata with six linked neighbours against the continuum's cell-averaged
      stress: step 0 1.3e-7 / 1.6e-7, step 50 (the issue's mid-run) 2.2e-7 / 5.5e-7 of
      max|sigma| (the kernels' geometric O(strain)); checked at the issue's 1e-6;
    - the coupled mass against rho |mesh| before and after: −4.1e-14 (the floor's mass moved
      to the other overlap automata, coupling/consistency_mass.py; −2.0e-5 before that);
      checked at 1e-12;
    - the conversion energy: 5e-16 ... 2.6e-14 of the total; checked at 1e-12 (issue: 1e-6);
    - the stored energy against the closed form after: 5.8e-10 ... 3.8e-8; checked at 4e-7;
    - the wave over the next 500 steps: 6e-15 ... 1.7e-14 of the stored; checked at 1e-12
      (issue: 1e-5).
    """
    from conversion_helpers import (block, continuum_stresses, hooke_voigt, new_full, stored,
                                    uniform_motion, wave_energy)
    from mca_fem import zone_growth as Z
    from mca_fem.scene import Support

    held = [Support("edge", "velocity", list(V0), history=((0.0, 1.0), (1.0, 1.0)))]
    sc = _scene(held)
    cs = _build(sc, tmp_path, monkeypatch)
    g = _grad(case)
    uniform_motion(cs, g, V0)
    sg = hooke_voigt(MAT, g[None])[0]
    exact = 0.5 * (sg[0] * g[0, 0] + sg[1] * g[1, 1] + sg[2] * (g[0, 1] + g[1, 0])) * _area(cs)
    scale = np.abs(sg).max()
    if before_steps:
        cs.coupler.step(before_steps)
    total = Z._coupled_energy(cs)
    mass_before = _coupled_mass(cs) / (MAT.rho * _area(cs)) - 1.0
    new = Z.grow(cs, sc, block(cs, "mca_zone", *BLOCK), tmp_path)
    assert new.conversions == 1 and new.coupler.weights.report.applied
    mass_after = _coupled_mass(new) / (MAT.rho * _area(new)) - 1.0
    full = new_full(cs, new, R, 6)
    ref = continuum_stresses(cs, new, full, MAT, R)
    err = {k: float(np.abs(new.mca.state.sig[full] - v).max() / scale) for k, v in ref.items()}
    jump = new.conversion_energy / total
    after = stored(new) / exact - 1.0
    wave = 0.0
    for _ in range(20):
        new.coupler.step(25)
        wave = max(wave, wave_energy(new, V0) / stored(new))
    print(f"{case}, step {before_steps}: {cs.mca.model.n} -> {new.mca.model.n} automata, "
          f"{full.sum()} new with six neighbours; stress against the continuum's (cell, "
          f"centre, pairs) {err['cell']:.2e} {err['centre']:.2e} {err['pairs']:.2e}; mass "
          f"{mass_before:+.1e} / {mass_after:+.1e}; jump {jump:+.2e} of the total; stored "
          f"after {after:+.2e}; wave {wave:.2e}")
    assert full.sum() >= 20
    assert err["cell"] <= 1e-6
    assert abs(mass_before) <= 1e-12 and abs(mass_after) <= 1e-12
    assert abs(jump) <= 1e-12
    assert abs(after) <= 4e-7
    assert wave <= 1e-12


@pytest.mark.parametrize("case", ["tension", "shear"])
def test_conversion_patch_conforming_spin(tmp_path, monkeypatch, case):
    """The strained body in a rigid motion v = W (x − c), spin omega = 20 rad/s about a centre
    10 mm above the body's middle (so the middle translates at (0.2, 0) m/s; every boundary
    node driven on that rotation, the continuum corotational), converted after 50 steps
    (turned by 4.8e-5 rad). Strain 1e-5 (the rotation's terms are relative to it).

    References: the rotation omega t (plus the strain's own polar rotation, −gamma/2 in shear),
    the spin omega, the continuum's co-rotated stress (Hooke of U − I of its own F = R U,
    averaged over each automaton's cell) against the automata's R^T sigma R, and the energy
    book against what the weights make of the rigid motion: ½ omega² Δ(Σ wm J) (the new
    automata's spin energy; a P1 continuum has none) + ½ Σ Δ(weighted mass) |v|² (the orbital
    part) + the stored energy's change. Measured (tension / shear):

    - rotation 3.5e-10 / 4.5e-10 rad off omega t (checked at 5e-9);
    - spin 1.1e-4 / 6.7e-5 of omega off (the continuum's own velocity field after 50 steps of
      the rotating drive; checked at 1e-3);
    - co-rotated stress against the continuum's 1.3e-5 / 6.6e-6 of max|sigma| (the kernels'
      geometric O(strain) at 1e-5, as without spin; checked at 1.3e-4);
    - the book against the rigid motion's change −1.6e-9 / +1.2e-9 of the total (checked at
      1.5e-8); the jump itself −1.3e-5 / −1.4e-5 of the total (checked at the issue's 1e-3) (the issue's 1e-3 is met, its 1e-6 on a
      conforming layout is not: the spin's +4.6e-6 / +4.8e-6 is the automata's own inertia,
      the orbital −1.8e-5 / −1.9e-5 is the layer's mass distribution: at a layer node the
      continuum's row sum of rho α φ_I plus the automaton's (1 − α_I) m is not m where α
      varies, so the point masses' moments change as the layer moves, docs/coupling.md);
    - the wave (kinetic energy relative to the rigid motion) over the next 500 steps 6.4e-9 /
      1.4e-8 of the stored (checked at 1.5e-7; issue: 1e-5).
    """
    from mca_fem.scene import Support

    centre = np.array([L / 2, H / 2 + 0.01])
    # strain 1e-5: at 1e-7 the spin's own dynamic stress (the drive's centripetal pull,
    # rho omega^2 L^2 ~ 1e-4 E 1e-5) would be the larger part
    sc = _scene([Support("edge", "rotation", centre=list(centre), omega=OMEGA)],
                "corotational")
    cs = _build(sc, tmp_path, monkeypatch)
    out = _spin_conversion(cs, sc, _grad(case) * 100.0, centre, BLOCK, R, tmp_path, case)
    assert out["full"] >= 20
    assert out["rot"] <= 5e-9 and out["om"] <= 1e-3
    assert abs(out["book"]) <= 1.5e-8
    assert abs(out["jump"]) <= 1e-3
    assert out["sig"] <= 1.3e-4
    assert out["wave"] <= 1.5e-7


def _spin_conversion(cs, sc, g, centre, blk, radius, tmp_path, case):
    """The built scene ``cs`` in u = g x and the rigid motion v = W (x − centre) (spin OMEGA),
    50 FE steps, the cells of the box ``blk`` converted, 500 more steps; the measures of
    :func:`test_conversion_patch_conforming_spin`."""
    from conversion_helpers import block, corotated, corotated_cell_stress, new_full, stored
    from mca_fem import zone_growth as Z
    from mca_fem.mca.conversion import adopt_affine_state

    w = OMEGA * np.array([[0.0, -1.0], [1.0, 0.0]])

    def rigid(x):
        return (x - centre) @ w.T

    fe, mca = cs.fe, cs.mca
    xd = fe.model.V.tabulate_dof_coordinates()[:, :2]
    fe.state.u.x.array[:] = (xd @ g.T).ravel()
    v = rigid(xd + xd @ g.T).ravel()
    fe.state.v.x.array[:] = v
    with fe.previous_velocity.localForm() as pv:
        pv.array[:] = v
    m = mca.model
    adopt_affine_state(mca, np.arange(m.n), m.x0 @ g.T, rigid(m.x0 + m.x0 @ g.T), g,
                       w @ (np.eye(2) + g))
    cs.coupler.initialise()

    def wave(c):
        fe, s = c.fe, c.mca.state
        x = fe.model.V.tabulate_dof_coordinates()[:, :2] + fe.state.u.x.array.reshape(-1, 2)
        dv = fe.state.v.x.array - rigid(x).ravel()
        k = 0.5 * float(np.sum(fe.mass * dv * dv))
        sv, so = s.v.copy(), s.om.copy()
        s.v[:], s.om[:] = sv - rigid(s.x), so - OMEGA
        try:
            k += c.mca.kinetic_energy(half_step=False)
        finally:
            s.v[:], s.om[:] = sv, so
        return k

    def rigid_kinetic(c):
        fe, mm, s = c.fe, c.mca.model, c.mca.state
        x = fe.model.V.tabulate_dof_coordinates()[:, :2] + fe.state.u.x.array.reshape(-1, 2)
        orbital = 0.5 * float(np.sum(fe.mass * rigid(x).ravel() ** 2))
        orbital += 0.5 * float(np.sum(mm.mass * mm.wm * (rigid(s.x) ** 2).sum(axis=1)))
        return orbital, 0.5 * OMEGA ** 2 * float(np.sum(mm.inertia * mm.wm))

    cs.coupler.step(50)
    total = Z._coupled_energy(cs)
    orb0, spin0 = rigid_kinetic(cs)
    e0 = stored(cs)
    new = Z.grow(cs, sc, block(cs, "mca_zone", *blk), tmp_path)
    orb1, spin1 = rigid_kinetic(new)
    expect = orb1 - orb0 + spin1 - spin0 + stored(new) - e0
    book = (new.conversion_energy - expect) / total
    ns = new.mca.state
    full = new_full(cs, new, radius, 6)
    theta = OMEGA * ns.t + np.arctan2(g[1, 0] - g[0, 1], 2.0 + g[0, 0] + g[1, 1])
    d_rot = float(np.abs(ns.rot[full] - theta).max())
    d_om = float(np.abs(ns.om[full] / OMEGA - 1.0).max())
    sig = corotated(ns.sig[full], ns.rot[full])
    ref = corotated_cell_stress(cs, np.asarray(new.mca.model.x0)[full], MAT, radius)
    scale = float(np.abs(ref).max())
    d_sig = float(np.abs(sig - ref).max() / scale)
    w_max = 0.0
    for _ in range(20):
        new.coupler.step(25)
        w_max = max(w_max, wave(new) / stored(new))
    print(f"{case} spinning: rotation {d_rot:.2e} rad off omega t, spin {d_om:.2e} of omega "
          f"off; co-rotated stress {d_sig:.2e}; jump {new.conversion_energy / total:+.2e} of "
          f"the total (spin {(spin1 - spin0) / total:+.2e}, orbital {(orb1 - orb0) / total:+.2e}"
          f"), book against the rigid motion {book:+.2e}; wave {w_max:.2e}")
    return {"full": int(full.sum()), "rot": d_rot, "om": d_om, "sig": d_sig, "book": book,
            "jump": new.conversion_energy / total, "wave": w_max}


@pytest.mark.parametrize("case", ["tension", "shear"])
def test_conversion_patch_gmsh_spin(tmp_path, case):
    """The spin case on the gmsh plate of test_zone_growth.py::test_conversion_patch_coupled
    (18 x 14 mm, triangles of 1 mm in zone and layer, h/d = 2 with the consistent weights):
    the same rigid motion (omega = 20 rad/s about a centre 10 mm above the middle), its four
    edges on that rotation, the continuum corotational, strain 1e-5, the 2 x 2 mm right of the
    zone converted after 50 steps. Measured (tension / shear):

    - rotation 1.1e-8 / 8.3e-9 rad off omega t (checked at 1.2e-7); spin 6.3e-3 / 2.0e-3 of
      omega off (the continuum's own velocity field on 1 mm cells after 50 steps, with the
      layer's motion; checked at 6e-2);
    - co-rotated stress against the continuum's cell average 8.3e-4 / 6.3e-4 of max|sigma|
      (as without spin; checked at the issue's 1e-3);
    - the book against the rigid motion's change −1.4e-6 / −6.7e-7 of the total (the motion
      after 50 steps is not exactly rigid; checked at 1.5e-5); the jump −4.2e-5 / −4.7e-5 of
      the total (spin +1.0e-5, orbital −5.4e-5 / −5.6e-5; checked at 5e-4, the issue's gmsh
      bound 1e-3);
    - the wave over the next 500 steps 3.3e-6 / 2.3e-6 of the stored (checked at the issue's
      1e-5; the layer's own, as without spin).
    """
    import test_zone_growth as G
    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load
    from mca_fem.scene import MCASettings, MeshBuilder, Scene, Support
    from mca_fem.scene_parts import FEMSettings

    centre = np.array([G.L / 2, G.H / 2 + 0.01])
    held = [Support(b, "rotation", centre=list(centre), omega=OMEGA)
            for b in ("left", "right", "bottom", "top")]
    sc = Scene(MeshBuilder("rectangle", {"L": G.L, "H": G.H, "h": 1.5e-3, "zone": G.ZONE,
                                         "layer": G.LAYER, "h_zone": 1e-3}),
               {"mca_zone": MAT, "handshake": MAT, "domain": MAT},
               MCASettings(radius=G.R_AUT, zone="mca_zone"), end_time=1e-6, supports=held,
               fem=FEMSettings(formulation="corotational"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), tmp_path)
    assert cs.coupler.weights.report.applied
    z = G.ZONE
    blk = ([z[2], z[1]], [z[2] + 2e-3, z[3]])
    out = _spin_conversion(cs, sc, _grad(case) * 100.0, centre, blk, G.R_AUT, tmp_path, case)
    assert out["full"] >= 20
    assert out["rot"] <= 1.2e-7 and out["om"] <= 6e-2
    assert abs(out["book"]) <= 1.5e-5
    assert abs(out["jump"]) <= 5e-4
    assert out["sig"] <= 1e-3
    assert out["wave"] <= 1e-5
