"""When a run writes: its output times and which of them carry a checkpoint.

The output grid counts from the run's original start (the end of the EP warm-up), also in
a run continued from a checkpoint (which carries that origin as ``output_origin_s``), so a
continued run's outputs fall on the same times as an uninterrupted run's.
"""
from __future__ import annotations

import json

import numpy as np

from parallel_gut.config import Config
from parallel_gut.io import checkpoint


def output_times(cfg: Config, t_start: float) -> np.ndarray:
    """Output times from ``t_start`` to the end time, every output interval."""
    dt = cfg.time.output_interval_s
    n = max(1, int(round((cfg.time.end_time_s - t_start) / dt)))
    times = np.minimum(t_start + np.arange(n + 1) * dt, cfg.time.end_time_s)
    times[-1] = cfg.time.end_time_s
    return np.unique(times)


def checkpoint_due(t: float, t0: float, cfg: Config) -> bool:
    """Whether the output at ``t`` is the first at or after a multiple of the interval."""
    interval = cfg.checkpoint.interval_s
    if interval <= 0:
        return False
    k = np.floor((t - t0) / interval + 1e-9)
    return k >= 1 and (t - cfg.time.output_interval_s - t0) / interval + 1e-9 < k


def checkpoint_origin(folder, default: float) -> float:
    """Where the output-time grid of the run that wrote the checkpoint ``folder`` starts
    (its meta key ``output_origin_s``; ``default`` for a checkpoint without one)."""
    try:
        meta = json.loads((checkpoint.find(folder)[0] / "meta.json").read_text())
    except (OSError, ValueError, checkpoint.CheckpointError):
        return default
    return float(meta.get("output_origin_s", default))
