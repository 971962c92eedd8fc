"""I/O faults on some ranks (issue 26, item 5): a field or checkpoint write that fails on one
rank of two ends every rank, keeps the checkpoint before and says so.

Each fault is injected on one rank only by tests/fault_launcher.py, into a 2-rank run of the
cheap ``ep-cable`` scene (checkpoints every 0.2 s, outputs every 0.1 s):

* a field write (``--fail-fields``): XDMF/HDF5 (dolfinx 0.5.2 and 0.9) and VTX/ADIOS2
  (dolfinx 0.9 only: run in the Debian 13 root): the failing rank's call raises at its
  start, so the other rank enters the collective write alone -- which hung such a run for
  good before parallel_gut/io/agreement.py;
* a full disk inside the library's write (``--file-size-limit``: RLIMIT_FSIZE on one rank,
  "File too large"): on dolfinx 0.5.2 / HDF5 1.10 the other rank returns from that call
  (the ranks then agree at once), on dolfinx 0.9 / HDF5 1.14 it stays inside it (the failed
  rank gives up after 30 s); before this, the run ended in SIGABRT (a C++ destructor's
  failed close at the interpreter's exit) with no error line;
* a checkpoint write (``--fail-checkpoint``): rank 1's own file (a full disk), rank 0's
  swap after the old checkpoint was moved aside; and the first checkpoint of a run continued
  in place (``--restart DIR/checkpoint --out DIR``).

Every case asserts: every rank ends (the subprocess timeout is the bound; parallel_gut/cli.py
ends the ranks of a failure not all of them saw with MPI_Abort), exit status 2 (a failed
write, parallel_gut/failures.py), exactly one ``error`` line naming the write, the rank and
the cause, no traceback; the checkpoint before the failed write is complete and a restart
from it continues to the uninterrupted run's probes (1e-8, as the 2-rank restarts of
tests/test_restart.py); an earlier complete output directory is untouched byte for byte; no
half-written checkpoint under a final name, no temporary one left.
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import SAME_PARTITION, read_probes, read_summary, run_cli
from parallel_gut import compat
from parallel_gut.io.checkpoint import layout

pytestmark = [pytest.mark.slow, pytest.mark.serial]

END_S = 0.8
#: A run with a fault ends within the agreement's wait and the command line's exit wait
#: (30 s each) plus its own run time; the subprocess timeout is the bound asserted.
TIMEOUT_S = 300


def _cable(end_s: float = END_S, fmt: str = "xdmf", fields: bool = True) -> list[str]:
    sets = [f"time.end_time_s={end_s}", "time.output_interval_s=0.1",
            "checkpoint.interval_s=0.2", f"output.fields={str(fields).lower()}",
            f"output.format={fmt}"]
    return ["ep-cable", *[a for s in sets for a in ("--set", s)]]


def _run(args, cwd, fault=()):
    return run_cli(args, cwd, ranks=2, timeout=TIMEOUT_S, fault=fault, **SAME_PARTITION)


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error")]


def _snapshot(folder: Path) -> dict:
    """{path relative to ``folder``: sha256 of its bytes} of every file under it."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _checkpoint_time(folder: Path) -> float:
    assert layout.complete(folder), sorted(p.name for p in folder.parent.iterdir())
    return json.loads((folder / "meta.json").read_text())["t"]


def _no_temporary_checkpoint(root: Path) -> None:
    left = [str(p) for p in root.rglob("*") if ".tmp-" in p.name]
    assert not left, left


def _assert_continues(resumed: Path, whole: Path, t_restart: float) -> None:
    """The resumed run started at ``t_restart`` and its probes equal the uninterrupted run's
    at the same times (1e-8 relative to the largest value)."""
    assert read_summary(resumed)["time_window_s"] == pytest.approx([t_restart, END_S])
    a, b = read_probes(whole), read_probes(resumed)
    rows = [np.flatnonzero(np.isclose(a[:, 0], t, atol=1e-9)) for t in b[:, 0]]
    assert all(len(r) == 1 for r in rows), (a[:, 0], b[:, 0])
    a = a[[r[0] for r in rows]]
    scale = max(1.0, float(np.max(np.abs(a[:, 1:]))))
    assert np.max(np.abs(b[:, 1:] - a[:, 1:])) <= 1e-8 * scale


def _resume(checkpoint: Path, cwd: Path, fmt: str = "xdmf") -> Path:
    out = cwd / "resumed"
    result = _run([*_cable(fmt=fmt), "--restart", str(checkpoint), "--out", str(out)], cwd)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """The uninterrupted 2-rank run to END_S (no field files: they do not change the probes)."""
    base = tmp_path_factory.mktemp("whole")
    result = _run([*_cable(fields=False), "--out", str(base / "whole")], base)
    assert result.returncode == 0, result.stderr[-3000:]
    return base / "whole"


def _earlier_run(out: Path) -> dict:
    out.mkdir(parents=True)
    (out / "summary.json").write_text('{"earlier": true}')
    return _snapshot(out)


# --------------------------------------------------------------------------------------------
# A field write fails on rank 1
@pytest.mark.timeout(900)
@pytest.mark.parametrize("fmt,rank", [("xdmf", 1), ("xdmf", 0), pytest.param(
    "vtx", 1, marks=pytest.mark.skipif(not compat.has_vtx(), reason="VTX (ADIOS2) needs "
                                       "dolfinx 0.9: the Debian 13 root"))])
def test_a_field_write_failing_on_one_rank_ends_every_rank(tmp_path, whole, fmt, rank):
    """One rank's write of the fields at t = 0.5 s raises at its start; the other rank is
    then inside the collective write alone, for good. Every rank ends (the failed one gives
    up waiting after 30 s and the command line aborts the other) with exit 2 and one error
    line; the run's checkpoint of t = 0.4 s is kept in DIR.partial (named in the error) and
    continues to the uninterrupted result; the earlier DIR is untouched."""
    out = tmp_path / "run"
    earlier = _earlier_run(out)
    failed = _run([*_cable(fmt=fmt), "--out", str(out)], tmp_path,
                  fault=["--fail-fields", f"0.5@{rank}"])
    assert failed.returncode == 2, failed.stderr[-3000:]
    errors = _errors(failed.stderr)
    assert len(errors) == 1, failed.stderr[-3000:]
    assert (f"writing the fields at t = 0.5 s failed: rank {rank}: RuntimeError: injected "
            f"field write failure on rank {rank}") in errors[0], errors
    kept = Path(f"{out}.partial") / "checkpoint"
    assert f"(t = 0.4 s) is kept in {kept}: continue with --restart {kept}" in errors[0]
    assert "Traceback" not in failed.stderr
    assert _snapshot(out) == earlier
    assert _checkpoint_time(kept) == pytest.approx(0.4)
    _no_temporary_checkpoint(tmp_path)
    _assert_continues(_resume(kept, tmp_path, fmt), whole, 0.4)


#: File size limits [bytes] that the field files pass after the first checkpoint (0.2 s)
#: and before the end, while a checkpoint's rank file (about 100 kB) stays below them:
#: ep-cable's fields.h5 grows to about 350 kB at 0.8 s; VTX's fields.bp and zones.bp data
#: files by about 140 kB per output (the mesh with every step), 450 kB at 0.2 s.
FIELD_FILE_LIMIT = {"xdmf": 250_000, "vtx": 650_000}


@pytest.mark.timeout(900)
@pytest.mark.parametrize("fmt,rank", [("xdmf", 1), ("xdmf", 0), pytest.param(
    "vtx", 0, marks=pytest.mark.skipif(not compat.has_vtx(), reason="VTX (ADIOS2) needs "
                                       "dolfinx 0.9: the Debian 13 root"))])
def test_a_full_disk_on_one_rank_inside_the_field_write(tmp_path, whole, fmt, rank):
    """One rank's file size limit (RLIMIT_FSIZE: "File too large", a full disk or quota as
    that rank alone sees it) passed inside the library's collective write: in HDF5 that
    rank's call raises and the other's returns (the next call would wait for good); VTX's
    BP4 aggregation writes through rank 0. Every rank ends with exit 2 and one error line
    naming the output time and the rank; the last checkpoint before it is kept and continues
    to the uninterrupted result."""
    out = tmp_path / "run"
    failed = _run([*_cable(fmt=fmt), "--out", str(out)], tmp_path,
                  fault=["--file-size-limit", f"{FIELD_FILE_LIMIT[fmt]}@{rank}"])
    assert failed.returncode == 2, failed.stderr[-3000:]
    errors = _errors(failed.stderr)
    assert len(errors) == 1, failed.stderr[-3000:]
    said = re.search(r"writing the fields at t = ([0-9.]+) s failed: rank (\d+): ", errors[0])
    assert said and int(said[2]) == rank, errors
    t_failed = float(said[1])
    t_kept = 0.2 * np.floor((t_failed - 1e-9) / 0.2)     # the last checkpoint before it
    assert t_kept >= 0.2, f"the limit is passed before the first checkpoint: {errors}"
    kept = Path(f"{out}.partial") / "checkpoint"
    assert f"(t = {t_kept:g} s) is kept in {kept}" in errors[0], errors
    assert "Traceback" not in failed.stderr
    assert _checkpoint_time(kept) == pytest.approx(t_kept)
    _no_temporary_checkpoint(tmp_path)
    _assert_continues(_resume(kept, tmp_path, fmt), whole, t_kept)


# --------------------------------------------------------------------------------------------
# A checkpoint write fails on one rank
# fault -> (what it models, where the checkpoint before is left)
CHECKPOINT_FAULTS = {
    "rank-file:2@1": ("rank 1 cannot write its own file", "checkpoint"),
    "moved:2@0": ("rank 0 fails once the old one is moved aside", "checkpoint.previous"),
}


@pytest.mark.timeout(600)
@pytest.mark.parametrize("fault", sorted(CHECKPOINT_FAULTS))
def test_a_checkpoint_write_failing_on_one_rank_keeps_the_one_before(tmp_path, whole, fault):
    """The second checkpoint (t = 0.4 s) fails on one rank: exit 2, one error line naming the
    checkpoint, the rank and the cause; the first one (t = 0.2 s) is left complete -- as
    ``checkpoint`` or, when the swap had moved it aside, ``checkpoint.previous`` -- with no
    new one under either name, and continues to the uninterrupted result."""
    out = tmp_path / "run"
    failed = _run([*_cable(), "--out", str(out)], tmp_path, fault=["--fail-checkpoint", fault])
    assert failed.returncode == 2, failed.stderr[-3000:]
    errors = _errors(failed.stderr)
    rank = fault.rpartition("@")[2]
    assert len(errors) == 1, failed.stderr[-3000:]
    assert (f"checkpoint not written (rank {rank}: [Errno 28] No space left on device "
            f"(injected at {fault.partition(':')[0]}, rank {rank}))") in errors[0], errors
    partial = Path(f"{out}.partial")
    assert f"(t = 0.2 s) is kept in {partial / 'checkpoint'}" in errors[0], errors
    assert "Traceback" not in failed.stderr
    assert not out.exists()
    left = CHECKPOINT_FAULTS[fault][1]
    assert sorted(p.name for p in partial.glob("checkpoint*")) == [left]
    assert _checkpoint_time(partial / left) == pytest.approx(0.2)
    _no_temporary_checkpoint(tmp_path)
    _assert_continues(_resume(partial / "checkpoint", tmp_path), whole, 0.2)


@pytest.mark.timeout(600)
def test_a_run_continued_in_place_keeps_its_restart_checkpoint(tmp_path, whole):
    """``--restart DIR/checkpoint --out DIR``, whose first checkpoint (t = 0.6 s) fails on
    rank 1: exit 2, one error line; DIR -- the checkpoint it continued from included -- is
    untouched byte for byte, no partial directory is left (it held no checkpoint yet), and
    DIR/checkpoint still continues to the uninterrupted result."""
    out = tmp_path / "run"
    first = _run([*_cable(end_s=0.4, fields=False), "--out", str(out)], tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    before = _snapshot(out)
    failed = _run([*_cable(), "--restart", str(out / "checkpoint"), "--out", str(out)],
                  tmp_path, fault=["--fail-checkpoint", "rank-file:1@1"])
    assert failed.returncode == 2, failed.stderr[-3000:]
    errors = _errors(failed.stderr)
    assert len(errors) == 1 and "checkpoint not written (rank 1: [Errno 28]" in errors[0], \
        failed.stderr[-3000:]
    assert "is kept in" not in errors[0]
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    _assert_continues(_resume(out / "checkpoint", tmp_path), whole, 0.4)
