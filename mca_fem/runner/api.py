"""Run a :class:`~mca_fem.scene.Scene`: ``mca_fem.run(scene, mode="mca", out=DIR)`` (the command
line ``mca-fem run`` is :mod:`mca_fem.runner.command`).

Mode ``"mca"`` fills the whole body with automata (materials by cell group), puts the supports
and loads on the automata of their boundary groups (:mod:`mca_fem.mca.geometry_fill`), the
impactors as moving rigid walls or balls, and runs to the end time with a live progress bar. It
stops cleanly on Ctrl-C or instability, with a checkpoint. ``out`` then holds:

* ``automata.pvd`` + ``automata_*.vtu`` -- the point-cloud series (ParaView);
* ``energy.csv``, ``energy.png`` -- the energy book and its balance residual;
* ``loads.csv`` -- time [s], then per named boundary/impactor the force on it [N; N/m in 2D]
  and its displacement [m] (see :class:`Result`);
* ``damage.png``; ``load_displacement.png`` when a support or impactor moves;
* ``checkpoint.npz`` when the run was interrupted or went unstable;
* ``scene.toml`` -- the scene as a case file, from which ``mca-fem restart`` rebuilds the run
  (:mod:`mca_fem.restart`); a scene that cannot be written (a Python-function geometry or
  history) leaves none, and ``summary.json`` says why restart is unavailable;
* ``summary.json`` (written last): status, end time, steps, wall time, energies and residual,
  broken pairs, fragment count and sizes, peak loads on named boundaries, ``restart``
  (available or not, and why) and ``restarts`` (how many times the run was continued).

Ctrl-C stops the run at its next energy record (``output.energy_every`` steps at most) with a
checkpoint from which :mod:`mca_fem.restart` continues it bit for bit; a second Ctrl-C stops at
once (the checkpoint may then hold part of a step and is not offered for restart).
``stop_after_steps`` (for tests and batch queues) makes the same clean stop after a given
number of steps.

Mode ``"fem"`` runs the same scene as a P1 continuum with the explicit FE solver
(one elastic material, no fracture; impactors and projectiles as rigid bodies in contact,
:mod:`mca_fem.runner.fem_setup`); ``"coupled"`` runs the MCA zone as automata
and the rest as continuum, joined by the handshake layer (:mod:`mca_fem.coupled_run`).

Every mode is wired into solvers by its own module (:mod:`mca_fem.runner.automata_setup`,
:mod:`mca_fem.runner.fem_setup`, :mod:`mca_fem.coupled_run`) and stepped by the one loop
:func:`mca_fem.runner.loop.simulate` over a stepper of :mod:`mca_fem.runner.steppers`; the
outputs come from :mod:`mca_fem.runner.report`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from pathlib import Path

from mca_fem.runner.control import RunControl, checked_stop
from mca_fem.runner.folder import PROGRAM, SCENE_FILE, SUMMARY, check_output_folder, write_scene
from mca_fem.runner.report import Result

__all__ = ["run", "execute", "Result", "MODES", "PROGRAM", "SUMMARY", "SCENE_FILE",
           "check_output_folder"]

MODES = ("mca", "fem", "coupled")


def run(scene, mode: str = "mca", out: str | Path = "results/run", *, overwrite: bool = False,
        progress: bool | None = None, stop_after_steps: int | None = None,
        on_record=None) -> Result:
    """Run a scene and write its outputs into ``out``.

    Args:
        scene: the :class:`~mca_fem.scene.Scene`.
        mode: "mca" (all automata), "fem" (P1 continuum: one elastic material, rigid
            impactors and projectiles),
            "coupled" (automata in ``scene.mca.zone`` and its layer, continuum elsewhere).
        out: output folder (see :func:`check_output_folder`).
        overwrite: replace a previous run in ``out``.
        progress: live progress bar (default: ``scene.output.progress``).
        stop_after_steps: for tests and batch queues: stop at the first record point after
            this many steps (automata steps in mode "mca", FE steps in "fem" and "coupled"),
            as Ctrl-C does: status "interrupted", a checkpoint, and ``mca-fem restart out``
            continues the run (:mod:`mca_fem.restart`).
        on_record: called after every energy record as ``on_record(region)`` with the run's
            current solver (mode "mca": the MCASolver; "fem": the ExplicitSolver;
            "coupled": the :class:`~mca_fem.coupled_run.CoupledScene`, a new one after the
            zone grew): to follow a quantity in time (e.g. a crack's length) without outputs.

    Numba threads: the automatic count of :mod:`mca_fem.mca.threads` (one thread unless the
    region has 20,000 automata or more and a second core is free) for the run, then the
    previous setting back; ``mca-fem run --threads`` (or ``NUMBA_NUM_THREADS``) overrides it.

    Returns:
        The :class:`Result`; ``status`` says whether it completed.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    from mca_fem.mca.threads import automatic

    with automatic():  # the thread count from the free cores and the region's size
        return execute(scene, mode, out, progress,
                       RunControl(checked_stop(stop_after_steps), on_record=on_record),
                       overwrite=overwrite)


def execute(scene, mode: str, out: str | Path, progress: bool | None, control: RunControl,
            overwrite: bool = False) -> Result:
    """Build and run ``scene`` in ``mode``: a new run into a checked folder (``scene.toml``
    written there), or with ``control.resume`` the continuation of the run in ``out``
    (:func:`mca_fem.restart.restart`). Under MPI the run is watched
    (:mod:`mca_fem.runner.watchdog`): an error on any rank is raised on every rank, a stage
    that hangs aborts the job with its name."""
    from mca_fem.io.ranks import world
    from mca_fem.runner.watchdog import watched

    with watched(world(), f"set-up of the {mode} run"):
        return _execute(scene, mode, out, progress, control, overwrite)


def _execute(scene, mode: str, out: str | Path, progress: bool | None, control: RunControl,
             overwrite: bool = False) -> Result:
    import dolfinx_solver  # noqa: F401  (must precede dolfinx)

    from mca_fem.fem.geometry import load
    from mca_fem.io.ranks import is_root, on_root, world

    if progress is not None:
        scene = replace(scene, output=replace(scene.output, progress=bool(progress)))
    t0 = time.perf_counter()
    # mode mca builds its automata from the whole mesh on every rank (the same model as a
    # serial run, then distributed by ParallelMCASolver); fem and coupled distribute the mesh
    geo = load(scene.geometry, _mesh_comm(mode))
    scene.check(geo)
    if mode == "fem":
        from mca_fem.runner.fem_setup import check_fem_scene

        check_fem_scene(scene)
    if mode == "coupled" and scene.mca.zone is None:
        raise ValueError("mode 'coupled' needs mca.zone: the cell group of the MCA zone, or "
                         "\"auto\" for a zone from a pre-analysis (the mesh has "
                         f"{geo.describe_groups()})")
    if mode == "coupled" and scene.mca.zone == "auto" and geo.comm.size > 1:
        raise ValueError(f"mca.zone = \"auto\": the automatic zone (and the growth it starts) "
                         f"runs on one rank only so far, this run has {geo.comm.size} MPI "
                         f"ranks; run the scene serially, or name a zone cell group")
    created = control.resume is None and not Path(out).exists()
    if control.resume is None:
        out = on_root(check_output_folder, out, overwrite)
        control.restart_note = on_root(write_scene, scene, out)
    out = Path(out)
    if mode != "fem":  # the automata kernels compile on their first call (a cold cache)
        from mca_fem.io.progress import kernel_notice

        kernel_notice(geo.dim)
    try:
        result = _RUNNERS[mode](scene, geo, out, t0, control)
        world().Barrier()  # every rank returns once rank 0 has written the outputs
        return result
    except BaseException:
        # a scene refused (or Ctrl-C) while building leaves no trace: the folder this run
        # created is removed, one that existed is left as it found it (empty)
        if control.resume is None and not (out / SUMMARY).exists():
            if is_root():
                (out / SCENE_FILE).unlink(missing_ok=True)
                if created and out.is_dir() and not any(out.iterdir()):
                    out.rmdir()
        raise


def _mesh_comm(mode: str):
    """The communicator a scene's mesh is loaded on: every rank holds the whole mesh in mode
    ``mca`` (COMM_SELF), the mesh is distributed in ``fem`` and ``coupled`` (COMM_WORLD)."""
    from mpi4py import MPI

    from mca_fem.io.ranks import world

    return MPI.COMM_SELF if mode == "mca" else world()


def _run_mca(scene, geo, out: Path, t0: float, control: RunControl) -> Result:
    from mca_fem.io.ranks import is_root
    from mca_fem.runner.automata_setup import build_mca
    from mca_fem.runner.loop import simulate
    from mca_fem.runner.report import report_mca
    from mca_fem.runner.steppers import MCAStepper

    solver, groups, totals, proj = build_mca(scene, geo, checkpoint_dir=out)
    setup_s = time.perf_counter() - t0
    stepper = MCAStepper.for_scene(solver, scene, groups, totals, proj, out, is_root())
    facts = simulate(stepper, control, scene.output.progress)
    return report_mca(stepper, scene, facts, control, setup_s)


def _run_fem(scene, geo, out: Path, t0: float, control: RunControl) -> Result:
    """The continuum scene; what the mode leaves out (fracture, friction) is warned once,
    after the progress bar, and listed in ``summary.json``'s warnings."""
    from mca_fem.io.ranks import is_root
    from mca_fem.runner.fem_setup import build_fem
    from mca_fem.runner.loop import simulate
    from mca_fem.runner.report import report_fem
    from mca_fem.runner.steppers import FEMStepper

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver = build_fem(scene, geo)
        setup_s = time.perf_counter() - t0
        stepper = FEMStepper(solver, scene, out, control.resume)
        facts = simulate(stepper, control, scene.output.progress)
    messages = list(dict.fromkeys(str(w.message) for w in caught))
    for w in caught if is_root() else ():
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return report_fem(stepper, scene, facts, control, setup_s, messages)


def _run_coupled(scene, geo, out: Path, t0: float, control: RunControl) -> Result:
    """The coupled scene; its warnings are caught during the run and shown once, after the
    progress bar, and listed in ``summary.json`` (a continued run's first, each once)."""
    from mca_fem.coupled_run import build_coupled
    from mca_fem.io.ranks import is_root
    from mca_fem.runner.loop import simulate
    from mca_fem.runner.report import report_coupled
    from mca_fem.runner.steppers import CoupledStepper

    resume, root = control.resume, is_root()
    auto = None
    if scene.mca.zone == "auto":  # the first zone from a pre-analysis, a mesh made for it
        from mca_fem.zone_auto import prepare

        scene, geo, auto = prepare(scene, geo, out if root else None)
    geo_whole = None
    if geo.comm.size > 1:  # the automata are set up from the whole mesh on every rank
        from mpi4py import MPI

        from mca_fem.fem.geometry import load

        geo_whole = load(scene.geometry, MPI.COMM_SELF)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cs = None
        if resume is not None:  # a run whose zone grew goes on from its grown scene
            from mca_fem.growth_restart import grown_scene

            cs = grown_scene(scene, geo, resume.checkpoint, out)
        if cs is None:
            cs = build_coupled(scene, geo, out, geo_whole)
        setup_s = time.perf_counter() - t0
        stepper = CoupledStepper(cs, scene, out, root, resume)
        facts = simulate(stepper, control, scene.output.progress)
    messages = [str(w.message) for w in caught]
    if resume is not None:  # the stopped run's warnings first, each once
        old = list(resume.summary.get("warnings", []))
        messages = old + [m for m in messages if m not in old]
    for w in caught if root else ():  # shown to the user once, after the progress bar
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    result = report_coupled(stepper, scene, facts, control, setup_s, messages)
    if auto is not None:
        from mca_fem.zone_auto import record

        record(result, auto, root)
    return result


_RUNNERS = {"mca": _run_mca, "fem": _run_fem, "coupled": _run_coupled}
