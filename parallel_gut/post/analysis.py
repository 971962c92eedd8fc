"""Post-processing of time series: threshold crossings, slow-wave periods."""
from __future__ import annotations

import numpy as np


def upward_crossings(t: np.ndarray, y: np.ndarray, level: float) -> np.ndarray:
    """Times where ``y`` crosses ``level`` upwards, linearly interpolated."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    i = np.flatnonzero((y[:-1] < level) & (y[1:] >= level))
    frac = (level - y[i]) / (y[i + 1] - y[i])
    return t[i] + frac * (t[i + 1] - t[i])


def mean_period(t: np.ndarray, y: np.ndarray, level: float, skip: int = 1) -> float:
    """Mean interval between upward crossings after the first ``skip`` (transient); NaN if
    fewer than two remain."""
    c = upward_crossings(t, y, level)[skip:]
    return float(np.mean(np.diff(c))) if len(c) >= 2 else float("nan")


def wave_delay(t_a: np.ndarray, t_b: np.ndarray) -> float:
    """Travel time of one wave from point a to point b, given the crossing times at each:
    the first crossing at a followed by a crossing at b before the next crossing at a
    (NaN if no wave of the record makes it)."""
    t_a = np.sort(np.asarray(t_a, float)[np.isfinite(t_a)])
    t_b = np.sort(np.asarray(t_b, float)[np.isfinite(t_b)])
    for i, ta in enumerate(t_a):
        stop = t_a[i + 1] if i + 1 < len(t_a) else np.inf
        following = t_b[(t_b > ta) & (t_b < stop)]
        if len(following):
            return float(following[0] - ta)
    return float("nan")
