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
