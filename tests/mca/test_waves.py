"""Plane-wave speeds of the automaton lattice at wavelength 20 d.

Reference: continuum P and S speeds c_p = sqrt((lam + 2G)/rho), c_s = sqrt(G/rho) (3D and plane
strain), tolerance 2 %. Method: Bloch analysis of the linearised law (mca_fem.mca.linear, tied
to the kernels to 1e-8 by test_kernel_reference): for a wave vector k the dynamical matrix of an
interior automaton, D(k) = sum_j K_cj exp(i k.(x_j - x_c)), with its translational and
rotational dofs, gives omega^2 as eigenvalues of M^-1/2 D M^-1/2; the P branch is the mode
polarised along k, the S branches across it. Two lattice directions each: 2D hex at 0 and 30
degrees ([10], [11]), 3D FCC [100] and [110]. Moments on (c_moment = 0.25).
"""

import numpy as np
import pytest

from mca_fem.materials import Material
from mca_fem.mca.linear import linear_stiffness, lumped_mass
from mca_fem.mca.scenes import block

R = 1e-3


def wave_speeds(kind, cells, nu, direction):
    mat = Material(E=1e9, nu=nu, rho=1000.0)
    model = block(kind, cells, R, mat, c_moment=0.25)
    k = linear_stiffness(model.x0, model.bonds, model.packing, mat, 0.25).tocsr()
    mass = lumped_mass(model.packing, mat)
    n, dim, nr = model.n, model.dim, model.n_rot
    c = int(np.argmin(np.linalg.norm(model.x0, axis=1)))
    per = dim + nr
    rows = np.r_[c * dim + np.arange(dim), n * dim + c * nr + np.arange(nr)]
    block_rows = k[rows]
    kvec = 2 * np.pi / (20 * 2 * R) * np.asarray(direction) / np.linalg.norm(direction)
    d = np.zeros((per, per), complex)
    coo = block_rows.tocoo()
    owner = np.where(coo.col < n * dim, coo.col // dim, (coo.col - n * dim) // nr)
    local = np.where(coo.col < n * dim, coo.col % dim, dim + (coo.col - n * dim) % nr)
    phase = np.exp(1j * (model.x0[owner] - model.x0[c]) @ kvec)
    np.add.at(d, (coo.row, local), coo.data * phase)
    m = mass[rows]
    a = d / np.sqrt(np.outer(m, m))
    w2, vec = np.linalg.eigh(0.5 * (a + a.conj().T))
    khat = kvec / np.linalg.norm(kvec)
    speeds = np.sqrt(np.maximum(w2, 0)) / np.linalg.norm(kvec)
    trans = vec[:dim]
    along = np.abs(khat @ trans) ** 2
    share = (np.abs(trans) ** 2).sum(axis=0)
    acoustic = np.argsort(-share)[:dim]  # the dim modes living on translations
    p = acoustic[np.argmax(along[acoustic])]
    s = [m_ for m_ in acoustic if m_ != p]
    return speeds[p], [speeds[i] for i in s], mat


@pytest.mark.parametrize("nu", [0.25, 0.4])
@pytest.mark.parametrize("kind,cells,direction", [
    ("hex", (10, 10), (1.0, 0.0)), ("hex", (10, 10), (np.sqrt(3.0), 1.0)),
    ("fcc", (3, 3, 3), (1.0, 0.0, 0.0)), ("fcc", (3, 3, 3), (1.0, 1.0, 0.0)),
])
def test_wave_speeds_at_20_diameters(kind, cells, direction, nu):
    cp, cs, mat = wave_speeds(kind, cells, nu, direction)
    print(f"{kind} {direction} nu={nu}: P {cp / mat.c_p:.4f} c_p, S {[round(c / mat.c_s, 4) for c in cs]} c_s")
    assert cp == pytest.approx(mat.c_p, rel=0.02)
    for c in cs:
        assert c == pytest.approx(mat.c_s, rel=0.02)
