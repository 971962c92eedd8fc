"""What a checkpoint on disk must look like before anything is restored from it.

``--restart`` takes a folder from the user, who may give a file, a folder they cannot read,
a truncated or altered ``meta.json``, one written by another version of the program (a
``format`` this one does not read), by a warm-up or by a scene with other physics. Each is
refused here with a :class:`~parallel_gut.io.checkpoint.layout.CheckpointError` naming the
folder and the cause (one ``error:`` line and exit 2 on the command line), rather than
failing later inside a component's ``restore`` with a KeyError or a shape mismatch:

* :func:`read_meta`: the folder readable, ``meta.json`` parsed (None: no meta.json or not
  JSON, i.e. an interrupted write: incomplete), its own keys sane -- a known ``format``, a
  rank count a writer could have had (a billion would make the completeness check list a
  billion rank files), a known backend;
* :func:`check_structure`: the rest of the checkpoint's own keys (``mesh``, ``entries``,
  ``rows``) and the run's times ``t``, ``output_origin_s``, before the rank files are read;
* :func:`check_rank_data`: every keyed array of a rank file has rows x cols values, one row
  per key (a file altered so that its size still matches meta.json);
* :class:`CheckpointMeta`: the meta handed to the components, whose missing key raises a
  CheckpointError naming it, so that "this checkpoint has no mechanics" is said as such.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from parallel_gut.io.checkpoint.layout import KEY_PREFIX, CheckpointError

#: the formats this version reads (it writes layout.FORMAT)
FORMATS = (1, 2)
#: the most ranks a checkpoint may say wrote it
MAX_RANKS = 1 << 20
BACKENDS = ("adios2", "npz")


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:32]}... ({len(text)} characters)"


def read_meta(folder: Path) -> dict | None:
    """``folder``'s meta.json, parsed and its own keys checked; None when it has none or it
    is not JSON (incomplete). Raises CheckpointError when ``folder`` is a file, cannot be
    read, or its meta.json is not one this version reads."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise CheckpointError(f"{folder}: not a checkpoint folder (a file; --restart takes "
                              "the checkpoint folder of a run, DIR/checkpoint)")
    try:
        text = (folder / "meta.json").read_text()
        meta = json.loads(text)
    except (FileNotFoundError, NotADirectoryError, ValueError):  # none yet, or half-written
        return None
    except PermissionError as err:
        raise CheckpointError(f"{folder}: cannot be read ({err.strerror}: "
                              f"{err.filename})") from None
    except OSError as err:
        raise CheckpointError(f"{folder}: cannot be read ({err})") from None
    except RecursionError:
        raise CheckpointError(f"{folder}: meta.json is nested too deeply to be a "
                              "checkpoint's") from None
    _check_own_keys(folder, meta)
    return meta


def _check_own_keys(folder: Path, meta) -> None:
    if not isinstance(meta, dict):
        raise CheckpointError(f"{folder}: meta.json holds {type(meta).__name__}, not a "
                              "checkpoint's table")
    fmt = meta.get("format", 1)
    if isinstance(fmt, bool) or fmt not in FORMATS:
        raise CheckpointError(f"{folder}: checkpoint format {_shown(fmt)}, which this version "
                              f"does not read (it reads formats {' and '.join(map(str, FORMATS))}"
                              "): written by another version of parallel_gut")
    ranks = meta.get("ranks")
    if isinstance(ranks, bool) or not isinstance(ranks, int) or not 1 <= ranks <= MAX_RANKS:
        raise CheckpointError(f"{folder}: meta.json: ranks = {_shown(ranks)} is not a rank "
                              "count")
    if meta.get("backend") not in BACKENDS:
        raise CheckpointError(f"{folder}: meta.json: backend = {_shown(meta.get('backend'))} "
                              f"is not one of {', '.join(BACKENDS)}")


def check_structure(folder: Path, meta: dict) -> None:
    """The rest of the checkpoint's own keys (format 2), and the run's times where it put
    them (``t``, ``output_origin_s``: schedule.py reads the latter)."""
    for key in ("t", "output_origin_s"):
        t = meta.get(key, 0.0)
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise CheckpointError(f"{folder}: meta.json: {key} = {_shown(t)} is not a time")
    if meta.get("format", 1) == 1:
        return
    mesh = meta.get("mesh")
    if not (isinstance(mesh, dict) and isinstance(mesh.get("fingerprint"), str)
            and all(isinstance(mesh.get(k), int) for k in ("nodes", "cells"))):
        raise CheckpointError(f"{folder}: meta.json: mesh = {_shown(mesh)} is not a mesh's "
                              "fingerprint")
    entries = meta.get("entries")
    if not isinstance(entries, dict) or not all(_is_entry(e) for e in entries.values()):
        raise CheckpointError(f"{folder}: meta.json: entries are not a checkpoint's (each "
                              "{group, per, cols} or {group: null})")
    rows = meta.get("rows")
    if rows is not None and not (isinstance(rows, list) and len(rows) == meta["ranks"]
                                 and all(isinstance(r, dict) for r in rows)):
        raise CheckpointError(f"{folder}: meta.json: rows are not one table per rank")


def _is_entry(entry) -> bool:
    if not isinstance(entry, dict) or "group" not in entry:
        return False
    if entry["group"] is None:
        return True
    cols = entry.get("cols")
    return (isinstance(entry["group"], str) and entry.get("per") in ("dof", "node")
            and isinstance(cols, int) and not isinstance(cols, bool) and cols >= 1)


def check_rank_data(folder: Path, meta: dict, rank: int, data: dict) -> None:
    """Every keyed array of rank ``rank``'s file (``data``: name -> values, keys included)
    has one row of ``cols`` values per key, and as many keys as meta.json's ``rows``."""
    rows = (meta.get("rows") or [None] * meta["ranks"])[rank] or {}
    for name, entry in meta.get("entries", {}).items():
        group = entry["group"]
        if group is None or name not in data:
            continue
        keys = data.get(KEY_PREFIX + group)
        n_keys = 0 if keys is None else keys.size
        if (group in rows and rows[group] != n_keys) or data[name].size != n_keys * entry["cols"]:
            raise CheckpointError(
                f"{folder}: rank {rank}'s file: array {name!r} has {data[name].size} values for "
                f"{n_keys} keys x {entry['cols']} (meta.json: {rows.get(group)} keys): a "
                "damaged or altered file")


class CheckpointMeta(dict):
    """A checkpoint's meta.json as the components read it: a missing key raises a
    CheckpointError naming the folder and the key (:func:`named_meta` builds one, nested
    tables included)."""

    folder = ""

    def __missing__(self, key):
        raise CheckpointError(
            f"{self.folder}: not a checkpoint of this run: its meta.json has no {key!r} "
            "(written by a warm-up, by a scene with other physics, or by another version)")


def named_meta(meta, folder: Path):
    """``meta`` with every table a :class:`CheckpointMeta` of ``folder``."""
    if isinstance(meta, list):
        return [named_meta(v, folder) for v in meta]
    if not isinstance(meta, dict):
        return meta
    out = CheckpointMeta({k: named_meta(v, folder) for k, v in meta.items()})
    out.folder = str(folder)
    return out
