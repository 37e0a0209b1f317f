"""A growing zone at a supported face (issue 14, item 6; :func:`mca_fem.zone_growth.
check_supports`): a driven face (velocity, rotation) is not converted to automata, the run stops
with a GrowthError naming the support's group, recorded and with a checkpoint that restarts; a
held face (fixed) is converted, its new automata held as an all-automata run holds them.

The scene: a 24 x 12 mm glass plate (r = 0.25 mm) held on 'bottom', its first zone 6 x 4 mm
under the top edge 4 mm from the face 'right', hit above the zone by the steel disc; the
contact trigger's margin of 14 diameters (7 mm) takes the zone to 'right' at the first check
(and leaves the layer room on the other sides).
"""

import warnings
from dataclasses import replace

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np
import pytest


def _scene(kind: str, end_time: float = 1e-6):
    from mca_fem.scene import Support, plate_impact

    sc = plate_impact(W=0.024, H=0.012, zone_w=0.006, zone_h=0.004, layer=1e-3,
                      radius=2.5e-4, h=1.5e-3, R=0.75e-3, speed=20.0, frames=1,
                      end_time=end_time, grow=True)
    geometry = replace(sc.geometry, args={**sc.geometry.args,
                                          "zone": [0.014, 0.008, 0.020, 0.012]})
    disc = sc.projectiles[0]
    disc = replace(disc, center=[0.017, disc.center[1]])
    side = (Support("right", "velocity", velocity=[0.0, 0.0]) if kind == "velocity"
            else Support("right"))
    return replace(sc, geometry=geometry, projectiles=[disc],
                   supports=[Support("bottom"), side],
                   mca=replace(sc.mca, grow_margin=14.0))


def _run(scene, out):
    import mca_fem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mca_fem.run(scene, "coupled", out, progress=False)


def test_a_driven_face_stops_the_growth_with_a_checkpoint_that_restarts(tmp_path):
    """The velocity-driven face 'right': the run stops ("stopped") at the first growth check
    with the message naming 'right', its energy record at the stop and a checkpoint; the
    restart from it stops again one FE step later (its first check) with the same message; with
    'right' held instead (scene.toml edited) the restart grows the zone onto it and runs on to
    the end time from that checkpoint."""
    from mca_fem.restart import restart

    out = tmp_path / "run"
    res = _run(_scene("velocity"), out)
    msg = res.summary["message"]
    print("\nstopped:", msg)
    assert res.status == "stopped"
    assert "the support on 'right'" in msg and "kind 'velocity'" in msg
    assert res.summary["zone"]["conversions"] == 0
    info = res.summary["restart"]
    assert info["available"] and (out / info["checkpoint"]).is_dir()
    t_stop = res.summary["end_time_s"]
    assert 0 < t_stop < 1e-6
    again = restart(out, progress=False)
    # the restart's first check comes after its first FE step: the same stop one step later
    dt = again.solver.coupler.dt
    t_again = again.summary["end_time_s"]
    print(f"stopped at t = {t_stop:.6g} s, restarted and stopped at {t_again:.6g} s (dt "
          f"{dt:.6g} s)")
    assert again.status == "stopped"
    assert again.summary["message"] == msg.replace(f"t = {t_stop:.6g} s", f"t = {t_again:.6g} s")
    assert t_again - t_stop == pytest.approx(dt, rel=1e-9)
    text = (out / "scene.toml").read_text()
    driven = 'boundary = "right"\nkind = "velocity"\nvelocity = [0.0, 0.0]'
    assert driven in text
    (out / "scene.toml").write_text(text.replace(driven, 'boundary = "right"\nkind = "fixed"'))
    final = restart(out, progress=False)
    print("restarted with 'right' held:", final.status, final.summary["end_time_s"],
          final.summary["zone"]["conversions"], "conversions")
    assert final.status == "completed" and final.summary["zone"]["conversions"] >= 1
    assert abs(final.summary["end_time_s"] - 1e-6) <= final.solver.coupler.dt  # to its step
    rows = (out / "energy.csv").read_text().splitlines()
    t = [float(r.split(",")[1]) for r in rows[1:]]
    assert t_stop in t and np.all(np.diff(t) > 0)  # one record at the stop, then on


def test_a_held_face_is_converted_and_its_automata_held(tmp_path):
    """The fixed face 'right': the zone grows onto it (one event or more, no stop) and the
    automata within a radius of x = 24 mm outside the FE carry the support: at rest at the end
    (|v| = 0 exactly, as the all-MCA run's held automata)."""
    res = _run(_scene("fixed"), tmp_path / "run")
    assert res.status == "completed", res.summary.get("message")
    assert res.summary["zone"]["conversions"] >= 1
    cs = res.solver
    mca = cs.mca
    x0 = np.asarray(mca.model.x0)[: cs.n_body]
    on_face = x0[:, 0] > 0.024 - 1.5 * 2.5e-4
    held = cs.groups.get("right")
    print(f"\nautomata on the face {int(on_face.sum())}, held there "
          f"{0 if held is None else held.size}")
    assert held is not None and held.size > 0
    assert np.all(on_face[held])
    assert np.abs(mca.state.v[held]).max() == 0.0


def test_check_supports_on_a_grown_geometry():
    """check_supports on the scene's first mesh grown by the cells whose centres lie within
    3 mm of 'right' above y = 6 mm (zone_growth.grown_geometry): refused for the velocity and
    the rotation support on 'right' (the message names the group and the kind), passed for a
    fixed one and for a support the zone does not reach ('left'); a free spin is refused under
    MPI only (ranks = 2); the unchanged geometry passes for any kind."""
    import dolfinx.mesh as dm

    from mca_fem.fem.geometry import load
    from mca_fem.scene import Support
    from mca_fem.zone_growth import GrowthError, GrowthEvent, check_supports, grown_geometry

    sc = _scene("velocity")
    geo = load(sc.geometry)
    n = geo.mesh.topology.index_map(2).size_local
    mid = dm.compute_midpoints(geo.mesh, 2, np.arange(n, dtype=np.int32))
    add = np.flatnonzero((mid[:, 0] > 0.021) & (mid[:, 1] > 0.006)).astype(np.int64)
    grown, _ = grown_geometry(geo, sc.mca, GrowthEvent(add, 1e-3, 1.0))
    kinds = {"velocity": Support("right", "velocity", velocity=[0.0, 0.0]),
             "rotation": Support("right", "rotation", centre=[0.0, 0.0], omega=0.0),
             "fixed": Support("right"), "left": Support("left", "velocity", velocity=[0.0, 0.0]),
             "free": Support("right", spin="free")}
    for name, sup in kinds.items():
        scene = replace(sc, supports=[Support("bottom"), sup])
        check_supports(geo, geo, scene, 0.0, ranks=2)  # nothing new in the zone
        if name in ("velocity", "rotation"):
            with pytest.raises(GrowthError, match=f"the support on 'right'.*kind '{name}'"):
                check_supports(geo, grown, scene, 1e-6)
        elif name == "free":
            check_supports(geo, grown, scene, 1e-6)
            with pytest.raises(GrowthError, match="spin 'free'"):
                check_supports(geo, grown, scene, 1e-6, ranks=2)
        else:
            check_supports(geo, grown, scene, 1e-6, ranks=2)
