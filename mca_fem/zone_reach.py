"""How far one growth event reaches ahead of a running crack (:mod:`mca_fem.zone_growth`).

A crack that triggers an event (damaged automata within ``crack_distance`` diameters of the
layer's inner edge) is given

* **a disc** of :func:`crack_margin` diameters (plus a layer cell) around each damaged
  automaton near the edge: at least the trigger distance plus twice the crack's run at the
  Rayleigh speed until the next full check, so that no crack front outruns the zone between
  two checks, in whatever direction it turns;
* **a reach along its direction**: from each of those automata at the front of the damage
  around it (the damaged automata within the disc's radius lie behind it:
  :func:`crack_directions`), a ray of :func:`crack_ahead_length`: the
  distance the crack runs at the Rayleigh speed in ``crack_ahead`` automaton steps, with the
  disc's radius around it. A crack runs on along its path; the zone reaches what it can reach
  in that time (a running crack turns slowly and branches at small angles, which the disc's
  radius around the ray covers), instead of a disc of that radius (the crack needs a band, a
  disc of radius L adds L² where the crack uses L). Fewer events for the same zone: an event
  lasts until the crack has run the ray's length.

The rays' cells are bounded by :data:`BODY_SHARE_MAX` of the body's measure per event: on a
small body the crack crosses (the demo's quick plate, the Kalthoff-Winkler quick plate) the
reach is shortened (halved until it fits) so that one event never converts more than that
share beyond its discs; the discs themselves are the safety margin and are never cut.
The share is of the body's measure in both dimensions (area in 2D, volume in 3D): a crack's
reach is a band of width 2R along its run, whose measure per unit run is 2R in 2D (the front
is a point) and 2R times the front's length in 3D (the front is a line), so a crack through
the thickness of a plate reaches the same share of it for the same run L in 2D and in 3D
(tests/coupling/test_growth_reach_cover.py).

A projectile's event (:func:`contact_growth_radius`, :func:`contact_cells`) grows the zone
farther than the contact trigger's radius: by twice the projectile's travel in the trigger's
look-ahead time and one cell, so that the next contact event waits until the projectile has
run that far (without it, every cell centre the projectile's motion brought within the
trigger radius was an event of its own: the 3D sphere on the glass block grew in 21-36 events
of 1-13 tetrahedra each).
docs/coupling.md, "Events sized by the crack's reach" and "Where the main job's interface
excess comes from".
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["BODY_SHARE_MAX", "FRONT", "ANTICIPATE", "anticipation", "crack_tips", "rayleigh_speed", "crack_speed",
           "crack_margin", "crack_ahead_length", "crack_directions", "ray_points",
           "reach_ahead", "contact_growth_radius", "contact_cells"]

#: the largest share of the body's measure (area in 2D, volume in 3D) the reach along the
#: cracks may add to one event beyond its discs
BODY_SHARE_MAX = 0.05
#: a damaged automaton is at the front of the damage around it when its offset from the
#: centroid of the damaged automata within the disc's radius is at least this fraction of the
#: radius (at the front of a half-disc of damage 4/(3π) = 0.42, along a thin crack's tip 1/2)
FRONT = 0.25


#: a crack event takes along every other crack front within this many reach lengths
#: (:func:`crack_ahead_length`) of the trigger distance (:func:`crack_tips`; 0: only the
#: damaged automata within the trigger distance)
ANTICIPATE = 0.5


def anticipation(scene, settings, dt_fine: float) -> float:
    """How far [m] beyond the trigger distance :func:`crack_tips` takes a front along:
    :data:`ANTICIPATE` × :func:`crack_ahead_length` (``dt_fine`` [s]: the automaton step)."""
    return ANTICIPATE * crack_ahead_length(scene, settings, dt_fine)


def crack_tips(damaged: np.ndarray, dist: np.ndarray, limit: float, soon: float,
               radius: float) -> np.ndarray:
    """The points (n, dim) [m] a crack event grows the zone around: none unless a damaged
    automaton is within ``limit`` [m] of the layer's inner edge (the trigger); then those, and
    the fronts of the damage (:func:`crack_directions` over ``radius`` [m]: the damage lies
    behind them) within ``limit + soon`` [m]. ``damaged`` (D, dim) [m]: the damaged automata;
    ``dist`` (D,) [m]: their distances to the inner edge (exact below ``limit + soon``).

    A front that close reaches the trigger distance after running ``soon`` at most (the
    distance a crack runs at the Rayleigh speed in ANTICIPATE × the reach's time): it would
    start its own event while this one's reach still holds. The cone of the main job has two
    fronts, which triggered alternately (13 events); with both taken in one event, 7. An
    automaton inside the damage (behind a front, along a crack's flank) is not taken: its
    crack runs nowhere new."""
    near = dist < limit
    if not near.any():
        return np.zeros((0, damaged.shape[1]))
    ahead = np.flatnonzero(~near & (dist < limit + soon))
    tips = damaged[near]
    if ahead.size:
        front = np.linalg.norm(crack_directions(damaged, damaged[ahead], radius), axis=1) > 0
        tips = np.concatenate([tips, damaged[ahead[front]]])
    return tips


@functools.lru_cache(maxsize=64)
def rayleigh_speed(material) -> float:
    """Rayleigh wave speed [m/s] of an isotropic material: c_R = c_S √ξ with ξ the root in
    (0, 1) of (2 − ξ)² = 4 √(1 − ξ) √(1 − κ ξ), κ = c_S²/c_P² = (1 − 2ν)/(2(1 − ν)),
    c_S = √(G/ρ). The speed limit of a running crack in a brittle solid (kept per material: a
    growth check asks for it every time)."""
    from scipy.optimize import brentq

    nu = material.nu
    c_s = math.sqrt(material.E / (2.0 * (1.0 + nu) * material.rho))
    kappa = (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu))

    def rayleigh(xi: float) -> float:
        return (2.0 - xi) ** 2 - 4.0 * math.sqrt(1.0 - xi) * math.sqrt(1.0 - kappa * xi)

    return c_s * math.sqrt(brentq(rayleigh, 0.5, 1.0 - 1e-12, xtol=1e-14))


def crack_speed(scene) -> float:
    """The fastest crack of ``scene`` [m/s]: the largest Rayleigh speed of its breakable
    materials (0 when none can break)."""
    speeds = [rayleigh_speed(m) for m in scene.materials.values() if m.strength is not None]
    return max(speeds, default=0.0)


def crack_margin(scene, settings, interval: float) -> float:
    """How far [automaton diameters] the zone grows around a crack that triggers: at least
    ``settings.margin``, and at least the trigger distance plus twice the distance a crack can
    run (at the Rayleigh speed of the fastest breakable material) in ``interval`` [s], the time
    between two checks: so a crack front can never outrun the zone between checks, and the zone
    grows at most every other check (each growth costs a rebuild)."""
    speed = crack_speed(scene)
    if speed == 0.0 or interval <= 0.0:
        return settings.margin
    d = 2.0 * scene.mca.radius
    return max(settings.margin, settings.crack_distance + 2.0 * speed * interval / d)


def crack_ahead_length(scene, settings, dt_fine: float) -> float:
    """The reach [m] along a crack's direction: its run at the Rayleigh speed in
    ``settings.crack_ahead`` automaton steps of ``dt_fine`` [s] (0: discs only)."""
    return crack_speed(scene) * settings.crack_ahead * dt_fine


def crack_directions(damaged: np.ndarray, tips: np.ndarray, radius: float) -> np.ndarray:
    """Unit directions (n, dim) a crack's damage advances in at each of ``tips`` (n, dim) [m]
    (damaged automata), from the damaged automata ``damaged`` (m, dim) [m] within ``radius``
    [m] of it: where the tip lies at their front (its offset from their centroid at least
    :data:`FRONT` × ``radius``: the damage lies behind it), the direction of that offset; a
    zero row elsewhere (a point inside a crack or a damaged region rather than at its front).
    At the tip of a thin crack the offset runs along the crack; at the front of a wide damaged
    band (the main job's cone, several diameters thick) along its outward normal."""
    from scipy.spatial import cKDTree

    n, dim = tips.shape
    out = np.zeros((n, dim))
    if n == 0 or damaged.shape[0] < 2:
        return out
    pairs = cKDTree(tips).sparse_distance_matrix(cKDTree(damaged), radius,
                                                output_type="ndarray")
    i, j = pairs["i"], pairs["j"]
    count = np.bincount(i, minlength=n).astype(float)
    centre = np.stack([np.bincount(i, damaged[j, a], n) for a in range(dim)], 1)
    centre /= np.maximum(count, 1.0)[:, None]
    off = tips - centre
    size = np.linalg.norm(off, axis=1)
    good = (count >= 3) & (size >= FRONT * radius)
    out[good] = off[good] / size[good, None]
    return out


def ray_points(tips: np.ndarray, dirs: np.ndarray, length: float, spacing: float
               ) -> np.ndarray:
    """Points (k, dim) [m] along the rays from ``tips`` (n, dim) [m] in the directions ``dirs``
    (n, dim) (zero rows: no ray), ``length`` [m] long, at most ``spacing`` [m] apart (the tip
    itself not included)."""
    has = np.linalg.norm(dirs, axis=1) > 0
    if length <= 0.0 or not has.any():
        return np.zeros((0, tips.shape[1]))
    m = max(1, int(math.ceil(length / spacing)))
    t = np.linspace(length / m, length, m)
    return (tips[has, None, :] + t[None, :, None] * dirs[has, None, :]).reshape(-1, tips.shape[1])


def reach_ahead(near_cells, tree, measure: np.ndarray, continuum: np.ndarray,
                near: np.ndarray, tips: np.ndarray, dirs: np.ndarray, length: float,
                radius: float, cap: float) -> tuple[np.ndarray, float]:
    """The cells ``near`` (sorted indices of the cells ``tree`` holds) with those within
    ``radius`` [m] of the rays from ``tips`` along ``dirs`` (:func:`ray_points`), the rays
    ``length`` [m] long or halved until the continuum cells (``continuum`` (C,) bool, measures
    ``measure`` (C,) [m² or m³]) they add beyond ``near`` measure at most ``cap``;
    ``near_cells(points, tree, radius)``: the cells of ``tree`` within ``radius`` of the points.
    Returns (cells, the rays' length used [m]; 0 when none fit)."""
    for _ in range(8):
        pts = ray_points(tips, dirs, length, 0.5 * radius)
        if pts.shape[0] == 0:
            return near, 0.0
        extra = np.setdiff1d(near_cells(pts, tree, radius), near)
        if float(measure[extra][continuum[extra]].sum()) <= cap:
            return np.union1d(near, extra).astype(np.int64), length
        length *= 0.5
    return near, 0.0


def contact_growth_radius(trigger: float, speed: float, look_ahead: float, cell: float
                          ) -> float:
    """How far [m] the zone grows around a projectile's points once the contact trigger has
    fired within ``trigger`` [m] of a continuum cell centre: the trigger's radius, plus twice
    the travel of its fastest automaton (``speed`` [m/s]) in the trigger's look-ahead time
    ``look_ahead`` [s], plus one cell size ``cell`` [m] (the layer's).

    The hysteresis between the trigger's radius and the growth's is what makes an event last:
    with both equal (before) every cell centre that the projectile's motion brings within the
    trigger radius fires an event of its own, one rebuild for one to four tetrahedra (the
    sphere on the glass block, 3D: 35 of 36 events). With it the next contact event waits
    until the projectile has run two look-aheads and a cell further (the crack's disc,
    :func:`crack_margin`, is the trigger distance plus twice the crack's run for the same
    reason). The same rule in 2D and 3D: a length, not a measure."""
    for name, v in (("trigger", trigger), ("speed", speed), ("look_ahead", look_ahead),
                    ("cell", cell)):
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"contact_growth_radius: {name} must be a finite number >= 0, "
                             f"got {v!r}")
    return trigger + 2.0 * speed * look_ahead + cell


def contact_cells(near_cells, tree, points: np.ndarray, trigger: float, grow: float
                  ) -> np.ndarray:
    """The cells (sorted indices of ``tree``'s centres) of a contact event: none when no
    centre lies within ``trigger`` [m] of ``points`` (k, dim) [m] (the trigger does not fire),
    else every centre within ``grow`` [m] >= ``trigger`` of them (:func:`contact_growth_radius`);
    ``near_cells(points, tree, radius)`` as in :func:`reach_ahead`."""
    if grow < trigger:
        raise ValueError(f"contact_cells: grow must be >= trigger ({trigger!r}), got {grow!r}")
    if points.shape[0] == 0 or near_cells(points, tree, trigger).size == 0:
        return np.zeros(0, np.int64)
    return near_cells(points, tree, grow)
