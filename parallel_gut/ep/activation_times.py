"""Activation times: when u_s crosses the activation threshold upwards, at every node."""
from __future__ import annotations

import numpy as np

from parallel_gut.ep.model import Electrophysiology
from parallel_gut.io import checkpoint


class ActivationRecorder:
    """Times u_s crosses the threshold upwards at each node, linearly interpolated within
    the step: ``crossings[n, k]`` is the k-th crossing since the last :meth:`reset` (NaN
    where there was none; at most ``max_crossings`` are kept), ``times`` the first."""

    def __init__(self, ep: Electrophysiology, max_crossings: int = 16):
        self.threshold = ep.cfg.activation_threshold
        self.space = ep.V  # the owned nodes of the EP space are this recorder's rows
        self.crossings = np.full((ep.n_owned, max_crossings), np.nan)
        self.count = np.zeros(ep.n_owned, dtype=np.int64)
        self._t, self._u = None, None

    @property
    def times(self) -> np.ndarray:
        return self.crossings[:, 0]

    def reset(self) -> None:
        """Forget the crossings so far (e.g. those of an EP warm-up)."""
        self.crossings[:] = np.nan
        self.count[:] = 0

    def update(self, t: float, us: np.ndarray) -> None:
        if self._u is not None:
            crossed = np.flatnonzero((self._u < self.threshold) & (us >= self.threshold)
                                     & (self.count < self.crossings.shape[1]))
            if len(crossed):
                frac = (self.threshold - self._u[crossed]) / (us[crossed] - self._u[crossed])
                self.crossings[crossed, self.count[crossed]] = self._t + frac * (t - self._t)
                self.count[crossed] += 1
        self._t, self._u = t, us.copy()

    def state(self) -> tuple[dict, dict]:
        """(arrays per owned node of the EP space, as checkpoint Fields; scalars)."""
        return ({"activation_crossings": checkpoint.on_nodes(self.crossings.copy(), self.space),
                 "activation_count": checkpoint.on_nodes(self.count.astype(np.float64),
                                                         self.space),
                 "activation_last_us": checkpoint.on_nodes(
                     self._u.copy() if self._u is not None else np.full(len(self.count), np.nan),
                     self.space)},
                {"activation_last_t": self._t})

    def restore(self, arrays, meta: dict) -> None:
        """From :meth:`state`'s arrays or a checkpoint read back (io.checkpoint)."""
        self.crossings = checkpoint.restored(arrays, "activation_crossings", self.space) \
            .reshape(self.crossings.shape)
        self.count = checkpoint.restored(arrays, "activation_count", self.space).astype(np.int64)
        self._t = meta["activation_last_t"]
        self._u = checkpoint.restored(arrays, "activation_last_us", self.space) \
            if self._t is not None else None
