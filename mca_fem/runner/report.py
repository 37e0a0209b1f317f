"""What a run leaves: ``summary.json`` (written last: a folder with it holds a complete output)
and the pictures of each mode (damage, energy, load--displacement), and the :class:`Result` a
run returns. Rank 0 writes; every figure that needs the whole region is gathered collectively
first."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mca_fem.runner.control import RunControl, restart_fields
from mca_fem.runner.folder import PROGRAM, SUMMARY
from mca_fem.runner.records import (MergedLoads, any_rank, broken_pairs, damaged_area,
                                    fem_energy_columns, fragment_sizes, projectile_automata,
                                    projectile_summary, rank_count, relative_residual,
                                    rigid_summary)

__all__ = ["Result", "plot_load_displacement", "report_mca", "report_fem", "report_coupled"]


@dataclass
class Result:
    """What a run returns.

    Attributes:
        status: "completed", "interrupted" (Ctrl-C or ``stop_after_steps``) or "unstable".
        summary: the content of ``summary.json``.
        out: the output folder.
        solver: the solver in its final state: the :class:`~mca_fem.mca.solver.MCASolver`
            (mode ``mca``), the :class:`~mca_fem.fem.explicit.ExplicitSolver` (``fem``) or the
            :class:`~mca_fem.coupled_run.CoupledScene` (``coupled``).
        loads: column -> (R,) arrays of ``loads.csv``: ``time`` [s], ``<name>_force_<x|y|z>``
            (force the body exerts on a support / impactor, the load applied for a load)
            [N; N/m in 2D], ``<name>_disp_<x|y|z>`` (mean displacement of its automata, or the
            punch travel) [m].
        groups: boundary/impactor name -> automata indices (M,) (empty for impactors).
    """

    status: str
    summary: dict
    out: Path
    solver: object
    loads: dict[str, np.ndarray] = field(default_factory=dict)
    groups: dict[str, np.ndarray] = field(default_factory=dict)


def _units(dim: int) -> tuple[str, str]:
    """(energy unit, force unit): per metre of thickness in 2D."""
    return ("J/m", "N/m") if dim == 2 else ("J", "N")


def _write_summary(summary: dict, root: bool, out: Path) -> None:
    from mca_fem.io.atomic import atomic_write_text

    if root:
        atomic_write_text(out / SUMMARY, json.dumps(summary, indent=2) + "\n")


def plot_load_displacement(loads: dict, names: list[str], dim: int, path: Path,
                            unit: str) -> Path | None:
    """Force against displacement of every moving boundary/impactor (largest components)."""
    from mca_fem.io.plots import pyplot, save_figure

    curves = []
    for name in names:
        d = np.stack([loads[f"{name}_disp_{c}"] for c in "xyz"[:dim]], axis=1)
        f = np.stack([loads[f"{name}_force_{c}"] for c in "xyz"[:dim]], axis=1)
        if d.shape[0] < 2 or not np.any(d):
            continue
        ax = int(np.argmax(np.abs(d).max(axis=0)))
        curves.append((name, "xyz"[ax], d[:, ax], f[:, ax]))
    if not curves:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.8), dpi=130)
    for name, c, d, f in curves:
        ax.plot(d * 1e6, f, label=f"{name} ({c})")
    ax.set_xlabel("displacement [µm]")
    ax.set_ylabel(f"force on the boundary [{unit}]")
    ax.set_title("Load–displacement")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def _fe_picture_arrays(cs):
    """FE node coordinates (n, dim), triangles (C, 3) or tetrahedra (C, 4), von Mises (C,)
    [Pa] (P1)."""
    from mca_fem.io.plots import cell_von_mises_2d
    from mca_fem.io.plots3d import cell_von_mises_3d

    model = cs.fe.model
    V = model.V
    dim = model.dim
    cs.fe.state.u.x.scatter_forward()  # the ghost nodes' displacements (MPI)
    x = V.tabulate_dof_coordinates()[:, :dim]
    tri = V.dofmap.list
    u = cs.fe.state.u.x.array.reshape(-1, dim)
    mat = model.material
    vm = (cell_von_mises_2d if dim == 2 else cell_von_mises_3d)(x, tri, u, mat.E, mat.nu)
    comm = model.mesh.comm
    if comm.size == 1:
        return x, tri, vm
    parts = comm.gather((x, tri, vm), root=0)  # rank 0 draws the picture
    if comm.rank != 0:
        return None
    offsets = np.cumsum([0] + [p[0].shape[0] for p in parts[:-1]])
    return (np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] + o for p, o in zip(parts, offsets)]),
            np.concatenate([p[2] for p in parts]))




def _pictures_3d(scene, solver, out: Path, fe, title: str, subtitle: str) -> None:
    """section.png and damage.png of a 3D run (mca_fem.io.plots3d): the section through the
    first projectile's or impactor's start (else the damage's centroid)."""
    from mca_fem.io.plots3d import write_pictures_3d

    hitter = [*scene.projectiles, *scene.impactors]
    impact = velocity = None
    if hitter:
        first = hitter[0]
        impact = np.asarray(getattr(first, "center", getattr(first, "point", None)) or
                            solver.state.x.mean(axis=0), float)
        velocity = getattr(first, "velocity", None)
    write_pictures_3d(solver.state.x, solver.damage(), solver.model.rad, out, impact=impact,
                      velocity=velocity, fe=fe, title=title, subtitle=subtitle)


def _moving(scene, totals=(), present=None) -> list[str]:
    """Names whose load--displacement curve is drawn: velocity supports (those in ``present``
    when given), loads carried by automata, impactors."""
    names = [s.boundary for s in scene.supports if s.kind == "velocity"
             and (present is None or f"{s.boundary}_disp_x" in present)]
    return names + list(totals) + [i.name for i in scene.impactors]


def report_mca(st, scene, facts: dict, control: RunControl, setup_s: float) -> Result:
    """Outputs and summary of mode ``mca`` (``st``: its :class:`MCAStepper` after the loop)."""
    from mca_fem.io.plots import plot_damage, plot_energy
    from mca_fem.io.ranks import is_root

    root, out, loads = is_root(), st.out, st.loads
    live = st.solver
    dim = live.model.dim
    unit_e, unit_f = _units(dim)
    loads.write(out / "loads.csv")
    book = live.energies()
    nb = broken_pairs(live)
    solver = live.snapshot()  # the whole region, serial-shaped, for the report
    sizes = fragment_sizes(solver)
    arrays = loads.arrays()
    proj = loads.projectiles
    n_body = solver.model.n - projectile_automata(proj)
    ld = None
    if root:
        if dim == 2:
            plot_damage(solver.state.x, solver.damage(), solver.model.rad, out / "damage.png",
                        title=f"{scene.name}: damage at t = {solver.state.t * 1e6:.2f} µs",
                        subtitle=f"{solver.model.n} automata, {nb} broken pairs, {len(sizes)} "
                                 f"fragment(s), status {facts['status']}")
        else:
            _pictures_3d(scene, solver, out, None, f"{scene.name} (mca)",
                         f"t = {solver.state.t * 1e6:.2f} µs, {solver.model.n} automata, "
                         f"{nb} broken pairs")
        plot_energy(st.log.as_arrays(), out / "energy.png", energy_unit=unit_e,
                    title=f"{scene.name}: energy balance")
        ld = plot_load_displacement(arrays, _moving(scene, loads.totals), dim,
                                    out / "load_displacement.png", unit_f)
    summary = {
        "program": PROGRAM, "scene": scene.name, "mode": "mca", "status": facts["status"],
        "message": facts["message"], "checkpoint": facts["checkpoint"], "dim": dim,
        "automata": solver.model.n, "initial_bonds": int(solver.model.bonds.shape[0]),
        "radius_m": scene.mca.radius, "packing": scene.mca.packing,
        "dt_s": solver.dt, "dt_crit_s": solver.dt_crit, "end_time_s": solver.state.t,
        "requested_end_time_s": scene.end_time, "steps": solver.state.step,
        "wall_s": facts["wall_s"], "setup_s": setup_s,
        "steps_per_s": facts["steps_done"] / max(facts["wall_s"], 1e-9),
        f"energies_{unit_e.replace('/', '_per_')}": book,
        "residual_over_input": relative_residual(book),
        "broken_pairs": nb, "fragments": len(sizes), "fragment_sizes": sorted(sizes)[::-1][:20],
        "damaged_area": damaged_area(solver, n_body),
        "crack_surface": nb * solver.model.packing.contact_area,
        "crack": scene.crack_summary(solver, n_body),
        "projectiles": projectile_summary(proj, solver) if proj is not None else {},
        f"peak_loads_{unit_f.replace('/', '_per_')}": loads.peaks(),
        "boundary_automata": {k: int(v.size) for k, v in loads.groups.items()},
        "warnings": list(st.range.messages),
        "vtu_frames": len(st.series.entries),
        "load_displacement_png": any_rank(ld is not None),
        "ranks": rank_count(),
        **restart_fields(facts, control),
    }
    _write_summary(summary, root, out)
    return Result(facts["status"], summary, out, live, arrays, loads.groups)


def report_fem(st, scene, facts: dict, control: RunControl, setup_s: float,
               messages: list[str] = ()) -> Result:
    """Outputs and summary of mode ``fem`` (``st``: its :class:`FEMStepper` after the loop):
    the energy book from the FE solver's own history; ``messages``: the run's warnings."""
    from mca_fem.io.energy import EnergyLog
    from mca_fem.io.plots import plot_energy
    from mca_fem.io.ranks import is_root

    root, out, solver, loads = is_root(), st.out, st.solver, st.loads
    dim = solver.model.dim
    unit_e, unit_f = _units(dim)
    cols = fem_energy_columns(solver, st.e_start)
    log = EnergyLog(out / "energy.csv", root)
    for r in range(cols["time"].size):
        log.append(r, float(cols["time"][r]), {k: float(v[r]) for k, v in cols.items()
                                               if k != "time"})
    log.write()
    if root:
        plot_energy(cols, out / "energy.png", energy_unit=unit_e,
                    title=f"{scene.name} (fem): energy balance")
    loads.write(out / "loads.csv")
    arrays = loads.arrays()
    ld = (plot_load_displacement(arrays, _moving(scene), dim, out / "load_displacement.png",
                                 unit_f) if root else None)
    book = {k: float(v[-1]) for k, v in cols.items() if k != "time"}
    scale = abs(st.e_start) + abs(book["boundary"]) + abs(book["external"])
    resume = control.resume
    old = list(resume.summary.get("warnings", [])) if resume is not None else []
    summary = {
        "program": PROGRAM, "scene": scene.name, "mode": "fem", "status": facts["status"],
        "message": facts["message"], "checkpoint": facts["checkpoint"], "dim": dim,
        "dofs": int(solver.model.V.dofmap.index_map.size_global * dim),
        "dt_s": solver.dt, "dt_crit_s": solver.dt_crit, "end_time_s": solver.state.t,
        "requested_end_time_s": scene.end_time, "steps": solver.state.step,
        "wall_s": facts["wall_s"], "setup_s": setup_s,
        "steps_per_s": facts["steps_done"] / max(facts["wall_s"], 1e-9),
        f"energies_{unit_e.replace('/', '_per_')}": book,
        "residual_over_input": book["residual"] / scale if scale > 0 else 0.0,
        "broken_pairs": 0, "fragments": 1,
        "projectiles": rigid_summary(loads.contact, scene),
        f"peak_loads_{unit_f.replace('/', '_per_')}": loads.peaks(),
        "warnings": old + [m for m in messages if m not in old],
        "fields": (resume.fields if resume is not None else []) + [p.name for p in
                                                                   st.fields.paths],
        "load_displacement_png": any_rank(ld is not None),
        **restart_fields(facts, control),
    }
    _write_summary(summary, root, out)
    return Result(facts["status"], summary, out, solver, arrays, {})


def _zone_facts(cs, mca) -> dict:
    """The ``zone`` block of a coupled summary: growth events, automata at the start and the
    end, the automata's share of the body (the cells of the zone and its layer over the whole
    mesh, area in 2D, volume in 3D, from the whole mesh held on this rank: the automata's own
    site volumes reach past the body's faces and overcount it, up to 1.11 of a block), the
    largest energy jump of one conversion over the coupled measure's total, refinements and
    the wall time of the growth [s]."""
    import numpy as np

    from mca_fem.fem.regroup import cell_group_of

    geo = cs.geo_whole
    x = geo.mesh.geometry.x[:, : geo.dim]
    simplex = x[geo.mesh.geometry.dofmaps[0][:, : geo.dim + 1]]  # (C, dim + 1, dim) [m]
    size = np.abs(np.linalg.det(simplex[:, 1:] - simplex[:, :1]))  # ∝ cell area / volume
    tag = cell_group_of(geo)
    automata = np.isin(tag, [geo.groups[n][1] for n in (cs.zone.zone, cs.zone.layer)])
    return {"conversions": int(cs.conversions),
            "automata_initial": int(cs.automata_initial), "automata_final": int(mca.model.n),
            "zone_fraction_final": float(size[automata].sum() / size.sum()),
            "conversion_energy_max": float(cs.conversion_energy_max),
            "refinements": int(cs.refinements), "growth_wall_s": float(cs.growth_wall_s)}


def report_coupled(st, scene, facts: dict, control: RunControl, setup_s: float,
                   messages: list[str]) -> Result:
    """Outputs and summary of mode ``coupled`` (``st``: its :class:`CoupledStepper` after the
    loop; ``messages``: the warnings of the run, each once)."""
    from mca_fem.coupled_run import fine_group_facts
    from mca_fem.io.plots import plot_coupled, plot_energy
    from mca_fem.io.ranks import is_root

    root, out, cs = is_root(), st.out, st.cs
    dim = cs.fe.model.dim
    unit_e, unit_f = _units(dim)
    merged = MergedLoads(st.loads, st.fe_loads)
    merged.write(out / "loads.csv")
    cp, book = cs.coupler, st.book
    nb = broken_pairs(cs.mca)
    mismatch = cp.displacement_mismatch()
    picture = _fe_picture_arrays(cs)
    mca = cs.mca.snapshot()  # the whole region, serial-shaped (gathered when distributed)
    frag = mca.fragments()
    sizes = [int(v) for v in np.bincount(frag)]
    ld = None
    fe_nodes = int(cs.fe.model.V.dofmap.index_map.size_global)
    if root and dim == 2:
        x, tri, vm = picture
        plot_coupled(x, tri, vm, mca.state.x, mca.damage(), mca.model.rad, out / "damage.png",
                     title=f"{scene.name} (coupled): t = {mca.state.t * 1e6:.2f} µs",
                     subtitle=f"{mca.model.n} automata, {fe_nodes} FE nodes, {nb} broken "
                              f"pairs, {len(sizes)} fragment(s), status {facts['status']}",
                     outlines=_zone_outlines(cs))
    if root and dim == 3:
        _pictures_3d(scene, mca, out, picture, f"{scene.name} (coupled)",
                     f"t = {mca.state.t * 1e6:.2f} µs, {mca.model.n} automata, {fe_nodes} FE "
                     f"nodes, {nb} broken pairs")
    arrays = merged.arrays()
    if root:
        plot_energy(st.log.as_arrays(), out / "energy.png", energy_unit=unit_e,
                    title=f"{scene.name} (coupled): energy balance")
        ld = plot_load_displacement(arrays, _moving(scene, present=arrays), dim,
                                    out / "load_displacement.png", unit_f)
    resume = control.resume
    summary = {
        "program": PROGRAM, "scene": scene.name, "mode": "coupled", "status": facts["status"],
        "message": facts["message"], "checkpoint": facts["checkpoint"], "dim": dim,
        "automata": mca.model.n, "zone_automata": int(cs.n_body),
        "overlap_automata": int(cp.coupled.weights.overlap.sum()),
        "fe_nodes": fe_nodes, "dofs": fe_nodes * dim,
        "initial_bonds": int(mca.model.bonds.shape[0]), "radius_m": scene.mca.radius,
        "packing": scene.mca.packing, "layer_width_m": [cs.zone.width_min, cs.zone.width_max],
        "layer_fe_size_m": cs.layer_h, "layer_h_over_d": cs.layer_h / (2 * scene.mca.radius),
        "subcycles": cp.k, "dt_fe_s": cp.dt, "dt_mca_s": cp.dt_fine,
        "dt_crit_fe_s": cs.fe.dt_crit, "dt_crit_mca_s": mca.dt_crit,
        "fine_group": fine_group_facts(cp),
        # steps and time of one state, the automata's (a second Ctrl-C stops inside a chunk
        # of FE steps, which the stepper's counter counts whole)
        "end_time_s": mca.state.t, "requested_end_time_s": scene.end_time,
        "fe_steps": cp.step_count, "steps": mca.state.step,
        "wall_s": facts["wall_s"], "setup_s": setup_s,
        "steps_per_s": facts["steps_done"] * cp.k / max(facts["wall_s"], 1e-9),
        f"energies_{unit_e.replace('/', '_per_')}": book,
        "residual_over_input": relative_residual(book),
        "max_residual_over_input": st.max_residual,
        "velocity_mismatch_max": cp.mismatch_drift,
        "displacement_mismatch_m": mismatch,
        "broken_pairs": nb, "layer_broken_pairs": st.layer_cracks,
        "fragments": int(np.unique(frag[: cs.n_body]).size),  # of the body (not projectiles)
        "fragment_sizes": sorted(sizes)[::-1][:20],
        "damaged_area": damaged_area(mca, cs.n_body),
        "crack_surface": nb * mca.model.packing.contact_area,
        "crack": scene.crack_summary(mca, cs.n_body),
        "projectiles": projectile_summary(cs.projectiles, mca),
        "warnings": messages, "load_displacement_png": any_rank(ld is not None),
        "fields": ([] if resume is None else resume.fields) + st.field_files,
        "zone": {"grow": st.growth is not None, **_zone_facts(cs, mca)},
        "vtu_frames": len(st.series.entries),
        "ranks": rank_count(),
        **restart_fields(facts, control),
    }
    _write_summary(summary, root, out)
    return Result(facts["status"], summary, out, cs, arrays, cs.groups)


def _zone_outlines(cs) -> list:
    """The first and the final zone's edges for the damage picture (a grown zone only)."""
    if not cs.conversions:
        return []
    return [(cs.zone_outline_initial, "first zone"),
            (cs.zone.inner, f"zone after {cs.conversions} conversion(s)")]
