"""The crash-safe writer: a checkpoint is either the new one or the one before, never half.

:func:`save` writes into ``<folder>.tmp-<host>-<pid>`` (files fsynced, ``meta.json`` last),
then rank 0 swaps it in by renames: ``<folder>`` -> ``<folder>.previous``, temporary ->
``<folder>``, and removes ``<folder>.previous``. At every instant one of ``<folder>`` and
``<folder>.previous`` holds a complete checkpoint (the new one or the one before), so a
process killed at any point -- SIGKILL included -- leaves a checkpoint that restarts;
the reader (:func:`~parallel_gut.io.checkpoint.reading.find`) reads ``<folder>``, or falls
back to ``<folder>.previous`` when ``<folder>`` is missing or incomplete. Leftover temporary
folders of dead writers are removed by the next save.

A write that fails on some ranks only (a full disk or quota, a permission, an ADIOS2
error) fails on all: every rank writes its own file with no collective call in between, the
ranks then agree on the errors (an allgather every rank reaches, whatever its write did), and
rank 0 swaps the new checkpoint in only when every rank's file is written; else it removes
the temporary folder and every rank raises the same :class:`CheckpointError`
(``collective``), naming the failed ranks. The checkpoint before stays where it was.

Fault injection: :data:`fault_hook`, None in a run, is called at each stage of a write --
on every rank ``"rank-file"`` (before it writes its own file), then on rank 0 ``"files"``
(rank files written, no meta.json yet), ``"meta"`` (complete, not swapped in), ``"moved"``
(the old one moved aside, the new one not in place), ``"swapped"`` (the new one in place,
the old one not yet removed) -- with the stage and the number of this save in the process
(1, 2, ...). The crash-safety tests set it to SIGKILL the process at a stage, or to slow
every stage down so that a kill at a random time lands inside a write, the I/O-fault tests
to raise an OSError on one rank (tests/fault_launcher.py sets it in a run's subprocess).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
from pathlib import Path
from typing import Callable

import numpy as np

from parallel_gut.io.checkpoint import layout
from parallel_gut.io.checkpoint.fields import Field, owned_rows
from parallel_gut.io.checkpoint.fingerprints import mesh_fingerprint, partition_fingerprint
from parallel_gut.io.checkpoint.keys import entry_keys
from parallel_gut.io.checkpoint.layout import (BACKEND, FORMAT, KEY_PREFIX, RESERVED,
                                               CheckpointError, adios2)

#: Called as ``fault_hook(stage, save_number)`` at each stage of a write (module doc); set
#: by tests only.
fault_hook: Callable[[str, int], None] | None = None
_saves = 0          # saves started by this process (the save_number of fault_hook)
#: What a failed write of a file raises: OSError (the file system, NumPy), RuntimeError and
#: ValueError (ADIOS2's bindings turn its C++ exceptions into these).
WRITE_ERRORS = (OSError, RuntimeError, ValueError)


def _stage(name: str) -> None:
    """A stage of the write that this rank has reached (the fault-injection point)."""
    if fault_hook is not None:
        fault_hook(name, _saves)


def _fsync(path: Path) -> None:
    """fsync a file or a directory (its entries)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(path: Path) -> None:
    """fsync every file under ``path``, its directories and ``path`` itself."""
    if path.is_file():
        _fsync(path)
        return
    for p in sorted(path.rglob("*"), key=lambda p: -len(p.parts)):
        _fsync(p)
    _fsync(path)


def _write_rank_file(target: Path, data: dict) -> None:
    if BACKEND == "adios2":
        with adios2.Stream(str(target), "w") as stream:
            for name, value in data.items():
                if value.size:
                    stream.write(name, value, [value.size], [0], [value.size])
    else:
        np.savez(target, **data)
    _fsync_tree(target)


def _remove_stale(folder: Path) -> None:
    """Temporary folders of writers that died (this host, process gone)."""
    host = socket.gethostname()
    for tmp in folder.parent.glob(folder.name + ".tmp-*"):
        owner, _, pid = tmp.name[len(folder.name) + 5:].rpartition("-")
        if owner != host or not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
            alive = int(pid) != os.getpid()
        except ProcessLookupError:
            alive = False
        except PermissionError:
            alive = True
        if not alive:
            shutil.rmtree(tmp, ignore_errors=True)


def _rank_data(arrays: dict) -> tuple[dict, dict, dict]:
    """(this rank's data: keys per group (space, per) and values per array; the entries of
    meta.json; the groups, {(id(space), per): name})."""
    data, entries, groups = {}, {}, {}
    for name, value in arrays.items():
        if name.startswith(KEY_PREFIX):
            raise ValueError(f"checkpoint array name {name!r} is reserved")
        if not isinstance(value, Field):
            data[name] = np.ascontiguousarray(value, dtype=np.float64).ravel()
            entries[name] = {"group": None}
            continue
        group = groups.setdefault((id(value.space), value.per), f"g{len(groups)}")
        rows, cols = owned_rows(value.space, value.per), _cols(value.values)
        values = np.asarray(value.values, dtype=np.float64)
        if values.size != rows * cols:
            raise ValueError(f"checkpoint array {name!r}: {values.shape} values for {rows} "
                             f"owned {value.per}s of its space")
        values = values.reshape(rows, cols)
        key_name = KEY_PREFIX + group
        if key_name not in data:
            data[key_name] = np.ascontiguousarray(entry_keys(value.space, value.per)[:rows])
        data[name] = np.ascontiguousarray(values).ravel()
        entries[name] = {"group": group, "per": value.per, "cols": int(values.shape[1])}
    return data, entries, groups


def save(folder: str | Path, comm, arrays: dict, meta: dict, mesh=None) -> Path:
    """Write ``arrays`` (name -> :class:`Field`, or a plain per-rank array) and ``meta``
    (JSON scalars, the same on all ranks) as the checkpoint ``folder``; collective. ``mesh``
    (default: the mesh of the first Field) is fingerprinted into the meta."""
    global _saves
    _saves += 1
    folder = Path(folder)
    clash = sorted(set(meta) & set(RESERVED))
    if clash:
        raise ValueError(f"checkpoint meta keys {clash} are reserved")
    fields = {k: v for k, v in arrays.items() if isinstance(v, Field)}
    if mesh is None:
        mesh = next(iter(fields.values())).space.mesh
    mark = mesh_fingerprint(mesh)
    partition = partition_fingerprint(comm, mesh.geometry.x)

    data, entries, groups = _rank_data(arrays)
    entries = comm.bcast(entries, root=0)   # identical on all ranks; rank 0's is written
    rows = {g: int(data[KEY_PREFIX + g].size) for g in groups.values()}

    tmp, error = None, None
    if comm.rank == 0:
        tmp = folder.with_name(f"{folder.name}.tmp-{socket.gethostname()}-{os.getpid()}")
        try:
            _remove_stale(folder)
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
        except OSError as err:
            error = f"rank 0: {_describe(err)}"
    tmp, error = comm.bcast((tmp, error), root=0)
    if error:
        _fail(comm, folder, [error], tmp)
    size = 0
    try:
        _stage("rank-file")
        target = layout.rank_file(tmp, comm.rank, BACKEND)
        _write_rank_file(target, data)
        size = layout.size(target)
    except WRITE_ERRORS as err:
        error = f"rank {comm.rank}: {_describe(err)}"
    errors = [e for e in comm.allgather(error) if e]
    all_rows = comm.gather(rows, root=0)
    sizes = comm.gather(size, root=0)
    if not errors and comm.rank == 0:
        try:
            _stage("files")
            text = json.dumps({**meta, "format": FORMAT, "ranks": comm.size, "backend": BACKEND,
                               "mesh": mark, "partition": partition, "entries": entries,
                               "rows": all_rows, "sizes": sizes}, indent=1)
            with open(tmp / "meta.json", "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            _fsync(tmp)
            _stage("meta")
            _swap_in(tmp, folder)
        except OSError as err:
            errors = [f"rank 0: {_describe(err)}"]
    errors = comm.bcast(errors, root=0)
    if errors:
        _fail(comm, folder, errors, tmp)
    return folder


def _describe(err: BaseException) -> str:
    """A failed write's cause on one line (an OSError's text names its file), without the
    terminal colour codes ADIOS2 puts into its exception texts."""
    text = str(err) if isinstance(err, OSError) else f"{type(err).__name__}: {err}"
    return " ".join(re.sub(r"\x1b\[[0-9;]*m", "", text).split())


def _fail(comm, folder: Path, errors: list[str], tmp: Path | None) -> None:
    """Raise the failed write's CheckpointError on every rank (collective: every rank calls
    it with the same ``errors``), after rank 0 has removed the temporary folder ``tmp``."""
    if comm.rank == 0 and tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    raise CheckpointError(f"{folder}: checkpoint not written ({'; '.join(errors)}); the "
                          "previous one, if any, is kept", collective=True)


def _cols(values) -> int:
    values = np.asarray(values)
    return int(np.prod(values.shape[1:])) if values.ndim > 1 else 1


def _swap_in(tmp: Path, folder: Path) -> None:
    """Make the complete ``tmp`` the checkpoint ``folder``, keeping a complete checkpoint at
    ``folder`` or ``folder.previous`` at every instant (rank 0)."""
    previous = layout.previous_folder(folder)
    if folder.exists():
        if layout.complete(folder):
            shutil.rmtree(previous, ignore_errors=True)   # older than folder
            try:
                os.rename(folder, previous)
            except FileNotFoundError:     # a concurrent writer (shared warm-up) moved it
                pass
        else:                             # not ours to trust; .previous (if any) stays
            shutil.rmtree(folder, ignore_errors=True)
    _stage("moved")
    try:
        os.rename(tmp, folder)
    except OSError:
        if not layout.complete(folder):   # not a concurrent writer's, in place first
            raise                         # (the caller removes tmp; .previous stays)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    _fsync(folder.parent)
    _stage("swapped")
    shutil.rmtree(previous, ignore_errors=True)
