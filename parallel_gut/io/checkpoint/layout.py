"""The on-disk layout of a checkpoint: its folder, its rank files, and when it is complete.

On disk (format 2)
------------------
``<folder>/``
    ``meta.json`` -- written last: its presence means the checkpoint is complete. The
    caller's scalars (``t``, ``scene``, per-component meta ...) at the top level, plus
    ``format`` (2), ``ranks`` (the rank count that wrote it), ``backend`` ("adios2" or
    "npz"), ``mesh`` ({"fingerprint", "nodes", "cells"}: a partition-independent hash of the
    input-ordered node coordinates and of the cells' input vertex indices), ``partition``
    (a hash of the writer's partition, for the same-partition fast path), ``entries`` ({name:
    {"group", "per", "cols"}} or {name: {"group": null}} for a per-rank array), ``rows``
    ([rank][group] -> number of keys), ``sizes`` ([rank] -> bytes of its file: a truncated
    or damaged file makes the checkpoint incomplete).
``<folder>/rank<r>.bp`` (ADIOS2, where Python ADIOS2 is available -- the PyPI wheel on
    Debian 12, Debian's package on Debian 13) or ``rank<r>.npz`` (NumPy, the fallback), one
    per writing rank, holding that rank's owned entries: ``__keys_<group>`` (int64, one key
    per row, :mod:`.keys`) and, per array, its float64 values row by row (``rows x cols``,
    flattened).

Format 1 (earlier versions: per-rank arrays, no keys) is still read when the rank count and
the partition fingerprint match.

Both the writer (:mod:`.writer`) and the reader (:mod:`.reading`) go through the names here,
so that the two cannot disagree on where a file is or what makes a checkpoint complete.
"""
from __future__ import annotations

import json
from pathlib import Path

try:  # serial bindings are enough: every rank writes its own file
    import adios2
    BACKEND = "adios2" if hasattr(adios2, "Stream") else "npz"
except ImportError:  # pragma: no cover - depends on the stack
    adios2 = None
    BACKEND = "npz"

FORMAT = 2
PREVIOUS = ".previous"
#: meta.json keys the checkpoint itself writes (a caller's meta may not use them)
RESERVED = ("format", "ranks", "backend", "mesh", "partition", "entries", "rows", "sizes")
#: prefix of the key arrays in a rank file (``__keys_<group>``)
KEY_PREFIX = "__keys_"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, or written for another mesh or scene, or one
    that could not be written. ``collective``: raised on every rank alike (a failed write
    is: parallel_gut/io/checkpoint/writer.py)."""

    def __init__(self, message: str, collective: bool = False):
        super().__init__(message)
        self.collective = collective


def rank_file(folder: Path, rank: int, backend: str) -> Path:
    """The file (ADIOS2: a directory) that holds rank ``rank``'s entries."""
    return folder / (f"rank{rank}.bp" if backend == "adios2" else f"rank{rank}.npz")


def previous_folder(folder: Path) -> Path:
    """``<folder>.previous``: the checkpoint before, while a new one is swapped in."""
    return folder.with_name(folder.name + PREVIOUS)


def size(path: Path) -> int:
    """Bytes of a file, or of every file under a directory (an ADIOS2 .bp)."""
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def complete(folder: Path) -> bool:
    """Whether ``folder`` holds a complete checkpoint: meta.json and every rank file, of
    the size meta.json records (format 2)."""
    try:
        meta = json.loads((Path(folder) / "meta.json").read_text())
        files = [rank_file(Path(folder), r, meta["backend"]) for r in range(int(meta["ranks"]))]
        sizes = meta.get("sizes") or [None] * len(files)
        return all(f.exists() and (n is None or size(f) == n) for f, n in zip(files, sizes))
    except (OSError, ValueError, KeyError, TypeError):
        return False
