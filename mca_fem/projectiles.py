"""Deformable projectiles: discs (2D) or balls (3D) of automata added to a scene's body.

A projectile is filled with the body's lattice kind and automaton radius, centred on its own
centre (a symmetric packing), and merged into the body's :class:`~mca_fem.mca.packing.Packing`.
It must start clear of the body: its automata at least 2 r (1 + 1 %) from every body automaton,
so that no pair is bonded across (it is its own body; they meet through contact pairs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from mca_fem.mca.packing import Packing, ball, fill_region, surface_flags

if TYPE_CHECKING:
    from mca_fem.scene_parts import Projectile

__all__ = ["ProjectileSet", "add_projectiles"]

#: clearance of a projectile from the body, in automaton diameters beyond touching [-]
CLEARANCE = 0.01


@dataclass
class ProjectileSet:
    """Where the projectiles sit in the merged packing.

    Attributes:
        names: projectile names, in scene order.
        index: name -> automata indices (M,) int64 in the merged packing.
        velocity: name -> initial velocity (dim,) [m/s].
    """

    names: list[str]
    index: dict[str, np.ndarray]
    velocity: dict[str, np.ndarray]

    def set_velocities(self, v: np.ndarray) -> None:
        """Write the initial velocities into the automata velocities v (N, dim) [m/s]."""
        for name in self.names:
            v[self.index[name]] = self.velocity[name]

    def mean_velocity(self, name: str, v: np.ndarray, mass: np.ndarray) -> np.ndarray:
        """Mass-weighted mean velocity (dim,) [m/s] of projectile ``name``."""
        idx = self.index[name]
        return (mass[idx, None] * v[idx]).sum(axis=0) / mass[idx].sum()


def add_projectiles(body: Packing, projectiles: Sequence[Projectile], first_material: int
                    ) -> tuple[Packing, np.ndarray, ProjectileSet]:
    """Merge the projectiles into the body packing.

    Args:
        body: the body's packing.
        projectiles: :class:`mca_fem.scene.Projectile` records.
        first_material: material id of the first projectile (the next ones follow).

    Returns:
        (merged packing, material id (M,) int32 of the added automata, :class:`ProjectileSet`).
    """
    r, kind, dim = body.radius, body.kind, body.dim
    pts, mids, index, vel = [body.points], [], {}, {}
    tree = cKDTree(body.points)
    n = body.n
    for k, p in enumerate(projectiles):
        c = np.asarray(p.center, float)
        pad = np.full(dim, p.radius + 2 * r)
        pk = fill_region(kind, r, ball(c, p.radius), c - pad, c + pad, origin=c)
        gap, _ = tree.query(pk.points)
        need = 2 * r * (1 + CLEARANCE)
        if gap.min() < need:
            raise ValueError(
                f"projectile {p.name!r} overlaps the body or touches it: its nearest automaton "
                f"is {gap.min():.4g} m from a body automaton, less than {need:.4g} m "
                f"(2 r + {CLEARANCE:.0%}); move it at least {need - gap.min():.4g} m away")
        for other in pts[1:]:
            if cKDTree(other).query(pk.points)[0].min() < need:
                raise ValueError(f"projectile {p.name!r} overlaps another projectile")
        pts.append(pk.points)
        mids.append(np.full(pk.n, first_material + k, np.int32))
        index[p.name] = np.arange(n, n + pk.n, dtype=np.int64)
        vel[p.name] = np.asarray(p.velocity, float)
        n += pk.n
    if len(pts) == 1:
        return body, np.zeros(0, np.int32), ProjectileSet([], {}, {})
    x = np.ascontiguousarray(np.concatenate(pts))
    surf = surface_flags(x, r, body.n_c)
    x.setflags(write=False)
    surf.setflags(write=False)
    merged = replace(body, points=x, surface=surf)
    return merged, np.concatenate(mids), ProjectileSet([p.name for p in projectiles], index, vel)
