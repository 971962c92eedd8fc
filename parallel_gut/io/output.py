"""Everything a run writes: fields (XDMF or VTX), probes.csv, summary.json (progress lines:
:mod:`parallel_gut.io.progress`).

A run writes into ``DIR.partial`` and renames it to ``DIR`` only when it completes, so an
output directory is never left half-written and an earlier complete run in ``DIR`` survives
a failed one. Physics modules never write files: they return values and this module writes.

An output directory that cannot be written (no permission, read-only or full file system,
a file in the way) raises :class:`OutputError` naming the directory and the cause: up front
(:func:`check_writable`, also called by the command line before the scene is built), and
during the run, where the writes of one rank (probes.csv, summary.json on rank 0) or of all
(the field files) are agreed on by every rank so that all of them raise it together. The
field files are written by collective library calls (HDF5, ADIOS2), each followed by an
agreement that a rank whose part failed waits for a bounded time only
(:mod:`parallel_gut.io.agreement`): when the others stay inside the call, it raises alone and
the command line ends them all. The partial directory is removed -- unless it holds a complete
checkpoint of the failed run (written at an earlier ``checkpoint.interval_s``), which is kept
and named in the error, for ``--restart`` -- and an earlier complete ``DIR`` stays.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut.io import agreement, provenance


class OutputError(RuntimeError):
    """The output directory cannot be written. ``collective``: raised on every rank alike
    (else only on the ranks whose write failed: the caller must end the others)."""

    def __init__(self, message: str, collective: bool = True):
        super().__init__(message)
        self.collective = collective


#: terminal colour codes, which ADIOS2 puts into its exception texts
_COLOURS = re.compile(r"\x1b\[[0-9;]*m")


def _describe(err: BaseException) -> str:
    """The cause of a failed write, on one line."""
    if isinstance(err, OSError):
        where = f": {err.filename}" if err.filename else ""
        text = f"{err.strerror or err}{where}"
    else:
        text = f"{type(err).__name__}: {err}"
    return " ".join(_COLOURS.sub("", text).split())


def _agree(comm, error: str | None, what: str, root: int | None = 0) -> None:
    """Raise OutputError on every rank if the write of ``root`` (None: of any rank) failed.
    Collective."""
    if root is None:
        errors = [e for e in comm.allgather(error) if e]
        error = errors[0] if errors else None
    else:
        error = comm.bcast(error, root=root)
    if error:
        raise OutputError(f"{what}: {error}")


#: Bytes written (and synced) by the up-front check: a full file system fails it.
PROBE_BYTES = 1 << 16


def _probe_write(parent: Path) -> str | None:
    """Create ``parent`` and write, sync and remove a test file in it; the error or None."""
    try:
        if parent.exists() and not parent.is_dir():
            return f"{parent} is not a directory"
        parent.mkdir(parents=True, exist_ok=True)
        probe = parent / f".parallel_gut-write-test-{os.getpid()}"
        try:
            with open(probe, "wb") as fh:
                fh.write(b"\0" * PROBE_BYTES)
                fh.flush()
                os.fsync(fh.fileno())
        finally:
            probe.unlink(missing_ok=True)
    except OSError as err:
        return _describe(err)
    return None


def check_writable(out_dir: str | Path, comm=MPI.COMM_WORLD) -> None:
    """Raise OutputError (on every rank) unless rank 0 can create ``out_dir``'s partial
    directory and write to it: the parent is created if missing, a file named like the
    output directory is refused. Collective."""
    final = Path(out_dir)
    error = None
    if comm.rank == 0:
        if final.exists() and not final.is_dir():
            error = f"{final} exists and is not a directory"
        else:
            error = _probe_write(final.absolute().parent)
    _agree(comm, error, f"output directory {final} cannot be written")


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


XINCLUDE = "{http://www.w3.org/2001/XInclude}include"


def one_grid_per_time(path: Path) -> None:
    """Rewrite dolfinx's XDMF file ``path`` so that each time step is one grid holding every
    function. dolfinx writes a temporal collection per function, each grid pointing at the
    mesh grid: ParaView then reads a block per function (and one for the bare mesh), and a
    filter such as Warp By Vector sees the displacement in one block and the other fields in
    others. Here every output time becomes one grid with the mesh's topology and geometry
    (the same HDF5 datasets) and all the time's attributes, point and cell data alike, in
    the order written; the HDF5 file is not touched."""
    import xml.etree.ElementTree as ET
    ET.register_namespace("xi", XINCLUDE[1:XINCLUDE.index("}")])
    tree = ET.parse(path)
    domain = tree.getroot().find("Domain")
    grids = domain.findall("Grid")
    mesh = next(g for g in grids if g.get("GridType") == "Uniform")
    steps = {}                                  # time value -> its attributes
    for collection in (g for g in grids if g.get("GridType") == "Collection"):
        for grid in collection.findall("Grid"):
            steps.setdefault(grid.find("Time").get("Value"), []).extend(
                grid.findall("Attribute"))
    for grid in grids:
        domain.remove(grid)
    series = ET.SubElement(domain, "Grid", Name="fields", GridType="Collection",
                           CollectionType="Temporal")
    for time in sorted(steps, key=float):
        grid = ET.SubElement(series, "Grid", Name="fields", GridType="Uniform")
        grid.extend([mesh.find("Topology"), mesh.find("Geometry"),
                     ET.Element("Time", Value=time), *steps[time]])
    ET.indent(tree)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write('<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
        fh.write(ET.tostring(tree.getroot(), encoding="unicode") + "\n")
    os.replace(tmp, path)


def with_provenance(summary: dict) -> dict:
    """``summary`` with a ``provenance`` block (parallel_gut/io/provenance.py) unless it has
    one. Gathering it never costs a finished run its summary: a failure is recorded in the
    block instead (it runs on rank 0 alone, which must not raise where the others do not)."""
    if "provenance" in summary:
        return summary
    try:
        block = provenance.gather(summary)
    except Exception as err:          # noqa: BLE001 - see the docstring
        block = {"error": f"{type(err).__name__}: {err}"}
    return {**summary, "provenance": block}


class RunOutput:
    """The output directory of one run. Used as ``with RunOutput(...) as output:``, a failure
    inside the block (any exception, Ctrl-C included) removes the partial directory and
    propagates; :meth:`finish` moves a complete run into place."""

    def __init__(self, out_dir: str | Path, comm=MPI.COMM_WORLD):
        self.comm = comm
        self.final = Path(out_dir)
        self.dir = self.final.with_name(self.final.name + ".partial")
        self._writers = []       # field files: (writer, its Functions or None for VTX)
        self._xdmf_files = []    # their XDMF files, made one grid per time by finish()
        self._csv = {}           # probe tables by file name (rank 0)
        self._broken = False     # a field file's call failed: its library state is unsafe
        check_writable(self.final, comm)
        self._agreement = agreement.WriteAgreement(comm)
        error = None
        if comm.rank == 0:
            try:
                shutil.rmtree(self.dir, ignore_errors=True)
                self.dir.mkdir(parents=True)
            except OSError as err:
                error = _describe(err)
        _agree(comm, error, f"output directory {self.final} cannot be written")

    def _failed(self, what: str) -> str:
        return f"output directory {self.final}: writing {what} failed"

    # fields -----------------------------------------------------------------------------
    @contextmanager
    def _collective_write(self, what: str):
        """The block is one collective library call (a field file's open, write or close);
        after it, every rank agrees on its outcome (:mod:`parallel_gut.io.agreement`):
        OutputError on every rank if it failed on any, or on this rank alone if its part
        failed and the others are still inside the call."""
        error = None
        try:
            yield
        except (OSError, RuntimeError, ValueError) as err:   # HDF5, ADIOS2 (pybind11), I/O
            error = _describe(err)
            if self.comm.size > 1:
                error = f"rank {self.comm.rank}: {error}"
        errors = self._agreement.errors(error)
        self._broken = self._broken or bool(error) or errors is None or any(errors)
        if errors is None:
            raise OutputError(f"{self._failed(what)}: {error} (the other ranks were still "
                              f"inside the write {agreement.WAIT_S:g} s later)",
                              collective=False)
        failed = [e for e in errors if e]
        if failed:
            raise OutputError(f"{self._failed(what)}: {'; '.join(failed)}")

    def open_fields(self, mesh, files: dict, fmt: str = "xdmf") -> None:
        """Time series of Functions: ``files`` {name: Functions}, each an XDMF file (``fmt``
        'xdmf': P1 or DG0 Functions, the mesh written once) or a VTX folder ('vtx': Functions
        of one Lagrange element; parallel_gut/compat.py). ParaView opens both
        (docs/paraview.md). Collective, as is :meth:`write_fields`."""
        from dolfinx.io import XDMFFile
        from parallel_gut import compat
        for name, functions in files.items():
            if fmt == "vtx":
                with self._collective_write(name):
                    self._writers.append((compat.vtx_writer(self.comm, self.dir / name,
                                                            functions), None))
                continue
            with self._collective_write(name):
                xdmf = XDMFFile(self.comm, str(self.dir / name), "w")
                self._writers.append((xdmf, list(functions)))
                self._xdmf_files.append(self.dir / name)
            with self._collective_write(name):
                xdmf.write_mesh(mesh)

    def write_fields(self, t: float) -> None:
        """The fields of :meth:`open_fields` at time ``t`` [s] (no-op without them): one
        agreed collective call per Function (XDMF) or file (VTX)."""
        what = f"the fields at t = {t:g} s"
        for writer, functions in self._writers:
            if functions is None:
                with self._collective_write(what):
                    writer.write(t)
                continue
            for f in functions:
                with self._collective_write(what):
                    writer.write_function(f, t)

    def _close_fields(self) -> None:
        """Close the field files, one agreed collective call each; a file whose close
        failed stays first in the list."""
        while self._writers:
            with self._collective_write("the field files"):
                self._writers[0][0].close()
            self._writers.pop(0)

    # probes -----------------------------------------------------------------------------
    def open_probes(self, columns: list[str], name: str = "probes.csv") -> None:
        """Start the probe table ``name`` (rank 0 writes it). Collective, as is
        :meth:`write_probes`."""
        error = None
        if self.comm.rank == 0:
            try:
                self._csv[name] = open(self.dir / name, "w")
                self._csv[name].write(",".join(["t"] + columns) + "\n")
                self._csv[name].flush()
            except OSError as err:
                error = _describe(err)
        _agree(self.comm, error, self._failed(name))

    def write_probes(self, t: float, values, name: str = "probes.csv") -> None:
        """One row of the probe table ``name`` (NaN as ``nan``)."""
        error = None
        if name in self._csv:
            try:
                self._csv[name].write(",".join([f"{t:.6g}"] + [f"{v:.15g}" for v in values])
                                      + "\n")
                self._csv[name].flush()
            except OSError as err:
                error = _describe(err)
        _agree(self.comm, error, self._failed(f"{name} at t = {t:g} s"))

    # end --------------------------------------------------------------------------------
    def _close_tables(self) -> None:
        tables, self._csv = self._csv, {}
        for fh in tables.values():
            fh.close()

    def path(self, name: str) -> Path:
        """Where to write an extra file of this run (inside the partial directory)."""
        return self.dir / name

    def finish(self, summary: dict) -> Path:
        """Write summary.json (with its ``provenance``: :func:`with_provenance`) and move the
        directory into place; collective. The earlier ``DIR`` is moved aside first and
        removed only once the new one is in place."""
        self._close_fields()
        error, what = None, "summary.json"
        if self.comm.rank == 0:
            try:
                what = "the probe tables"
                self._close_tables()
                for path in self._xdmf_files:   # dolfinx ignores a failed save of its XML
                    what = path.name
                    one_grid_per_time(path)
                what = "summary.json"
                write_json(self.dir / "summary.json", with_provenance(summary))
            except (OSError, SyntaxError) as err:      # SyntaxError: ElementTree.ParseError
                error = _describe(err)
        what = self.comm.bcast(what, root=0)
        _agree(self.comm, error, self._failed(what))
        if self.comm.rank == 0:
            old = self.final.with_name(f".{self.final.name}.replaced-{os.getpid()}")
            try:
                if self.final.exists():
                    os.replace(self.final, old)
                os.replace(self.dir, self.final)
            except OSError as err:
                error = _describe(err)
                if old.exists() and not self.final.exists():
                    os.replace(old, self.final)        # put the earlier run back
            shutil.rmtree(old, ignore_errors=True)
        _agree(self.comm, error, f"output directory {self.final}: moving the run into place "
                                 "failed")
        self._agreement.free()
        return self.final

    def __enter__(self) -> "RunOutput":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            return False
        collective = self.comm.size == 1 or _collective(exc)
        kept = self._kept_checkpoint() if _write_failure(exc) else ""
        self.abort(collective=collective, keep=bool(kept))
        if issubclass(exc_type, OSError):
            # a write outside this class (a checkpoint, a plot) on some ranks only
            raise OutputError(f"{_describe(exc)} (the run's output {self.final} was not "
                              f"written; an earlier one there is kept){kept}",
                              collective=False) from exc
        if kept:
            raise OutputError(f"{exc}{kept}", collective=collective) from exc
        return False

    def _kept_checkpoint(self) -> str:
        """The note of the error line when the partial directory holds a complete checkpoint
        of the failed run (:func:`parallel_gut.io.checkpoint.find`: it or its ``.previous``),
        which is then kept for ``--restart``; '' when it holds none."""
        from parallel_gut.io import checkpoint
        folder = self.dir / "checkpoint"
        try:
            found, _ = checkpoint.find(folder)
            t = json.loads((found / "meta.json").read_text()).get("t")
        except (checkpoint.CheckpointError, OSError, ValueError):
            return ""
        when = f" (t = {t:g} s)" if isinstance(t, (int, float)) else ""
        return (f"; the run's last checkpoint{when} is kept in {folder}: continue with "
                f"--restart {folder}")

    def abort(self, collective: bool = True, keep: bool = False) -> None:
        """Remove the partial directory after a failure (not collective; ``keep``: leave it,
        it holds the failed run's last checkpoint). The field files are closed -- each close
        agreed on as in :meth:`finish` -- only where that is safe: the failure is every
        rank's (``collective``) and none of their library calls failed. Else they are
        abandoned (:func:`_abandon`): a rank that failed alone must not wait in the close for
        ranks that wait elsewhere for it (the command line then ends them all), and after a
        failed HDF5 write on one rank the close fails there at once and hangs on the others
        (measured: parallel_gut/io/agreement.py). Without ``collective`` this rank removes
        the partial directory itself (rank 0 may not live to do it)."""
        while collective and not self._broken and self._writers:
            try:
                self._close_fields()
            except OutputError:
                break
        for writer, _ in self._writers:
            _abandon(writer)
        self._writers = []
        try:
            self._close_tables()
        except OSError:
            pass
        if (self.comm.rank == 0 or not collective) and not keep:
            shutil.rmtree(self.dir, ignore_errors=True)


def _abandon(writer) -> None:
    """Keep a field file's writer alive until the process ends, so that it is never closed:
    its destructor would close it -- collectively, while the other ranks are elsewhere, or,
    after a failed write, by throwing from a C++ destructor (std::terminate: SIGABRT at the
    interpreter's exit instead of the run's exit status). One extra reference that nothing
    releases: not even the interpreter's teardown frees it. The operating system closes its
    file when the process ends; the file is the failed run's, in its partial directory."""
    import ctypes
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(writer))


def _write_failure(exc: BaseException) -> bool:
    """Whether an exception is a failed write: of a file (OSError), of this class's files
    (OutputError), of a checkpoint (CheckpointError, which ``save`` raises)."""
    from parallel_gut.io.checkpoint import CheckpointError
    return isinstance(exc, (OSError, OutputError, CheckpointError))


def _collective(exc: BaseException) -> bool:
    """Whether an exception is raised on every rank alike (documented as such)."""
    from parallel_gut.failures import Interrupted, NumericalFailure, Stopped
    return (getattr(exc, "collective", False) is True
            or isinstance(exc, (NumericalFailure, Interrupted, Stopped))
            or type(exc).__name__ == "StopRequested")     # io/signals.py
