"""The same scene in ``fem`` mode: P1 continuum with the explicit FE solver (no fracture)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from mca_fem import run
from mca_fem.scene import MeshBuilder, bar_in_tension, glass, punch_on_block


@pytest.fixture(scope="module")
def fem_bar(tmp_path_factory):
    scene = bar_in_tension(progress=False)
    return scene, run(scene, mode="fem", out=tmp_path_factory.mktemp("fem"))


def test_fem_bar_stiffness(fem_bar):
    """Reaction slope over the second half against E' H / L (plane strain, E' = E/(1-nu^2))
    within 3 %; the clamped ends stiffen the 6:1 bar (measured 1.016 on the 2 mm mesh). The
    FE energy balance is constant to round-off (1e-12 of the work put in)."""
    scene, res = fem_bar
    assert res.status == "completed"
    m, L, H = scene.materials["domain"], scene.geometry.args["L"], scene.geometry.args["H"]
    d, f = res.loads["right_disp_x"], -res.loads["right_force_x"]
    late = d > 0.5 * d.max()
    ratio = np.polyfit(d[late], f[late], 1)[0] / (m.E / (1 - m.nu**2) * H / L)
    assert abs(ratio - 1) < 0.03, ratio
    assert abs(res.summary["residual_over_input"]) < 1e-12


def test_fem_and_mca_reactions_agree(fem_bar, tmp_path):
    """Same scene, both modes: the final reaction on 'right' agrees within 4 % (measured 2 %:
    the MCA body's rows span a little more than H)."""
    scene, fem = fem_bar
    mca = run(scene, mode="mca", out=tmp_path / "mca")
    a, b = fem.loads["right_force_x"][-1], mca.loads["right_force_x"][-1]
    assert abs(b / a - 1) < 0.04, b / a


def test_fem_outputs_and_overwrite(fem_bar):
    scene, res = fem_bar
    s = json.loads((res.out / "summary.json").read_text())
    assert s["mode"] == "fem" and (res.out / "fields.bp").is_dir()
    for name in ("energy.csv", "loads.csv", "energy.png", "load_displacement.png"):
        assert (res.out / name).stat().st_size > 0
    again = run(scene, mode="fem", out=res.out, overwrite=True)  # .bp folders are replaced
    assert again.status == "completed"


def test_fem_mode_refuses_what_it_cannot_do(tmp_path):
    # impactors are rigid bodies in contact in mode fem (tests/scenes/test_fem_contact.py)
    assert run(punch_on_block(progress=False), mode="fem",
               out=tmp_path / "a").status == "completed"
    zoned = MeshBuilder("rectangle", {"L": 0.024, "H": 0.004, "h": 0.002,
                                      "zone": (0.01, 0.0, 0.014, 0.004)})
    with pytest.raises(ValueError, match="one elastic material"):
        soft = glass().with_(E=50e9)
        run(replace(bar_in_tension(), geometry=zoned, materials={"domain": glass(),
                                                                 "mca_zone": soft}),
            mode="fem", out=tmp_path / "b")


def test_fem_ctrl_c_saves_the_state(tmp_path, monkeypatch):
    from mca_fem.fem.explicit import ExplicitSolver

    real, calls = ExplicitSolver.run, {"n": 0}

    def interrupt(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(ExplicitSolver, "run", interrupt)
    res = run(bar_in_tension(progress=False), mode="fem", out=tmp_path / "stop")
    assert res.status == "interrupted" and list((tmp_path / "stop" / "checkpoint").glob("*.npz"))
    assert json.loads((tmp_path / "stop" / "summary.json").read_text())["checkpoint"]
