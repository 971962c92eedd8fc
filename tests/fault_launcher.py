"""``python -m parallel_gut ARGS`` with a fault injected into its checkpoint writes (tests only).

    python tests/fault_launcher.py [--kill STAGE[:N]] [--delay SECONDS] -- ARGS...

The production code has no switch for this: the writer calls
``parallel_gut.io.checkpoint.writer.fault_hook`` (None in a run) on rank 0 at each stage of a
write. This launcher sets that hook, then runs ``parallel_gut.__main__`` as
``python -m parallel_gut`` would (also under ``mpirun``). ``--kill STAGE[:N]``: SIGKILL the
process at STAGE ("files", "meta", "moved", "swapped") of its N-th save (default 1);
``--delay SECONDS``: sleep at every stage, so that a kill at a random time lands inside a
write. tests/test_restart.py uses it for the crash-safety tests.
"""
from __future__ import annotations

import argparse
import os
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


def main() -> None:
    argv = sys.argv[1:]
    split = argv.index("--") if "--" in argv else len(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kill", default="", help="STAGE[:N]: SIGKILL at STAGE of save N")
    parser.add_argument("--delay", type=float, default=0.0, help="sleep at every stage [s]")
    options = parser.parse_args(argv[:split])
    from parallel_gut.io.checkpoint import writer
    writer.fault_hook = make_fault_hook(options.kill, options.delay)
    sys.argv = [sys.argv[0], *argv[split + 1:]]
    runpy.run_module("parallel_gut", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
