"""``run(scene, mode="coupled")`` on the disc-impact scene (:func:`mca_fem.scene.plate_impact`).

References:
- the same scene all-MCA (``mode="mca"``, same lattice, same disc): with the plate elastic,
  the disc's rebound velocity within 2 % and both energy books closed to 2e-3 of the input;
  with the glass breaking, broken pairs, damaged area and rebound within 10 % (issue #6), and
  the energy books within 1 %;
- the handshake weights: α = 0 on the zone boundary, 1 on the layer's outer boundary, and the
  linear ramp of the distance across the straight part of the layer (1e-9);
- the FE region is the mesh less the zone: its cells, and its piece of the 'top' group (the plate
  top less the zone's width), exactly.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from mca_fem import run
from mca_fem.scene import plate_impact


def _run(tmp_path_factory, mode: str, eps_crit: float, name: str):
    out = tmp_path_factory.mktemp(name) / "out"
    scene = plate_impact(speed=20.0, eps_crit=eps_crit, frames=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run(scene, mode, out, progress=False)


@pytest.fixture(scope="module")
def elastic(tmp_path_factory):
    # eps_crit far above any strain here: nothing breaks
    return {m: _run(tmp_path_factory, m, 1.0, f"el_{m}") for m in ("coupled", "mca")}


@pytest.fixture(scope="module")
def brittle(tmp_path_factory):
    return {m: _run(tmp_path_factory, m, 1e-3, f"br_{m}") for m in ("coupled", "mca")}


def _rebound(res) -> float:
    return res.summary["projectiles"]["disc"]["residual_velocity"][1]


def test_elastic_impact_matches_all_mca(elastic):
    c, m = elastic["coupled"], elastic["mca"]
    assert c.status == m.status == "completed"
    assert c.summary["broken_pairs"] == m.summary["broken_pairs"] == 0
    assert _rebound(m) > 0  # the disc bounced back up
    assert _rebound(c) == pytest.approx(_rebound(m), rel=0.02)
    for res in (c, m):
        assert abs(res.summary["residual_over_input"]) <= 2e-3, res.summary
    assert c.summary["automata"] < 0.25 * m.summary["automata"]  # automata only in the zone


def test_brittle_impact_matches_all_mca(brittle):
    c, m = brittle["coupled"], brittle["mca"]
    assert c.status == m.status == "completed"
    for key in ("broken_pairs", "damaged_area"):
        assert c.summary[key] == pytest.approx(m.summary[key], rel=0.10), key
    assert _rebound(c) == pytest.approx(_rebound(m), rel=0.10)
    for res in (c, m):
        assert abs(res.summary["residual_over_input"]) <= 0.01, res.summary


def test_coupled_outputs(brittle):
    res = brittle["coupled"]
    out, s = res.out, res.summary
    for name in ("damage.png", "energy.png", "energy.csv", "loads.csv", "automata.pvd",
                 "fields.bp", "summary.json"):
        assert (out / name).exists(), name
    assert json.loads((out / "summary.json").read_text())["mode"] == "coupled"
    assert s["subcycles"] >= 1 and s["overlap_automata"] > 0 and s["fe_nodes"] > 0
    assert s["displacement_mismatch_m"] <= 1e-12  # the layer automata follow the FE field
    header = (out / "loads.csv").read_text().splitlines()[0].split(",")
    assert "disc_vel_y" in header and "bottom_force_y" in header


def test_weights_ramp_across_the_layer(tmp_path):
    import dolfinx_solver  # noqa: F401

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem.geometry import load

    scene = plate_impact()
    geo = load(scene.geometry)
    cs = build_coupled(scene, geo, tmp_path)
    alpha = cs.coupler.coupled.weights.alpha
    x = cs.fe.model.alpha.function_space.tabulate_dof_coordinates()[:, :2]
    W, H, zw, zh, layer = 0.06, 0.03, 0.02, 0.01, 0.001  # plate_impact defaults
    x0, y0 = 0.5 * (W - zw), H - zh
    below = (np.abs(x[:, 0] - 0.5 * W) < 0.5 * zw - layer) & (x[:, 1] > y0 - layer - 1e-9) & (
        x[:, 1] < y0 + 1e-9)
    assert below.sum() > 5
    assert np.allclose(alpha[below], (y0 - x[below, 1]) / layer, atol=1e-9)
    outside = (x[:, 1] < y0 - layer - 1e-9) | (x[:, 0] < x0 - layer - 1e-9)
    assert np.all(alpha[outside] == 1.0)
    # the FE region: the mesh without the zone; 'top' keeps the plate top less the zone
    from mca_fem.mca.geometry_fill import facet_coordinates

    xf, _ = facet_coordinates(cs.geo_fe, "top")
    assert np.linalg.norm(xf[:, 1] - xf[:, 0], axis=1).sum() == pytest.approx(W - zw, rel=1e-9)
    assert cs.geo_fe.num_entities_global("handshake") == geo.num_entities_global("handshake")


def test_bad_input_names_the_group_and_the_numbers(tmp_path):
    from dataclasses import replace

    base = plate_impact()
    with pytest.raises(ValueError, match="mca.zone"):
        run(replace(base, mca=replace(base.mca, zone=None)), "coupled", tmp_path / "a",
            progress=False)
    thin = plate_impact(layer=3e-4)  # below two automaton diameters (1 mm)
    with pytest.raises(ValueError, match=r"'handshake'.*narrowest.*two automaton|2 automaton"):
        run(thin, "coupled", tmp_path / "b", progress=False)
    coarse = plate_impact(h_zone=5e-3, layer=5e-3)  # h/d = 10 in the layer
    with pytest.raises(ValueError, match=r"h/d"):
        run(coarse, "coupled", tmp_path / "c", progress=False)
    mixed = replace(base, materials={**base.materials,
                                     "domain": base.materials["domain"].with_(E=50e9)})
    with pytest.raises(ValueError, match="share one elastic material"):
        run(mixed, "coupled", tmp_path / "d", progress=False)
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())


@pytest.mark.parametrize("breakable", [False, True])
def test_crack_reaching_the_layer_warns_and_energy_closes(tmp_path, breakable):
    """A zone too small for the cone crack (8 x 4 mm): the crack reaches the handshake layer.
    The run completes with one LayerCrackWarning, the energy book closes within 1 % of the
    input, and with ``mca.layer_breakable`` (a breakable layer material) the layer's own pairs
    break too (measured: 251 pairs at the layer against 33 when it is unbreakable)."""
    from dataclasses import replace

    from mca_fem.coupled_run import LayerCrackWarning

    sc = plate_impact(speed=20.0, zone_w=0.008, zone_h=0.004, frames=2)
    sc = replace(sc, mca=replace(sc.mca, layer_breakable=breakable),
                 materials={**sc.materials, "handshake": sc.materials["mca_zone"]})
    with pytest.warns(LayerCrackWarning, match="reached the handshake layer"):
        res = run(sc, "coupled", tmp_path / "o", progress=False)
    s = res.summary
    assert res.status == "completed"
    assert abs(s["residual_over_input"]) <= 0.01
    assert s["layer_broken_pairs"] > 0 and s["warnings"]
    if breakable:
        assert s["layer_broken_pairs"] > 3 * 33  # the layer's own pairs break as well
    else:
        # no bond between two automata of the (unbreakable) layer material breaks; bonds of a
        # zone automaton to a layer automaton do (the mirror rule)
        from mca_fem.mca import params as P

        cs = res.solver
        st, nbr, cap = cs.mca.state.st, cs.mca.state.nbr, cs.mca.model.capacity
        rows = np.repeat(np.arange(cs.mca.model.n), cap)
        b = cs.mca.model.bonds
        mid = cs.mca.model.mid  # 0: zone, 1: layer (build order), then projectiles
        both_layer = (mid[b[:, 0]] == 1) & (mid[b[:, 1]] == 1)
        assert both_layer.sum() > 100
        linked = set(zip(rows[st == P.LINKED].tolist(), nbr[st == P.LINKED].tolist()))
        assert all((int(i), int(j)) in linked for i, j in b[both_layer])
