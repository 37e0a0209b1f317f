"""What docs/scenes.md and docs/physical-groups.md promise a user writing a scene:

* every builder ``MeshBuilder`` accepts has a row in the builders table of docs/scenes.md that
  names each of its arguments;
* a ``.geo`` needs no ``Mesh`` command (the loader meshes it) and one that meshes itself keeps
  its own mesh (here: ``Mesh 2; RefineMesh;`` gives 4x the cells);
* a mesh with zero-volume or inverted cells is refused with where they are (the centres of
  the first cells; reference: the hand-written cells' centroids);
* the TOML example of docs/scenes.md lists every material key of the case schema and shows
  ``[[projectiles]]``.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from mca_fem import meshes
from mca_fem.case import SCHEMA
from mca_fem.fem.geometry import load

DOCS = Path(__file__).resolve().parents[2] / "docs"
SCENES = (DOCS / "scenes.md").read_text(encoding="utf-8")
BUILDERS = sorted(n for n in meshes.__all__ if n not in ("box_field", "threshold", "use_fields"))


def _builders_table() -> dict[str, str]:
    part = SCENES.split("## Geometry builders", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in part.splitlines():
        m = re.match(r"\| `(\w+)`( \(3D\))? \|(.*)", line)
        if m:
            rows[m.group(1)] = m.group(3)
    return rows


@pytest.mark.parametrize("name", BUILDERS)
def test_every_builder_and_argument_is_documented(name):
    rows = _builders_table()
    assert name in rows, f"docs/scenes.md has no row for the builder {name!r}"
    args = rows[name].split("|")[0]
    for param in inspect.signature(getattr(meshes, name)).parameters:
        assert f"`{param}`" in args, f"{name}: argument {param!r} is not documented"
    assert f"`{name}`" in SCENES.split("| `MeshBuilder` |", 1)[1].split("\n", 1)[0]


def test_toml_example_has_every_material_key_and_projectiles():
    example = SCENES.split("## TOML case files", 1)[1].split("```toml", 1)[1].split("```")[0]
    for key in SCHEMA["material"]:
        assert re.search(rf"\b{key}\b", example), key
    assert "[[projectiles]]" in example
    for key in SCHEMA["projectile"]:
        assert f"{key} =" in example, key


_GEO = """SetFactory("OpenCASCADE");
Rectangle(1) = {0, 0, 0, 0.02, 0.01};
Physical Surface("domain") = {1};
Physical Curve("left") = {4};
MeshSize{:} = 0.002;
"""


def test_geo_needs_no_mesh_command(tmp_path):
    plain, meshed = tmp_path / "plain.geo", tmp_path / "meshed.geo"
    plain.write_text(_GEO)
    meshed.write_text(_GEO + "Mesh 2;\nRefineMesh;\n")
    n = [load(f).mesh.topology.index_map(2).size_global for f in (plain, meshed)]
    assert n[0] > 50 and n[1] == 4 * n[0]


def _msh(path: Path, nodes, cells) -> Path:
    lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$PhysicalNames", "1", '2 1 "domain"',
             "$EndPhysicalNames", "$Nodes", str(len(nodes))]
    lines += [f"{i + 1} {x} {y} 0" for i, (x, y) in enumerate(nodes)]
    lines += ["$EndNodes", "$Elements", str(len(cells))]
    lines += [f"{i + 1} 2 2 1 1 " + " ".join(map(str, c)) for i, c in enumerate(cells)]
    path.write_text("\n".join(lines + ["$EndElements"]) + "\n")
    return path


def test_bad_cells_are_located(tmp_path):
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    zero = _msh(tmp_path / "zero.msh", sq + [(2, 0), (3, 0)],
                [(1, 2, 3), (1, 3, 4), (1, 2, 5), (2, 5, 6)])
    with pytest.raises(ValueError) as err:
        load(zero)
    assert str(err.value) == f"{zero}: 2 cell(s) of zero volume, centred at (1, 0), (2, 0) [m]"
    inverted = _msh(tmp_path / "inv.msh", sq + [(2, 0), (2, 1)],
                    [(1, 2, 3), (1, 3, 4), (2, 5, 6), (2, 3, 6)])
    with pytest.raises(ValueError) as err:
        load(inverted)
    assert str(err.value) == (f"{inverted}: 1 inverted cell(s) (negative Jacobian "
                              f"determinant), centred at (1.33333, 0.666667) [m]")
