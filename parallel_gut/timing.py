"""Wall time per phase: the one timing mechanism of the package.

A :class:`Timer` accumulates wall time and call counts per named phase, and every phase is
also a PETSc log event of the same name, so ``-log_view`` and ``summary.json`` list the same
phases (nested phases are inclusive in both). Components take a timer (the simulation passes
its own, so that one report covers the run) or make their own; ``report`` is collective and
gives the maximum over ranks.

PETSc log stages. The top-level phases of a run open a PETSc log stage (:data:`STAGE_OF_PHASE`):
``setup`` (mesh, models, restart), ``warmup`` (the EP alone), and the coupled window split
into ``coupled.ep``, ``coupled.mechanics`` and ``coupled.output`` (records and checkpoints).
``-log_view`` prints one table per stage, and :meth:`Timer.report` breaks every phase down
by the same stages (``"stages"``), from PETSc's log. A stage per kind of work is what tells
PETSc's own events apart: the EP's TS and the mechanics' SNES both call ``KSPSolve``, and
only the stage says whose solve it was.

PETSc's own events of the solvers (:data:`PETSC_EVENTS`: ``SNESSolve``, ``KSPSolve``,
``PCSetUp``, ``PCApply``, ...) are reported next to the phases under their PETSc names, with
their per-stage times and counts (``"source": "petsc"``); e.g. the mechanics' linear solves
are ``phases["KSPSolve"]["stages"]["coupled.mechanics"]``. The Timer turns PETSc's logging
on (``PetscLogDefaultBegin``, what ``-log_view`` does too; it costs well under a microsecond
per event) and reports only what happened since it was made.
"""
from __future__ import annotations

import time
from contextlib import contextmanager, nullcontext

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

#: The PETSc log stage a top-level phase runs in (a phase inside another stage stays there).
STAGE_OF_PHASE = {"geometry": "setup", "setup": "setup", "restart": "setup",
                  "warmup": "warmup",
                  "ep": "coupled.ep", "mechanics": "coupled.mechanics",
                  "output": "coupled.output", "checkpoint": "coupled.output"}
#: The stages in the order of a run; PETSc's default stage is ``Main Stage`` (id 0).
STAGES = ("setup", "warmup", "coupled.ep", "coupled.mechanics", "coupled.output")
MAIN_STAGE = "Main Stage"
#: PETSc's own events reported in ``report()`` (the Newton-Krylov solves of the mechanics,
#: the EP's time steps, the contact tangent's matrix additions)
PETSC_EVENTS = ("SNESSolve", "SNESFunctionEval", "SNESJacobianEval", "KSPSolve", "PCSetUp",
                "PCApply", "MatAXPY", "TSStep")

_EVENTS: dict[str, PETSc.Log.Event] = {}
_STAGES: dict[str, PETSc.Log.Stage] = {}
_LOGGING = []


def _event(name: str) -> PETSc.Log.Event:
    if name not in _EVENTS:
        _EVENTS[name] = PETSc.Log.Event(name)   # PETSc's own event if the name exists
    return _EVENTS[name]


def _start_logging() -> None:
    """PETSc's default log (the one ``-log_view`` prints) on, and the stages registered in
    one order on every rank; once per process."""
    if not _LOGGING:
        PETSc.Log.begin()
        for name in STAGES:
            _STAGES[name] = PETSc.Log.Stage(name)
        _LOGGING.append(True)


def _stage_ids() -> dict[str, int]:
    return {MAIN_STAGE: 0, **{name: int(_STAGES[name].id) for name in STAGES}}


def _perf(name: str) -> np.ndarray:
    """(stages, 4): count, time [s], messages, message bytes of PETSc event ``name`` on this
    rank, per stage of :func:`_stage_ids`."""
    event = _event(name)
    out = np.zeros((len(_stage_ids()), 4))
    for i, stage in enumerate(_stage_ids().values()):
        try:
            info = event.getPerfInfo(stage)
        except PETSc.Error:        # an event PETSc has no record of in this stage
            continue
        out[i] = (info["count"], info["time"], info["numMessages"], info["messageLength"])
    return out


class Timer:
    """Named phases of one run (or one component): wall time, calls, the last call's time."""

    def __init__(self, comm=MPI.COMM_WORLD):
        _start_logging()
        self.comm = comm
        self.totals: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.last: dict[str, float] = {}
        self.stage_totals: dict[str, float] = {}
        self.stage_counts: dict[str, int] = {}
        self._stage: str | None = None          # the stage a phase of this timer opened
        # PETSc's log is per process: what happened before this timer is subtracted
        self._baseline = {name: _perf(name) for name in PETSC_EVENTS}
        self.start = time.perf_counter()

    @contextmanager
    def stage(self, name: str):
        """Run the block in PETSc log stage ``name`` (one of :data:`STAGES`)."""
        stage = _STAGES[name]
        stage.push()
        self._stage = name
        t0 = time.perf_counter()
        try:
            yield
        finally:
            wall = time.perf_counter() - t0
            self._stage = None
            stage.pop()
            self.stage_totals[name] = self.stage_totals.get(name, 0.0) + wall
            self.stage_counts[name] = self.stage_counts.get(name, 0) + 1

    @contextmanager
    def phase(self, name: str):
        """Time the block as phase ``name`` (and as the PETSc event ``name``); a top-level
        phase of :data:`STAGE_OF_PHASE` runs in its PETSc log stage."""
        if name not in self.totals and name not in self._baseline:
            self._baseline[name] = _perf(name)
        stage = STAGE_OF_PHASE.get(name) if self._stage is None else None
        with self.stage(stage) if stage else nullcontext():
            event = _event(name)
            event.begin()
            t0 = time.perf_counter()
            try:
                yield
            finally:
                wall = time.perf_counter() - t0
                event.end()
                self.totals[name] = self.totals.get(name, 0.0) + wall
                self.counts[name] = self.counts.get(name, 0) + 1
                self.last[name] = wall

    __call__ = phase

    def add(self, name: str, wall: float) -> None:
        """Account ``wall`` seconds measured elsewhere to ``name`` (no PETSc event)."""
        self.totals[name] = self.totals.get(name, 0.0) + wall
        self.counts[name] = self.counts.get(name, 0) + 1
        self.last[name] = wall

    def total(self, name: str) -> float:
        return self.totals.get(name, 0.0)

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def report(self) -> dict:
        """Collective. ``{phase: {"wall_s": max over ranks, "calls": n, "stages": {stage:
        {"wall_s", "calls"}}}}`` for this timer's phases, the same for PETSc's events of
        :data:`PETSC_EVENTS` that ran (plus ``"source": "petsc"``, ``"messages"`` and
        ``"message_bytes"`` summed over ranks), and ``"total"`` with the wall time of each
        stage this timer opened."""
        names = sorted(self.comm.allreduce(set(self.totals), op=MPI.BOR)
                       if self.comm.size > 1 else self.totals)
        local = np.array([self.totals.get(n, 0.0) for n in names] + [self.elapsed()])
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.MAX)
        report = {n: {"wall_s": float(out[i]), "calls": self.counts.get(n, 0)}
                  for i, n in enumerate(names)}
        # PETSc's log per stage: the phases of this timer (own events) and PETSc's own
        logged = names + [n for n in PETSC_EVENTS if n not in names]
        perf = np.array([_perf(n) - self._baseline.get(n, 0.0) for n in logged])
        worst, summed = np.empty_like(perf), np.empty_like(perf)
        self.comm.Allreduce(perf, worst, op=MPI.MAX)
        self.comm.Allreduce(perf, summed, op=MPI.SUM)
        whole = perf.sum(axis=1)                  # over the stages, then max over ranks
        worst_whole = np.empty_like(whole)
        self.comm.Allreduce(whole, worst_whole, op=MPI.MAX)
        stages = list(_stage_ids())
        for i, n in enumerate(logged):
            per_stage = {stages[k]: {"wall_s": float(worst[i, k, 1]),
                                     "calls": int(round(worst[i, k, 0]))}
                         for k in range(len(stages)) if worst[i, k, 0] > 0}
            if n in report:
                report[n]["stages"] = per_stage
            elif per_stage:
                report[n] = {"wall_s": float(worst_whole[i, 1]),
                             "calls": int(round(worst_whole[i, 0])),
                             "stages": per_stage, "source": "petsc",
                             "messages": int(round(summed[i, :, 2].sum())),
                             "message_bytes": float(summed[i, :, 3].sum())}
        walls = np.array([self.stage_totals.get(s, 0.0) for s in STAGES])
        stage_walls = np.empty_like(walls)
        self.comm.Allreduce(walls, stage_walls, op=MPI.MAX)
        report["total"] = {"wall_s": float(out[-1]), "calls": 1,
                           "stages": {s: {"wall_s": float(stage_walls[k]),
                                          "calls": self.stage_counts.get(s, 0)}
                                      for k, s in enumerate(STAGES) if self.stage_counts.get(s)}}
        return report
