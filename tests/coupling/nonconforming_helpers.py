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
    """u = grad·x on every FE node and automaton (from the reference pair state); grad
    (dim, dim)."""
    dim = grad.shape[0]
    X = cfg.fe.model.V.tabulate_dof_coordinates()[:, :dim]
    cfg.fe.state.u.x.array[:] = (X @ grad.T).ravel()
    m = cfg.mca.model
    cfg.reset()
    cfg.mca.state.x[:] = m.x0 + m.x0 @ grad.T
    cfg.mca._forces()


def generalized_forces(cfg: Config, lm, grad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(FE nodes (n, dim): −K u + Nᵀ f + Rᵀ T of the slaved automata; automata
    (N, dim + nrot): f, T/r) at the affine state of ``grad`` (dim, dim)."""
    fe, mca = cfg.fe, cfg.mca
    dim = grad.shape[0]
    affine_state(cfg, grad)
    ku = fe.state.u.x.petsc_vec.duplicate()
    fe.K.mult(fe.state.u.x.petsc_vec, ku)
    idx = lm.automata
    trq = mca.state.trq.reshape(mca.model.n, -1)
    g_fe = -ku.array + lm.N.T @ mca.state.f[idx].ravel() + lm.R.T @ trq[idx].ravel()
    return g_fe.reshape(-1, dim), np.column_stack([mca.state.f, trq / float(mca.model.rad.max())])


def measured_rows(cfg: Config, weights) -> tuple[np.ndarray, np.ndarray]:
    """FE nodes off the body's outer edges (faces); free automata with a full neighbourhood
    whose neighbours have one too (the hole's surface rows are left out)."""
    dim = cfg.fe.model.dim
    X = cfg.fe.model.V.tabulate_dof_coordinates()[:, :dim]
    lo, hi = X.min(axis=0), X.max(axis=0)
    fe_rows = ~((np.abs(X - lo) < 1e-9) | (np.abs(X - hi) < 1e-9)).any(axis=1)
    m, s = cfg.mca.model, cfg.mca.state
    st, nbr = s.st.reshape(m.n, -1), s.nbr.reshape(m.n, -1)
    linked = st == P.LINKED
    full = linked.sum(axis=1) >= m.packing.n_c
    deep = full & np.where(linked, full[np.maximum(nbr, 0)], True).all(axis=1)
    return fe_rows, ~weights.overlap & deep


def ghost(cfg: Config, weights, lm, case: str, strains: dict | None = None
          ) -> tuple[float, float]:
    """Largest ghost force (FE nodes, free automata) of strain ``case`` of ``strains``
    (default :data:`STRAINS`, 2D), in units of E ε A."""
    grad = AMP * np.array((STRAINS if strains is None else strains)[case], float)
    fp, mp = generalized_forces(cfg, lm, grad)
    fm, mm = generalized_forces(cfg, lm, -grad)
    fe_rows, mca_rows = measured_rows(cfg, weights)
    scale = GLASS.E * AMP * cfg.mca.model.packing.contact_area
    return (float(np.abs(0.5 * (fp - fm)[fe_rows]).max() / scale),
            float(np.abs(0.5 * (mp - mm)[mca_rows]).max() / scale))


# --------------------------------------------------------------------------- 3D

#: the six unit strains of 3D (normal, then shear ε_ab = ε_ba = 1)
STRAINS_3D = {name: np.array(g, float) for name, g in {
    "xx": [[1, 0, 0], [0, 0, 0], [0, 0, 0]], "yy": [[0, 0, 0], [0, 1, 0], [0, 0, 0]],
    "zz": [[0, 0, 0], [0, 0, 0], [0, 0, 1]], "xy": [[0, 1, 0], [1, 0, 0], [0, 0, 0]],
    "xz": [[0, 0, 1], [0, 0, 0], [1, 0, 0]], "yz": [[0, 0, 0], [0, 0, 1], [0, 1, 0]]}.items()}

#: the 3D patch's MCA zone (x0, y0, z0, x1, y1, z1) [m]: faces off the FCC lattice's planes
ZONE_3D = (0.00507, 0.00452, 0.00431, 0.00741, 0.00713, 0.00663)


def builder_3d(r: float, h_over_d: float, layer_d: float, L: float = 0.012):
    """The gmsh builder of the 3D patch: a glass cube of side L [m] (FE size 3 mm far away),
    the MCA zone :data:`ZONE_3D` (2.3 x 2.6 x 2.3 mm) and the handshake box ring around it,
    ``layer_d`` automaton diameters wide, tetrahedra of gmsh size h_over_d · 2r in both."""
    d = 2.0 * r
    return meshes.box(Lx=L, Ly=L, Lz=L, h=3e-3, zone=list(ZONE_3D), layer=layer_d * d,
                      h_zone=h_over_d * d)


def build_3d(r: float = 2.5e-4, h_over_d: float = 2.5, layer_d: float = 5.0,
             L: float = 0.012) -> Config:
    """The 3D configuration of :func:`build` (FCC automata in zone and layer, lattice anchored at
    the cube's lower corner, FE region = the cube without the zone; ``h_over_d`` of the result
    is the layer cells' mean longest edge / d)."""
    import dolfinx.mesh as dm

    geo = load(builder_3d(r, h_over_d, layer_d, L))
    zone = GroupZone.create(geo, "mca_zone", "handshake")
    names = sorted(n for n, (dim, _) in geo.groups.items() if dim == geo.dim)
    geo_fe = restrict(geo, [n for n in names if n != "mca_zone"])
    origin = geo.mesh.geometry.x[:, :3].min(axis=0)
    pk, _ = fill_groups(geo, ["mca_zone", "handshake"], r, "fcc", origin=origin)
    mca = MCASolver(build_model(pk, GLASS))
    fe = ExplicitSolver(ElasticModel.create(geo_fe, GLASS), [])
    _, cells = geo.entities("handshake")
    x = geo.mesh.geometry.x[dm.entities_to_geometry(geo.mesh, 3, cells.astype(np.int32))]
    edge = np.max([np.linalg.norm(x[:, a] - x[:, b], axis=1)
                   for a in range(4) for b in range(a)], axis=0)
    ref = {n: getattr(mca.state, n).copy() for n in ("tau", "mom", "nprev")}
    return Config("box3d", fe, mca, zone, float(edge.mean() / (2 * r)), ref)


def ghost_3d(cfg: Config, weights, lm, case: str) -> tuple[float, float]:
    """:func:`ghost` of the 3D unit strain ``case`` (:data:`STRAINS_3D`, amplitude
    :data:`AMP`): (FE nodes, free automata), in units of E ε A (A = √2 r², FCC)."""
    return ghost(cfg, weights, lm, case, STRAINS_3D)


def generalized_stiffness(cfg: Config, weights) -> np.ndarray:
    """Dense stiffness (n_gen, n_gen) of the coupled system on its own degrees of freedom (FE
    node components, then (u, θ·r) of each free automaton, dim + nrot each): K_FE(α) +
    Aᵀ K_MCA(w) A, A the slaving map, K_MCA the linearised weighted law
    (:mod:`mca_fem.mca.linear`'s factors, pair weights on the pair terms, w_i on the
    mean-strain term). 2D and 3D."""
    import scipy.sparse as sp

    from mca_fem.coupling.consistency import linked_pairs
    from mca_fem.coupling.consistency_rows import slaving_map
    from mca_fem.mca.linear import _factors

    m, s = cfg.mca.model, cfg.mca.state
    x0, n = np.asarray(m.x0), m.n
    dim = x0.shape[1]
    nrot = 1 if dim == 2 else 3
    nd = dim + nrot
    i, j, k, _ = linked_pairs(m, s)
    factors, ndof = _factors(x0, np.column_stack([i, j]), m.packing, GLASS,
                             float(m.mat[0, P.C_MOMENT]), None)
    K = sp.csr_matrix((ndof, ndof))
    for B, c in factors:
        w = weights.wi if B.shape[0] == n else np.repeat(weights.wp[k], B.shape[0] // i.size)
        K = K + B.T @ sp.diags(c * w) @ B
    # linear.py orders u (interleaved) then θ; the slaving map uses (u, θ r) per automaton
    r = float(m.rad.max())
    u_rows = (np.arange(dim * n) // dim) * nd + np.arange(dim * n) % dim
    t_rows = (np.arange(nrot * n) // nrot) * nd + dim + np.arange(nrot * n) % nrot
    Q = sp.csr_matrix((np.concatenate([np.ones(dim * n), np.full(nrot * n, 1.0 / r)]),
                       (np.arange(ndof), np.concatenate([u_rows, t_rows]))),
                      shape=(ndof, nd * n))
    Pm, nfe, _ = slaving_map(cfg.fe.model.alpha.function_space, cfg.fe.model.mesh, x0,
                              weights.overlap, weights.cells, 1.0 / r)
    A = (Q @ Pm).tocsr()
    kg = (A.T @ K @ A).toarray()
    ai, aj, av = cfg.fe.K.getValuesCSR()
    kg[:nfe, :nfe] += sp.csr_matrix((av, aj, ai), shape=cfg.fe.K.getSize()).toarray()
    return 0.5 * (kg + kg.T)
