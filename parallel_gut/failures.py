"""How a run ends when it does not end normally, and the exit status each way gets.

=====  =====================================================================================
 0     the run reached its end time
 2     bad input (config, scene, mesh, checkpoint, output directory): one ``error:`` line,
       nothing written
 3     numerical failure, stopped cleanly (:class:`NumericalFailure`): the message names the
       step, the time and the quantity; the output directory holds a checkpoint of the last
       good state and a summary with ``"failed"``; a mechanics step that gave up after its
       cut-backs is the :class:`MechanicsDivergence` kind of it
 75    interrupted by a signal (EX_TEMPFAIL: try again). In the warm-up or the window
       (:class:`Interrupted`): a checkpoint and a summary with ``"interrupted": true`` were
       written; ``--restart DIR/checkpoint`` continues. Before them -- start-up, meshing,
       setting up (:class:`Stopped`) -- there was nothing worth keeping: nothing was written
       and the same command starts the run again
 1     anything else (a bug): every rank ends, the message is printed
=====  =====================================================================================
"""
from __future__ import annotations

EXIT_OK = 0
EXIT_BUG = 1
EXIT_INPUT = 2
EXIT_NUMERICAL = 3
EXIT_INTERRUPTED = 75


class NumericalFailure(RuntimeError):
    """The solution stopped being a solution: a non-finite field, a solver that gave up
    after its cut-backs, an explicit step that cannot be stable. Collective: raised on every
    rank alike (the checks that raise it reduce over ranks first)."""

    def __init__(self, message: str, *, step: str, time_s: float, quantity: str):
        super().__init__(message)
        self.step, self.time_s, self.quantity = step, float(time_s), quantity

    def as_dict(self) -> dict:
        return {"message": str(self), "step": self.step, "time_s": self.time_s,
                "quantity": self.quantity}


class MechanicsDivergence(NumericalFailure):
    """A mechanics step failed after the allowed cut-backs: a :class:`NumericalFailure` of
    the step ``mechanics``; the time is the caller's (:func:`parallel_gut.guards.solve_mechanics`
    sets it), the quantity the last SNES reason. Here, not beside the solver
    (mechanics/problem.py raises it), so that whoever drives a solve -- the run's guards, the
    hernia ring's closing ramp -- catches it without importing the mechanics."""

    def __init__(self, message: str, *, reason: str = "", time_s: float = float("nan")):
        super().__init__(message, step="mechanics", time_s=time_s,
                         quantity=f"Newton convergence ({reason})" if reason
                         else "Newton convergence")


class Interrupted(Exception):
    """A stop signal arrived; the run finished its step, checkpointed and stopped, in
    ``phase`` ("warm-up" or "window")."""

    def __init__(self, time_s: float, checkpoint: str, summary: dict | None = None,
                 phase: str = "window"):
        super().__init__(f"interrupted at t = {time_s:g} s")
        self.time_s, self.checkpoint, self.summary = float(time_s), checkpoint, summary
        self.phase = phase

    def line(self) -> str:
        """The one line the command line prints (stderr): the signal, where, and how to
        continue."""
        return (f"interrupted: signal {(self.summary or {}).get('signal')} during "
                f"{self.phase} at t = {self.time_s:g} s; continue with: --restart "
                f"{self.checkpoint} --out DIR")


class Stopped(Exception):
    """A stop signal arrived before the run had a state worth keeping: every rank stopped at
    the same check after (or inside) ``phase`` -- "start-up", "meshing", "setting up" --, no
    output directory was made (an earlier complete one is untouched; the mesh cache and the
    compiled forms, caches, are kept as far as they got), and the same command starts the
    run again. ``signal``: the name of the signal the ranks agreed on."""

    def __init__(self, phase: str, signal: str):
        super().__init__(f"signal {signal} during {phase}")
        self.phase, self.signal = phase, signal

    def line(self) -> str:
        """The one line the command line prints (stderr)."""
        return f"stopped: {self}; nothing to keep, rerun the same command"
