"""The FE region split into a fine and a coarse element group for multi-rate stepping.

On a mesh graded from h ≈ d–2d at the handshake layer to large far-field elements, the far
field can step far larger than the automata. The elements are split in two groups:

* **fine**: every cell of the layer (a vertex with α < 1) and every cell whose height is at most
  ``ratio`` × the tallest layer cell's (the grading ramp next to the layer);
* **coarse**: the rest (all vertices α = 1).

The stiffness splits accordingly, K = K_fine + K_coarse (each assembled over its own cells, so
each matrix holds only its group's entries). The fine part kicks with the automata at δ, the
coarse part with the far-field step Δ = k δ (:class:`mca_fem.coupling.MultiRateSolver`).

Stable steps (of the unweighted region, as the common step uses): Δt_crit,fine from the fine
stiffness with the unweighted lumped masses, Δt_crit,coarse from the coarse stiffness with the
same masses (the nodes on the group boundary carry both groups' masses: a node's mass is not
split). The height of a simplex is its shortest altitude, dim·|e| / (largest facet measure).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dolfinx.mesh

    from mca_fem.fem.model import ElasticModel

#: default height ratio: the fine group takes cells up to twice the tallest layer cell
DEFAULT_RATIO = 2.0
#: default safety of the far-field step on its Verlet limit (lower than the common 0.9: a coarse
#: element with a node on the fine clock is less stable than alone; docs/coupling.md)
COARSE_SAFETY = 0.7


def cell_heights(mesh: dolfinx.mesh.Mesh) -> np.ndarray:
    """Shortest altitude [m] of every local cell (owned and ghost) of a simplex mesh, (n_cells,)."""
    import dolfinx.mesh as dm

    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    cells = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    x = mesh.geometry.x[dm.entities_to_geometry(mesh, tdim, cells)][:, :, :tdim]
    e = x[:, 1:] - x[:, :1]  # edge vectors from vertex 0, (n, tdim, tdim)
    volume = np.abs(np.linalg.det(e)) / math.factorial(tdim)
    facets = [np.delete(x, j, axis=1) for j in range(tdim + 1)]  # (n, tdim, tdim) each
    areas = np.stack([_simplex_measure(f) for f in facets], axis=1)
    return tdim * volume / areas.max(axis=1)


def _simplex_measure(x: np.ndarray) -> np.ndarray:
    """Measure of (n, m+1, dim) simplices of dimension m = dim − 1 (edges in 2D, triangles in 3D)."""
    e = x[:, 1:] - x[:, :1]
    if e.shape[1] == 1:
        return np.linalg.norm(e[:, 0], axis=1)
    return 0.5 * np.linalg.norm(np.cross(e[:, 0], e[:, 1]), axis=1)


def layer_cells(fe_model: ElasticModel) -> np.ndarray:
    """Local cells with a vertex of α < 1 (the FE region's part of the overlap), (n,) int32."""
    dm = fe_model.alpha.function_space.dofmap
    tdim = fe_model.mesh.topology.dim
    imap = fe_model.mesh.topology.index_map(tdim)
    n = imap.size_local + imap.num_ghosts
    dofs = dm.list[:n]
    alpha = fe_model.alpha.x.array
    return np.flatnonzero(alpha[dofs].min(axis=1) < 1.0 - 1e-12).astype(np.int32)


def fine_cells(fe_model: ElasticModel, ratio: float = DEFAULT_RATIO) -> np.ndarray:
    """The fine group (module docstring): layer cells and cells no taller than ``ratio`` × the
    tallest layer cell (over all ranks). Local cell indices, sorted, (n,) int32."""
    from mpi4py import MPI

    if not (math.isfinite(ratio) and ratio >= 1.0):
        raise ValueError(f"fine-group ratio must be a number >= 1, got {ratio!r}")
    heights = cell_heights(fe_model.mesh)
    layer = layer_cells(fe_model)
    comm = fe_model.mesh.comm
    tallest = comm.allreduce(float(heights[layer].max(initial=0.0)), op=MPI.MAX)
    if tallest <= 0.0:
        raise ValueError("the FE region has no layer cell (no vertex with alpha < 1): apply "
                         "the handshake weights before splitting the element groups")
    fine = heights <= ratio * tallest * (1.0 + 1e-9)
    fine[layer] = True
    return np.flatnonzero(fine).astype(np.int32)


@dataclass
class ElementGroups:
    """The split of the FE region (module docstring).

    Attributes: ``fine`` / ``coarse`` (local cell indices), ``K_fine`` / ``K_coarse``
    (weighted PETSc matrices, K_fine + K_coarse = K), ``dt_crit_fine`` / ``dt_crit_coarse``
    (unweighted limits [s]), ``n_fine_global`` / ``n_cells_global`` (owned cells over the ranks).
    """

    fine: np.ndarray
    coarse: np.ndarray
    K_fine: object
    K_coarse: object
    dt_crit_fine: float
    dt_crit_coarse: float
    n_fine_global: int
    n_cells_global: int

    @property
    def has_coarse(self) -> bool:
        return self.n_fine_global < self.n_cells_global


def split(fe_model: ElasticModel, ratio: float = DEFAULT_RATIO) -> ElementGroups:
    """Split the (weighted) FE model's elements and stiffness, with both groups' stable steps."""
    from mca_fem.fem import stable

    fine = fine_cells(fe_model, ratio)
    tdim = fe_model.mesh.topology.dim
    imap = fe_model.mesh.topology.index_map(tdim)
    is_fine = np.zeros(imap.size_local + imap.num_ghosts, bool)
    is_fine[fine] = True
    coarse = np.flatnonzero(~is_fine).astype(np.int32)
    comm = fe_model.mesh.comm
    n_fine = comm.allreduce(int(is_fine[: imap.size_local].sum()))
    n_all = imap.size_global
    K_fine = fe_model.assemble_stiffness(fine)
    K_coarse = fe_model.assemble_stiffness(coarse)
    m = fe_model.lumped_mass(weighted=False)
    K_fine_unweighted = fe_model.assemble_stiffness(fine, weighted=False)
    dt_fine = stable.critical_dt(stable.max_frequency(K_fine_unweighted, m))
    K_fine_unweighted.destroy()
    dt_coarse = (stable.critical_dt(stable.max_frequency(K_coarse, m)) if n_fine < n_all
                 else math.inf)  # the coarse cells have α = 1: weighted = unweighted
    m.destroy()
    return ElementGroups(fine, coarse, K_fine, K_coarse, dt_fine, dt_coarse, n_fine, n_all)


def impulse_step(u: np.ndarray, v: np.ndarray, a_coarse: np.ndarray, a_fine: np.ndarray,
                 dt: float, k: int, coarse_accel: Callable[[np.ndarray], np.ndarray],
                 fine_accel: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """One far-field step Δ = ``dt`` [s] of the element-group impulse method on plain dof
    arrays, in place on u [m] and v [m/s] (n,): the coarse group's kick Δ/2 a_coarse, k fine
    steps δ = Δ/k (the fine group's kick δ/2, a drift δ of every dof, the fine force, the kick
    δ/2), the coarse force and its kick Δ/2. The schedule
    :class:`mca_fem.coupling.MultiRateSolver` runs on the FE dofs (there with the automata and
    the constraint inside the fine steps).

    Args:
        a_coarse, a_fine (n,): the groups' accelerations [m/s²] at the current u.
        coarse_accel, fine_accel: u (n,) -> the group's acceleration (n,).
    Returns:
        (a_coarse, a_fine) at the new u, for the next step.
    """
    d = dt / k
    v += 0.5 * dt * a_coarse
    for _ in range(k):
        v += 0.5 * d * a_fine
        u += d * v
        a_fine = fine_accel(u)
        v += 0.5 * d * a_fine
    a_coarse = coarse_accel(u)
    v += 0.5 * dt * a_coarse
    return a_coarse, a_fine


def substep_count(dt_coarse_max: float, dt_fine_max: float) -> tuple[int, float]:
    """(k, Δ): k = floor(Δ_max / δ_max) fine steps per far-field step (≥ 1) and Δ = k δ_max
    (≤ Δ_max), so the fine group steps at its largest safe step δ_max [s]."""
    k = max(1, int(math.floor(dt_coarse_max / dt_fine_max * (1 + 1e-12))))
    return k, k * dt_fine_max if k > 1 else min(dt_coarse_max, dt_fine_max)
