"""The ``mca-fem`` command line: ``mca-fem demo | bench mca | bench fem | ...``.

Each subcommand imports its implementation lazily, so ``mca-fem --help`` starts fast and a
subcommand pays only for the kernels it uses.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

# subcommand -> (module, function, help); the module defines ``add_arguments(parser)`` and
# the function takes the parsed namespace and returns an exit code.
_COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("mca_fem.demo", "The default impact/fracture scene with pictures."),
    "run": ("mca_fem.runner.command", "Run a scene from a TOML case file (docs/scenes.md)."),
    "restart": ("mca_fem.restart", "Continue a run stopped early (Ctrl-C) from its folder."),
}
_BENCHES: dict[str, tuple[str, str]] = {
    "mca": ("mca_fem.bench.mca", "Throughput of the MCA kernels (2D lattice, 3D cubes)."),
    "fem": ("mca_fem.bench.fem", "Throughput of the explicit FE step against a bare PETSc mat-vec."),
    "coupling": ("mca_fem.bench.coupling", "Cost of a coupled step against the two regions alone."),
    "scaling": ("mca_fem.bench.scaling",
                "Time per step and memory against size (MCA, FE, coupled)."),
    "chart": ("mca_fem.bench.chart",
              "Speed against accuracy of the fem, mca and coupled modes (chart + CSV)."),
    "stability": ("mca_fem.bench.stability",
                  "Stability map of the coupled scheme: step ratio, subcycles, layer width."),
    "modes": ("mca_fem.bench.modes",
              "One scene in fem, mca and coupled side by side, pulled to failure."),
    "adaptive": ("mca_fem.bench.adaptive",
                 "The main job coupled with a growing zone against all-MCA, side by side."),
    "indentation": ("mca_fem.bench.indentation",
                    "Plastic flow under a flat punch against Prandtl and a J2 FE reference."),
    "hole-stress": ("mca_fem.bench.hole_stress",
                    "Stress of the automata at a hole's rim against Kirsch's closed form."),
}


def _attach(sub, name: str, module: str, help_: str) -> None:
    """Add subcommand ``name`` (``sub``: the subparsers of its parent) from ``module``."""
    parser = sub.add_parser(name, help=help_, description=help_)
    parser.set_defaults(command_module=module)
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:  # a stage not built yet is listed, not hidden
        if err.name != module:
            raise
        parser.set_defaults(command_missing=True)
        return
    mod.add_arguments(parser)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``mca-fem`` command."""
    parser = argparse.ArgumentParser(prog="mca-fem", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_) in _COMMANDS.items():
        _attach(sub, name, module, help_)
    bench = sub.add_parser("bench", help="Benchmarks that print figures (see README).")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    for name, (module, help_) in _BENCHES.items():
        _attach(bench_sub, name, module, help_)
    return parser


#: the output folder argument of the commands that write one
_FOLDER_ARG = {"run": "out", "demo": "out", "restart": "dir"}
#: exit code of a command stopped by Ctrl-C outside the stepping (128 + SIGINT, as a shell)
INTERRUPTED = 130


def _snapshot(folder: Path | None) -> dict:
    """Every file and folder under ``folder`` with its modification time and size."""
    if folder is None or not folder.is_dir():
        return {}
    out = {}
    for p in folder.rglob("*"):
        try:
            st = p.stat()
        except OSError:
            continue
        out[p.relative_to(folder)] = (st.st_mtime_ns, st.st_size)
    return out


def _interrupted(args: argparse.Namespace, folder: Path | None, existed: bool,
                 before: dict) -> int:
    """A Ctrl-C that reached the command (during set-up: meshing, SciPy, the kernels' first
    compilation; the stepping itself stops cleanly in :mod:`mca_fem.runner.loop`): one line,
    exit code 130, and a folder this command created is removed when it holds nothing but
    ``scene.toml``; a folder that existed is not touched."""
    from mca_fem.io.ranks import is_root, say

    name = f"mca-fem {args.command}"
    if folder is None:
        say(f"{name}: stopped by Ctrl-C", file=sys.stderr)
        return INTERRUPTED
    if is_root() and not existed and folder.is_dir():
        left = [p.name for p in folder.iterdir()]
        if set(left) <= {"scene.toml"}:
            (folder / "scene.toml").unlink(missing_ok=True)
            folder.rmdir()
    after = _snapshot(folder)
    if after == before:
        say(f"{name}: stopped by Ctrl-C during set-up; nothing was written", file=sys.stderr)
    elif all(before.get(k) == v for k, v in after.items()):  # only removals: --overwrite
        say(f"{name}: stopped by Ctrl-C during set-up; nothing was written (the previous "
            f"outputs in {folder} were already removed by --overwrite)", file=sys.stderr)
    else:
        say(f"{name}: stopped by Ctrl-C while writing; {folder} holds a partial output",
            file=sys.stderr)
    return INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mca-fem`` command; returns the process exit code (130 after a
    Ctrl-C that stopped it outside a run's stepping)."""
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print("mca-fem: stopped by Ctrl-C", file=sys.stderr)
        return INTERRUPTED
    if getattr(args, "command_missing", False):
        print(f"mca-fem: '{args.command_module}' is not available in this build",
              file=sys.stderr)
        return 2
    attr = _FOLDER_ARG.get(args.command) if args.command != "bench" else None
    folder = Path(getattr(args, attr)) if attr and getattr(args, attr, None) else None
    existed = folder is not None and folder.exists()
    before = _snapshot(folder)
    try:
        return int(importlib.import_module(args.command_module).main(args) or 0)
    except KeyboardInterrupt:
        return _interrupted(args, folder, existed, before)


if __name__ == "__main__":
    sys.exit(main())
