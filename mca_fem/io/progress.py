"""A live progress bar for runs (rich): simulated time, steps/s, ETA, energy residual."""

from __future__ import annotations


class RunProgress:
    """Live progress (rich): simulated time, steps/s, ETA, energy residual."""

    def __init__(self, t_end: float, enabled: bool, label: str):
        from mca_fem.io.ranks import is_root

        # one bar per run: an MPI run shows it on rank 0
        self.t_end, self.enabled, self.label = t_end, enabled and is_root(), label
        self._bar = self._task = None

    def __enter__(self) -> "RunProgress":
        if self.enabled:
            from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self._bar = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(),
                TextColumn("t = {task.fields[t_us]:8.3f} / {task.fields[end_us]:.3f} µs"),
                TextColumn("{task.fields[rate]:>7.0f} steps/s"),
                TextColumn("residual {task.fields[res]:+.2e}"),
                TextColumn("broken {task.fields[broken]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.t_end, t_us=0.0,
                                            end_us=self.t_end * 1e6, rate=0.0, res=0.0, broken=0)
        return self

    def update(self, t: float, rate: float, residual: float, broken: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=min(t, self.t_end), t_us=t * 1e6, rate=rate,
                             res=residual, broken=broken)

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
