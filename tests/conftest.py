"""Shared test helpers, fixtures and the test tiers.

Tiers (markers declared in pyproject.toml, ``[tool.pytest.ini_options]``):

* the serial pass, ``pytest --with-mpi tests``: every test on one rank;
* the 2-rank pass, ``mpirun -n 2 python -m pytest --with-mpi -m mpi tests``: the tests marked
  ``mpi`` again, on every rank of the session (they are collective over COMM_WORLD);
  ``mpi(min_size=2)`` ones run only there;
* ``serial``: tests that start processes of their own (a CLI run under ``mpirun``, a job
  template, a script) and so must run once, from a one-rank session: skipped, with the
  reason, in an MPI session of more than one rank (:func:`pytest_collection_modifyitems`);
* ``slow``: the long ones (a scene solved, several CLI runs, runs that start ``mpirun``),
  chosen from measured durations: left out of ``make test-quick``, which runs
  ``-m "not slow"`` serially, then ``-m "mpi and not slow"`` on 2 ranks.

A per-test timeout (pytest-timeout) is set in pyproject.toml; the known long tests carry a
longer ``@pytest.mark.timeout``. A shared temporary folder under MPI is pytest-mpi's
``mpi_tmp_path`` (rank 0's ``tmp_path``, broadcast).

Helpers for the tests that run the program in a subprocess: :func:`child_env`,
:func:`under_mpirun`, :func:`run_cli` (and the ``cli`` fixture: run_cli in ``tmp_path``),
:func:`run_and_signal` (a run sent a signal when its output says so),
and for reading a run's output folder: :func:`read_probes`, :func:`read_summary`.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

#: prefixes of the variables a test's own MPI session sets: passed on, they would make a child
#: ``mpirun`` (or a child singleton) think it is part of the test's job
MPI_SESSION_PREFIXES = ("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")
#: one SCOTCH thread: the mesh partition, and so the round-off of a multi-rank run, is then
#: the same from run to run (tests that compare two runs' numbers to 1e-10 need it)
SAME_PARTITION = {"SCOTCH_PTHREAD_NUMBER": "1"}


def pytest_collection_modifyitems(config, items):
    """A ``serial`` test starts processes of its own: inside an MPI session of more than one
    rank it would do so once per rank, so it is skipped there (it runs in the serial pass)."""
    from mpi4py import MPI
    if MPI.COMM_WORLD.size == 1:
        return
    skip = pytest.mark.skip(reason="serial: starts its own processes (mpirun, a CLI run, a "
                                   "job script); runs in the serial pass")
    for item in items:
        if item.get_closest_marker("serial") is not None:
            item.add_marker(skip)


def child_env(*, drop: tuple[str, ...] = (), **extra) -> dict:
    """The environment of a child process of a test: this one's, with root allowed to run
    ``mpirun``, this checkout's package first on PYTHONPATH and ``extra`` set, without the
    variables of the test's own MPI session (nor any starting with a prefix in ``drop``)."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT), **extra)
    for key in list(env):
        if key.startswith(MPI_SESSION_PREFIXES + tuple(drop)):
            env.pop(key)
    return env


def under_mpirun(cmd: list[str], ranks: int) -> list[str]:
    """``cmd`` as is for one rank, else under ``mpirun -n RANKS`` (oversubscribed beyond 2:
    the machines this runs on may have 2 cores)."""
    if ranks == 1:
        return cmd
    return ["mpirun", "-n", str(ranks), *(["--oversubscribe"] if ranks > 2 else []), *cmd]


#: runs parallel_gut with a fault injected into its checkpoint writes (--kill, --delay)
FAULT_LAUNCHER = ROOT / "tests" / "fault_launcher.py"


def cli_command(args, ranks: int = 1, fault=()) -> list[str]:
    """``python -m parallel_gut ARGS`` on ``ranks`` ranks; with ``fault`` (options of
    tests/fault_launcher.py, e.g. ``["--kill", "moved:2"]``) through the fault launcher."""
    program = ([sys.executable, str(FAULT_LAUNCHER), *fault, "--"] if fault
               else [sys.executable, "-m", "parallel_gut"])
    return under_mpirun([*program, *args], ranks)


def run_cli(args, cwd, ranks: int = 1, timeout: int = 600, fault=(), **env):
    """Run ``python -m parallel_gut ARGS`` (under mpirun for ranks > 1; ``fault``: see
    :func:`cli_command`) in a subprocess in ``cwd``, with :func:`child_env` (``env``: extra
    variables); output captured as text."""
    return subprocess.run(cli_command(list(args), ranks, fault), cwd=cwd,
                          env=child_env(**env), capture_output=True, text=True,
                          timeout=timeout)


def rank_process(launcher_pid: int, rank: int) -> int:
    """The pid of rank ``rank`` of the ``mpirun`` whose pid is ``launcher_pid``: its child
    whose environment says ``OMPI_COMM_WORLD_RANK=rank`` (Open MPI 4.1's mpirun starts the
    local ranks itself)."""
    wanted = f"OMPI_COMM_WORLD_RANK={rank}".encode()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            if parent == launcher_pid and \
                    wanted in (stat.parent / "environ").read_bytes().split(b"\0"):
                return int(stat.parent.name)
        except (OSError, ValueError, IndexError):   # a process that ended meanwhile
            continue
    raise LookupError(f"no rank {rank} among the children of mpirun {launcher_pid}")


def run_and_signal(args, cwd, sig, *, when, ranks: int = 1, to: int | None = None,
                   second_after: float | None = None, timeout: float = 300, **env):
    """Start ``python -m parallel_gut ARGS`` in ``cwd`` (under mpirun for ranks > 1, with
    :func:`child_env` and ``env``), and once ``when(stdout, stderr)`` -- the texts so far,
    looked at every 20 ms -- is true send ``sig``: to the started process (mpirun, or the
    single rank), or with ``to=R`` to rank R's process only; optionally the same signal again
    ``second_after`` seconds later. Returns (exit status, stdout, stderr, seconds from the
    first signal to the exit)."""
    out, err = Path(cwd, "stdout.txt"), Path(cwd, "stderr.txt")
    with open(out, "w") as fo, open(err, "w") as fe:
        proc = subprocess.Popen(cli_command(list(args), ranks), cwd=cwd, env=child_env(**env),
                                stdout=fo, stderr=fe, text=True)
    start = time.monotonic()
    try:
        while not when(out.read_text(), err.read_text()):
            if proc.poll() is not None or time.monotonic() - start > timeout:
                raise AssertionError(f"run ended or hung before the signal:\n{err.read_text()}")
            time.sleep(0.02)
        target = proc.pid if to is None or ranks == 1 else rank_process(proc.pid, to)
        sent = time.monotonic()
        os.kill(target, sig)
        if second_after is not None:
            time.sleep(second_after)
            os.kill(target, sig)
        status = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return status, out.read_text(), err.read_text(), time.monotonic() - sent


@pytest.fixture
def cli(tmp_path):
    """:func:`run_cli` in the test's ``tmp_path``: ``cli(*args, ranks=1, timeout=600)``."""
    def run_in_tmp_path(*args, ranks=1, timeout=600):
        return run_cli(list(args), tmp_path, ranks=ranks, timeout=timeout)
    return run_in_tmp_path


def read_probes(folder) -> np.ndarray:
    """A run's probes.csv as rows (t, values...), at least 2-D, the header left out."""
    return np.loadtxt(Path(folder, "probes.csv"), delimiter=",", skiprows=1, ndmin=2)


def read_summary(folder) -> dict:
    """A run's summary.json."""
    return json.loads(Path(folder, "summary.json").read_text())
