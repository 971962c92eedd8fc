"""Progress lines: what a run is doing from its first second, each phase with its own ETA.

A run goes through phases at very different rates: meshing, setting up (the JIT
compilation of the forms on a first run), the EP warm-up (fast), the preparation of an
imposed pathology, the coupled window (slow). One ETA over all of them is wrong in each:
here every phase has its own start, its own measure of progress (simulated seconds) and so
its own rate, and its ETA is its own elapsed wall time over the progress made in it, times
the progress left. Lines go to stdout on rank 0 only, times as h:mm:ss.
"""
from __future__ import annotations

import math
import time


def hms(seconds: float) -> str:
    """``seconds`` as h:mm:ss (``--:--:--`` when unknown)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class Progress:
    """The progress of one run (collective-free: only rank 0 prints).

    ``begin(phase, start, end)`` opens a phase (one line at once, so that a long phase
    without steps -- meshing, compilation -- is seen to have begun); ``update(t, note)``
    prints the phase's line at simulated time ``t``. ``min_interval_s``: the least wall time
    between two lines of a phase (the first and the last are always printed)."""

    def __init__(self, comm, clock=time.perf_counter, min_interval_s: float = 0.0,
                 stream=None):
        self.rank, self.clock, self.min_interval_s = comm.rank, clock, min_interval_s
        self.stream = stream
        self.phase: str | None = None
        self._interval = min_interval_s
        self._t0_wall = self._last_wall = 0.0
        self._start = self._end = 0.0
        self.last_eta_s = math.nan       # the ETA of the last line printed [s]

    def _print(self, text: str) -> None:
        if self.rank == 0:
            print(text, flush=True, file=self.stream)

    def begin(self, phase: str, start: float = 0.0, end: float | None = None,
              what: str = "", min_interval_s: float | None = None) -> None:
        """Open ``phase``; its progress runs from ``start`` to ``end`` (simulated s; None:
        no measure, e.g. meshing). ``min_interval_s``: this phase's (default: the run's)."""
        self.phase, self._start, self._end = phase, float(start), end
        self._interval = self.min_interval_s if min_interval_s is None else min_interval_s
        self._t0_wall = self._last_wall = self.clock()
        self.last_eta_s = math.nan
        self._print(f"{phase}{' ' + what if what else ''} ...")

    def eta(self, t: float) -> float:
        """The phase's ETA at ``t`` from its own rate [s] (NaN before any progress)."""
        done = t - self._start
        if self._end is None or done <= 0:
            return math.nan
        return (self.clock() - self._t0_wall) / done * max(self._end - t, 0.0)

    def update(self, t: float, note: str = "") -> None:
        """The phase's line at simulated time ``t``: progress, elapsed, ETA, ``note``."""
        now = self.clock()
        last = self._end is not None and t >= self._end - 1e-12
        if now - self._last_wall < self._interval and not last \
                and not math.isnan(self.last_eta_s):
            return
        self._last_wall = now
        self.last_eta_s = self.eta(t)
        end = f" / {self._end:g}" if self._end is not None else ""
        self._print(f"{self.phase:9s} t = {t:8.3f}{end} s | elapsed "
                    f"{hms(now - self._t0_wall)} | ETA {hms(self.last_eta_s)}"
                    + (f" | {note}" if note else ""))
