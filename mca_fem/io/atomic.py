"""Atomic file writes: write to a temporary file beside the target, then rename it into place.

A reader (ParaView polling a series, a CI job collecting results, a crashed run's folder) then
sees either the previous complete file or the new complete file, never half of one: the rename
is atomic on POSIX file systems when both names are in the same folder.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_text", "TMP_MARK"]

TMP_MARK = ".part-"
"""Marker in the names of temporary files (``.<name>.part-<pid>``); a crash may leave one."""


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is renamed to ``path``.

    On any exception inside the block the temporary file is removed and the exception
    re-raised, so ``path`` keeps its previous content (or stays absent). The temporary name
    keeps the target's suffix (``.automata.vtu.part-123.vtu``) for writers that pick the format
    from it.

    Args:
        path: the final file; its folder must exist.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"path {path}: folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, flushed to disk; returns the path."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)
