"""Stopping a run by signal: SIGTERM, SIGINT or SIGUSR1 end it cleanly at a step boundary.

:func:`handled` installs, for the duration of :func:`parallel_gut.simulation.run`, handlers
that only note the signal on the rank that got it (no I/O, no MPI: a handler may run in the
middle of anything). The run asks :func:`stop_requested` -- collective, one ``allreduce``
(MAX) of the flag -- at its step boundaries, so every rank agrees to stop after the same
step whichever rank the signal reached, and none waits for another that went on. Once a stop
has been agreed, or a rank got its first signal, a second signal aborts that rank at once
(the signal's default action: the kernel ends the process even inside a solve or a write);
the checkpoint written before stays readable because :mod:`parallel_gut.io.checkpoint`
writes to a temporary name and renames. ``mpirun`` sees the dead rank and ends the others.

Who sends what (OpenMPI 4.1, SLURM): ``mpirun`` kills its ranks on SIGTERM itself but
forwards SIGUSR1/SIGUSR2 to them; SLURM sends SIGTERM to every task at the time limit (then
SIGKILL after ``KillWait``) and ``--signal=USR1@T`` without ``B:`` signals the tasks T
seconds before. So: SIGUSR1 to ``mpirun``, or SIGTERM/SIGUSR1 to the ranks.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

from mpi4py import MPI

#: the signals that ask a run to stop
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)

_received = 0      # number of the first stop signal this rank got, 0: none
_agreed = 0        # the signal all ranks agreed to stop on (largest number), 0: none


class StopRequested(Exception):
    """Raised inside the run when the ranks agreed to stop; ``t`` is the time reached (the
    state is complete there: the run turns this into :class:`parallel_gut.failures.Interrupted`
    after writing its checkpoint)."""

    def __init__(self, t: float):
        super().__init__(f"stop requested at t = {t:g} s")
        self.t = float(t)


def _arm_abort() -> None:
    """From now on a stop signal ends this process at once (default action)."""
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_DFL)


def _note(signum, frame) -> None:
    global _received
    _received = signum
    _arm_abort()       # the next one aborts


def stop_requested(comm=MPI.COMM_WORLD) -> bool:
    """Whether any rank got a stop signal; collective (every rank gets the same answer).
    A True answer arms the abort on every rank: the next signal ends the process."""
    global _agreed
    agreed = comm.allreduce(_received, op=MPI.MAX)
    if agreed and not _agreed:
        _agreed = agreed
        if _installed:
            _arm_abort()
    return bool(agreed)


def stop_signal() -> str | None:
    """Name of the signal the ranks agreed to stop on (None before a stop was agreed)."""
    return signal.Signals(_agreed).name if _agreed else None


_installed = False


@contextmanager
def handled():
    """Stop signals only set a flag inside the block; the previous handlers afterwards.
    Outside the main thread (where Python cannot install handlers) nothing changes."""
    global _received, _agreed, _installed
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    _received = _agreed = 0
    _installed = True
    for sig in SIGNALS:
        signal.signal(sig, _note)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        _received = _agreed = 0
        _installed = False
