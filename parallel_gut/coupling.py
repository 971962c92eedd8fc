"""Staggered electromechanical coupling: EP -> activation -> mechanics (paper Sec. 2.5).

The EP advances in its own steps; the mechanics is quasi-static and is solved only every
``coupling.mechanics_every`` EP steps (multirate), and skipped while the activation drive
<u_s - u_th>_+ has changed by less than ``coupling.activation_tolerance`` since the last
mechanics solve (nothing would move). This object owns that policy and the one piece of
state it needs, the drive the mechanics last solved for, which it checkpoints itself so that
a restarted run skips or solves exactly where the continuous one does.

The other direction, mechanics -> EP (mechano-electric feedback, ``ep.mef``, off by
default), goes through this object too: with a ``feedback``
(:class:`parallel_gut.mechano_electric.StretchFeedback`) every solved mechanics step hands
the wall's stretches to the EP, and the feedback's state is part of this checkpoint.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut.config import Config
from parallel_gut.io import checkpoint


class StaggeredCoupling:
    """When the mechanics is due, and with which drive."""

    def __init__(self, cfg: Config, comm, has_ep: bool, feedback=None):
        self.comm = comm
        #: mechanics -> EP (mechano_electric.StretchFeedback), None when ep.mef is off
        self.feedback = feedback
        self.threshold = cfg.mechanics.activation.threshold
        self.tolerance = cfg.coupling.activation_tolerance
        #: simulated time between mechanics updates [s]; None: once per output (no EP)
        self.mechanics_dt = cfg.coupling.mechanics_every * cfg.ep.dt_s if has_ep else None
        self.last_drive: np.ndarray | None = None  # <u_s - u_th>_+ of the last solve
        self.skipped = 0

    def next_time(self, t: float, t_output: float) -> float:
        """The next time the EP stops for the mechanics, not beyond the next output."""
        return min(t + self.mechanics_dt, t_output) if self.mechanics_dt else t_output

    def mechanics_due(self, smc_potential: np.ndarray) -> bool:
        """Whether the drive moved more than the tolerance since the last solve; collective.
        A skipped update is counted."""
        drive = np.maximum(smc_potential - self.threshold, 0.0)
        change = np.max(np.abs(drive - self.last_drive), initial=0.0) \
            if self.last_drive is not None else np.inf
        change = self.comm.allreduce(change, op=MPI.MAX)
        self._pending = drive
        if change > self.tolerance:
            return True
        self.skipped += 1
        return False

    def solved(self) -> None:
        """The mechanics was solved for the drive of the last :meth:`mechanics_due`: with
        mechano-electric feedback its stretches go to the EP now (collective)."""
        self.last_drive = self._pending
        if self.feedback is not None:
            self.feedback.transfer()

    # Checkpoint: the arrays and scalars of this object's state (keys as in earlier versions).
    # ``space``: the function space of the potential given to mechanics_due (the EP's P1);
    # without it the drive is returned as the plain local array (an in-memory copy only).
    def checkpoint(self, space=None) -> tuple[dict, dict]:
        if self.last_drive is None:
            arrays = {}
        elif space is None:
            arrays = {"coupling_last_drive": self.last_drive.copy()}
        else:
            owned = space.dofmap.index_map.size_local * space.dofmap.index_map_bs
            arrays = {"coupling_last_drive": checkpoint.on_dofs(self.last_drive[:owned].copy(),
                                                                space)}
        meta = {"has_drive": self.last_drive is not None}
        if self.feedback is not None:
            mef_arrays, meta["mef"] = self.feedback.checkpoint()
            arrays.update(mef_arrays)
        return arrays, meta

    def restore(self, arrays, meta: dict, space=None) -> None:
        """From :meth:`checkpoint`'s arrays or a checkpoint read back (io.checkpoint); the
        drive comes back on all local dofs of ``space`` (owned and ghost)."""
        self.last_drive = checkpoint.restored(arrays, "coupling_last_drive", space, ghosts=True) \
            if meta["has_drive"] else None
        if self.feedback is not None and "mef" in meta:   # (a run without MEF wrote none)
            self.feedback.restore(arrays, meta["mef"])
