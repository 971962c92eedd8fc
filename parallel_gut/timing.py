"""Wall time per phase of a run, for summary.json and the benchmarks."""
from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
from mpi4py import MPI


class PhaseTimer:
    """Accumulates wall time per named phase; ``report`` gives the max over ranks."""

    def __init__(self, comm=MPI.COMM_WORLD):
        self.comm = comm
        self.totals: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.start = time.perf_counter()

    @contextmanager
    def __call__(self, phase: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[phase] = self.totals.get(phase, 0.0) + time.perf_counter() - t0
            self.counts[phase] = self.counts.get(phase, 0) + 1

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def report(self) -> dict:
        """{phase: {"wall_s": max over ranks, "calls": n}} plus the total; collective."""
        names = sorted(self.totals)
        local = np.array([self.totals[n] for n in names] + [self.elapsed()])
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.MAX)
        report = {n: {"wall_s": float(out[i]), "calls": self.counts[n]} for i, n in enumerate(names)}
        report["total"] = {"wall_s": float(out[-1]), "calls": 1}
        return report
