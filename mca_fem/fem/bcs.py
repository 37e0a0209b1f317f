"""Supports and loads by physical-group name, and their assembly into dof lists and vectors.

Records (frozen dataclasses) describe what the user wants; :func:`resolve` turns them into
arrays (constrained dofs), precomputed load vectors (scaled by their history each step) and the
absorbing-boundary dashpot matrix. Units SI; ``history(t)`` is dimensionless (default 1).

A ``value`` given as a callable receives the UFL spatial coordinate ``x`` and returns a UFL
vector (e.g. ``lambda x: ufl.as_vector([0, -1e6 * x[0]])``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .assemble import petsc_matrix

if TYPE_CHECKING:
    from petsc4py import PETSc
    
    from .model import ElasticModel

History = Callable[[float], float] | None
Value = Sequence[float] | Callable


@dataclass(frozen=True)
class Fixed:
    """Zero displacement and velocity on ``components`` (None = all) of the group."""

    group: str
    components: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Velocity:
    """Prescribed velocity v_c(t) = value[k] * history(t) [m/s] for component c = components[k]."""

    group: str
    value: Sequence[float]
    history: History = None
    components: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Rotation:
    """Prescribed rigid rotation about ``centre`` [m] at the constant rate ``omega`` [rad/s]
    (2D: a number about z; 3D: the angular velocity vector) of every node of ``group`` (a
    boundary or a cell group), from its reference position X: x(t) = c + Q(ω t)(X − c). The
    velocity imposed at time t is the central difference (x(t + Δt/2) − x(t − Δt/2))/Δt of
    that path, so the drift of every step lands on it exactly (no radial creep).
    ``elapsed``: a rate that varies, ω s(t): the path turns by ω τ(t) with τ(t) = ∫₀ᵗ s [s]
    (None: τ = t)."""

    group: str
    centre: Sequence[float]
    omega: float | Sequence[float]
    elapsed: Callable[[float], float] | None = None


@dataclass(frozen=True)
class Displacement:
    """Prescribed displacement [m] (static solves): a vector, or a callable of UFL x."""

    group: str
    value: Value
    components: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Traction:
    """Surface traction value * history(t) [Pa] on a boundary group."""

    group: str
    value: Value
    history: History = None


@dataclass(frozen=True)
class Pressure:
    """Pressure p * history(t) [Pa] on a boundary group: traction -p n (n outward)."""

    group: str
    p: float
    history: History = None


@dataclass(frozen=True)
class BodyForce:
    """Force density value * history(t) [N/m^3] (gravity: rho g) on a cell group (None = all)."""

    value: Value
    history: History = None
    group: str | None = None


@dataclass(frozen=True)
class Absorbing:
    """Lysmer–Kuhlemeyer viscous boundary: t = -ρ c_p (v·n) n - ρ c_s (v - (v·n) n)."""

    group: str


BC = Fixed | Velocity | Rotation | Displacement | Traction | Pressure | BodyForce | Absorbing


@dataclass
class Constraint:
    """Constrained dofs (local, unrolled, ghosts included) with a prescribed value each.

    ``values`` [m/s or m] (shape (n,)) is scaled by ``history(t)`` (None: constant).
    """

    dofs: np.ndarray
    values: np.ndarray
    history: History = None
    motion: Callable[[float, float], np.ndarray] | None = None  # (t, Δt) -> values (Rotation)


@dataclass
class Load:
    """A precomputed nodal force vector [N] (PETSc, owned entries) scaled by history(t)."""

    vec: object
    history: History = None


@dataclass
class Resolved:
    constraints: list[Constraint]
    loads: list[Load]
    dashpot: object | None  # PETSc Mat [N s/m] or None


def _components(bc, dim: int) -> tuple[int, ...]:
    comps = tuple(range(dim)) if bc.components is None else tuple(bc.components)
    if not comps or any(c not in range(dim) for c in comps):
        raise ValueError(f"{type(bc).__name__}('{bc.group}'): components must be in "
                         f"0..{dim - 1}, got {bc.components!r}")
    return comps


def group_dofs(model: ElasticModel, group: str, comps: Sequence[int]) -> np.ndarray:
    """Local unrolled dof indices (incl. ghosts) of the components ``comps`` on the group."""
    import dolfinx.fem as fem

    dim, ents = model.geometry.entities(group)
    blocks = fem.locate_dofs_topological(model.V, dim, ents)
    bs = model.V.dofmap.index_map_bs
    return np.sort(np.concatenate([blocks * bs + c for c in comps])).astype(np.int32)


def _vector_value(model, value: Value, what: str):
    import dolfinx.fem as fem
    import ufl

    if callable(value):
        return value(ufl.SpatialCoordinate(model.mesh))
    arr = np.asarray(value, dtype=float)
    if arr.shape != (model.dim,):
        raise ValueError(f"{what}: value must have {model.dim} components, got {value!r}")
    return fem.Constant(model.mesh, arr)


def _measure(model, kind: str, group: str | None):
    import ufl

    geo = model.geometry
    if group is None:
        return ufl.Measure("dx", domain=model.mesh)
    dim, _ = geo.entities(group)
    tag = geo.groups[group][1]
    if kind == "ds":
        if dim != geo.dim - 1:
            raise ValueError(f"{geo.source}: '{group}' is a group of dimension {dim}, "
                             f"a boundary (dimension {geo.dim - 1}) is expected")
        return ufl.Measure("ds", domain=model.mesh, subdomain_data=geo.facet_tags)(tag)
    if dim != geo.dim:
        raise ValueError(f"{geo.source}: '{group}' has dimension {dim}, cells ({geo.dim}) expected")
    return ufl.Measure("dx", domain=model.mesh, subdomain_data=geo.cell_tags)(tag)


def _check_on_boundary(model, group: str, ds) -> None:
    import dolfinx.fem as fem

    area = model.mesh.comm.allreduce(
        fem.assemble_scalar(fem.form(fem.Constant(model.mesh, 1.0) * ds)))
    if area <= 0:
        raise ValueError(f"{model.geometry.source}: group '{group}' has no facet on the "
                         "outer boundary (tractions and dashpots act on exterior facets)")


def _assemble_load(model, integrand, measure):
    import dolfinx.fem as fem
    import dolfinx.fem.petsc as fpetsc
    import ufl
    from petsc4py import PETSc

    w = ufl.TestFunction(model.V)
    vec = fpetsc.assemble_vector(fem.form(ufl.inner(integrand, w) * measure))
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    return vec


def load_vector(model: ElasticModel, bc: Traction | Pressure | BodyForce) -> Load:
    """Nodal force vector of a Traction, Pressure or BodyForce for history = 1."""
    import ufl

    if isinstance(bc, BodyForce):
        dx = _measure(model, "dx", bc.group)
        return Load(_assemble_load(model, _vector_value(model, bc.value, "BodyForce"), dx),
                    bc.history)
    ds = _measure(model, "ds", bc.group)
    _check_on_boundary(model, bc.group, ds)
    if isinstance(bc, Traction):
        t = _vector_value(model, bc.value, f"Traction('{bc.group}')")
    else:
        t = -float(bc.p) * ufl.FacetNormal(model.mesh)
    return Load(_assemble_load(model, t, ds), bc.history)


def dashpot_matrix(model: ElasticModel, groups: Sequence[str]) -> PETSc.Mat:
    """Lysmer–Kuhlemeyer dashpot matrix C [N s/m] on the boundary groups (consistent)."""
    import dolfinx.fem as fem
    import ufl

    mu, lam = model.lame()
    rho = model.material.rho
    zp, zs = np.sqrt(rho * (lam + 2 * mu)), np.sqrt(rho * mu)  # impedances ρ c
    u, w = ufl.TrialFunction(model.V), ufl.TestFunction(model.V)
    n = ufl.FacetNormal(model.mesh)
    form = 0
    for g in groups:
        ds = _measure(model, "ds", g)
        _check_on_boundary(model, g, ds)
        un, wn = ufl.dot(u, n), ufl.dot(w, n)
        form += (zp * un * wn + zs * ufl.dot(u - un * n, w - wn * n)) * ds
    return petsc_matrix(fem.form(form))


def rotation_matrix(omega: np.ndarray, t: float) -> np.ndarray:
    """Q(ω t) (dim, dim): 2D ``omega`` shape (1,), 3D (3,) [rad/s] (Rodrigues)."""
    if omega.size == 1:
        a = float(omega[0]) * t
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    w = np.linalg.norm(omega)
    if w == 0.0:
        return np.eye(3)
    k = omega / w
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = w * t
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def _rotation(model, bc: Rotation, dofs: np.ndarray) -> Constraint:
    dim = model.dim
    omega = np.asarray(bc.omega, float).reshape(-1)
    centre = np.asarray(bc.centre, float).reshape(-1)
    if omega.size != (1 if dim == 2 else 3) or centre.size != dim:
        raise ValueError(f"Rotation('{bc.group}'): omega needs {1 if dim == 2 else 3} and "
                         f"centre {dim} entries, got {bc.omega!r}, {bc.centre!r}")
    X = model.V.tabulate_dof_coordinates()[:, :dim]
    rel = X[dofs // dim] - centre
    comp = dofs % dim

    tau = bc.elapsed or (lambda t: t)

    def motion(t: float, dt: float) -> np.ndarray:
        dq = rotation_matrix(omega, tau(t + 0.5 * dt)) - rotation_matrix(omega, tau(t - 0.5 * dt))
        return np.einsum("nj,nj->n", dq[comp], rel) / dt

    return Constraint(dofs, np.zeros(len(dofs)), None, motion)


def constraint(model: ElasticModel, bc: Fixed | Velocity | Rotation | Displacement) -> Constraint:
    """Dofs and values of a Fixed, Velocity, Rotation or Displacement record."""
    if isinstance(bc, Rotation):
        return _rotation(model, bc, group_dofs(model, bc.group, tuple(range(model.dim))))
    comps = _components(bc, model.dim)
    dofs = group_dofs(model, bc.group, comps)
    bs = model.V.dofmap.index_map_bs
    if isinstance(bc, Fixed):
        return Constraint(dofs, np.zeros(len(dofs)))
    if isinstance(bc, Velocity):
        val = np.asarray(bc.value, dtype=float).reshape(-1)
        if len(val) != len(comps):
            raise ValueError(f"Velocity('{bc.group}'): value needs {len(comps)} entries "
                             f"(one per component {comps}), got {bc.value!r}")
        per_comp = dict(zip(comps, val))
        return Constraint(dofs, np.array([per_comp[d % bs] for d in dofs]), bc.history)
    return Constraint(dofs, _displacement_values(model, bc, dofs))


def _displacement_values(model, bc: Displacement, dofs: np.ndarray) -> np.ndarray:
    import dolfinx.fem as fem
    import ufl

    g = fem.Function(model.V)
    if callable(bc.value):
        expr = bc.value(ufl.SpatialCoordinate(model.mesh))
        g.interpolate(fem.Expression(expr, model.V.element.interpolation_points))
    else:
        val = np.asarray(bc.value, dtype=float)
        if val.shape != (model.dim,):
            raise ValueError(f"Displacement('{bc.group}'): value must have {model.dim} "
                             f"components, got {bc.value!r}")
        g.x.array.reshape(-1, model.dim)[:] = val
    return g.x.array[dofs].copy()


def _check_record(model: ElasticModel, bc: BC, static: bool) -> None:
    """The checks of one record that need no assembly (the same on every rank)."""
    if isinstance(bc, Rotation):
        if static:
            raise ValueError(f"Rotation('{bc.group}') is a dynamic condition")
        if np.asarray(bc.omega, float).size != (1 if model.dim == 2 else 3) \
                or np.asarray(bc.centre, float).size != model.dim:
            raise ValueError(f"Rotation('{bc.group}'): omega needs {1 if model.dim == 2 else 3} "
                             f"and centre {model.dim} entries, got {bc.omega!r}, {bc.centre!r}")
    elif isinstance(bc, (Fixed, Velocity, Displacement)):
        if isinstance(bc, Velocity) and static:
            raise ValueError(f"Velocity('{bc.group}') is a dynamic condition; use "
                             "Displacement in static solves")
        if isinstance(bc, Displacement) and not static:
            raise ValueError(f"Displacement('{bc.group}') is for static solves; use "
                             "Velocity (or Fixed) in dynamic runs")
        comps = _components(bc, model.dim)
        if isinstance(bc, Velocity) and len(np.asarray(bc.value, float).reshape(-1)) != len(comps):
            raise ValueError(f"Velocity('{bc.group}'): value needs {len(comps)} entries "
                             f"(one per component {comps}), got {bc.value!r}")
    elif not isinstance(bc, (Traction, Pressure, BodyForce, Absorbing)):
        raise ValueError(f"unknown boundary condition {bc!r}")
    group = getattr(bc, "group", None)
    if group is not None:
        dim = model.geometry.groups[group][0]
        kind = "dx" if isinstance(bc, BodyForce) else "ds" if isinstance(
            bc, (Traction, Pressure, Absorbing)) else None
        if kind == "ds" and dim != model.geometry.dim - 1:
            raise ValueError(f"{model.geometry.source}: '{group}' is a group of dimension "
                             f"{dim}, a boundary (dimension {model.geometry.dim - 1}) is "
                             "expected")
        if kind == "dx" and dim != model.geometry.dim:
            raise ValueError(f"{model.geometry.source}: '{group}' has dimension {dim}, cells "
                             f"({model.geometry.dim}) expected")


def resolve(model: ElasticModel, bcs: Sequence[BC], *, static: bool = False) -> Resolved:
    """Check group names and assemble constraints, load vectors and the dashpot matrix.

    Collective under MPI, and every rank takes the same branches: the group names are those of
    the whole mesh (a group whose facets lie on other ranks only is an empty local part here),
    and every record is checked before any assembly, from the records and the names alone, so
    a refused record is refused on every rank before any rank enters a collective."""
    model.geometry.require(sorted({b.group for b in bcs if getattr(b, "group", None)}))
    for bc in bcs:
        _check_record(model, bc, static)
    constraints, loads, absorbing = [], [], []
    for bc in bcs:
        if isinstance(bc, (Fixed, Velocity, Rotation, Displacement)):
            constraints.append(constraint(model, bc))
        elif isinstance(bc, (Traction, Pressure, BodyForce)):
            loads.append(load_vector(model, bc))
        else:
            absorbing.append(bc.group)
    C = dashpot_matrix(model, absorbing) if absorbing and not static else None
    return Resolved(constraints, loads, C)
