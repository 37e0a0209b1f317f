"""Names of the per-rank files of a distributed checkpoint (no heavy imports: the output layer
re-exports :func:`rank_part` from :mod:`mca_fem.io.ranks`)."""

from __future__ import annotations

from pathlib import Path


def rank_part(path: str | Path, rank: int, size: int) -> Path:
    """The part of rank ``rank`` of a checkpoint file written on ``size`` ranks:
    ``<stem>.rank<r>-of-<size>.npz`` beside ``path`` (``<stem>.npz``)."""
    p = Path(path)
    stem = p.name[:-4] if p.name.endswith(".npz") else p.name
    return p.with_name(f"{stem}.rank{rank}-of-{size}.npz")
