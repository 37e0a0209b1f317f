"""The simulate loop of every mode: step a stepper (:mod:`mca_fem.runner.steppers`) to its end
time in chunks of ``record_every`` steps, record after each chunk, write the output frames the
scene asks for, show progress, and stop cleanly on Ctrl-C, ``stop_after_steps`` or instability
with a checkpoint."""

from __future__ import annotations

import time

from mca_fem.io.progress import RunProgress
from mca_fem.runner.control import RunControl, Stop, Unstable
from mca_fem.runner.watchdog import stage

__all__ = ["simulate"]


def simulate(stepper, control: RunControl, progress: bool) -> dict:
    """Step ``stepper`` to its end time; returns the facts of the run: ``status``
    ("completed", "interrupted", "unstable"), ``message``, ``checkpoint`` (path or None),
    ``clean`` (False after a second Ctrl-C: the checkpoint may hold part of a step),
    ``wall_s`` [s] and ``steps_done`` (steps of this call).

    A new run records its first state; a continued one (``control.resume``) has its state and
    first records restored instead. A frame is written where the step count crosses a
    multiple of ``n_steps // frames`` and at the last step."""
    resume = control.resume
    if resume is not None:
        stepper.resume(resume)
    facts = {"status": "completed", "message": "", "checkpoint": None, "clean": True}
    with stepper:
        if resume is None:
            stepper.record_first()
        every, n_steps = stepper.record_every, stepper.n_steps
        frame_every = max(1, n_steps // stepper.frames)
        step0 = stepper.step
        stopper = control.stopper(step0, stepper.comm)
        wall0 = time.perf_counter()
        with RunProgress(stepper.end_time, progress, stepper.label) as bar, stopper:
            try:
                while (left := stepper.steps_left()) > 0:
                    stage(f"the output interval from step {stepper.step} (t = {stepper.t:.6g} s)")
                    every = stepper.record_every  # a grown zone may step another k
                    stepper.advance(min(every, left))
                    residual, broken = stepper.record()
                    if control.on_record is not None:
                        control.on_record(getattr(stepper, "cs", None) or stepper.solver)
                    step = stepper.step
                    finished = stepper.steps_left() == 0
                    if step % frame_every < every or step >= n_steps:
                        stepper.write_frame()
                        stepper.flush()
                    rate = (step - step0) * stepper.substeps / max(time.perf_counter() - wall0,
                                                                   1e-9)
                    bar.update(stepper.t, rate, residual, broken)
                    stopper.check(step, stepper.t, finished)
            except Stop as stop:
                facts.update(status="interrupted", message=str(stop),
                             checkpoint=stepper.save_checkpoint())
            except KeyboardInterrupt:
                facts.update(status="interrupted",
                             message=f"stopped by Ctrl-C at t = {stepper.t:.6g} s",
                             checkpoint=stepper.save_checkpoint(), clean=False)
            except Unstable as err:
                facts.update(status=err.status, message=str(err), checkpoint=err.checkpoint)
        stage(f"the final outputs at step {stepper.step} (t = {stepper.t:.6g} s)")
        if facts["status"] == "completed":
            stepper.final_frame()
        stepper.flush()
    facts["wall_s"] = time.perf_counter() - wall0
    facts["steps_done"] = stepper.step - step0
    return facts
