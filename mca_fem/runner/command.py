"""``mca-fem run CASE --mode MODE --out DIR``: a scene from a TOML case file
(:func:`mca_fem.case.load_case`) run by :func:`mca_fem.runner.api.run`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mca_fem.runner.api import MODES, run
from mca_fem.runner.folder import SUMMARY

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mca-fem run``."""
    parser.add_argument("case", type=Path, help="the case file (TOML, see docs/scenes.md)")
    parser.add_argument("--mode", choices=MODES, default="mca", help="mca (default), fem, coupled")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--overwrite", action="store_true",
                        help=f"replace a previous run in --out (only a folder holding its "
                             f"{SUMMARY})")
    parser.add_argument("--no-progress", action="store_true", help="no live progress bar")
    parser.add_argument("--threads", type=int, default=None,
                        help="Numba threads (default: automatic, one thread unless the region has "
                             "20,000 automata or more and a second core is idle; "
                             "NUMBA_NUM_THREADS also sets it)")


def main(args: argparse.Namespace) -> int:
    """Run ``mca-fem run``; exit code 0 (completed), 1 (stopped early), 2 (refused input)."""
    from mca_fem.case import CaseError, load_case
    from mca_fem.io.ranks import say

    if args.threads is not None and args.threads < 1:
        say(f"mca-fem run: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    from mca_fem.mca import threads

    threads.request(args.threads)
    try:
        scene = load_case(args.case)
        res = run(scene, args.mode, args.out, overwrite=args.overwrite,
                  progress=False if args.no_progress else None)
    except (CaseError, ValueError, FileExistsError, NotImplementedError) as err:
        say(f"mca-fem run: {err}", file=sys.stderr)
        return 2
    s = res.summary
    size = (f"{s['automata']} automata" if "automata" in s else f"{s['dofs']} dofs")
    if s.get("mode") == "coupled":
        size += f" + {s['dofs']} FE dofs (k = {s['subcycles']})"
    say(f"{s['status']}: {s['steps']} steps to t = {s['end_time_s'] * 1e6:.3f} µs in "
          f"{s['wall_s']:.1f} s ({s['steps_per_s']:.0f} steps/s), {size}, "
          f"{s['broken_pairs']} broken pairs, {s['fragments']} fragment(s), energy residual "
          f"{100 * s['residual_over_input']:+.3f} % of the input -> {res.out}")
    if s["message"]:
        say(f"  {s['message']}")
    if s["restart"]["available"]:
        say(f"  continue it with: mca-fem restart {res.out}")
    return 0 if res.status == "completed" else 1
