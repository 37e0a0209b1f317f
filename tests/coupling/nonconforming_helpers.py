"""Coupled configurations on unstructured gmsh meshes for the non-conforming patch test.

The pieces are put together as :func:`mca_fem.coupled_run.build_coupled` does (zone and layer
from cell groups, FE region = the mesh without the zone, lattice anchored at the mesh's lower
corner, weights, layer map), without the solvers' stepping. Units: m, Pa; 2D plane strain.
"""

from __future__ import annotations

from dataclasses import dataclass

import dolfinx_solver  # noqa: F401  (before dolfinx)
import numpy as np

from mca_fem import meshes
from mca_fem.coupling.layer import apply_weights, build_layer_map, compute_weights
from mca_fem.coupling.zones import GroupZone
from mca_fem.fem import ElasticModel, ExplicitSolver
from mca_fem.fem.geometry import load, restrict
from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.geometry_fill import fill_groups
from mca_fem.mca.model import build_model
from mca_fem.mca.solver import MCASolver

GLASS = Material(E=70e9, nu=0.22, rho=2500.0)
STRAINS = {"xx": [[1, 0], [0, 0]], "yy": [[0, 0], [0, 1]], "shear": [[0, 1], [1, 0]],
           "mixed": [[1, 0.3], [0.3, -0.5]]}
AMP = 1e-7  # strain amplitude [-]


def builder(kind: str, r: float, h_over_d: float, layer_d: float):
    """The gmsh builder of ``kind`` ('box' or 'hole') for automata of radius r [m], FE size
    h_over_d · 2r in zone and layer, a layer ``layer_d`` diameters wide."""
    d = 2.0 * r
    if kind == "box":  # a zone whose edges lie off the lattice's rows and columns
        return meshes.rectangle(L=0.03, H=0.02, h=3e-3,
                                zone=[0.01007, 0.00652, 0.01991, 0.01363],
                                layer=layer_d * d, h_zone=h_over_d * d)
    if kind == "hole":  # the ring around a hole: a radial ramp
        return meshes.plate_with_hole(W=0.03, H=0.03, d=0.006, h=3e-3, zone_radius=0.0065,
                                      layer=layer_d * d, h_zone=h_over_d * d)
    raise ValueError(kind)


@dataclass
class Config:
    """One coupled configuration: the FE solver on the region outside the zone, the automata of
    zone and layer, the zone, and the solver state at the reference (tau, mom, nprev copies)."""

    kind: str
    fe: ExplicitSolver
    mca: MCASolver
    zone: GroupZone
    h_over_d: float  # measured: mean longest edge of the layer's cells / d
    reference: dict

    def reset(self) -> None:
        """Put the automata's incremental pair state back to the reference."""
        for name, value in self.reference.items():
            getattr(self.mca.state, name)[:] = value


def build(kind: str, r: float = 2.5e-4, h_over_d: float = 2.5, layer_d: float = 5.0) -> Config:
    import dolfinx.mesh as dm

    geo = load(builder(kind, r, h_over_d, layer_d))
    zone = GroupZone.create(geo, "mca_zone", "handshake")
    names = sorted(n for n, (dim, _) in geo.groups.items() if dim == geo.dim)
    geo_fe = restrict(geo, [n for n in names if n != "mca_zone"])
    origin = geo.mesh.geometry.x[:, :2].min(axis=0)
    pk, _ = fill_groups(geo, ["mca_zone", "handshake"], r, "hex", origin=origin)
    mca = MCASolver(build_model(pk, GLASS))
    fe = ExplicitSolver(ElasticModel.create(geo_fe, GLASS, plane="strain"), [])
    _, cells = geo.entities("handshake")
    x = geo.mesh.geometry.x[dm.entities_to_geometry(geo.mesh, 2, cells.astype(np.int32))][..., :2]
    edge = np.max([np.linalg.norm(x[:, a] - x[:, b], axis=1)
                   for a, b in ((0, 1), (1, 2), (0, 2))], axis=0)
    ref = {n: getattr(mca.state, n).copy() for n in ("tau", "mom", "nprev")}
    return Config(kind, fe, mca, zone, float(edge.mean() / (2 * r)), ref)


def couple(cfg: Config, rule: str):
    """Weights of ``rule`` into both regions; returns (LayerWeights, LayerMap)."""
    w = compute_weights(cfg.fe.model, cfg.mca.model, cfg.mca.state, cfg.zone, pair_rule=rule)
    apply_weights(w, cfg.fe, cfg.mca)
    idx = np.flatnonzero(w.overlap)
    lm = build_layer_map(cfg.fe.model, np.asarray(cfg.mca.model.x0)[idx], idx, w.cells[idx])
    return w, lm


def affine_state(cfg: Config, grad: np.ndarray) -> None:
    """u = grad·x on every FE node and automaton (from the reference pair state)."""
    X = cfg.fe.model.V.tabulate_dof_coordinates()[:, :2]
    cfg.fe.state.u.x.array[:] = (X @ grad.T).ravel()
    m = cfg.mca.model
    cfg.reset()
    cfg.mca.state.x[:] = m.x0 + m.x0 @ grad.T
    cfg.mca._forces()


def generalized_forces(cfg: Config, lm, grad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(FE nodes (n, 2): −K u + Nᵀ f + Rᵀ T of the slaved automata; automata (N, 3): f, T/r)."""
    fe, mca = cfg.fe, cfg.mca
    affine_state(cfg, grad)
    ku = fe.state.u.x.petsc_vec.duplicate()
    fe.K.mult(fe.state.u.x.petsc_vec, ku)
    idx = lm.automata
    g_fe = -ku.array + lm.N.T @ mca.state.f[idx].ravel() + lm.R.T @ mca.state.trq[idx]
    g_mca = np.column_stack([mca.state.f, mca.state.trq / float(mca.model.rad.max())])
    return g_fe.reshape(-1, 2), g_mca


def measured_rows(cfg: Config, weights) -> tuple[np.ndarray, np.ndarray]:
    """FE nodes off the plate's outer edges; free automata with a full neighbourhood whose
    neighbours have one too (the hole's surface rows are left out)."""
    X = cfg.fe.model.V.tabulate_dof_coordinates()[:, :2]
    lo, hi = X.min(axis=0), X.max(axis=0)
    fe_rows = ~((np.abs(X - lo) < 1e-9) | (np.abs(X - hi) < 1e-9)).any(axis=1)
    m, s = cfg.mca.model, cfg.mca.state
    st, nbr = s.st.reshape(m.n, -1), s.nbr.reshape(m.n, -1)
    linked = st == P.LINKED
    full = linked.sum(axis=1) >= m.packing.n_c
    deep = full & np.where(linked, full[np.maximum(nbr, 0)], True).all(axis=1)
    return fe_rows, ~weights.overlap & deep


def ghost(cfg: Config, weights, lm, case: str) -> tuple[float, float]:
    """Largest ghost force (FE nodes, free automata) of strain ``case``, in units of E ε A."""
    grad = AMP * np.array(STRAINS[case], float)
    fp, mp = generalized_forces(cfg, lm, grad)
    fm, mm = generalized_forces(cfg, lm, -grad)
    g_fe, g_mca = 0.5 * (fp - fm), 0.5 * (mp - mm)
    fe_rows, mca_rows = measured_rows(cfg, weights)
    scale = GLASS.E * AMP * cfg.mca.model.packing.contact_area
    return (float(np.abs(g_fe[fe_rows]).max() / scale),
            float(np.abs(g_mca[mca_rows]).max() / scale))


def generalized_stiffness(cfg: Config, weights) -> np.ndarray:
    """Dense stiffness (n_gen, n_gen) of the coupled system on its own degrees of freedom (FE
    node components, then force/rotation·r of each free automaton): K_FE(α) + Aᵀ K_MCA(w) A,
    A the slaving map, K_MCA the linearised weighted law (:mod:`mca_fem.mca.linear`'s factors,
    pair weights on the pair terms, w_i on the mean-strain term)."""
    import scipy.sparse as sp

    from mca_fem.coupling.consistency import _slaving_map, linked_pairs
    from mca_fem.mca.linear import _factors

    m, s = cfg.mca.model, cfg.mca.state
    x0, n = np.asarray(m.x0), m.n
    i, j, k, _ = linked_pairs(m, s)
    factors, ndof = _factors(x0, np.column_stack([i, j]), m.packing, GLASS,
                             float(m.mat[0, P.C_MOMENT]), None)
    K = sp.csr_matrix((ndof, ndof))
    for B, c in factors:
        w = weights.wi if B.shape[0] == n else np.repeat(weights.wp[k], B.shape[0] // i.size)
        K = K + B.T @ sp.diags(c * w) @ B
    # linear.py orders u (interleaved) then θ; the slaving map uses (u, θ r) per automaton
    r = float(m.rad.max())
    rows = np.concatenate([(np.arange(2 * n) // 2) * 3 + np.arange(2 * n) % 2,
                           np.arange(n) * 3 + 2])
    Q = sp.csr_matrix((np.concatenate([np.ones(2 * n), np.full(n, 1.0 / r)]),
                       (np.arange(ndof), rows)), shape=(ndof, 3 * n))
    Pm, nfe, _ = _slaving_map(cfg.fe.model.alpha.function_space, cfg.fe.model.mesh, x0,
                              weights.overlap, weights.cells, 1.0 / r)
    A = (Q @ Pm).tocsr()
    kg = (A.T @ K @ A).toarray()
    ai, aj, av = cfg.fe.K.getValuesCSR()
    kg[:nfe, :nfe] += sp.csr_matrix((av, aj, ai), shape=cfg.fe.K.getSize()).toarray()
    return 0.5 * (kg + kg.T)
