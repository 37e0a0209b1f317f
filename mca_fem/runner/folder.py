"""The output folder of a run: what may be written into it and what may be replaced, and the
scene file (``scene.toml``) from which ``mca-fem restart`` rebuilds the run."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

__all__ = ["PROGRAM", "SUMMARY", "SCENE_FILE", "RUN_OUTPUTS", "check_output_folder",
           "write_scene"]

PROGRAM = "mca-fem run"
SUMMARY = "summary.json"
SCENE_FILE = "scene.toml"
#: the files and folders a run writes (a previous run's are removed by ``overwrite``)
RUN_OUTPUTS = ("fields.bp", "fields_stress.bp", "checkpoint", "damage.png", "energy.png",
               "energy.csv", "loads.csv", "load_displacement.png", "automata.pvd",
               "automata_*.vtu", "checkpoint.npz", "unstable-step*", SCENE_FILE,
               "fields-restart*", SUMMARY)


def _is_previous_run(out: Path, programs: tuple[str, ...]) -> bool:
    try:
        return json.loads((out / SUMMARY).read_text()).get("program") in programs
    except (OSError, ValueError, AttributeError):
        return False


def check_output_folder(out: str | Path, overwrite: bool, *,
                        programs: tuple[str, ...] = (PROGRAM, "mca-fem demo"),
                        outputs: tuple[str, ...] = RUN_OUTPUTS, what: str = "previous run",
                        owner: str = PROGRAM) -> Path:
    """Make ``out`` ready: a missing or empty folder is used; a folder holding a previous
    output (its ``summary.json`` written by one of ``programs``) is cleared of ``outputs``
    (glob patterns) only with ``overwrite``; anything else is refused with FileExistsError.
    ``what`` and ``owner`` name the output and its program in the messages."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        out.mkdir(parents=True, exist_ok=True)
        return out
    if not _is_previous_run(out, programs):
        raise FileExistsError(
            f"--out {out} is not empty and holds no {what} ({SUMMARY} from '{owner}'); "
            "refusing to write there, even with --overwrite. Choose a new or empty folder.")
    if not overwrite:
        raise FileExistsError(f"--out {out} holds a {what}; pass --overwrite to replace "
                              "it, or choose another folder.")
    for pattern in outputs:
        for f in out.glob(pattern):
            shutil.rmtree(f) if f.is_dir() else f.unlink()  # the .bp outputs are folders
    return out


def write_scene(scene, out: Path) -> str:
    """Write ``out/scene.toml`` (a geometry path made absolute) for a later restart; returns ""
    or why the run cannot be restarted (the scene has no case file, or it does not read back
    equal)."""
    from mca_fem.case import dump_case, parse_case
    from mca_fem.io.atomic import atomic_write_text

    if isinstance(scene.geometry, (str, os.PathLike)):
        scene = replace(scene, geometry=str(Path(scene.geometry).resolve()))
    try:
        text = dump_case(scene) + "\n"
    except (ValueError, TypeError) as err:
        return f"the scene cannot be written as a case file: {err}"
    try:
        same = parse_case(text, SCENE_FILE, out) == scene
    except ValueError:
        same = False
    if not same:
        return "the scene does not read back equal from its case file"
    atomic_write_text(out / SCENE_FILE, text)
    return ""
