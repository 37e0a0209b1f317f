"""Shared pieces of the conversion patch tests (tests/coupling/test_zone_growth*.py): a coupled
scene in a uniform strain translating at a uniform velocity, the block of cells to convert, and
the measures taken after the conversion.

The measures (docs/coupling.md, "Conversion accuracy"):

- the **wave**: the kinetic energy ½ m |v − v0|² + ½ J ω² of both regions (their own weighted
  masses) relative to the uniform motion v0, over the stored energy. Not the energy book's
  half-step measure ½ m (v² − h² a²): at rest in a uniform strain the layer's FE part and its
  automata each carry forces the constraint balances, so that measure is −½ h² Σ m a² ≠ 0
  without any motion;
- the **stored energy against the closed form** W(ε) |Ω| = ½ σ(ε):ε |Ω| (2D per unit
  thickness), before and after the conversion.
"""

from __future__ import annotations

import numpy as np


def uniform_motion(cs, grad: np.ndarray, v0: np.ndarray) -> None:
    """A built coupled scene in u = grad x, v = v0 on both regions (the automata adopt the same
    gradient and velocity: strain, rotation, pair state, no spin); its constraint initialised."""
    from mca_fem.mca.conversion import adopt_affine_state

    dim = grad.shape[0]
    fe, mca = cs.fe, cs.mca
    x = fe.model.V.tabulate_dof_coordinates()[:, :dim]
    fe.state.u.x.array[:] = (x @ grad.T).ravel()
    fe.state.v.x.array[:] = np.tile(v0, x.shape[0])
    with fe.previous_velocity.localForm() as pv:
        pv.array[:] = np.tile(v0, x.shape[0])
    m = mca.model
    adopt_affine_state(mca, np.arange(m.n), m.x0 @ grad.T, v0, grad, 0.0)
    cs.coupler.initialise()


def wave_energy(cs, v0: np.ndarray) -> float:
    """Kinetic energy [J; J/m in 2D] of both regions relative to the uniform velocity v0."""
    fe, s = cs.fe, cs.mca.state
    dv = fe.state.v.x.array - np.tile(v0, fe.mass.size // v0.size)
    k_fe = 0.5 * float(np.sum(fe.mass * dv * dv))
    saved = s.v.copy()
    s.v[:] = saved - v0
    try:
        k_mca = cs.mca.kinetic_energy(half_step=False)
    finally:
        s.v[:] = saved
    return k_fe + k_mca


def stored(cs) -> float:
    """Stored energy of both regions [J; J/m in 2D]."""
    e = cs.coupler.energies()
    return e["fe_strain"] + e["mca_elastic"]


def block(cs, zone_name: str, lo, hi) -> np.ndarray:
    """Local cells of the whole mesh outside the zone whose midpoints lie in the box [lo, hi]."""
    import dolfinx.mesh as dm

    from mca_fem.fem.regroup import cell_group_of

    geo = cs.geo_whole
    tag = cell_group_of(geo)
    c = dm.compute_midpoints(geo.mesh, geo.dim, np.arange(tag.size, dtype=np.int32))[:, :geo.dim]
    inside = np.all((c > np.asarray(lo)) & (c < np.asarray(hi)), axis=1)
    return np.flatnonzero((tag != geo.groups[zone_name][1]) & inside)


def new_full(cs_old, cs_new, radius: float, n_links: int) -> np.ndarray:
    """Mask (N_new,) of the new automata with ``n_links`` linked neighbours."""
    from mca_fem.mca import params as P
    from mca_fem.mca.remap import site_map

    m, nm, ns = cs_old.mca.model, cs_new.mca.model, cs_new.mca.state
    idx = site_map(np.asarray(m.x0), np.asarray(nm.x0), radius)
    is_new = np.ones(nm.n, bool)
    is_new[idx] = False
    linked = (ns.st.reshape(nm.n, nm.capacity) == P.LINKED).sum(axis=1)
    return is_new & (linked == n_links)


def hex_lattice_geometry(radius: float, nx: int, ny: int, zone, width: float):
    """A conforming layout (FE nodes on the automaton centres): the hexagonal lattice of radius
    ``radius`` [m] (the scene's lattice: origin (0, 0), neighbours (2r, 0) and (r, √3 r)), rows
    j = 0 … ny − 1 at y = √3 r j, row j's nodes at x = 2 r i + r (j mod 2), i = 0 … nx − 1,
    triangulated by its equilateral triangles (h = d). Cell groups: 'mca_zone' (centroids in
    the box ``zone`` = [x0, y0, x1, y1] [m]), 'handshake' (the other cells with a centroid
    closer than ``width`` [m] to that box), 'domain' (the rest); facet group 'edge' (the whole
    boundary). Serial (the mesh on rank 0)."""
    import basix.ufl
    import dolfinx.mesh as dm
    import ufl
    from mpi4py import MPI

    from mca_fem.fem.geometry import from_dolfinx
    from mca_fem.fem.regroup import with_cell_groups

    r = radius
    j, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    pts = np.column_stack([(2 * i + j % 2).ravel() * r, (np.sqrt(3.0) * r * j).ravel()])

    def node(a, b):
        return b * nx + a

    tris = []
    for b in range(ny - 1):
        for a in range(nx - 1):
            if b % 2 == 0:
                tris += [(node(a, b), node(a + 1, b), node(a, b + 1)),
                         (node(a + 1, b), node(a + 1, b + 1), node(a, b + 1))]
            else:
                tris += [(node(a, b), node(a + 1, b), node(a + 1, b + 1)),
                         (node(a, b), node(a + 1, b + 1), node(a, b + 1))]
    domain = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    mesh = dm.create_mesh(MPI.COMM_WORLD, np.array(tris, np.int64), domain, pts)
    geo = from_dolfinx(mesh, {"edge": lambda x: np.full(x.shape[1], True)},
                       source="hexagonal lattice mesh")
    geo.groups.update({"mca_zone": (2, 2), "handshake": (2, 3)})
    ncell = mesh.topology.index_map(2).size_local
    c = dm.compute_midpoints(mesh, 2, np.arange(ncell, dtype=np.int32))[:, :2]
    lo, hi = np.asarray(zone[:2], float), np.asarray(zone[2:], float)
    gap = np.maximum(np.maximum(lo - c, c - hi), 0.0)
    dist = np.sqrt((gap ** 2).sum(axis=1))
    in_zone = dist == 0.0
    in_layer = ~in_zone & (dist < width)
    return with_cell_groups(geo, {"handshake": np.flatnonzero(in_layer),
                                  "mca_zone": np.flatnonzero(in_zone)})


def hexagon_points(centres: np.ndarray, radius: float, n: int) -> np.ndarray:
    """Equal-weight quadrature points (M, 12 n², 2) [m] of the Voronoi cells (regular hexagons
    of inradius ``radius``, vertices at 30° + k 60°) of hexagonal-lattice automata at
    ``centres`` (M, 2): each cell cut into 12 triangles by the rays to its vertices and to its
    sides' midpoints (the lattice's pair directions, so on a conforming mesh every triangle lies
    in one FE cell), each refined into n² equal triangles, one point at each centroid."""
    ang_v = np.deg2rad(30.0 + 60.0 * np.arange(6))
    ang_m = np.deg2rad(60.0 * np.arange(6))
    rv = 2.0 * radius / np.sqrt(3.0)
    corners = []
    for k in range(6):
        v = rv * np.array([np.cos(ang_v[k]), np.sin(ang_v[k])])
        m_prev = radius * np.array([np.cos(ang_m[k]), np.sin(ang_m[k])])
        m_next = radius * np.array([np.cos(ang_m[(k + 1) % 6]), np.sin(ang_m[(k + 1) % 6])])
        corners += [(m_prev, v), (v, m_next)]
    bary = []  # centroids of the n² sub-triangles in barycentric (a, b) of (p, q)
    for a in range(n):
        for b in range(n - a):
            bary.append(((a + 1 / 3) / n, (b + 1 / 3) / n))
            if a + b < n - 1:
                bary.append(((a + 2 / 3) / n, (b + 2 / 3) / n))
    bary = np.array(bary)
    local = np.vstack([bary[:, :1] * p + bary[:, 1:] * q for p, q in corners])  # from the centre
    return np.asarray(centres, float)[:, None, :] + local[None, :, :]


def hooke_voigt(mat, g: np.ndarray) -> np.ndarray:
    """(N, 4) plane-strain Hooke stress (xx, yy, xy, zz) [Pa] of displacement gradients
    g (N, 2, 2) (the symmetric part)."""
    eps = 0.5 * (g + np.swapaxes(g, 1, 2))
    tr = eps[:, 0, 0] + eps[:, 1, 1]
    return np.column_stack([mat.lam * tr + 2 * mat.G * eps[:, 0, 0],
                            mat.lam * tr + 2 * mat.G * eps[:, 1, 1], 2 * mat.G * eps[:, 0, 1],
                            mat.lam * tr])


def continuum_stresses(cs_old, new, full: np.ndarray, mat, radius: float,
                       n_quad: int = 6) -> dict[str, np.ndarray]:
    """The old continuum's (P1, cell-wise constant) plane-strain stress (M, 4) [Pa] at the new
    automata ``full`` (mask over the grown scene's automata, every pair midpoint and cell in
    the old continuum), three ways: 'centre' (the cell holding the automaton's centre),
    'pairs' (the mean over its pairs' midpoints), 'cell' (the mean over its Voronoi hexagon,
    :func:`hexagon_points` with ``n_quad``)."""
    from mca_fem.coupling.fe_sample import sample_vector_p1
    from mca_fem.mca import params as P

    u = [cs_old.fe.state.u]
    x0 = np.asarray(new.mca.model.x0)
    xs = x0[full]
    _, (gc,), _ = sample_vector_p1(cs_old.fe.model, u, xs)
    nm, ns = new.mca.model, new.mca.state
    nb, st = ns.nbr.reshape(nm.n, -1)[full], ns.st.reshape(nm.n, -1)[full]
    rows, cols = np.nonzero((nb >= 0) & (st == P.LINKED))
    mids = 0.5 * (xs[rows] + x0[nb[rows, cols]])
    _, (gm,), _ = sample_vector_p1(cs_old.fe.model, u, mids)
    per = np.bincount(rows, minlength=xs.shape[0])
    pairs = np.zeros((xs.shape[0], 4))
    np.add.at(pairs, rows, hooke_voigt(mat, gm))
    pts = hexagon_points(xs, radius, n_quad)
    _, (gq,), _ = sample_vector_p1(cs_old.fe.model, u, pts.reshape(-1, 2))
    cell = hooke_voigt(mat, gq).reshape(xs.shape[0], -1, 4).mean(axis=1)
    return {"centre": hooke_voigt(mat, gc), "pairs": pairs / per[:, None], "cell": cell}


def corotated(sig: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Plane stresses (N, 4) (xx, yy, xy, zz) [Pa] in the frame turned by theta (N,) [rad]:
    R^T sigma R (zz unchanged)."""
    c, s = np.cos(theta), np.sin(theta)
    r = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
    t = np.stack([np.stack([sig[:, 0], sig[:, 2]], -1), np.stack([sig[:, 2], sig[:, 1]], -1)], -2)
    u = np.einsum("nba,nbc,ncd->nad", r, t, r)
    return np.column_stack([u[:, 0, 0], u[:, 1, 1], u[:, 0, 1], sig[:, 3]])


def corotated_cell_stress(cs_old, xs: np.ndarray, mat, radius: float, n_quad: int = 6
                          ) -> np.ndarray:
    """The old continuum's stress in its own co-rotated frame (M, 4) [Pa], averaged over the
    Voronoi hexagons of sites xs (M, 2): at each quadrature point F = I + grad u, its polar
    F = R U and Hooke's law of U − I (the corotational P1 element's stress, unrotated)."""
    from mca_fem.coupling.fe_sample import sample_vector_p1
    from mca_fem.mca.conversion import polar_rotation

    pts = hexagon_points(xs, radius, n_quad)
    _, (gq,), _ = sample_vector_p1(cs_old.fe.model, [cs_old.fe.state.u], pts.reshape(-1, 2))
    f = np.eye(2) + gq
    th = polar_rotation(f)
    c, s = np.cos(th), np.sin(th)
    rt = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # R^T
    strain = rt @ f - np.eye(2)
    return hooke_voigt(mat, strain).reshape(xs.shape[0], -1, 4).mean(axis=1)

