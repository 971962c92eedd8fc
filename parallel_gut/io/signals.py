"""Stopping a run by signal: SIGTERM, SIGINT or SIGUSR1 end it cleanly in whichever phase it is.

:func:`handled` installs handlers that only note the signal on the rank that got it (no I/O,
no MPI: a handler may run in the middle of anything) -- for the whole ``run`` command (the
command line enters it on its first line, before PETSc and MPI are even imported) and for
:func:`parallel_gut.simulation.run` called on its own. Blocks nest: an inner one keeps what
the outer one noted. The run asks at its stop checks -- collective, one ``allreduce`` (MAX)
of the flag -- so every rank agrees to stop at the same check whichever rank the signal
reached, and none waits for another that went on:

* before there is a state worth keeping -- at the start, after meshing, between the models
  of the set-up (each one's forms compiled) -- :func:`check` raises
  :class:`parallel_gut.failures.Stopped`: nothing is written, the same command reruns it;
* in the warm-up and the window -- after each chunk of EP steps, coupled step, output --
  :func:`stop_requested` says True and the run checkpoints (:class:`StopRequested`, then
  :class:`parallel_gut.failures.Interrupted`).

A signal that lands inside a long call that does not return to Python (gmsh's meshing, a
form's C compilation, a solve) is acted on when the call returns: Python runs the handler
then, and the next check stops. Once a stop has been agreed, or a rank got its first signal,
a second signal aborts that rank at once (the signal's default action: the kernel ends the
process even inside a solve or a write); the checkpoint written before stays readable
because :mod:`parallel_gut.io.checkpoint` writes to a temporary name and renames.
``mpirun`` sees the dead rank and ends the others.

The processes a run starts -- the C compiler of the forms on a first run -- never get the
stop signals (they inherit the main thread's blocked mask, :func:`handled`): Ctrl-C at a
terminal, ``mpirun``'s forwarding of SIGUSR1 and SLURM signal the whole process group or job
step, and would otherwise kill the compiler and so fail the run.

Other libraries' handlers: PETSc's (PetscPushSignalHandler) are not installed -- petsc4py's
initialisation leaves SIGTERM, SIGINT and SIGUSR1 at their defaults (checked with sigaction
on PETSc 3.18, 1 and 2 ranks, and 3.22), as does Open MPI in its ranks. gmsh takes SIGINT:
4.8 sets it to the default action when its module is first imported and puts back the
handler of that time in ``finalize``; 4.11 and later do it in ``initialize`` unless
``interruptible=False`` (4.13.1 never puts it back). So :mod:`parallel_gut.mesh.gmsh_build`
imports and runs gmsh through :func:`parallel_gut.compat.gmsh_initialize` and calls
:func:`reassert` after each step.

Who sends what (OpenMPI 4.1, SLURM): ``mpirun`` kills its ranks on SIGTERM and SIGINT
itself but forwards SIGUSR1/SIGUSR2 to them; SLURM sends SIGTERM to every task at the time
limit (then SIGKILL after ``KillWait``) and ``--signal=USR1@T`` without ``B:`` signals the
tasks T seconds before. So: SIGUSR1 to ``mpirun``, or SIGTERM/SIGUSR1 to the ranks.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

from parallel_gut.failures import Stopped

#: the signals that ask a run to stop
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)

_received = 0      # number of the first stop signal this rank got, 0: none
_agreed = 0        # the signal all ranks agreed to stop on (largest number), 0: none
_depth = 0         # how many handled() blocks are open (the outermost installs)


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


def reassert() -> None:
    """Put the handlers back as they should be now (inside :func:`handled`: noting before the
    first signal, the default action after it), after a library replaced one (gmsh takes
    SIGINT). Nothing outside a block, or outside the main thread."""
    if not _depth or threading.current_thread() is not threading.main_thread():
        return
    if _received or _agreed:
        _arm_abort()
    else:
        for sig in SIGNALS:
            signal.signal(sig, _note)


def stop_requested(comm=None) -> bool:
    """Whether any rank got a stop signal; collective over ``comm`` (default COMM_WORLD:
    every rank gets the same answer). A True answer arms the abort on every rank: the next
    signal ends the process."""
    global _agreed
    from mpi4py import MPI   # here: the command line enters handled() before MPI starts
    comm = MPI.COMM_WORLD if comm is None else comm
    agreed = comm.allreduce(_received, op=MPI.MAX)
    if agreed and not _agreed:
        _agreed = agreed
        if _depth:
            _arm_abort()
    return bool(agreed)


def check(phase: str, comm=None) -> None:
    """A stop check where the run has no state worth keeping yet (collective): raises
    :class:`parallel_gut.failures.Stopped` naming ``phase`` -- the phase the progress lines
    last announced, so the one the signal came in -- when the ranks agreed to stop."""
    if stop_requested(comm):
        raise Stopped(phase, stop_signal())


def stop_signal() -> str | None:
    """Name of the signal the ranks agreed to stop on (None before a stop was agreed)."""
    return signal.Signals(_agreed).name if _agreed else None


def _start_receiver() -> threading.Event:
    """Start the one thread the stop signals are delivered to (the caller, the main thread,
    has blocked them); setting the returned event ends it. Python runs the handlers in the
    main thread all the same."""
    ready, done = threading.Event(), threading.Event()

    def receive():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
        ready.set()
        done.wait()

    threading.Thread(target=receive, name="stop-signal receiver", daemon=True).start()
    ready.wait()
    return done


@contextmanager
def handled():
    """Stop signals only set a flag inside the block; the previous handlers afterwards. The
    outermost block installs and clears the flags; an inner one changes nothing. Outside
    the main thread (where Python cannot install handlers) nothing changes.

    Inside the block the main thread blocks the stop signals, and every thread and process
    it starts inherits that -- above all the C compiler of the forms: a signal sent to the
    whole process group or job step (Ctrl-C at a terminal, ``mpirun`` forwarding SIGUSR1,
    SLURM signalling every process of the step) would otherwise kill the compiler, and the
    run with it ("Failed just-in-time compilation"). They reach the process through one
    thread of its own that leaves them unblocked (:func:`_start_receiver`)."""
    global _received, _agreed, _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth:
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
        return
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    _received = _agreed = 0
    _depth = 1
    reassert()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    receiver = _start_receiver()
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        receiver.set()
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        _received = _agreed = 0
        _depth = 0
