r"""The first Newton guess of a mechanics solve: the last equilibrium, or its extrapolation.

A quasi-static solve at t_{n+1} starts Newton from the state of the last solve, w_n. The
wall follows the slow wave smoothly between contact events, so the linear extrapolation

    w_{n+1}^(0) = w_n + (t_{n+1} - t_n) / (t_n - t_{n-1}) (w_n - w_{n-1})

starts it closer, saving Newton iterations (``mechanics.predictor = "linear"``;
``bench mechanics-levers`` measures by how much). It changes only where Newton starts:
the converged state is the same to the Newton tolerance. The two accepted states are part
of the checkpoint, so a restart predicts as the continuous run does.
"""
from __future__ import annotations

import numpy as np

from parallel_gut.io import checkpoint

KINDS = ("none", "linear")


class Predictor:
    """The accepted states (w_{n-1}, t_{n-1}), (w_n, t_n) and the guess from them."""

    def __init__(self, kind: str, state, n_owned: int):
        if kind not in KINDS:
            raise ValueError(f"mechanics.predictor: {kind!r} is not one of {KINDS}")
        self.kind, self.state, self.n_owned = kind, state, n_owned
        self.history: list[tuple[float, np.ndarray]] = []   # [(t, state array with ghosts)]
        self._target: float | None = None

    def predict(self, t: float) -> None:
        """Move the state to the guess for the solve at ``t`` (called before that solve)."""
        self._target = float(t)
        if self.kind != "linear" or len(self.history) < 2:
            return
        (t0, w0), (t1, w1) = self.history
        if t1 - t0 <= 0.0 or t - t1 <= 0.0:
            return
        self.state.x.array[:] = w1 + (t - t1) / (t1 - t0) * (w1 - w0)

    def accept(self) -> None:
        """Remember the converged state of the solve announced by :meth:`predict`."""
        if self.kind == "none" or self._target is None:
            return
        self.history = (self.history + [(self._target, self.state.x.array.copy())])[-2:]
        self._target = None

    def checkpoint(self) -> tuple[dict, dict]:
        """(arrays, meta) of the accepted states (none without a predictor)."""
        if self.kind == "none":
            return {}, {}
        W = self.state.function_space
        arrays = {f"predictor_{k}": checkpoint.on_dofs(w[:self.n_owned].copy(), W)
                  for k, (_, w) in enumerate(self.history)}
        return arrays, {"predictor_times": [t for t, _ in self.history]}

    def restore(self, arrays, meta: dict) -> None:
        if self.kind == "none":
            return
        W = self.state.function_space
        self.history = [(float(t), checkpoint.restored(arrays, f"predictor_{k}", W, ghosts=True))
                        for k, t in enumerate(meta.get("predictor_times", []))]
        self._target = None
