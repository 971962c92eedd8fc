"""Wall time per phase: the one timing mechanism of the package.

A :class:`Timer` accumulates wall time and call counts per named phase, and every phase is
also a PETSc log event of the same name, so ``-log_view`` and ``summary.json`` list the same
phases (nested phases are inclusive in both). Components take a timer (the simulation passes
its own, so that one report covers the run) or make their own; ``report`` is collective and
gives the maximum over ranks.
"""
from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

_EVENTS: dict[str, PETSc.Log.Event] = {}


def _event(name: str) -> PETSc.Log.Event:
    if name not in _EVENTS:
        _EVENTS[name] = PETSc.Log.Event(name)
    return _EVENTS[name]


class Timer:
    """Named phases of one run (or one component): wall time, calls, the last call's time."""

    def __init__(self, comm=MPI.COMM_WORLD):
        self.comm = comm
        self.totals: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.last: dict[str, float] = {}
        self.start = time.perf_counter()

    @contextmanager
    def phase(self, name: str):
        """Time the block as phase ``name`` (and as the PETSc event ``name``)."""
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
        """{phase: {"wall_s": max over ranks, "calls": n}} plus the total; collective."""
        names = sorted(self.comm.allreduce(set(self.totals), op=MPI.BOR)
                       if self.comm.size > 1 else self.totals)
        local = np.array([self.totals.get(n, 0.0) for n in names] + [self.elapsed()])
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.MAX)
        report = {n: {"wall_s": float(out[i]), "calls": self.counts.get(n, 0)}
                  for i, n in enumerate(names)}
        report["total"] = {"wall_s": float(out[-1]), "calls": 1}
        return report

