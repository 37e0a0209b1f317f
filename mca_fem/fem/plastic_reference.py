"""Quasi-static small-strain J2 plasticity in dolfinx: the finite-element reference of the
indentation checks (issue 18 item 5, :mod:`mca_fem.bench.indentation`).

A rigid flat punch of side B is pressed into the top face of a block whose bottom face is
clamped; the punch face is rough (the punch nodes move by (0, ..., -delta)).
3D: a square punch on a W x W x D block, the quarter x >= 0, y >= 0 meshed (u_x = 0 on x = 0,
u_y = 0 on y = 0). 2D (plane strain, eps_zz = 0 and sigma_zz carried): a strip punch on a
W x D block, the half x >= 0 meshed.

Method: P2 tetrahedra (triangles in 2D) on a box mesh graded towards the punch edge (a node
plane at x = B/2, and y = B/2 in 3D), small strain, von Mises plasticity with linear isotropic hardening H by the
radial return at the quadrature points (degree 2, 4 points a tetrahedron; NumPy over all points
at once; the strain and stress are 3 x 3 in 2D too), and a Newton solve per depth increment with the consistent tangent
``C_ep = K I(x)I + 2G theta I_dev - 2G theta_bar N(x)N`` (theta = 1 - 3G dp / q_trial,
theta_bar = 3G/(3G + H) - 3G dp / q_trial, N the unit trial deviator). The linear systems are
solved by PETSc (CG with GAMG, or MUMPS). The punch force is the reaction: the residual
summed over the punch's vertical rows (times 4 for the whole 3D block, 2 in 2D: N/m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np



@dataclass(frozen=True)
class PunchBlock:
    """The flat-punch problem.

    Args:
        width: block side W along x (and y in 3D) [m].
        depth: block height D along the last axis [m] (top face at 0, clamped bottom at -D).
        punch: side B of the punch centred on the top face [m] (3D square, 2D strip), B < W.
        E: Young's modulus [Pa]; nu: Poisson's ratio [-].
        sigma_y: initial yield stress [Pa]; hardening: linear isotropic hardening modulus H [Pa].
        dim: 3 (square punch) or 2 (strip punch, plane strain).
        sides: "free" lateral faces, or "roller" (normal displacement zero, frictionless).
    """

    width: float
    depth: float
    punch: float
    E: float
    nu: float
    sigma_y: float
    hardening: float = 0.0
    dim: int = 3
    sides: str = "free"

    def __post_init__(self) -> None:
        if self.sides not in ("free", "roller"):
            raise ValueError(f"PunchBlock.sides must be 'free' or 'roller', got {self.sides!r}")
        if self.dim not in (2, 3):
            raise ValueError(f"PunchBlock.dim must be 2 or 3, got {self.dim!r}")
        for name in ("width", "depth", "punch", "E", "sigma_y"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"PunchBlock.{name} must be a finite number > 0, got {v!r}")
        if not self.punch < self.width:
            raise ValueError(f"PunchBlock.punch ({self.punch}) must be smaller than width ({self.width})")
        if not -1.0 < self.nu < 0.5:
            raise ValueError(f"PunchBlock.nu must lie in (-1, 0.5), got {self.nu!r}")
        if not (np.isfinite(self.hardening) and self.hardening >= 0):
            raise ValueError(f"PunchBlock.hardening must be a finite number >= 0 [Pa], got {self.hardening!r}")


def graded_nodes(length: float, edge: float, n_in: int, n_out: int, ratio: float = 1.15) -> np.ndarray:
    """Node coordinates on [0, length] [m]: n_in equal cells on [0, edge] whose last cells
    shrink towards ``edge`` and n_out cells on [edge, length] growing by ``ratio`` away from it.
    Returns (n_in + n_out + 1,)."""
    if not (0 < edge < length and n_in >= 1 and n_out >= 1 and ratio >= 1):
        raise ValueError("graded_nodes needs 0 < edge < length, n_in >= 1, n_out >= 1, ratio >= 1")
    w_in = ratio ** np.arange(n_in)[::-1]  # smallest cell at the edge
    w_out = ratio ** np.arange(n_out)
    inner = edge * np.concatenate([[0.0], np.cumsum(w_in) / w_in.sum()])
    outer = edge + (length - edge) * np.cumsum(w_out) / w_out.sum()
    return np.concatenate([inner, outer])


def _mesh(prob: PunchBlock, n_punch: int):
    """Quarter-block tetrahedral (2D: half-block triangular) mesh, n_punch cells across the
    punch half-width, graded."""
    from mpi4py import MPI

    import dolfinx.mesh as dmesh

    half, b2 = 0.5 * prob.width, 0.5 * prob.punch
    n_out = max(2, int(round(n_punch * 0.75 * np.log1p((half - b2) / b2 * 3) + 1)))
    xs = graded_nodes(half, b2, n_punch, n_out)
    # z: graded from the top face down, cells of the punch's size near the top
    nz = max(3, int(round(n_punch * 0.75 * np.log1p(prob.depth / b2 * 3) + 1)))
    w = 1.15 ** np.arange(nz)
    zs = -prob.depth * np.concatenate([[0.0], np.cumsum(w) / w.sum()])[::-1]
    nx = xs.size - 1
    if prob.dim == 3:
        msh = dmesh.create_box(MPI.COMM_SELF, [np.zeros(3), np.ones(3)], [nx, nx, nz],
                               dmesh.CellType.tetrahedron)
    else:
        msh = dmesh.create_rectangle(MPI.COMM_SELF, [np.zeros(2), np.ones(2)], [nx, nz],
                                     dmesh.CellType.triangle, diagonal=dmesh.DiagonalType.crossed)
    g = msh.geometry.x
    u = np.linspace(0.0, 1.0, nx + 1)
    uz = np.linspace(0.0, 1.0, nz + 1)
    for c in range(prob.dim - 1):
        g[:, c] = np.interp(g[:, c], u, xs)
    g[:, prob.dim - 1] = np.interp(g[:, prob.dim - 1], uz, zs)
    return msh


def _return_map(eps: np.ndarray, eps_p: np.ndarray, p: np.ndarray, lam: float, G: float,
                sy: float, H: float):
    """Radial return at all points: eps, eps_p (M,3,3), p (M,). Returns the stress (M,3,3),
    the new eps_p and p, the unit trial deviator N (M,3,3; 0 where elastic), theta, theta_bar (M,)."""
    I = np.eye(3)
    ee = eps - eps_p
    tr = np.trace(ee, axis1=1, axis2=2)
    sig = lam * tr[:, None, None] * I + 2 * G * ee
    s = sig - (np.trace(sig, axis1=1, axis2=2) / 3)[:, None, None] * I
    snorm = np.sqrt(np.einsum("mij,mij->m", s, s))
    q = np.sqrt(1.5) * snorm
    f = q - (sy + H * p)
    yl = f > 0
    dp = np.where(yl, f, 0.0) / (3 * G + H)
    N = np.where(yl[:, None, None], s / np.where(snorm > 0, snorm, 1.0)[:, None, None], 0.0)
    flow = np.sqrt(1.5) * N  # (3/2) s / q
    sig = sig - (2 * G * dp)[:, None, None] * flow
    ratio = np.where(yl, 3 * G * dp / np.where(q > 0, q, 1.0), 0.0)
    theta = 1.0 - ratio
    theta_bar = np.where(yl, 3 * G / (3 * G + H) - ratio, 0.0)
    return sig, eps_p + dp[:, None, None] * flow, p + dp, N, theta, theta_bar


def _solver(V, A, kind: str):
    """PETSc KSP: 'mumps' (direct LU) or 'cg-gamg' (CG, GAMG with the rigid-body modes as
    near-nullspace; the J2 tangent with associated flow is symmetric positive definite)."""
    import dolfinx.fem.petsc as fpetsc
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(V.mesh.comm)
    if kind == "mumps":
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        return ksp
    dim = V.mesh.geometry.dim
    nloc = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:nloc]
    rot = [(0, 1)] if dim == 2 else [(0, 1), (1, 2), (2, 0)]
    modes = []
    for k in range(dim + len(rot)):
        vec = fpetsc.create_vector(V)
        arr = vec.array.reshape(nloc, dim)
        arr[:] = 0.0
        if k < dim:
            arr[:, k] = 1.0
        else:
            i, j = rot[k - dim]
            arr[:, i], arr[:, j] = -x[:, j], x[:, i]
        for w in modes:
            vec.axpy(-vec.dot(w), w)
        vec.normalize()
        modes.append(vec)
    A.setNearNullSpace(PETSc.NullSpace().create(vectors=modes, comm=V.mesh.comm))
    ksp.setType("cg")
    ksp.setTolerances(rtol=1e-10, atol=1e-300, max_it=2000)
    ksp.getPC().setType("gamg")
    return ksp


def punch_force_depth(prob: PunchBlock, depths: np.ndarray, n_punch: int = 4,
                      tol: float = 1e-9, max_newton: int = 25, solver: str = "cg-gamg") -> dict:
    """Force on the punch at each depth of a monotonic path.

    Args:
        prob: the problem.
        depths (K,): increasing punch depths [m] (> 0), the load steps of the path.
        n_punch: mesh cells across the punch half-width B/2 (the mesh is graded from there).
        solver: "cg-gamg" (default) or "mumps" (direct).
        tol: Newton stops when the residual norm on the free rows is below tol times the
            norm of the reaction rows.
    Returns:
        dict with "depth" (K,) [m], "force" (K,) [N; N/m in 2D] (whole block, the punch
        pushing down), "dofs" (number of displacement unknowns of the quarter or half), "newton" (K,) iterations,
        "plastic_volume" (K,) the yielded fraction of the meshed volume, "points" (M, dim)
        [m] the quadrature points of the meshed part and "stress" (M, 3, 3) [Pa] there at the
        last depth.
    """
    import basix
    import basix.ufl
    import dolfinx.fem as fem
    import dolfinx.fem.petsc as fpetsc
    import ufl
    from petsc4py import PETSc

    depths = np.asarray(depths, float)
    if depths.ndim != 1 or depths.size == 0 or not np.all(np.diff(np.r_[0.0, depths]) > 0):
        raise ValueError("depths must be a non-empty 1D array of increasing depths > 0 [m]")
    if not (isinstance(n_punch, int) and n_punch >= 1):
        raise ValueError(f"n_punch must be an integer >= 1, got {n_punch!r}")
    E, nu, sy, H = prob.E, prob.nu, prob.sigma_y, prob.hardening
    G = E / (2 * (1 + nu))
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    K = lam + 2 * G / 3
    dim = prob.dim
    msh = _mesh(prob, n_punch)
    V = fem.functionspace(msh, ("Lagrange", 2, (dim,)))
    cell = "tetrahedron" if dim == 3 else "triangle"
    pts, wts = basix.make_quadrature(getattr(basix.CellType, cell), 2)
    qt = basix.ufl.quadrature_element(cell, value_shape=(3, 3), points=pts, weights=wts)
    qs = basix.ufl.quadrature_element(cell, value_shape=(), points=pts, weights=wts)
    QT, QS = fem.functionspace(msh, qt), fem.functionspace(msh, qs)
    sig_q, n_q = fem.Function(QT), fem.Function(QT)
    th_q, thb_q = fem.Function(QS), fem.Function(QS)
    u, du, v = fem.Function(V), ufl.TrialFunction(V), ufl.TestFunction(V)
    dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 2,
                                                 "quadrature_scheme": "default"})

    def eps(w):  # the 3 x 3 small strain (plane strain in 2D: the z row and column zero)
        e = ufl.sym(ufl.grad(w))
        if dim == 3:
            return e
        return ufl.as_tensor([[e[0, 0], e[0, 1], 0.0], [e[1, 0], e[1, 1], 0.0], [0.0, 0.0, 0.0]])

    def sig_tan(e):
        return (K * ufl.tr(e) * ufl.Identity(3) + 2 * G * th_q * ufl.dev(e)
                - 2 * G * thb_q * ufl.inner(n_q, e) * n_q)

    res_form = fem.form(ufl.inner(sig_q, eps(v)) * dx)
    tan_form = fem.form(ufl.inner(sig_tan(eps(du)), eps(v)) * dx)
    strain_expr = fem.Expression(eps(u), pts)

    b2, tolx, up = 0.5 * prob.punch, 1e-9 * prob.width, dim - 1

    def in_punch(x):
        inside = np.isclose(x[up], 0.0, atol=tolx)
        for c in range(up):
            inside &= x[c] <= b2 + tolx
        return inside

    zero = fem.Constant(msh, PETSc.ScalarType(0.0))
    push = fem.Constant(msh, PETSc.ScalarType(0.0))  # the punch's depth increment (Newton step 0)
    sets = {c: [lambda x, c=c: np.isclose(x[c], 0.0, atol=tolx), in_punch] for c in range(up)}
    if prob.sides == "roller":
        for c in range(up):
            sets[c].append(lambda x, c=c: np.isclose(x[c], 0.5 * prob.width, atol=tolx))
    sets[up] = [in_punch]
    bottom = fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[up], -prob.depth, atol=tolx))
    bcs = [fem.dirichletbc(np.zeros(dim), bottom, V)]
    punch_z = None
    for c, markers in sets.items():
        Vc, _ = V.sub(c).collapse()
        for mk in markers:
            dofs = fem.locate_dofs_geometrical((V.sub(c), Vc), mk)
            if c == up:
                punch_z = dofs[0]
                bcs.append(fem.dirichletbc(push, dofs[0], V.sub(c)))
            else:
                bcs.append(fem.dirichletbc(zero, dofs[0], V.sub(c)))
    bs = V.dofmap.index_map_bs
    ncell = msh.topology.index_map(msh.topology.dim).size_local
    cells = np.arange(ncell, dtype=np.int32)
    nq = pts.shape[0]
    qt_dofs = QT.dofmap.list[:ncell].reshape(-1)
    qs_dofs = QS.dofmap.list[:ncell].reshape(-1)
    bt = QT.dofmap.bs

    def put_tensor(f, a):
        f.x.array.reshape(-1, bt)[qt_dofs] = a.reshape(-1, 9)

    th_q.x.array[:] = 1.0
    if solver not in ("cg-gamg", "mumps"):
        raise ValueError(f"solver must be 'cg-gamg' or 'mumps', got {solver!r}")
    A = fpetsc.create_matrix(tan_form)
    b = fpetsc.create_vector(V)
    ksp = _solver(V, A, solver)
    x = fpetsc.create_vector(V)
    free = np.ones(V.dofmap.index_map.size_local * bs, bool)
    for bc in bcs:
        idx = bc.dof_indices()[0]
        free[idx[idx < free.size]] = False
    forces, its, plastic = [], [], []
    vol_q = None
    eps_p = np.zeros((ncell * nq, 3, 3))
    p_acc = np.zeros(ncell * nq)
    state = {"eps_p": eps_p, "p": p_acc, "done": 0.0}

    def newton(target: float):
        """Newton from the converged state to depth ``target``: (converged, residual, its,
        new eps_p, new p)."""
        first = None
        for it in range(max_newton + 1):
            e = strain_expr.eval(msh, cells).reshape(ncell * nq, 3, 3)
            sig, ep_new, p_new, N, th, thb = _return_map(e, state["eps_p"], state["p"], lam, G,
                                                         sy, H)
            put_tensor(sig_q, sig)
            put_tensor(n_q, N)
            th_q.x.array[qs_dofs] = th
            thb_q.x.array[qs_dofs] = thb
            b.zeroEntries()
            fpetsc.assemble_vector(b, res_form)
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            r = b.array.copy()
            rnorm, reac = np.linalg.norm(r[free]), np.linalg.norm(r[~free])
            if it > 0 and rnorm <= tol * max(reac, 1e-300):
                return True, r, it, ep_new, p_new
            if it == 1:
                first = rnorm
            if it == max_newton or (first is not None and rnorm > 1e3 * first):
                return False, r, it, ep_new, p_new
            push.value = -(target - state["done"]) if it == 0 else 0.0
            A.zeroEntries()
            fpetsc.assemble_matrix(A, tan_form, bcs=bcs)
            A.assemble()
            b.scale(-1.0)
            fpetsc.apply_lifting(b, [tan_form], bcs=[bcs])
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            fpetsc.set_bc(b, bcs)  # the increments on the constrained rows
            ksp.setOperators(A)
            ksp.solve(b, x)
            if ksp.getConvergedReason() <= 0:
                return False, r, it, ep_new, p_new
            u.x.array[: x.array.size] += x.array
            u.x.scatter_forward()
        return False, r, it, ep_new, p_new

    for d in depths:
        targets, total = [d], 0
        while targets:
            saved = u.x.array.copy()
            ok, r, it, ep_new, p_new = newton(targets[0])
            if not ok:  # halve the increment (at most 2^6 pieces)
                u.x.array[:] = saved
                if len(targets) > 6:
                    raise RuntimeError(f"Newton did not converge towards depth {d:.3e} m")
                targets.insert(0, 0.5 * (state["done"] + targets[0]))
                continue
            state.update(eps_p=ep_new, p=p_new, done=targets.pop(0))
            total += it
        forces.append(-(4.0 if dim == 3 else 2.0) * float(r[punch_z].sum()))
        its.append(total)
        if vol_q is None:
            vol_q = fem.assemble_vector(fem.form(ufl.TestFunction(QS) * dx)).array[qs_dofs]
        plastic.append(float(vol_q[state["p"] > 0].sum() / vol_q.sum()))
    ksp.destroy()
    points = fem.Expression(ufl.SpatialCoordinate(msh), pts).eval(msh, cells)
    return {"depth": depths.copy(), "force": np.array(forces), "newton": np.array(its),
            "dofs": int(V.dofmap.index_map.size_global * bs), "plastic_volume": np.array(plastic),
            "points": points.reshape(ncell * nq, dim),
            "stress": sig_q.x.array.reshape(-1, bt)[qt_dofs].reshape(ncell * nq, 3, 3).copy()}
