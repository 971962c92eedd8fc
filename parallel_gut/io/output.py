"""Everything a run writes: fields (XDMF), probes.csv, summary.json, progress lines.

A run writes into ``DIR.partial`` and renames it to ``DIR`` only when it completes, so an
output directory is never left half-written and an earlier complete run in ``DIR`` survives
a failed one. Physics modules never write files: they return values and this module writes.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(type(obj))


def clean_json(obj):
    """NaN/inf -> None, recursively (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if isinstance(obj, (float, np.floating)) and not math.isfinite(float(obj)):
        return None
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    return obj


def write_json(path: Path, data) -> None:
    """Write JSON atomically (temporary file + rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(clean_json(data), indent=1, default=_json_default) + "\n")
    os.replace(tmp, path)


class RunOutput:
    """The output directory of one run. Used as ``with RunOutput(...) as output:``, a failure
    inside the block (any exception, Ctrl-C included) removes the partial directory and
    propagates; :meth:`finish` moves a complete run into place."""

    def __init__(self, out_dir: str | Path, comm=MPI.COMM_WORLD):
        self.comm = comm
        self.final = Path(out_dir)
        self.dir = self.final.with_name(self.final.name + ".partial")
        if comm.rank == 0:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir.mkdir(parents=True)
        comm.barrier()
        self._xdmf = None
        self._fields = []
        self._csv = None
        self._t0 = time.perf_counter()

    # fields -----------------------------------------------------------------------------
    def open_fields(self, mesh, functions, name: str = "fields.xdmf") -> None:
        """XDMF time series of P1 ``functions`` (ParaView opens it on both stacks)."""
        from dolfinx.io import XDMFFile
        self._xdmf = XDMFFile(self.comm, str(self.dir / name), "w")
        self._xdmf.write_mesh(mesh)
        self._fields = list(functions)

    def write_fields(self, t: float) -> None:
        if self._xdmf is not None:
            for f in self._fields:
                self._xdmf.write_function(f, t)

    # probes -----------------------------------------------------------------------------
    def open_probes(self, columns: list[str]) -> None:
        if self.comm.rank == 0:
            self._csv = open(self.dir / "probes.csv", "w")
            self._csv.write(",".join(["t"] + columns) + "\n")

    def write_probes(self, t: float, values) -> None:
        if self._csv is not None:
            self._csv.write(",".join([f"{t:.6g}"] + [f"{v:.15g}" for v in values]) + "\n")
            self._csv.flush()

    # progress ---------------------------------------------------------------------------
    def progress(self, t: float, t_end: float, steps: int, extra: str = "",
                 t_start: float = 0.0) -> None:
        """One line: simulated time, steps, wall time, ETA (from the progress since
        ``t_start``, the time the run started at)."""
        if self.comm.rank != 0:
            return
        wall = time.perf_counter() - self._t0
        eta = wall / (t - t_start) * (t_end - t) if t > t_start else float("nan")
        print(f"t = {t:8.3f} / {t_end:g} s | steps {steps:6d} | wall {wall:8.1f} s | "
              f"ETA {eta:7.1f} s{(' | ' + extra) if extra else ''}", flush=True)

    # end --------------------------------------------------------------------------------
    def _close(self) -> None:
        if self._xdmf is not None:
            self._xdmf.close()
            self._xdmf = None
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    def path(self, name: str) -> Path:
        """Where to write an extra file of this run (inside the partial directory)."""
        return self.dir / name

    def finish(self, summary: dict) -> Path:
        """Write summary.json and move the directory into place; collective."""
        self._close()
        self.comm.barrier()
        if self.comm.rank == 0:
            write_json(self.dir / "summary.json", summary)
            if self.final.exists():
                shutil.rmtree(self.final)
            os.replace(self.dir, self.final)
        self.comm.barrier()
        return self.final

    def __enter__(self) -> "RunOutput":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self.abort()
        return False

    def abort(self) -> None:
        """Remove the partial directory after a failure (not collective)."""
        try:
            self._close()
        except Exception:
            pass
        if self.comm.rank == 0:
            shutil.rmtree(self.dir, ignore_errors=True)
