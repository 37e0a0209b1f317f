"""TOML case files: round trip, and the message of every kind of bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from mca_fem.case import CaseError, dump_case, load_case, parse_case
from mca_fem.scene import (FlatPunch, Load, MCASettings, MeshBuilder, Output, Scene, Support,
                           bar_in_tension, glass, punch_on_block)

EXAMPLE = Path(__file__).parents[2] / "examples" / "cases" / "bar_tension.toml"

GOOD = """
end_time = 1e-5
[geometry]
builder = "rectangle"
args = { L = 0.02, H = 0.004, h = 0.001 }
[materials.domain]
E = 70e9
nu = 0.22
rho = 2500.0
[mca]
radius = 1e-4
[[supports]]
boundary = "left"
"""


def _full_scene() -> Scene:
    base = bar_in_tension(material=glass(1.2e-3))
    return Scene(base.geometry, base.materials, MCASettings(radius=1e-4, band=1.5, safety=0.8,
                                                            fine_ratio=2.5),
                 base.end_time, base.supports,
                 loads=[Load("top", "pressure", 1e6, [[0, 0], [1e-6, 1]]),
                        Load("bottom", "traction", [0.0, -2e5])],
                 impactors=[FlatPunch([0.03, 0], [-1, 0], [-5, 0], friction=0.1, name="p")],
                 output=Output(frames=3, energy_every=7, progress=False), name="full")


def test_round_trip_is_exact():
    """dump -> parse gives back an equal Scene (every record, float for float)."""
    for scene in (_full_scene(), punch_on_block()):
        again = parse_case(dump_case(scene))
        assert again == scene


def test_example_case_parses():
    scene = load_case(EXAMPLE)
    assert scene.name == "bar_tension" and scene.supports[1].velocity == (2.0, 0.0)
    assert parse_case(dump_case(scene)) == scene


def test_relative_geometry_path_is_taken_from_the_case_folder(tmp_path):
    (tmp_path / "c.toml").write_text(GOOD.replace('builder = "rectangle"\nargs = { L = 0.02, '
                                                  'H = 0.004, h = 0.001 }', 'path = "p.msh"'))
    assert load_case(tmp_path / "c.toml").geometry == str(tmp_path / "p.msh")


@pytest.mark.parametrize("edit, message", [
    (lambda s: s + "colour = 1\n", "unknown key 'colour' in [supports[0]]; allowed:"),
    (lambda s: s.replace("[mca]\n", "[mca]\nshape = 2\n"), "unknown key 'shape' in [mca]"),
    (lambda s: "foo = 1\n" + s, "unknown key 'foo' in the top level"),
    (lambda s: s.replace("E = 70e9", 'E = "stiff"'), "[materials.domain].E must be a number"),
    (lambda s: s.replace("radius = 1e-4", "radius = [1e-4]"), "[mca].radius must be a number"),
    (lambda s: s + 'kind = "velocity"\nvelocity = "fast"\n',
     "[supports[0]].velocity must be a vector"),
    (lambda s: s + "history = [1, 2]\n", "must be a list of [time, scale] pairs"),
    (lambda s: s.replace("nu = 0.22\n", ""), "missing key 'nu' in [materials.domain]"),
    (lambda s: s.replace("end_time = 1e-5\n", ""), "missing key 'end_time' in the top level"),
    (lambda s: s.replace("end_time = 1e-5", "end_time = -1.0"), "end_time [s] must be > 0"),
    (lambda s: s.replace("end_time = 1e-5", "end_time = 0"), "end_time [s] must be > 0"),
    (lambda s: s.replace("nu = 0.22", "nu = 0.7"), "nu (Poisson's ratio) must lie in (-1, 0.5)"),
    (lambda s: s.replace("radius = 1e-4", "radius = 1e-4\nsafety = 1.5"),
     "mca.safety must lie in (0, 1]"),
    (lambda s: s.replace("radius = 1e-4", 'radius = 1e-4\npacking = "cubic"'),
     "mca.packing must be one of"),
    (lambda s: s.replace("radius = 1e-4", "radius = 1e-4\nfine_ratio = 0.5"),
     "mca.fine_ratio must be >= 1"),
    (lambda s: s + 'kind = "glued"\n', "kind must be one of ('fixed', 'velocity', 'rotation')"),
    (lambda s: s + 'kind = "velocity"\n', "kind 'velocity' needs velocity"),
    (lambda s: s + "history = [[1e-6, 1], [0, 0]]\n", "strictly increasing"),
    (lambda s: s.replace('builder = "rectangle"', 'builder = "circle"'),
     "geometry builder 'circle' is not one of"),
    (lambda s: s.replace('builder = "rectangle"', 'path = "x.msh"\nbuilder = "rectangle"'),
     "needs exactly one of 'builder'"),
    (lambda s: s.replace("[materials.domain]", "[materials.domain.fracture]\nkind = \"strain\"\n"
                         "[materials.domain]"), "Fracture('strain') needs eps_crit > 0"),
    (lambda s: s + "[output]\nframes = 2.5\n", "[output].frames must be a integer"),
    (lambda s: s + "[[impactors]]\nkind = \"wedge\"\npoint = [0, 0]\nnormal = [1, 0]\n"
                   "velocity = [1, 0]\n", "kind must be 'flat_punch' or 'ball'"),
    (lambda s: s + "[[impactors]]\nkind = \"ball\"\npoint = [0, 0]\nnormal = [1, 0]\n"
                   "velocity = [1, 0]\n", "unknown key 'point' in [impactors[0]]"),
    (lambda s: s + "[[impactors]]\npoint = [0, 0]\nnormal = [0, 0]\nvelocity = [1, 0]\n",
     "normal must be non-zero"),
    (lambda s: s + "[[supports]]\nboundary = \"left\"\n", "have more than one support"),
    (lambda s: s + "[[", "not valid TOML"),
])
def test_bad_input_messages(edit, message):
    with pytest.raises(CaseError) as err:
        parse_case(edit(GOOD), "case.toml")
    assert message in str(err.value)
    assert str(err.value).startswith("case.toml")


def test_missing_file_and_unwritable_scenes(tmp_path):
    with pytest.raises(CaseError, match="cannot read the case file"):
        load_case(tmp_path / "none.toml")
    scene = bar_in_tension()
    with pytest.raises(ValueError, match="geometry is a function"):
        dump_case(Scene(lambda m: None, scene.materials, scene.mca, 1.0))
    with pytest.raises(ValueError, match="history given as a function"):
        dump_case(Scene(scene.geometry, scene.materials, scene.mca, 1.0,
                        [Support("right", "velocity", [1, 0], lambda t: 1.0)]))


def test_record_checks():
    with pytest.raises(ValueError, match="must be a .geo or .msh file"):
        Scene("plate.stl", {"domain": glass()}, MCASettings(1e-4), 1.0)
    with pytest.raises(ValueError, match="fixed' takes no velocity"):
        Support("left", "fixed", [1, 0])
    with pytest.raises(ValueError, match="kind must be one of"):
        Load("top", "shear", 1.0)
    with pytest.raises(ValueError, match="same number of components"):
        FlatPunch([0, 0], [1, 0, 0], [1, 0])
    with pytest.raises(ValueError, match="band"):
        MCASettings(1e-4, band=0)
    with pytest.raises(ValueError, match="materials must name at least one cell group"):
        Scene(MeshBuilder("rectangle", {}), {}, MCASettings(1e-4), 1.0)
