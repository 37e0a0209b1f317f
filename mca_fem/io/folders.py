"""Output folders of the example scripts: a new or empty folder, or one of their own previous
runs, which is replaced; anything else is refused (nothing there is touched)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path


def prepare_example_out(out: str | Path, marker: str, program: str) -> Path:
    """Make ``out`` ready for the example ``program``: missing or empty, it is used; holding
    ``marker`` (a JSON file written last by that program, whose ``program`` entry names it) it
    is cleared; otherwise SystemExit with the reason (the scripts' command-line error)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        try:
            mine = json.loads((out / marker).read_text()).get("program") == program
        except (OSError, ValueError, AttributeError):
            mine = False
        if not mine:
            raise SystemExit(f"--out {out} is not empty and holds no run of {program}; choose a "
                             "new or empty folder")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out
