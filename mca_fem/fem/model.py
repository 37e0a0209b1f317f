"""The FE model of the continuum region: function space, material law, handshake weight α,
lumped mass and stiffness.

Model (this module) and state (``explicit.State``) are kept apart: the model holds the mesh,
forms and assembled operators; the state holds u, v, a and t.

Equations (small strain, isotropic): ε(u) = sym ∇u, σ = 2μ ε + λ tr(ε) I; plane stress uses
λ* = 2λμ/(λ + 2μ). The handshake weight α(x) (scalar P1 field, 1 = pure continuum) sits inside
the integrals, at the quadrature points:

    K_ij = ∫ α σ(φ_j) : ε(φ_i) dΩ,    m_i = ∫ α ρ φ_i dΩ   (P1, row-sum lumping)

P2 uses HRZ lumping, m_i = s · ∫ α ρ φ_i² dΩ with s the global ratio of total mass to the
consistent diagonal's sum; for affine simplices and α ρ constant per element this is exactly the
element-wise HRZ rule (the element ratio is the same on every element), and every mass is > 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.fem
    import dolfinx.mesh
    import ufl
    from petsc4py import PETSc
    from ufl.core.expr import Expr

from ..materials import Material
from .assemble import petsc_matrix
from .geometry import Geometry

PLANES = ("strain", "stress")


@dataclass
class ElasticModel:
    """Linear elastic continuum on a :class:`Geometry`.

    Attributes:
        geometry: mesh and named groups.
        material: :class:`mca_fem.materials.Material` (E [Pa], nu, rho [kg/m^3]).
        plane: 'strain' or 'stress' in 2D, None in 3D.
        degree: Lagrange degree, 1 or 2.
        V: vector function space (block size = dim).
        alpha: scalar P1 handshake weight field in [0, 1] (1 everywhere by default).
    """

    geometry: Geometry
    material: Material
    plane: str | None
    degree: int
    V: object
    alpha: object

    @classmethod
    def create(cls, geometry: Geometry, material: Material, *, plane: str | None = "strain",
               degree: int = 1) -> "ElasticModel":
        """Build the function spaces; ``plane`` is ignored (None) in 3D."""
        import dolfinx.fem as fem

        if not isinstance(material, Material):
            raise ValueError(f"material must be a mca_fem.materials.Material, got {material!r}")
        dim = geometry.dim
        plane = None if dim == 3 else plane
        if dim == 2 and plane not in PLANES:
            raise ValueError(f"plane must be one of {PLANES} for a 2D mesh, got {plane!r}")
        if degree not in (1, 2):
            raise ValueError(f"degree must be 1 or 2, got {degree!r}")
        V = fem.functionspace(geometry.mesh, ("Lagrange", degree, (dim,)))
        alpha = fem.Function(fem.functionspace(geometry.mesh, ("Lagrange", 1)), name="alpha")
        alpha.x.array[:] = 1.0
        return cls(geometry, material, plane, degree, V, alpha)

    @property
    def mesh(self) -> dolfinx.mesh.Mesh:
        return self.geometry.mesh

    @property
    def dim(self) -> int:
        return self.geometry.dim

    def lame(self) -> tuple[float, float]:
        """(μ, λ) [Pa] used in σ (λ* for plane stress)."""
        mu, lam = self.material.G, self.material.lam
        if self.plane == "stress":
            lam = 2.0 * lam * mu / (lam + 2.0 * mu)
        return mu, lam

    def sigma(self, u: Expr) -> Expr:
        """UFL Cauchy stress of the displacement u (dim x dim)."""
        import ufl

        mu, lam = self.lame()
        eps = ufl.sym(ufl.grad(u))
        return 2.0 * mu * eps + lam * ufl.tr(eps) * ufl.Identity(self.dim)

    def stiffness_form(self, u: Expr | None = None, w: Expr | None = None, *,
                       dx: ufl.Measure | None = None, weighted: bool = True) -> ufl.Form:
        """UFL form ∫ α σ(u) : ε(w) dΩ (bilinear with trial/test, or linear if u is a Function).

        ``dx``: the cell measure (default ``ufl.dx``: every cell); ``weighted=False`` drops α."""
        import ufl

        u = ufl.TrialFunction(self.V) if u is None else u
        w = ufl.TestFunction(self.V) if w is None else w
        dx = ufl.dx if dx is None else dx
        inner = ufl.inner(self.sigma(u), ufl.sym(ufl.grad(w)))
        return (self.alpha * inner if weighted else inner) * dx

    def cell_measure(self, cells: np.ndarray) -> ufl.Measure:
        """The UFL cell measure over the local cells ``cells`` only (local indices; the
        assembled matrix then holds the entries of those cells only, its sparsity included)."""
        import dolfinx.mesh as dmesh
        import ufl

        tdim = self.mesh.topology.dim
        n = self.mesh.topology.index_map(tdim)
        n_local = n.size_local + n.num_ghosts
        marker = np.zeros(n_local, dtype=np.int32)
        marker[np.asarray(cells, dtype=np.int64)] = 1
        tags = dmesh.meshtags(self.mesh, tdim, np.arange(n_local, dtype=np.int32), marker)
        return ufl.Measure("dx", domain=self.mesh, subdomain_data=tags, subdomain_id=1)

    def assemble_stiffness(self, cells: np.ndarray | None = None, *,
                           weighted: bool = True) -> PETSc.Mat:
        """K as an assembled PETSc matrix (no boundary conditions), [N/m]; ``cells``: only
        those local cells' contributions (default all); ``weighted=False``: without α."""
        import dolfinx.fem as fem

        if cells is not None:
            return petsc_matrix(fem.form(self.stiffness_form(dx=self.cell_measure(cells),
                                                             weighted=weighted)))
        return petsc_matrix(self._compiled(("K", weighted),
                                           lambda: self.stiffness_form(weighted=weighted)))

    def _compiled(self, key, ufl_form):
        """The compiled dolfinx form of ``ufl_form()`` kept on this model under ``key``: the
        whole-mesh K and lumped mass are asked again when α changes (the handshake's weights,
        a growth event's second assembly), and compiling (or finding the compiled form again)
        is about as costly as assembling on the main job. α is a coefficient: its new values
        enter every assembly of the kept form; E, ν, ρ are fixed per model."""
        import dolfinx.fem as fem

        forms = self.__dict__.setdefault("_forms", {})
        if key not in forms:
            forms[key] = fem.form(ufl_form())
        return forms[key]

    def lumped_mass(self, *, weighted: bool = True) -> PETSc.Vec:
        """Diagonal lumped mass [kg] as a ghosted PETSc vector (ghost values up to date);
        ``weighted=False``: without α (the unweighted region's mass)."""
        import dolfinx.fem as fem
        import dolfinx.fem.petsc as fpetsc
        import ufl
        from petsc4py import PETSc

        rho = fem.Constant(self.mesh, float(self.material.rho))

        def form():
            w = ufl.TestFunction(self.V)
            ones = fem.Constant(self.mesh, np.ones(self.dim))
            density = self.alpha * rho if weighted else rho
            return density * ufl.inner(ones, w) * ufl.dx

        m = fpetsc.assemble_vector(self._compiled(("m", weighted), form))
        m.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.degree == 2:
            m = self._hrz(m, rho)
        m.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        if m.min()[1] <= 0:
            raise ValueError(f"non-positive lumped mass {m.min()[1]:.3g} kg: is alpha > 0?")
        return m

    def _hrz(self, rowsum, rho):
        import dolfinx.fem as fem
        import dolfinx.fem.petsc as fpetsc
        import ufl

        u, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        M = petsc_matrix(fem.form(self.alpha * rho * ufl.inner(u, w) * ufl.dx))
        diag = fpetsc.create_vector(self.V)
        M.getDiagonal(diag)
        diag.scale(rowsum.sum() / diag.sum())
        M.destroy()
        return diag

    def von_mises_expr(self, u: Expr) -> Expr:
        """UFL von Mises stress [Pa] of u, with σ_zz = λ tr ε (plane strain) or 0 (plane stress)."""
        import ufl

        s = self.sigma(u)
        if self.dim == 2:
            szz = 0.0 if self.plane == "stress" else self.material.lam * ufl.tr(ufl.sym(ufl.grad(u)))
            s = ufl.as_matrix([[s[0, 0], s[0, 1], 0.0], [s[1, 0], s[1, 1], 0.0], [0.0, 0.0, szz]])
        dev = s - ufl.tr(s) / 3.0 * ufl.Identity(3)
        return ufl.sqrt(1.5 * ufl.inner(dev, dev))

    def stress_space(self) -> dolfinx.fem.FunctionSpace:
        """DG(p-1) scalar space where stresses of a degree-p field are exact."""
        import dolfinx.fem as fem

        return fem.functionspace(self.mesh, ("DG", self.degree - 1))

    def von_mises(self, u: Expr, out: dolfinx.fem.Function | None = None) -> dolfinx.fem.Function:
        """von Mises stress [Pa] of u, interpolated into DG(p-1) (cell-wise exact)."""
        import dolfinx.fem as fem

        out = fem.Function(self.stress_space(), name="von_mises") if out is None else out
        V = out.function_space
        # the compiled expression kept per (u, out) pair: a writer asks again every frame, and
        # compiling (or finding the compiled form again) costs ~20 ms each time on the main job
        key = (id(u), id(out))
        cache = self.__dict__.setdefault("_vm_exprs", {})
        hit = cache.get(key)
        if hit is None or hit[0] is not u or hit[1] is not out:
            expr = fem.Expression(self.von_mises_expr(u), V.element.interpolation_points)
            cache.clear()  # one pair at a time (a writer's): no stale entries kept alive
            cache[key] = hit = (u, out, expr)
        out.interpolate(hit[2])
        return out
