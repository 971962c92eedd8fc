"""Checkpoints: the complete state of a run, independent of the partition that wrote it.

A checkpoint written on N ranks restarts on any number of ranks (and on N exactly as before):
every saved value is stored with a *key* that names its degree of freedom independently of
the partition, and a restart looks its own local dofs up among the saved keys.

Keys
----
dolfinx keeps, for each geometry node, its index in the input mesh
(``mesh.geometry.input_global_indices``; the mesh is read from the XDMF mesh cache, whose node
order does not depend on the rank count that reads it). A Lagrange dof of degree 1 or 2 sits
on a vertex or on an edge of the mesh, so its key is built from the input indices of the
vertices of that entity -- ``(g, g)`` for a vertex, the sorted pair ``(g0, g1)`` for an edge
(a P2 edge dof) -- plus a small code: 16 x (sub-space of a mixed space) + (component + 1) for
a value per dof of a blocked space, 16 x sub-space for a value per node (block). The three
are packed into one int64: ``g0 << 35 | g1 << 7 | code`` (input indices below 2**28).
:func:`entry_keys` computes them from the cell dofmap, the element's dof layout and basix's
reference topology; nothing in it depends on the dolfinx version (``compat.as_array2d``
reads both dofmap types).

What a component hands over
---------------------------
A component's ``checkpoint()`` returns its arrays as :class:`Field` s -- :func:`on_dofs`
(one value per owned dof of a space, e.g. the EP state on the blocked P1 space, the
mechanics state on the mixed space) or :func:`on_nodes` (rows per owned node (block), e.g.
the activation crossings) -- so that this module can key them without knowing the
component. A plain array is stored per rank (it can only restart on the same partition).
``restore()`` asks for its arrays back with :func:`restored` ``(arrays, name, space,
ghosts=...)``, which accepts the checkpoint read from disk (:func:`reader` ->
:class:`Restored`, remapped to this rank's dofs) and also the dict the component's own ``checkpoint()`` returned (the
in-memory round trip of the failure guards).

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
    per row) and, per array, its float64 values row by row (``rows x cols``, flattened).

Format 1 (earlier versions: per-rank arrays, no keys) is still read when the rank count and
the partition fingerprint match.

Crash safety
------------
:func:`save` writes into ``<folder>.tmp-<host>-<pid>`` (files fsynced, ``meta.json`` last),
then rank 0 swaps it in by renames: ``<folder>`` -> ``<folder>.previous``, temporary ->
``<folder>``, and removes ``<folder>.previous``. At every instant one of ``<folder>`` and
``<folder>.previous`` holds a complete checkpoint (the new one or the one before), so a
process killed at any point -- SIGKILL included -- leaves a checkpoint that restarts;
:func:`reader` reads ``<folder>``, or says that it falls back to ``<folder>.previous`` when
``<folder>`` is missing or incomplete (:func:`load`, the inspection reader, falls back
silently). Leftover temporary folders of dead writers are removed by the next save.

A restart reads only its own rank file when the rank count and the partition are those of
the writer; otherwise every rank reads every rank file (memory: the whole checkpoint per
rank, for the duration of the restore).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import sys
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:  # serial bindings are enough: every rank writes its own file
    import adios2
    BACKEND = "adios2" if hasattr(adios2, "Stream") else "npz"
except ImportError:  # pragma: no cover - depends on the stack
    adios2 = None
    BACKEND = "npz"

FORMAT = 2
PREVIOUS = ".previous"
_RESERVED = ("format", "ranks", "backend", "mesh", "partition", "entries", "rows", "sizes")
_KEY_PREFIX = "__keys_"

# Test hooks (used by tests/test_restart.py only): SIGKILL this process on rank 0 at a stage
# of the n-th save (``stage`` or ``stage:n``; stages "files", "meta", "moved", "swapped"), or
# sleep at every stage (seconds), so that a kill at a random time lands inside a write.
KILL_ENV = "PARALLEL_GUT_TEST_CHECKPOINT_KILL"
DELAY_ENV = "PARALLEL_GUT_TEST_CHECKPOINT_DELAY_S"
_saves = 0


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, or written for another mesh or scene."""


# --------------------------------------------------------------------------------------------
# What components hand over
@dataclass
class Field:
    """Values on the owned dofs (``per="dof"``) or owned nodes (``per="node"``, rows) of a
    dolfinx function space, in this rank's local order."""
    values: np.ndarray
    space: object
    per: str = "dof"

    def __deepcopy__(self, memo):  # copy the values, share the space
        return Field(np.array(self.values, copy=True), self.space, self.per)

    def __array__(self, dtype=None):  # np.asarray(field) is its values
        return np.asarray(self.values, dtype=dtype)


def on_dofs(values, space) -> Field:
    """``values`` of the owned dofs of ``space`` (unrolled: size_local * block size)."""
    return Field(np.asarray(values), space, "dof")


def on_nodes(values, space) -> Field:
    """Rows of ``values`` for the owned nodes (dof blocks) of ``space``."""
    return Field(np.asarray(values), space, "node")


def restored(arrays, name: str, space=None, ghosts: bool = False) -> np.ndarray:
    """The values of ``name`` on this rank's owned dofs/nodes of ``space`` (a copy), from a
    :class:`Restored` checkpoint or from a dict of a component's own ``checkpoint()``.
    ``ghosts=True``: on all local dofs (owned and ghost; ``per="dof"``, one column)."""
    if isinstance(arrays, (Restored, _Prefixed)):
        return arrays.field(name, space, ghosts)
    value = arrays[name]
    if isinstance(value, Field):
        space = value.space if space is None else space
        value = value.values
    value = np.array(value, copy=True)
    if ghosts and space is not None and len(value) == _owned_rows(space, "dof"):
        value = _with_ghosts(space, value)
    return value


def _owned_rows(space, per: str) -> int:
    imap = space.dofmap.index_map
    return imap.size_local * (space.dofmap.index_map_bs if per == "dof" else 1)


def _with_ghosts(space, owned: np.ndarray) -> np.ndarray:
    from dolfinx import fem
    f = fem.Function(space)
    f.x.array[:len(owned)] = owned
    f.x.scatter_forward()
    return f.x.array.copy()


# --------------------------------------------------------------------------------------------
# Partition-independent keys
_SUB = 16
_KEY_CACHE: dict = {}     # (id(space), per) -> (weak reference to the space, keys)
_KEY_CACHE_SIZE = 32


def _pack(g0, g1, code):
    if len(g1) and (np.max(g1) >= 2 ** 28 or np.min(g0) < 0):
        raise CheckpointError("checkpoint keys: mesh input indices beyond 2**28 (or unset)")
    return (np.asarray(g0, np.int64) << 35) | (np.asarray(g1, np.int64) << 7) | code


def _node_entities(space) -> tuple[np.ndarray, np.ndarray]:
    """For each local dof block (owned and ghost) of a scalar or blocked Lagrange ``space``
    of degree <= 2: the input indices (g0 <= g1) of the vertex or edge it sits on."""
    import basix
    from parallel_gut import compat
    mesh = space.mesh
    topology = basix.topology(getattr(basix.CellType, mesh.topology.cell_name()))
    n_vertices = len(topology[0])
    inputs = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    cell_inputs = inputs[compat.as_array2d(mesh.geometry.dofmap)[:, :n_vertices]]
    cell_dofs = compat.as_array2d(space.dofmap.list)
    layout = space.dofmap.dof_layout
    imap = space.dofmap.index_map
    n_blocks = imap.size_local + imap.num_ghosts
    g0 = np.full(n_blocks, -1, dtype=np.int64)
    g1 = np.full(n_blocks, -1, dtype=np.int64)
    for dim, entities in enumerate(topology):
        for index, vertices in enumerate(entities):
            local = list(layout.entity_dofs(dim, index))
            if not local:
                continue
            if dim > 1 or len(local) > 1:
                raise CheckpointError("checkpoint keys: only Lagrange spaces of degree 1 and 2 "
                                      "are supported")
            g = cell_inputs[:, vertices]
            blocks = cell_dofs[:, local[0]]
            g0[blocks], g1[blocks] = g.min(axis=1), g.max(axis=1)
    if np.any(g0 < 0):
        raise CheckpointError("checkpoint keys: a dof of the space is on no vertex or edge")
    return g0, g1


def entry_keys(space, per: str = "dof") -> np.ndarray:
    """The partition-independent key (int64) of every local entry of ``space``, owned first:
    per unrolled dof (``per="dof"``) or per dof block (``per="node"``). Collective for mixed
    spaces (their sub-spaces are collapsed)."""
    cached = _KEY_CACHE.get((id(space), per))
    if cached is not None and cached[0]() is space:
        return cached[1]
    bs = space.dofmap.index_map_bs
    if bs == 1 and space.num_sub_spaces > 0:     # a mixed space: keys of its parts
        if per != "dof":
            raise CheckpointError("checkpoint keys: a mixed space has values per dof only")
        imap = space.dofmap.index_map
        keys = np.full(imap.size_local + imap.num_ghosts, -1, dtype=np.int64)
        for i in range(space.num_sub_spaces):
            sub, dofs = space.sub(i).collapse()
            keys[np.asarray(dofs)] = entry_keys(sub, "dof") + _SUB * i
    else:
        g0, g1 = _node_entities(space)
        if per == "node":
            keys = _pack(g0, g1, 0)
        else:
            keys = (_pack(g0, g1, 0)[:, None] + np.arange(1, bs + 1)[None, :]).ravel()
    for dead in [k for k, (ref, _) in _KEY_CACHE.items() if ref() is None]:
        del _KEY_CACHE[dead]
    if len(_KEY_CACHE) >= _KEY_CACHE_SIZE:
        _KEY_CACHE.pop(next(iter(_KEY_CACHE)))
    try:
        _KEY_CACHE[(id(space), per)] = (weakref.ref(space), keys)
    except TypeError:             # not weakly referenceable: no caching
        pass
    return keys


# --------------------------------------------------------------------------------------------
# Fingerprints
def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64 of uint64 values (vectorised, wrapping)."""
    with np.errstate(over="ignore"):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _chain(columns) -> np.ndarray:
    h = np.zeros(len(columns[0]), dtype=np.uint64)
    for c in columns:
        h = _mix(h ^ np.asarray(c).astype(np.uint64))
    return h


def mesh_fingerprint(mesh) -> dict:
    """{"fingerprint", "nodes", "cells"}: a hash of the node coordinates by input index and
    of each cell's input vertex indices, summed over the owned ones -- the same on every
    partition of the same mesh (collective)."""
    from parallel_gut import compat
    geometry = mesh.geometry
    n_nodes = geometry.index_map().size_local
    inputs = np.asarray(geometry.input_global_indices, dtype=np.int64)
    x = np.ascontiguousarray(np.round(geometry.x[:n_nodes, :3], 10) + 0.0)
    bits = x.view(np.uint64).reshape(-1, 3)
    nodes = _chain([inputs[:n_nodes], bits[:, 0], bits[:, 1], bits[:, 2]])
    tdim = mesh.topology.dim
    n_cells = mesh.topology.index_map(tdim).size_local
    dofmap = compat.as_array2d(geometry.dofmap)[:n_cells]
    cells = _chain(list(np.sort(inputs[dofmap], axis=1).T)) if n_cells else np.zeros(0, np.uint64)
    with np.errstate(over="ignore"):
        local = [int(np.sum(nodes, dtype=np.uint64)), int(np.sum(cells, dtype=np.uint64))]
    total = [sum(v) % 2 ** 64 for v in zip(*mesh.comm.allgather(local))]
    return {"fingerprint": f"{total[0]:016x}{total[1]:016x}",
            "nodes": int(geometry.index_map().size_global),
            "cells": int(mesh.topology.index_map(tdim).size_global)}


def partition_fingerprint(comm, coordinates: np.ndarray) -> str:
    """Hash of every rank's local coordinates, gathered in rank order: identifies the
    partition (format 1 used it as its only check)."""
    local = hashlib.sha1(np.round(np.ascontiguousarray(coordinates), 12).tobytes()).hexdigest()
    return hashlib.sha1("".join(comm.allgather(local)).encode()).hexdigest()[:16]


fingerprint = partition_fingerprint   # the name of format 1


# --------------------------------------------------------------------------------------------
# Writing
def _rank_file(folder: Path, rank: int, backend: str) -> Path:
    return folder / (f"rank{rank}.bp" if backend == "adios2" else f"rank{rank}.npz")


def _previous(folder: Path) -> Path:
    return folder.with_name(folder.name + PREVIOUS)


def _stage(name: str, rank: int) -> None:
    """Test hooks (see KILL_ENV, DELAY_ENV)."""
    delay = os.environ.get(DELAY_ENV)
    if delay:
        time.sleep(float(delay))
    kill = os.environ.get(KILL_ENV)
    if kill and rank == 0:
        stage, _, n = kill.partition(":")
        if stage == name and _saves == int(n or 1):
            os.kill(os.getpid(), signal.SIGKILL)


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


def save(folder: str | Path, comm, arrays: dict, meta: dict, mesh=None) -> Path:
    """Write ``arrays`` (name -> :class:`Field`, or a plain per-rank array) and ``meta``
    (JSON scalars, the same on all ranks) as the checkpoint ``folder``; collective. ``mesh``
    (default: the mesh of the first Field) is fingerprinted into the meta."""
    global _saves
    _saves += 1
    folder = Path(folder)
    clash = sorted(set(meta) & set(_RESERVED))
    if clash:
        raise ValueError(f"checkpoint meta keys {clash} are reserved")
    fields = {k: v for k, v in arrays.items() if isinstance(v, Field)}
    if mesh is None:
        mesh = next(iter(fields.values())).space.mesh
    mark = mesh_fingerprint(mesh)
    partition = partition_fingerprint(comm, mesh.geometry.x)

    # This rank's data: keys per group (space, per), values per array.
    data, entries, groups = {}, {}, {}
    for name, value in arrays.items():
        if name.startswith(_KEY_PREFIX):
            raise ValueError(f"checkpoint array name {name!r} is reserved")
        if not isinstance(value, Field):
            data[name] = np.ascontiguousarray(value, dtype=np.float64).ravel()
            entries[name] = {"group": None}
            continue
        group = groups.setdefault((id(value.space), value.per), f"g{len(groups)}")
        rows, cols = _owned_rows(value.space, value.per), _cols(value.values)
        values = np.asarray(value.values, dtype=np.float64)
        if values.size != rows * cols:
            raise ValueError(f"checkpoint array {name!r}: {values.shape} values for {rows} "
                             f"owned {value.per}s of its space")
        values = values.reshape(rows, cols)
        key_name = _KEY_PREFIX + group
        if key_name not in data:
            data[key_name] = np.ascontiguousarray(entry_keys(value.space, value.per)[:rows])
        data[name] = np.ascontiguousarray(values).ravel()
        entries[name] = {"group": group, "per": value.per, "cols": int(values.shape[1])}
    entries = comm.bcast(entries, root=0)   # identical on all ranks; rank 0's is written
    rows = {g: int(data[_KEY_PREFIX + g].size) for g in groups.values()}

    tmp = None
    if comm.rank == 0:
        _remove_stale(folder)
        tmp = folder.with_name(f"{folder.name}.tmp-{socket.gethostname()}-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    tmp = Path(comm.bcast(str(tmp), root=0))
    error, size = None, 0
    try:
        target = _rank_file(tmp, comm.rank, BACKEND)
        _write_rank_file(target, data)
        size = _size(target)
    except OSError as err:
        error = f"rank {comm.rank}: {err}"
    errors = [e for e in comm.allgather(error) if e]
    all_rows = comm.gather(rows, root=0)
    sizes = comm.gather(size, root=0)
    if not errors and comm.rank == 0:
        try:
            _stage("files", comm.rank)
            text = json.dumps({**meta, "format": FORMAT, "ranks": comm.size, "backend": BACKEND,
                               "mesh": mark, "partition": partition, "entries": entries,
                               "rows": all_rows, "sizes": sizes}, indent=1)
            with open(tmp / "meta.json", "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            _fsync(tmp)
            _stage("meta", comm.rank)
            _swap_in(tmp, folder, comm.rank)
        except OSError as err:
            errors = [f"rank 0: {err}"]
    errors = comm.bcast(errors, root=0)
    if errors:
        if comm.rank == 0:
            shutil.rmtree(tmp, ignore_errors=True)
        raise CheckpointError(f"{folder}: checkpoint not written ({'; '.join(errors)}); the "
                              "previous one, if any, is kept")
    return folder


def _cols(values) -> int:
    values = np.asarray(values)
    return int(np.prod(values.shape[1:])) if values.ndim > 1 else 1


def _swap_in(tmp: Path, folder: Path, rank: int) -> None:
    """Make the complete ``tmp`` the checkpoint ``folder``, keeping a complete checkpoint at
    ``folder`` or ``folder.previous`` at every instant (rank 0)."""
    previous = _previous(folder)
    if folder.exists():
        if _complete(folder):
            shutil.rmtree(previous, ignore_errors=True)   # older than folder
            try:
                os.rename(folder, previous)
            except FileNotFoundError:     # a concurrent writer (shared warm-up) moved it
                pass
        else:                             # not ours to trust; .previous (if any) stays
            shutil.rmtree(folder, ignore_errors=True)
    _stage("moved", rank)
    try:
        os.rename(tmp, folder)
    except OSError:                       # a concurrent writer put its own there first
        shutil.rmtree(tmp, ignore_errors=True)
        return
    _fsync(folder.parent)
    _stage("swapped", rank)
    shutil.rmtree(previous, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# Reading
def _size(path: Path) -> int:
    """Bytes of a file, or of every file under a directory (an ADIOS2 .bp)."""
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _complete(folder: Path) -> bool:
    """Whether ``folder`` holds a complete checkpoint: meta.json and every rank file, of
    the size meta.json records (format 2)."""
    try:
        meta = json.loads((Path(folder) / "meta.json").read_text())
        files = [_rank_file(Path(folder), r, meta["backend"]) for r in range(int(meta["ranks"]))]
        sizes = meta.get("sizes") or [None] * len(files)
        return all(f.exists() and (n is None or _size(f) == n) for f, n in zip(files, sizes))
    except (OSError, ValueError, KeyError, TypeError):
        return False


def find(folder: str | Path) -> tuple[Path, str | None]:
    """(the complete checkpoint to read for ``folder``, a note when it is ``.previous``).
    Raises CheckpointError when neither is complete."""
    folder = Path(folder)
    if _complete(folder):
        return folder, None
    previous = _previous(folder)
    if _complete(previous):
        state = "incomplete" if folder.exists() else "missing"
        return previous, (f"checkpoint {folder} is {state} (an interrupted write, or a "
                          f"damaged file); using the one before it, {previous}")
    what = "incomplete" if folder.exists() else "missing"
    raise CheckpointError(f"{folder}: no complete checkpoint there ({what}, and no complete "
                          f"{previous.name})")


def exists(folder: str | Path) -> bool:
    """Whether :func:`reader` would find a complete checkpoint for ``folder``."""
    try:
        find(folder)
        return True
    except CheckpointError:
        return False


def _read_rank_file(path: Path, backend: str, names) -> dict:
    if backend == "adios2":
        if adios2 is None:
            raise CheckpointError(f"{path.parent}: written with ADIOS2, which this stack lacks")
        with adios2.FileReader(str(path)) as reader:
            available = set(reader.available_variables())
            return {n: np.array(reader.read(n)) for n in names if n in available}
    with np.load(path) as data:
        return {n: data[n].copy() for n in names if n in data.files}


def load(folder: str | Path, comm=None) -> tuple[dict, dict]:
    """(arrays, meta) of the checkpoint ``folder`` (or its ``.previous``) for inspection:
    every saved array with all writer ranks' values concatenated in rank order (for a
    checkpoint of one rank: that rank's arrays, as earlier versions returned). To restart
    from a checkpoint use :func:`reader`. ``comm`` is not used."""
    path, _ = find(folder)
    meta = json.loads((path / "meta.json").read_text())
    names = list(meta["arrays"]) if meta.get("format", 1) == 1 else list(meta["entries"])
    parts = [_read_rank_file(_rank_file(path, r, meta["backend"]), meta["backend"], names)
             for r in range(int(meta["ranks"]))]
    return {n: np.concatenate([p.get(n, np.zeros(0)) for p in parts]) for n in names}, meta


def reader(folder: str | Path, comm, mesh, scene: str | None = None) -> "Restored":
    """The checkpoint ``folder`` (or its ``.previous``, saying so on rank 0) to restart from,
    checked against ``mesh`` (fingerprint) and ``scene`` (if given); collective."""
    found = None
    if comm.rank == 0:
        try:
            path, note = find(folder)
            found = (str(path), note, json.loads((path / "meta.json").read_text()))
        except CheckpointError as err:
            found = err
    found = comm.bcast(found, root=0)
    if isinstance(found, CheckpointError):
        raise found
    path, note, meta = Path(found[0]), found[1], found[2]
    if note and comm.rank == 0:
        print(f"note: {note}", file=sys.stderr, flush=True)
    partition = partition_fingerprint(comm, mesh.geometry.x)
    same_partition = meta["ranks"] == comm.size and meta.get("partition",
                                                             meta.get("fingerprint")) == partition
    if meta.get("format", 1) == 1:
        if not same_partition:
            n = meta["ranks"]
            raise CheckpointError(
                f"{path}: written by an earlier version for one partition only ({n} "
                f"rank{'s' if n != 1 else ''}): restart it with the settings and rank count "
                "that wrote it")
        return Restored(path, comm, meta, same_partition=True).preload()
    if scene is not None and meta.get("scene") not in (None, scene):
        raise CheckpointError(f"{path}: written by scene {meta.get('scene')!r}, not {scene!r}: "
                              "restart a checkpoint with the scene that wrote it")
    mark = mesh_fingerprint(mesh)
    if meta["mesh"]["fingerprint"] != mark["fingerprint"]:
        saved = meta["mesh"]
        raise CheckpointError(
            f"{path}: written for another mesh ({saved['nodes']} nodes, {saved['cells']} cells, "
            f"fingerprint {saved['fingerprint'][:12]}; this run: {mark['nodes']} nodes, "
            f"{mark['cells']} cells, {mark['fingerprint'][:12]}): restart with the geometry "
            "settings and mesh cache that wrote it")
    return Restored(path, comm, meta, same_partition=same_partition).preload()


class Restored:
    """A checkpoint read back: ``meta``, and :meth:`field` -- the saved values of an array on
    this rank's dofs of a space, looked up by key in the saved ranks' entries (this rank's
    file only when the partition is the writer's, else all of them); collective."""

    def __init__(self, folder: Path, comm, meta: dict, same_partition: bool):
        self.folder, self.comm, self.meta = Path(folder), comm, meta
        self.same_partition = same_partition
        self._ranks = [comm.rank] if same_partition else list(range(meta["ranks"]))
        self._data: dict[int, dict] = {}
        self._tables: dict = {}

    @property
    def legacy(self) -> bool:
        return self.meta.get("format", 1) == 1

    def _names(self):
        if self.legacy:
            return list(self.meta["arrays"])
        return list(self.meta["entries"])

    def __contains__(self, name: str) -> bool:
        return name in self._names()

    def __iter__(self):
        return iter(self._names())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.field(name)

    def sub(self, prefix: str) -> "_Prefixed":
        """The arrays whose names start with ``prefix``, under the rest of their names."""
        return _Prefixed(self, prefix)

    def _rank_data(self, rank: int) -> dict:
        if rank not in self._data:
            names = self._names() + [_KEY_PREFIX + g for g in
                                     {e["group"] for e in self.meta.get("entries", {}).values()
                                      if e["group"]}]
            self._data[rank] = _read_rank_file(_rank_file(self.folder, rank, self.meta["backend"]),
                                               self.meta["backend"], names)
        return self._data[rank]

    def preload(self) -> "Restored":
        """Read the rank files this rank needs now, so that an unreadable checkpoint fails
        here, on every rank alike, before anything is restored (collective)."""
        error = None
        try:
            for rank in self._ranks:
                self._rank_data(rank)
        except Exception as err:  # noqa: BLE001 -- any reader failure, reported collectively
            error = f"rank {self.comm.rank}: {type(err).__name__}: {err}"
        errors = [e for e in self.comm.allgather(error) if e]
        if errors:
            raise CheckpointError(f"{self.folder}: unreadable checkpoint ({errors[0]})")
        return self

    def _raw(self, rank: int, name: str) -> np.ndarray:
        return self._rank_data(rank).get(name, np.zeros(0))

    def field(self, name: str, space=None, ghosts: bool = False) -> np.ndarray:
        if name not in self:
            raise CheckpointError(f"{self.folder}: no array {name!r} in the checkpoint")
        entry = None if self.legacy else self.meta["entries"][name]
        if entry is None or entry["group"] is None:        # stored per rank
            if not self.same_partition:
                raise CheckpointError(f"{self.folder}: array {name!r} was stored per rank, "
                                      f"without its function space: restart on the same "
                                      f"{self.meta['ranks']} ranks")
            value = self._raw(self.comm.rank, name).copy()
            if ghosts and space is not None and len(value) == _owned_rows(space, "dof"):
                value = _with_ghosts(space, value)
            return value
        if space is None:
            raise CheckpointError(f"array {name!r}: a function space is needed to restore it")
        per, cols = entry["per"], entry["cols"]
        rows = _owned_rows(space, per)
        query = entry_keys(space, per)[:rows]
        values = self._lookup(name, entry["group"], query, cols)
        if values is None and len(self._ranks) < self.meta["ranks"]:
            self._ranks = list(range(self.meta["ranks"]))      # collective fallback
            self._tables.clear()
            self.preload()
            values = self._lookup(name, entry["group"], query, cols)
        if values is None:
            raise CheckpointError(
                f"{self.folder}: array {name!r}: dofs of this run have no saved value (the "
                "checkpoint was written with another discretisation, e.g. mechanics.element)")
        values = values.ravel() if cols == 1 else values
        if ghosts:
            values = _with_ghosts(space, values)
        return values

    def _lookup(self, name: str, group: str, query: np.ndarray, cols: int):
        """Saved rows of ``name`` at ``query`` keys, or None if any rank misses one."""
        if group not in self._tables:
            keys = np.concatenate([self._raw(r, _KEY_PREFIX + group).astype(np.int64)
                                   for r in self._ranks])
            order = np.argsort(keys, kind="stable")
            self._tables[group] = (keys[order], order)
        keys, order = self._tables[group]
        values = np.concatenate([self._raw(r, name).reshape(-1, cols) for r in self._ranks])
        pos = np.searchsorted(keys, query)
        hit = pos < len(keys)
        hit[hit] = keys[pos[hit]] == query[hit]
        missing = self.comm.allreduce(int(np.count_nonzero(~hit)))
        if missing:
            return None
        return values[order[pos]].copy()


class _Prefixed:
    """A view of a :class:`Restored` on the arrays named ``prefix + name``."""

    def __init__(self, parent: Restored, prefix: str):
        self.parent, self.prefix = parent, prefix
        self.meta = parent.meta

    def __contains__(self, name: str) -> bool:
        return self.prefix + name in self.parent

    def __iter__(self):
        return (n[len(self.prefix):] for n in self.parent if n.startswith(self.prefix))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.field(name)

    def field(self, name: str, space=None, ghosts: bool = False) -> np.ndarray:
        return self.parent.field(self.prefix + name, space, ghosts)

    def sub(self, prefix: str) -> "_Prefixed":
        return _Prefixed(self.parent, self.prefix + prefix)


__all__ = ["CheckpointError", "Field", "on_dofs", "on_nodes", "restored", "entry_keys",
           "mesh_fingerprint", "partition_fingerprint", "save", "reader", "load", "find", "exists",
           "Restored", "FORMAT", "BACKEND"]
