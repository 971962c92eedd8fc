"""Shared test helpers. Run serially with `pytest --with-mpi` and on 2 ranks with
`mpirun -n 2 python -m pytest --with-mpi -m mpi`."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_cli(args, cwd, ranks: int = 1, timeout: int = 600):
    """Run `python -m parallel_gut ARGS` (under mpirun for ranks > 1) in a subprocess."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT))
    # Don't let a test's own MPI environment leak into a child mpirun.
    for key in list(env):
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")):
            env.pop(key)
    cmd = [sys.executable, "-m", "parallel_gut", *args]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def cli(tmp_path):
    def _run(*args, ranks=1, timeout=600):
        return run_cli(list(args), tmp_path, ranks=ranks, timeout=timeout)
    return _run
