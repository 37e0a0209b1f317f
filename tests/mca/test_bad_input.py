"""Bad input to the MCA engine gets a ValueError that names the parameter and the accepted range."""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.model import build_model
from mca_fem.mca.packing import Packing, box, fill_region
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.state import load_state

MAT = Material(E=1e9, nu=0.3, rho=1000.0)


@pytest.mark.parametrize("kw,match", [
    ({"nu": 0.5}, r"nu .* \(-1, 0.5\)"), ({"nu": -1.0}, r"nu .* \(-1, 0.5\)"),
    ({"E": 0.0}, "E must be"), ({"rho": -1.0}, "rho must be"), ({"E": float("nan")}, "E must be"),
    ({"friction": -0.1}, "friction"),
])
def test_material_parameters(kw, match):
    args = {"E": 1e9, "nu": 0.3, "rho": 1000.0} | kw
    with pytest.raises(ValueError, match=match):
        Material(**args)


def test_fracture_parameters():
    with pytest.raises(ValueError, match="eps_crit > 0"):
        Fracture("strain")
    with pytest.raises(ValueError, match="sigma_c .* must be >= sigma_t"):
        Fracture("drucker_prager", sigma_t=2.0, sigma_c=1.0)
    with pytest.raises(ValueError, match="Fracture.kind must be one of"):
        Fracture("shear")


def test_packing_inputs():
    with pytest.raises(ValueError, match="radius"):
        fill_region("hex", -1.0, box([0, 0], [1, 1]), [0, 0], [1, 1])
    with pytest.raises(ValueError, match="no automaton"):
        fill_region("hex", 1e-3, lambda p: np.zeros(len(p), bool), [0, 0], [1e-2, 1e-2])
    with pytest.raises(ValueError, match="kind must be one of"):
        fill_region("hexagonal", 1e-3, box([0, 0], [1, 1]), [0, 0], [1, 1])


def _packing(points):
    pk = fill_region("hex", 1e-3, box([0, 0], [1e-2, 1e-2]), [0, 0], [1e-2, 1e-2])
    return Packing(points, pk.radius, pk.kind, pk.dim, pk.n_c, pk.cell_volume, pk.contact_area,
                   np.zeros(len(points), bool))


def test_overlapping_duplicated_and_nan_automata():
    with pytest.raises(ValueError):
        build_model(_packing(np.array([[0.0, 0.0], [0.0, 0.0]])), MAT)
    with pytest.raises(ValueError):
        build_model(_packing(np.array([[0.0, 0.0], [1e-3, 0.0]])), MAT)
    with pytest.raises(ValueError):
        build_model(_packing(np.array([[0.0, 0.0], [np.nan, 0.0]])), MAT)


def test_inconsistent_lengths_and_time_step():
    model = block("hex", (4, 4), 1e-3, MAT)
    pk = model.packing
    with pytest.raises(ValueError, match=r"mid must have shape"):
        build_model(pk, MAT, mid=np.zeros(3, int))
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        MCASolver(model, dt=float("nan"))
    with pytest.raises(ValueError, match="safety must lie in"):
        MCASolver(model, safety=1.5)
    solver = MCASolver(model)
    with pytest.raises(ValueError, match="kind must be one of"):
        solver.add_bc(np.arange(3), "glue")
    with pytest.raises(ValueError, match="selects no automaton"):
        solver.add_bc(np.zeros(model.n, bool), "fixed")
    solver.add_bc([0], "fixed")
    with pytest.raises(ValueError, match="already has a boundary condition"):
        solver.add_bc([0], "fixed")


def test_checkpoint_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_state(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match="not an mca-fem MCA checkpoint"):
        load_state(bad)
    model = block("hex", (4, 4), 1e-3, MAT)
    path = MCASolver(model).save(tmp_path / "ok.npz")
    other = MCASolver(block("hex", (5, 5), 1e-3, MAT))
    with pytest.raises(ValueError, match="is for n="):
        other.restore(path)
    assert not list(tmp_path.glob("*.part"))
