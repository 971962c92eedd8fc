"""Checkpoints: the complete state of a run, written so that a restart continues bit-for-bit.

A checkpoint is a directory ``.../checkpoint-<label>/`` with one file per rank holding that
rank's owned arrays (ADIOS2 ``.bp`` where Python ADIOS2 is available -- the PyPI wheel on
Debian 12, Debian's package on Debian 13 -- otherwise NumPy ``.npz``, the documented fallback)
and ``meta.json`` (time, counters, scene, number of ranks, a fingerprint of the partition).
Per-rank files make the restart exact; the price is that a run restarts on the number of
ranks that wrote it (the fingerprint check refuses anything else with a clear error).

Writes go to a temporary directory renamed into place, so a checkpoint is complete or absent.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

try:  # serial bindings are enough: every rank writes its own file
    import adios2
    BACKEND = "adios2" if hasattr(adios2, "Stream") else "npz"
except ImportError:  # pragma: no cover - depends on the stack
    adios2 = None
    BACKEND = "npz"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, or from another partition."""


def fingerprint(comm, coordinates: np.ndarray) -> str:
    """Hash of this rank's owned dof coordinates, gathered: identifies the partition."""
    local = hashlib.sha1(np.round(np.ascontiguousarray(coordinates), 12).tobytes()).hexdigest()
    return hashlib.sha1("".join(comm.allgather(local)).encode()).hexdigest()[:16]


def _rank_file(folder: Path, rank: int) -> Path:
    return folder / (f"rank{rank}.bp" if BACKEND == "adios2" else f"rank{rank}.npz")


def save(folder: str | Path, comm, arrays: dict, meta: dict) -> Path:
    """Write ``arrays`` (this rank's, name -> ndarray) and ``meta`` (same on all ranks)."""
    folder = Path(folder)
    tmp = folder.with_name(folder.name + ".tmp")
    if comm.rank == 0:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    comm.barrier()
    target = _rank_file(tmp, comm.rank)
    if BACKEND == "adios2":
        with adios2.Stream(str(target), "w") as stream:
            for name, value in arrays.items():
                value = np.ascontiguousarray(value, dtype=np.float64).ravel()
                stream.write(name, value, [value.size], [0], [value.size])
    else:
        np.savez(target, **{k: np.asarray(v, dtype=np.float64).ravel() for k, v in arrays.items()})
    comm.barrier()
    if comm.rank == 0:
        (tmp / "meta.json").write_text(json.dumps({**meta, "ranks": comm.size,
                                                   "backend": BACKEND,
                                                   "arrays": sorted(arrays)}, indent=1))
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    comm.barrier()
    return folder


def load(folder: str | Path, comm) -> tuple[dict, dict]:
    """(arrays of this rank, meta) of a checkpoint written on as many ranks as ``comm``."""
    folder = Path(folder)
    meta_file = folder / "meta.json"
    if not meta_file.exists():
        raise CheckpointError(f"{folder}: no checkpoint (meta.json missing)")
    meta = json.loads(meta_file.read_text())
    if meta["ranks"] != comm.size:
        raise CheckpointError(f"{folder}: written on {meta['ranks']} ranks, restart on "
                              f"{comm.size}: restart with mpirun -n {meta['ranks']}")
    path = folder / (f"rank{comm.rank}.bp" if meta["backend"] == "adios2" else f"rank{comm.rank}.npz")
    if meta["backend"] == "adios2":
        if adios2 is None:
            raise CheckpointError(f"{folder}: written with ADIOS2, which this stack lacks")
        with adios2.FileReader(str(path)) as reader:
            arrays = {name: np.array(reader.read(name)) for name in meta["arrays"]}
    else:
        with np.load(path) as data:
            arrays = {name: data[name].copy() for name in meta["arrays"]}
    return arrays, meta
