"""``python -m parallel_gut ARGS`` with a fault injected into its writes (tests only).

    python tests/fault_launcher.py [--kill STAGE[:N]] [--delay SECONDS]
                                   [--fail-checkpoint STAGE[:N]@RANK] [--fail-fields T@RANK]
                                   [--file-size-limit BYTES@RANK] -- ARGS...

The production code has no switch for this: the checkpoint writer calls
``parallel_gut.io.checkpoint.writer.fault_hook`` (None in a run) at each stage of a write
(on every rank at "rank-file", on rank 0 at the others). This launcher sets that hook, or
wraps dolfinx's field writers, then runs ``parallel_gut.__main__`` as ``python -m
parallel_gut`` would (also under ``mpirun``).

* ``--kill STAGE[:N]``: SIGKILL the process at STAGE ("files", "meta", "moved", "swapped")
  of its N-th save (default 1);
* ``--delay SECONDS``: sleep at every stage, so that a kill at a random time lands inside a
  write (tests/test_restart.py uses these two for the crash-safety tests);
* ``--fail-checkpoint STAGE[:N]@RANK``: on rank RANK only, raise ``OSError(ENOSPC)`` at
  STAGE of save N, as a full disk would ("rank-file": that rank's own file);
* ``--fail-fields T@RANK``: on rank RANK only, the first field write at a time >= T [s]
  (``XDMFFile.write_function``, ``VTXWriter.write``) raises a RuntimeError as the
  library's failed call would, at its start: the other ranks enter the collective write
  alone (tests/test_io_faults.py);
* ``--file-size-limit BYTES@RANK``: on rank RANK only, RLIMIT_FSIZE = BYTES once MPI is up
  (MPI's own files are made by then): a write of that rank past BYTES in any file fails
  with EFBIG, "File too large" (Python ignores SIGXFSZ) -- a full disk or a quota as that
  rank alone sees it, inside whichever library writes.
"""
from __future__ import annotations

import argparse
import errno
import os
import resource
import runpy
import signal
import sys
import time


def make_fault_hook(kill: str = "", delay_s: float = 0.0):
    """The ``fault_hook(stage, save_number)`` that sleeps ``delay_s`` at every stage and
    SIGKILLs this process at ``kill`` ("stage" or "stage:n", the n-th save)."""
    stage, _, n = kill.partition(":")
    number = int(n or 1)

    def fault_hook(name: str, save_number: int) -> None:
        if delay_s:
            time.sleep(delay_s)
        if kill and name == stage and save_number == number:
            os.kill(os.getpid(), signal.SIGKILL)
    return fault_hook


def make_failing_hook(spec: str):
    """The ``fault_hook`` that raises ``OSError(ENOSPC)`` on one rank at one stage of one
    save: ``spec`` "stage[:n]@rank"."""
    where, _, rank = spec.partition("@")
    stage, _, n = where.partition(":")
    number = int(n or 1)

    def fault_hook(name: str, save_number: int) -> None:
        from mpi4py import MPI
        if name == stage and save_number == number and MPI.COMM_WORLD.rank == int(rank):
            raise OSError(errno.ENOSPC, f"No space left on device (injected at {name}, "
                                        f"rank {rank})")
    return fault_hook


def fail_field_writes(spec: str) -> None:
    """Make the first field write at a time >= T on rank RANK raise (``spec`` "T@RANK"),
    before the library call: dolfinx's XDMFFile.write_function and, where dolfinx has it,
    VTXWriter.write."""
    import dolfinx.io
    from mpi4py import MPI
    when, _, rank = spec.partition("@")
    if MPI.COMM_WORLD.rank != int(rank):
        return
    fired = []

    def failing(real, time_of):
        def write(self, *args, **kwargs):
            t = time_of(*args, **kwargs)
            if not fired and t >= float(when) - 1e-12:
                fired.append(t)
                raise RuntimeError(f"injected field write failure on rank {rank} at t = {t:g}")
            return real(self, *args, **kwargs)
        return write

    xdmf = dolfinx.io.XDMFFile
    xdmf.write_function = failing(xdmf.write_function, lambda u, t=0.0, *_, **__: t)
    if hasattr(dolfinx.io, "VTXWriter"):
        vtx = dolfinx.io.VTXWriter
        vtx.write = failing(vtx.write, lambda t: t)


def limit_file_size(spec: str) -> None:
    """RLIMIT_FSIZE on one rank (``spec`` "BYTES@RANK")."""
    from mpi4py import MPI
    size, _, rank = spec.partition("@")
    if MPI.COMM_WORLD.rank == int(rank):
        resource.setrlimit(resource.RLIMIT_FSIZE, (int(size), int(size)))


def main() -> None:
    argv = sys.argv[1:]
    split = argv.index("--") if "--" in argv else len(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kill", default="", help="STAGE[:N]: SIGKILL at STAGE of save N")
    parser.add_argument("--delay", type=float, default=0.0, help="sleep at every stage [s]")
    parser.add_argument("--fail-checkpoint", default="",
                        help="STAGE[:N]@RANK: OSError(ENOSPC) on RANK at STAGE of save N")
    parser.add_argument("--fail-fields", default="",
                        help="T@RANK: the first field write at t >= T fails on RANK")
    parser.add_argument("--file-size-limit", default="",
                        help="BYTES@RANK: RLIMIT_FSIZE on RANK")
    options = parser.parse_args(argv[:split])
    from parallel_gut.io.checkpoint import writer
    writer.fault_hook = (make_failing_hook(options.fail_checkpoint) if options.fail_checkpoint
                         else make_fault_hook(options.kill, options.delay))
    if options.fail_fields:
        fail_field_writes(options.fail_fields)
    if options.file_size_limit:
        limit_file_size(options.file_size_limit)
    sys.argv = [sys.argv[0], *argv[split + 1:]]
    runpy.run_module("parallel_gut", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
