"""Energy history of a run: rows of ``solver.energies()`` with step and time, as ``energy.csv``.

The CSV has a header row ``step,time,<energy terms...>`` and one row per record; floats are
written with ``repr`` (shortest string that reads back to the same float64), so the file
reproduces the logged numbers exactly. Units: time [s], energies [J] (2D: J per metre of
thickness). The meaning of the terms is that of :meth:`mca_fem.mca.solver.MCASolver.energies`.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from mca_fem.io.atomic import atomic_write_text

__all__ = ["EnergyLog", "read_energy_csv"]


class EnergyLog:
    """Rows of an energy book, written as CSV by an atomic rewrite.

    Args:
        path: where :meth:`write` puts the CSV (``energy.csv`` in a run folder), or None to
            give it to :meth:`write`.
        root: whether :meth:`write` writes (False on the MPI ranks that do not write files).

    The columns are fixed by the first row: ``step``, ``time`` and the book's keys in order.
    """

    def __init__(self, path: str | Path | None = None, root: bool = True):
        self.path = Path(path) if path is not None else None
        self.root = root  # False: keep the rows, write nothing (another MPI rank writes)
        self.columns: list[str] = []
        self.rows: list[list[float]] = []

    def record(self, solver) -> dict[str, float]:
        """Append the solver's current energy book; returns the row (with step and time)."""
        book = solver.energies()
        self.append(solver.state.step, solver.state.t, book)
        return {"step": solver.state.step, "time": solver.state.t, **book}

    def append(self, step: int, time: float, book: dict[str, float]) -> None:
        """Append one row: step count, time [s] and energy terms [J]."""
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"step must be an integer >= 0, got {step!r}")
        keys = ["step", "time", *book]
        if not self.columns:
            if len(set(keys)) != len(keys):
                raise ValueError(f"book must not have keys 'step' or 'time', got {list(book)}")
            self.columns = keys
        elif keys != self.columns:
            raise ValueError(f"book keys {list(book)} differ from the log's columns "
                             f"{self.columns[2:]}")
        values = [float(time), *(float(v) for v in book.values())]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"non-finite value in the energy row at step {step}: {values}")
        self.rows.append([int(step), *values])

    def column(self, name: str) -> np.ndarray:
        """One column over all rows (R,)."""
        if name not in self.columns:
            raise ValueError(f"name must be one of the columns {self.columns}, got {name!r}")
        k = self.columns.index(name)
        return np.array([r[k] for r in self.rows])

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Every column as an array (R,): ``step`` int64, the others float64."""
        out = {name: self.column(name) for name in self.columns}
        if "step" in out:
            out["step"] = out["step"].astype(np.int64)
        return out

    def to_csv(self) -> str:
        """The CSV text (header and rows, ``repr`` floats)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow([str(r[0]), *(repr(v) for v in r[1:])])
        return buf.getvalue()

    def write(self, path: str | Path | None = None) -> Path:
        """(Re)write the whole CSV atomically; returns its path."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ValueError("path must be given (here or to EnergyLog(path))")
        if not self.columns:
            raise ValueError("the energy log is empty: record() at least one row first")
        if not self.root:
            return target
        return atomic_write_text(target, self.to_csv())


def read_energy_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of an ``energy.csv``: ``step`` int64 (R,), the others float64 (R,)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = list(reader)
    cols = {name: np.array([float(r[k]) for r in rows]) for k, name in enumerate(header)}
    if "step" in cols:
        k = header.index("step")
        cols["step"] = np.array([int(r[k]) for r in rows], dtype=np.int64)
    return cols
