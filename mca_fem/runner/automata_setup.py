"""A scene's automata and the conditions on them: the fill of the body's cell groups (plus the
scene's projectiles), supports and loads on the automata of their boundary groups
(:mod:`mca_fem.mca.geometry_fill`), impactors as moving rigid walls or balls, and the solver:
:class:`~mca_fem.mca.solver.MCASolver` on one rank, :class:`~mca_fem.mca.parallel.ParallelMCASolver`
under ``mpiexec``. Mode ``mca`` uses :func:`build_mca`; the coupled wiring
(:mod:`mca_fem.coupled_run`) uses the pieces."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["apply_supports", "apply_loads", "apply_impactors", "body_model", "body_materials",
           "extended_body_model", "ExtendedBody", "make_mca_solver", "build_mca"]


def _near_boundary(geo, name, x, r, band, optional: bool) -> np.ndarray:
    """Automata near boundary group ``name``; with ``optional`` none is an empty answer (the
    group lies on the FE region only) instead of an error."""
    from mca_fem.mca.geometry_fill import boundary_automata

    try:
        return boundary_automata(geo, name, x, r, band)
    except ValueError:
        if optional:
            return np.zeros(0, np.int64)
        raise


def _support_automata(geo, sup, x, r, band, optional: bool) -> np.ndarray:
    """The automata a support acts on: near its boundary group, or (a rotation on a cell
    group) inside the group's cells."""
    from mca_fem.mca.geometry_fill import group_predicate

    if sup.kind == "rotation" and geo.groups[sup.boundary][0] == geo.dim:
        if optional:
            raise ValueError(f"support on {sup.boundary!r}: a rotation of a cell group is not "
                             "available in mode 'coupled' yet (the continuum takes boundary "
                             "groups only); drive a boundary group, or run mode mca or fem")
        idx = np.flatnonzero(group_predicate(geo, [sup.boundary])(x))
        if idx.size == 0 and not optional:
            raise ValueError(f"support on {sup.boundary!r}: no automaton in the cell group")
        return idx
    return _near_boundary(geo, sup.boundary, x, r, band, optional)


def _extra_options(solver, sup) -> dict:
    """The keyword options of ``add_bc`` for a rotation or a free spin (serial solver only)."""
    from mca_fem.scene_parts import history_integral

    if sup.kind != "rotation" and sup.spin == "held":
        return {}
    import inspect

    if "spin" not in inspect.signature(solver.add_bc).parameters:  # ParallelMCASolver
        raise ValueError(f"support on {sup.boundary!r}: kind 'rotation' and spin = 'free' are "
                         "not available on the automata under mpiexec yet; run serially")
    if sup.kind != "rotation":
        return {"spin": sup.spin}
    return {"spin": sup.spin, "centre": list(sup.centre),
            "elapsed": history_integral(sup.history)}


def apply_supports(solver, scene, geo, band: float, taken: np.ndarray, n_body: int | None = None,
                   optional: bool = False) -> dict[str, np.ndarray]:
    """Supports on the automata of their boundary groups (the first ``n_body`` automata: the
    body, not the projectiles); a rotation on a cell group drives the automata in its cells.
    ``taken`` marks automata that already carry a condition (or, in coupled mode, are tied to
    the FE); ``optional``: a group without free automata is skipped (coupled mode: the FE
    region carries it) instead of refused."""
    from mca_fem.scene import history_function

    r, x = scene.mca.radius, solver.whole_model.x0[:n_body]
    groups = {}
    order = sorted(scene.supports, key=lambda s: s.kind != "fixed")  # fixed corners win
    for sup in order:
        idx = _support_automata(geo, sup, x, r, band, optional)
        idx = idx[~taken[idx]]  # an automaton on two groups keeps the first one
        taken[idx] = True
        if idx.size == 0 and optional:
            continue
        if idx.size == 0:
            raise ValueError(f"support on {sup.boundary!r}: all its automata already belong to "
                             "another support")
        value = None if sup.kind == "fixed" else (
            sup.omega if sup.kind == "rotation" else list(sup.velocity))
        solver.add_bc(idx, sup.kind, value, history_function(sup.history), name=sup.boundary,
                      **_extra_options(solver, sup))
        groups[sup.boundary] = idx
    return groups


def apply_loads(solver, scene, geo, band: float, taken: np.ndarray, n_body: int | None = None,
                keep_sample: Callable[[np.ndarray], np.ndarray] | None = None
                ) -> tuple[dict[str, np.ndarray], dict]:
    """Tractions and pressures as forces on the boundary automata: the load on each quadrature
    point (spacing r/4) goes to the nearest automaton, so the total is exact. Automata with
    equal forces share one force group. ``keep_sample(points) -> bool``: the samples the
    automata carry (coupled mode: those outside the FE region); a load with none is skipped."""
    from mca_fem.mca.geometry_fill import boundary_samples, nearest_shares
    from mca_fem.scene import history_function

    r, x = scene.mca.radius, solver.whole_model.x0[:n_body]
    groups, totals = {}, {}
    for load in scene.loads:
        idx = _near_boundary(geo, load.boundary, x, r, band, keep_sample is not None)
        idx = idx[~taken[idx]]
        pts, w, n = boundary_samples(geo, load.boundary, 0.25 * r)
        if keep_sample is not None:
            keep = keep_sample(pts)
            pts, w, n = pts[keep], w[keep], n[keep]
            if idx.size == 0 or pts.shape[0] == 0:
                continue
        taken[idx] = True
        if idx.size == 0:
            raise ValueError(f"load on {load.boundary!r}: all its automata carry a support")
        trac = -load.value * n if load.kind == "pressure" else np.tile(load.value, (w.size, 1))
        force = nearest_shares(x, idx, pts, trac * w[:, None])
        key = np.round(force / max(np.abs(force).max(), 1e-300), 9)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        hist = history_function(load.history)
        for g in range(inverse.max() + 1):
            members = idx[inverse.ravel() == g]
            fv = force[inverse.ravel() == g][0]
            solver.add_bc(members, "force", fv, hist, name=f"{load.boundary}#{g}")
        groups[load.boundary] = idx
        totals[load.boundary] = (force.sum(axis=0), hist)
    return groups, totals


def apply_impactors(solver, scene) -> None:
    """The scene's impactors on the automata: flat punches as moving rigid walls, balls as
    rigid balls; refused when one starts pressed into the body."""
    from mca_fem.scene import RigidBall

    whole = solver.whole_model
    x, r = whole.x0, scene.mca.radius
    for imp in scene.impactors:
        if isinstance(imp, RigidBall):
            gap = np.linalg.norm(x - np.asarray(imp.center), axis=1) - imp.radius - whole.rad
            if gap.min() < -1e-9 * r:
                raise ValueError(
                    f"impactor {imp.name!r}: the ball (centre {imp.center}, radius "
                    f"{imp.radius:g} m) overlaps the automata by {-gap.min():.4g} m (it would "
                    "start pressed into the body); start it clear of the body")
            solver.add_ball(imp.center, imp.radius, imp.velocity)
            continue
        gap = (x - np.asarray(imp.point)) @ np.asarray(imp.normal)
        if gap.min() < r * (1 - 1e-9):
            raise ValueError(
                f"impactor {imp.name!r}: the punch face is {gap.min():.4g} m from the nearest "
                f"automaton centre, less than the radius r = {r:g} m (it would start pressed "
                f"into the body); move it at least {r - gap.min():.4g} m back along its normal")
        solver.add_wall(imp.point, imp.normal, imp.friction, imp.velocity)


def body_model(scene, geo, names: list[str], materials: dict | None = None):
    """The automata of the cell groups ``names`` plus the scene's projectiles (the lattice
    anchored at the lower corner of the whole mesh, so that ``mca`` and ``coupled`` runs of a
    scene share their automata positions):
    (MCAModel, number of body automata, :class:`~mca_fem.projectiles.ProjectileSet`).
    ``materials``: the material per group name (default the scene's)."""
    from mca_fem.mca.geometry_fill import fill_groups
    from mca_fem.mca.model import build_model
    from mca_fem.projectiles import add_projectiles

    origin = geo.mesh.geometry.x[:, : geo.dim].min(axis=0)  # one lattice for every mode
    pk, group = fill_groups(geo, names, scene.mca.radius, scene.mca.packing, origin=origin)
    mats = body_materials(scene, names, materials)
    mid = group.astype(np.int32)
    n_body = pk.n
    pk, pmid, proj = add_projectiles(pk, scene.projectiles, len(names))
    model = build_model(pk, mats, mid=np.concatenate([mid, pmid]), c_moment=scene.mca.c_moment)
    return model, n_body, proj


def body_materials(scene, names: list[str], materials: dict | None) -> list:
    """The materials of ``body_model``'s automata: one per group name, then the projectiles'."""
    table = materials or scene.materials
    mats = [table[n].with_(name=n) if table[n].name == "material" else table[n] for n in names]
    return mats + [p.material for p in scene.projectiles]


@dataclass
class ExtendedBody:
    """A body model extended by the sites of a grown zone (:func:`extended_body_model`).

    Attributes:
        model: the grown model: the old body automata in their order, the new sites in the
            lattice's order, then the projectiles' block as it was.
        n_body: its number of body automata.
        proj: the projectiles (:class:`~mca_fem.projectiles.ProjectileSet`) at their new indices.
        index (N_old,) int64: the new index of each old automaton.
    """

    model: object
    n_body: int
    proj: object
    index: np.ndarray


def _lattice_keys(x: np.ndarray, origin: np.ndarray, scale: np.ndarray) -> np.ndarray | None:
    """Integer lattice coordinates (N, dim) int64 of sites x (N, dim) [m] of the unrotated
    lattice ``origin + scale * m`` (m integer, :func:`mca_fem.mca.packing.lattice_scale`), or None
    when a site is off that lattice by more than 1e-6 of a lattice unit."""
    frac = (x - origin) / scale
    m = np.rint(frac)
    if x.shape[0] and np.abs(frac - m).max() > 1e-6:
        return None
    return m.astype(np.int64)


def _flat_keys(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """One int64 per row of the integer rows a (A, dim) and b (B, dim), the same for equal
    rows (None if the ranges would overflow)."""
    both = np.concatenate([a, b])
    lo = both.min(axis=0)
    span = both.max(axis=0) - lo + 1
    if float(np.prod(span.astype(np.float64))) > 2.0**62:
        return None
    ka, kb = np.zeros(a.shape[0], np.int64), np.zeros(b.shape[0], np.int64)
    for k in range(a.shape[1]):
        ka = ka * span[k] + (a[:, k] - lo[k])
        kb = kb * span[k] + (b[:, k] - lo[k])
    return ka, kb


def extended_body_model(scene, geo, names: list[str], materials: dict | None, old_model,
                        n_body_old: int, proj_old) -> ExtendedBody | None:
    """:func:`body_model` of the cell groups ``names`` of a grown zone's mesh ``geo`` as an
    extension of the running model ``old_model`` (its first ``n_body_old`` automata the body,
    then the projectiles ``proj_old``): the old body automata first, in their order, with
    their sites bit for bit, then the lattice sites of the groups that no old automaton holds
    (in the lattice's order), then the projectiles' block. The sites are those of
    :func:`body_model` (the same lattice formula on the same origin: old and new pair as the
    lattice's own neighbours); the bonds are the old model's (old-old pairs carried) and the
    pairs found around the new sites only; the old body automata keep their group (an old
    zone automaton stays in the zone; an old layer automaton takes the group of the cell it
    now lies in, as the new sites do). None where the extension cannot apply (another
    lattice kind, radius or origin, a rotated lattice, an old automaton outside the groups,
    an old model whose materials differ): the caller fills the zone again."""
    from scipy.spatial import cKDTree

    from mca_fem.mca.geometry_fill import group_cells, locate_in
    from mca_fem.mca.model import sites_model
    from mca_fem.mca.packing import BOND_TOL, lattice_scale, lattice_sites
    from mca_fem.projectiles import CLEARANCE, ProjectileSet

    import dolfinx.mesh as dm

    c = scene.mca
    pk_old = old_model.packing
    r, kind = float(c.radius), c.packing
    mats = body_materials(scene, names, materials)
    if (pk_old.kind != kind or pk_old.radius != r or len(old_model.materials) != len(mats)
            or any(a != b for a, b in zip(old_model.materials, mats))):
        return None
    dim = geo.dim
    origin = geo.mesh.geometry.x[:, :dim].min(axis=0)  # body_model's lattice
    scale = lattice_scale(kind, r)
    x_old = np.asarray(old_model.x0)
    xb_old = x_old[:n_body_old]
    key_old = _lattice_keys(xb_old, origin, scale)
    if key_old is None:
        return None
    # the candidates fill_groups would test, less the old sites
    cells, which = group_cells(geo, names)
    nodes = dm.entities_to_geometry(geo.mesh, dim, cells)
    xn = geo.mesh.geometry.x[np.unique(nodes), :dim]
    lo, hi = xn.min(axis=0), xn.max(axis=0)
    pad = 1e-9 * float((hi - lo).max())
    cand = lattice_sites(kind, r, lo - pad, hi + pad, origin)
    key_cand = _lattice_keys(cand, origin, scale)
    flat = _flat_keys(key_cand, key_old) if key_cand is not None else None
    if flat is None:
        return None
    taken = np.isin(flat[0], flat[1])
    if int(taken.sum()) != n_body_old:  # an old site outside the groups' box or duplicated
        return None
    cand = cand[~taken]
    # the group of each new site and of each old layer automaton (an old zone one stays)
    zone_mid = 0
    again = np.flatnonzero(old_model.mid[:n_body_old] != zone_mid)
    pos = locate_in(geo, cells, np.concatenate([cand, xb_old[again]]))
    pos_new, pos_again = pos[: cand.shape[0]], pos[cand.shape[0]:]
    if np.any(pos_again < 0):  # an old automaton outside the grown groups
        return None
    keep = pos_new >= 0
    x_new = cand[keep]
    mid_body = np.asarray(old_model.mid[:n_body_old], np.int32).copy()
    mid_body[again] = which[pos_again]
    mid_new = which[pos_new[keep]].astype(np.int32)
    n_new, n_old = x_new.shape[0], old_model.n
    x_proj = x_old[n_body_old:]
    need = 2 * r * (1 + CLEARANCE)
    if n_new and x_proj.shape[0] and cKDTree(x_proj).query(x_new)[0].min() < need:
        return None  # a new site by a projectile's first place: body_model refuses it
    index = np.concatenate([np.arange(n_body_old), np.arange(n_body_old, n_old) + n_new])
    points = np.concatenate([xb_old, x_new, x_proj])
    # bonds: the old ones (old-old pairs carried) and those of the new sites
    cut = 2.0 * r * (1.0 + BOND_TOL)
    old_b = index[np.asarray(old_model.bonds, np.int64)]
    new_b = [np.zeros((0, 2), np.int64)]
    if n_new:
        t_new = cKDTree(x_new)
        nn = t_new.query_pairs(cut, output_type="ndarray").astype(np.int64)
        new_b.append(np.sort(nn + n_body_old, axis=1))
        near = np.all((xb_old >= x_new.min(axis=0) - cut) & (xb_old <= x_new.max(axis=0) + cut),
                      axis=1)
        cand_old = np.flatnonzero(near)
        if cand_old.size:
            m = cKDTree(xb_old[cand_old]).sparse_distance_matrix(t_new, cut,
                                                                 output_type="ndarray")
            new_b.append(np.stack([cand_old[m["i"]], m["j"].astype(np.int64) + n_body_old],
                                  axis=1))
    bonds = np.concatenate([old_b, *new_b])
    bonds = bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))]
    model = sites_model(points, bonds, kind, r, mats,
                        np.concatenate([mid_body, mid_new, old_model.mid[n_body_old:]]),
                        old_model.c_moment)
    proj = ProjectileSet(list(proj_old.names),
                         {k: v + n_new for k, v in proj_old.index.items()},
                         dict(proj_old.velocity))
    return ExtendedBody(model, n_body_old + n_new, proj, index)


def make_mca_solver(model, safety: float, checkpoint_dir: str | Path | None,
                    set_velocities: Callable[[np.ndarray], None] | None = None,
                    owner: np.ndarray | None = None, contacts: bool | None = None):
    """The automata solver of a scene: :class:`~mca_fem.mca.solver.MCASolver` on one rank,
    :class:`~mca_fem.mca.parallel.ParallelMCASolver` (the same trajectory, distributed) under
    ``mpiexec``. ``set_velocities(v)`` sets initial velocities (N, dim) [m/s] in place;
    ``owner`` (N,) the rank of each automaton (default: recursive bisection); ``contacts``:
    the contact search (default: when fracture is possible; True with projectiles, which
    meet the body through contact pairs only)."""
    from mca_fem.io.ranks import world
    from mca_fem.mca.solver import MCASolver

    comm = world()
    if comm.size == 1:
        solver = MCASolver(model, safety=safety, checkpoint_dir=checkpoint_dir,
                           contacts=contacts)
        if set_velocities is not None:
            set_velocities(solver.state.v)
        return solver
    from mca_fem.mca.parallel import ParallelMCASolver
    from mca_fem.mca.state import initial_state

    if model.n < comm.size:
        raise ValueError(f"{comm.size} MPI ranks for {model.n} automata: every rank needs "
                         f"automata; run on at most {model.n} ranks or use smaller automata "
                         f"(mca.radius)")
    state = initial_state(model)
    if set_velocities is not None:
        set_velocities(state.v)
    return ParallelMCASolver(model, comm, safety=safety, checkpoint_dir=checkpoint_dir,
                             owner=owner, state=state, contacts=contacts)


def build_mca(scene, geo, checkpoint_dir: str | Path | None = None):
    """The MCA solver of a scene in ``mca`` mode: (solver, groups, load totals, projectiles)."""

    model, n_body, proj = body_model(scene, geo, sorted(scene.materials))
    solver = make_mca_solver(model, scene.mca.safety, checkpoint_dir, proj.set_velocities,
                             contacts=True if proj.names else None)
    band, taken = scene.mca.band, np.zeros(model.n, bool)  # automata with a condition
    groups = apply_supports(solver, scene, geo, band, taken, n_body)
    load_groups, totals = apply_loads(solver, scene, geo, band, taken, n_body)
    groups.update(load_groups)
    apply_impactors(solver, scene)
    return solver, groups, totals, proj
