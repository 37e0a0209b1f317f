"""The per-automaton stress tensor in the VTU output (``stress``, ParaView's symmetric-tensor
order xx, yy, zz, xy, yz, xz): read back bit for bit, and consistent with the other two stress
fields written beside it -- sigma_m is its trace over 3 and sigma_eq its von Mises invariant
(to round-off, 1e-12 of sigma_eq's largest value) -- in 2D (plane strain, zz out of plane) and
3D (there the surface automata's tensor is the fit of mca/surface3d.py, the kernels' own for
complete stars)."""

from __future__ import annotations

import numpy as np
import pytest

from mca_fem.io import automata as A
from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.mca.surface3d import surface_stress_3d

MAT = Material(E=70e9, nu=0.22, rho=2500.0)


def _deformed(kind, cells):
    solver = MCASolver(block(kind, cells, 0.2e-3, MAT))
    x = solver.model.x0
    rng = np.random.default_rng(3)
    solver.state.v[:] = 2.0 * (x @ rng.standard_normal((x.shape[1],) * 2)) / np.abs(x).max()
    solver.step(40)
    return solver


@pytest.mark.parametrize("kind,cells", [("hex", (10, 10)), ("fcc", (4, 4, 4))])
def test_stress_tensor_written_and_consistent(tmp_path, kind, cells):
    solver = _deformed(kind, cells)
    series = A.AutomataSeries(tmp_path, "automata")
    path = series.write(solver, 1e-7)
    _, data = A.read_vtu(path)
    t = data["stress"]
    assert t.shape == (solver.model.n, 6)
    if kind == "fcc":  # 3D: the surface fit (mca.surface3d), the kernels' stress for full stars
        fitted = surface_stress_3d(solver)
        np.testing.assert_array_equal(t, A.stress_tensor6(fitted))
        full = np.bincount(solver.model.bonds.ravel(), minlength=solver.model.n) == 12
        assert full.any() and not full.all()
        np.testing.assert_array_equal(fitted[full], solver.state.sig[full])
    else:
        np.testing.assert_array_equal(t, A.stress_tensor6(solver.state.sig))
    xx, yy, zz, xy, yz, xz = t.T
    sm = (xx + yy + zz) / 3
    seq = np.sqrt(0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2)
                  + 3 * (xy ** 2 + yz ** 2 + xz ** 2))
    scale = np.abs(data["sigma_eq"]).max()
    assert scale > 0
    assert np.abs(sm - data["sigma_m"]).max() <= 1e-12 * scale
    assert np.abs(seq - data["sigma_eq"]).max() <= 1e-12 * scale
    if kind == "hex":  # 2D: xy from the kernels' third component, no out-of-plane shear
        np.testing.assert_array_equal(xy, solver.state.sig[:, 2])
        assert not np.any(yz) and not np.any(xz)


def test_stress_tensor_rejects_bad_shape():
    with pytest.raises(ValueError, match="sig must have shape"):
        A.stress_tensor6(np.zeros((3, 5)))
