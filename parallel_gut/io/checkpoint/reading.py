"""The reader: a checkpoint read back and remapped to this run's partition.

:func:`reader` finds the checkpoint (or its ``.previous``, saying so), checks it against
this run's mesh (fingerprint) and scene, and returns a :class:`Restored`; its
:meth:`Restored.field` looks this rank's dofs up by key (:mod:`.keys`) among the saved
entries. A restart reads only its own rank file when the rank count and the partition are
those of the writer; otherwise every rank reads every rank file (memory: the whole
checkpoint per rank, for the duration of the restore). What a checkpoint must look like
before anything is read from it -- and the errors for one that does not -- is
:mod:`.validation`'s. A component's ``restore()`` asks for
its arrays with :func:`restored` ``(arrays, name, space, ghosts=...)``, which accepts a
:class:`Restored` and also the dict the component's own ``checkpoint()`` returned (the
in-memory round trip of the failure guards). :func:`load` reads every array for inspection.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from parallel_gut.io.checkpoint import layout
from parallel_gut.io.checkpoint.fields import Field, owned_rows, with_ghosts
from parallel_gut.io.checkpoint.fingerprints import mesh_fingerprint, partition_fingerprint
from parallel_gut.io.checkpoint.keys import entry_keys
from parallel_gut.io.checkpoint.layout import KEY_PREFIX, CheckpointError, adios2
from parallel_gut.io.checkpoint.validation import (check_rank_data, check_structure, named_meta,
                                                   read_meta)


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
    if ghosts and space is not None and len(value) == owned_rows(space, "dof"):
        value = with_ghosts(space, value)
    return value


def find(folder: str | Path) -> tuple[Path, str | None]:
    """(the complete checkpoint to read for ``folder``, a note when it is ``.previous``).
    Raises CheckpointError when neither is complete, and when the one to read is not a
    checkpoint this version reads (:func:`.validation.read_meta`: a file, unreadable,
    another format)."""
    folder = Path(folder)
    if read_meta(folder) is not None and layout.complete(folder):
        return folder, None
    previous = layout.previous_folder(folder)
    if read_meta(previous) is not None and layout.complete(previous):
        state = "incomplete" if folder.exists() else "missing"
        return previous, (f"checkpoint {folder} is {state} (an interrupted write, or a "
                          f"damaged file); using the one before it, {previous}")
    what = "incomplete" if folder.exists() else "missing"
    raise CheckpointError(f"{folder}: no complete checkpoint there ({what}, and no complete "
                          f"{previous.name}){_run_folder_hint(folder)}")


def _run_folder_hint(folder: Path) -> str:
    """What to say when ``folder`` is a run's output folder rather than its checkpoint."""
    inside = folder / "checkpoint"
    try:
        if folder.is_dir() and read_meta(inside) is not None and layout.complete(inside):
            return f"; {inside} is one: --restart takes a run's checkpoint folder"
    except CheckpointError:
        pass
    return ""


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
    meta = read_meta(path)
    check_structure(path, meta)
    names = list(meta["arrays"]) if meta.get("format", 1) == 1 else list(meta["entries"])
    backend = meta["backend"]
    parts = [_read_rank_file(layout.rank_file(path, r, backend), backend, names)
             for r in range(int(meta["ranks"]))]
    return {n: np.concatenate([p.get(n, np.zeros(0)) for p in parts]) for n in names}, meta


def reader(folder: str | Path, comm, mesh, scene: str | None = None) -> "Restored":
    """The checkpoint ``folder`` (or its ``.previous``, saying so on rank 0) to restart from,
    checked against ``mesh`` (fingerprint) and ``scene`` (if given); collective."""
    found = None
    if comm.rank == 0:
        try:
            path, note = find(folder)
            meta = read_meta(path)
            check_structure(path, meta)
            found = (str(path), note, meta)
        except CheckpointError as err:
            found = err
    found = comm.bcast(found, root=0)
    if isinstance(found, CheckpointError):
        raise found
    path, note = Path(found[0]), found[1]
    meta = named_meta(found[2], path)   # a key it lacks: a CheckpointError naming it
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
            names = self._names() + [KEY_PREFIX + g for g in
                                     {e["group"] for e in self.meta.get("entries", {}).values()
                                      if e["group"]}]
            backend = self.meta["backend"]
            data = _read_rank_file(layout.rank_file(self.folder, rank, backend), backend, names)
            check_rank_data(self.folder, self.meta, rank, data)
            self._data[rank] = data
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
            if ghosts and space is not None and len(value) == owned_rows(space, "dof"):
                value = with_ghosts(space, value)
            return value
        if space is None:
            raise CheckpointError(f"array {name!r}: a function space is needed to restore it")
        per, cols = entry["per"], entry["cols"]
        rows = owned_rows(space, per)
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
            values = with_ghosts(space, values)
        return values

    def _lookup(self, name: str, group: str, query: np.ndarray, cols: int):
        """Saved rows of ``name`` at ``query`` keys, or None if any rank misses one."""
        if group not in self._tables:
            keys = np.concatenate([self._raw(r, KEY_PREFIX + group).astype(np.int64)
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
