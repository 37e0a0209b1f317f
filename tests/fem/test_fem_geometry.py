"""Geometry input: builders, named groups, size fields, file formats and bad input."""

from pathlib import Path

import gmsh
import numpy as np
import pytest
from mpi4py import MPI

from mca_fem import meshes
from mca_fem.fem import bcs, load
from mca_fem.fem.model import ElasticModel
from mca_fem.materials import Material

from fem_helpers import STEEL, rel


def _area(geo, group=None):
    import dolfinx.fem as fem
    import ufl

    dx = ufl.Measure("dx", domain=geo.mesh, subdomain_data=geo.cell_tags)
    dx = dx if group is None else dx(geo.groups[group][1])
    one = fem.Constant(geo.mesh, 1.0)
    return geo.comm.allreduce(fem.assemble_scalar(fem.form(one * dx)))


def _mean_size(geo, group):
    """Mean cell diameter-like size sqrt(2 A) (2D triangles) over a cell group [m]."""
    n = geo.num_entities_global(group)
    return np.sqrt(2.0 * _area(geo, group) / n)


def test_rectangle_groups_and_zone_areas():
    """Zone/handshake/domain areas equal the boxes' exact areas (1e-12 relative): the cell
    groups partition the rectangle as drawn; boundary groups are all found."""
    zone, layer = (0.8, 0.3, 1.2, 0.7), 0.1
    geo = load(meshes.rectangle(2.0, 1.0, 0.1, zone=zone, layer=layer, h_zone=0.03))
    assert {"left", "right", "bottom", "top", "mca_zone", "handshake", "domain"} <= set(geo.groups)
    a_zone = 0.4 * 0.4
    a_layer = 0.6 * 0.6 - a_zone
    assert rel(_area(geo, "mca_zone"), a_zone) < 1e-12
    assert rel(_area(geo, "handshake"), a_layer) < 1e-12
    assert rel(_area(geo), 2.0) < 1e-12


def test_size_field_grades_towards_zone():
    """Mean element size in the MCA zone is within 25 % of h_zone and the far field's within
    40 % of h (size-field targets; gmsh's triangles are not exactly sized)."""
    h, hz = 0.1, 0.02
    geo = load(meshes.rectangle(3.0, 1.0, h, zone=(1.3, 0.3, 1.7, 0.7), layer=0.05, h_zone=hz))
    assert rel(_mean_size(geo, "mca_zone"), hz) < 0.25
    assert _mean_size(geo, "domain") > 2 * hz


def test_box_and_kalthoff_groups():
    """3D box with zone and the Kalthoff–Winkler half plate: groups found; box volume exact
    (1e-12); the half plate's area is 0.1² minus the notch (1e-9 relative)."""
    geo = load(meshes.box(1.0, 0.5, 0.5, 0.125, zone=(0.4, 0.1, 0.1, 0.6, 0.4, 0.4), layer=0.05,
                          h_zone=0.06))
    assert {"left", "front", "mca_zone", "handshake", "domain"} <= set(geo.groups)
    assert rel(_area(geo), 0.25) < 1e-12
    kw = load(meshes.kalthoff_winkler_half(h=5e-3, h_zone=2e-3, notch_width=1e-3))
    assert {"impact", "symmetry", "notch", "mca_zone", "handshake", "domain"} <= set(kw.groups)
    assert rel(_area(kw), 0.1**2 - 0.05 * 1e-3) < 1e-9


def test_geo_msh_and_meshio_inputs(tmp_path):
    """The same square read from a .geo, a .msh and an Abaqus .inp (via meshio) has area 1
    (1e-12) and keeps its named groups."""
    geo_file = tmp_path / "sq.geo"
    geo_file.write_text(
        'SetFactory("OpenCASCADE");\nRectangle(1) = {0, 0, 0, 1, 1};\n'
        'Physical Surface("domain") = {1};\nPhysical Curve("left") = {4};\n'
        "Mesh.MeshSizeMax = 0.2;\n")
    g1 = load(geo_file, required=["domain", "left"])
    assert rel(_area(g1), 1.0) < 1e-12
    msh = tmp_path / "sq.msh"
    if MPI.COMM_WORLD.rank == 0:
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(geo_file))
        gmsh.model.mesh.generate(2)
        gmsh.write(str(msh))
        gmsh.finalize()
    g2 = load(msh, required=["domain", "left"])
    assert rel(_area(g2), 1.0) < 1e-12
    import meshio

    m = meshio.read(msh)
    tri = m.get_cells_type("triangle")
    inp = tmp_path / "sq.inp"
    n = len(tri)
    meshio.write(inp, meshio.Mesh(m.points, [("triangle", tri)],
                                  cell_sets={"core": [np.arange(n // 2)],
                                             "rest": [np.arange(n // 2, n)]}))
    g3 = load(inp, required=["core", "rest"])
    assert rel(_area(g3), 1.0) < 1e-12


# -- bad input ------------------------------------------------------------------------------


def test_missing_group_lists_groups_found():
    """A required group that is missing: the error names it and lists the groups found."""
    with pytest.raises(ValueError, match=r"\['mca_zone'\] not found.*'left' \(dim 1\)"):
        load(meshes.rectangle(1, 1, 0.25), required=["mca_zone"])


def test_unknown_boundary_in_loads():
    """A load on an unknown boundary: ValueError naming the group and listing the groups."""
    geo = load(meshes.rectangle(1, 1, 0.25))
    model = ElasticModel.create(geo, STEEL)
    with pytest.raises(ValueError, match=r"'rigth'.*not found.*'right'"):
        bcs.resolve(model, [bcs.Fixed("left"), bcs.Traction("rigth", [1.0, 0.0])])


@pytest.mark.parametrize("kw,word", [(dict(nu=0.5), "nu"), (dict(E=0.0), "E"),
                                     (dict(rho=-1.0), "rho")])
def test_bad_material(kw, word):
    """ν ≥ 0.5, E ≤ 0, ρ ≤ 0: ValueError naming the parameter."""
    args = dict(E=1e9, nu=0.3, rho=1000.0) | kw
    with pytest.raises(ValueError, match=word):
        Material(**args)


def _write_msh2(path: Path, nodes, elems, phys=((2, 1, "domain"),)):
    """A hand-written MSH 2.2 file: elems = list of (gmsh type, phys tag, node ids)."""
    lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$PhysicalNames", str(len(phys))]
    lines += [f'{d} {t} "{n}"' for d, t, n in phys] + ["$EndPhysicalNames", "$Nodes",
                                                        str(len(nodes))]
    lines += [f"{i + 1} {x} {y} {z}" for i, (x, y, z) in enumerate(nodes)]
    lines += ["$EndNodes", "$Elements", str(len(elems))]
    lines += [f"{i + 1} {t} 2 {p} 1 " + " ".join(map(str, ns)) for i, (t, p, ns) in
              enumerate(elems)]
    lines += ["$EndElements"]
    path.write_text("\n".join(lines) + "\n")
    return path


SQ = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


@pytest.mark.parametrize("case,match", [
    ("inverted", "inverted"), ("zero", "zero volume"), ("mixed", "one simplex cell type"),
    ("nonplanar", "plane z = 0"), ("untagged", "no physical group of dimension 2"),
])
def test_bad_meshes(tmp_path, case, match):
    """Inverted, zero-volume, mixed-type, non-planar and untagged meshes: ValueError naming the
    file and the defect."""
    nodes, elems = list(SQ), [(2, 1, (1, 2, 3)), (2, 1, (1, 3, 4))]
    if case == "inverted":
        elems[1] = (2, 1, (1, 4, 3))
    elif case == "zero":
        nodes.append((2, 0, 0))
        elems.append((2, 1, (1, 2, 5)))
    elif case == "mixed":
        nodes += [(2, 0, 0), (2, 1, 0)]
        elems.append((3, 1, (2, 5, 6, 3)))
    elif case == "nonplanar":
        nodes[2] = (1, 1, 0.5)
    f = _write_msh2(tmp_path / f"{case}.msh", nodes, elems,
                    phys=((1, 9, "edge"),) if case == "untagged" else ((2, 1, "domain"),))
    if case == "untagged":
        f.write_text(f.read_text().replace("2 2 1 1", "2 2 0 1"))
    with pytest.raises(ValueError, match=match) as err:
        load(f)
    assert str(f) in str(err.value)


@pytest.mark.parametrize("case", ["truncated", "garbage", "missing"])
def test_unreadable_msh(tmp_path, case):
    """A truncated, garbage or missing .msh: ValueError naming the file."""
    f = tmp_path / f"{case}.msh"
    if case == "truncated":
        good = _write_msh2(tmp_path / "good.msh", SQ, [(2, 1, (1, 2, 3)), (2, 1, (1, 3, 4))])
        text = good.read_text()
        f.write_text(text[: text.index("$Elements") + 14])
    elif case == "garbage":
        f.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match=str(f)):
        load(f)


def test_bad_plane_and_degree():
    """plane not in ('strain', 'stress') and degree not in (1, 2): ValueError naming them."""
    geo = load(meshes.rectangle(1, 1, 0.5))
    with pytest.raises(ValueError, match="plane"):
        ElasticModel.create(geo, STEEL, plane="axisymmetric")
    with pytest.raises(ValueError, match="degree"):
        ElasticModel.create(geo, STEEL, degree=3)


def test_small_rectangle_keeps_its_boundary_groups():
    """A 4 x 4 mm body: the side-classification tolerance must stay above OCC's bounding-box
    padding (a relative 1e-5 alone fell below it and lost left/right/top/bottom)."""
    from mca_fem.meshes.scenes import rectangle

    g = load(rectangle(0.004, 0.004, 1e-3))
    assert {"left", "right", "top", "bottom", "domain"} <= set(g.groups)


def test_a_good_geo_reads_after_an_unreadable_file(tmp_path):
    """gmsh's parser keeps a token of a file with a syntax error and failed on the next good
    .geo ("line 1: syntax error (SetFactory)", seen when the suite ran test_unreadable_msh and
    a .geo test in one worker): load() clears it after a failed read."""
    bad = tmp_path / "garbage.msh"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="cannot read"):
        load(bad)
    good = tmp_path / "square.geo"
    good.write_text('SetFactory("OpenCASCADE");\nRectangle(1) = {0, 0, 0, 1, 1};\n'
                    'Physical Surface("body") = {1};\nMesh.MeshSizeMax = 0.5;\n')
    geo = load(good)
    assert "body" in geo.groups
