"""Small helpers shared by the benchmarks that write files: output folder, CSV, JSON-safe
numbers, the copy of a full run's figure into ``docs/figures``, least-squares slopes.

Imported by the benchmark modules as ``from mca_fem.bench import output as O``.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from argparse import Namespace
from pathlib import Path
from typing import Any, Callable

DOCS_FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures"


def out_dir(path: str | Path) -> Path:
    """Create the output folder ``path`` (parents too); a clear error when it is a file."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SystemExit(f"--out {p}: exists and is not a folder")
    p.mkdir(parents=True, exist_ok=True)
    return p


def check_docs_option(quick: bool, docs: bool) -> None:
    """``--docs`` copies the full run's figure: refuse it with ``--quick`` or outside a checkout."""
    if not docs:
        return
    if quick:
        raise SystemExit("--docs copies the full run's figure into docs/figures: drop --quick")
    if not DOCS_FIGURES.is_dir():
        raise SystemExit(f"--docs: {DOCS_FIGURES} is not there (not a source checkout)")


def copy_to_docs(files: dict[str, Path]) -> list[Path]:
    """Copy each file to ``docs/figures/<name>``; returns the new paths."""
    done = []
    for name, src in files.items():
        dst = DOCS_FIGURES / name
        shutil.copyfile(src, dst)
        done.append(dst)
    return done


def finish(res: dict, args: Namespace, csv_path: Path, png_path: Path,
           print_report: Callable[[dict], None]) -> int:
    """The end of a benchmark that writes a figure and its data: their paths into ``res``, the
    ``--docs`` copy (under their own names), then ``res`` as one JSON object (``--json``) or the
    report and where the files went. ``args`` needs ``docs`` and ``json`` (bool). Returns the
    exit code 0."""
    res["csv"], res["png"] = str(csv_path), str(png_path)
    if args.docs:
        res["docs"] = [str(q) for q in copy_to_docs({png_path.name: png_path,
                                                     csv_path.name: csv_path})]
    if args.json:
        print(json.dumps(json_safe(res)))
        return 0
    print_report(res)
    print(f"wrote {csv_path} and {png_path}"
          + (f"; copied to {', '.join(res['docs'])}" if args.docs else ""))
    return 0


def finite_or_none(value: Any) -> Any:
    """``value`` unchanged unless it is a non-finite float (then None: strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_safe(obj: Any) -> Any:
    """A copy of dicts/lists with non-finite floats as None (``json.dumps`` would write NaN)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return finite_or_none(obj)


def write_csv(rows: list[dict], path: Path) -> Path:
    """Rows (dicts) as CSV at ``path``: the union of their keys in first-seen order (a row
    without a key leaves its cell empty); floats with 6 significant digits. Returns ``path``."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def loglog_slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x, over the pairs with x > 0 and y > 0
    (dimensionless; NaN with fewer than two valid points)."""
    pts = [(math.log(a), math.log(b)) for a, b in zip(x, y) if a > 0 and b > 0]
    return linear_slope([p[0] for p in pts], [p[1] for p in pts])


def linear_slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope dy/dx [unit of y per unit of x] (NaN with fewer than two distinct
    x)."""
    if len(x) < 2:
        return math.nan
    mx, my = sum(x) / len(x), sum(y) / len(y)
    sxx = sum((a - mx) ** 2 for a in x)
    if sxx == 0:
        return math.nan
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / sxx
