"""The EP warm-up: the electrophysiology alone from 0 to ``warmup.duration_s``, before the
coupled window, so that the window starts on slow waves that have developed (the paper's
coupled results are at t ~ 660 s) rather than from rest.

It is the same for every scene with the same mesh, EP parameters and duration, so it is
computed once and stored as a checkpoint beside the mesh cache
(``<mesh cache>/../checkpoints/warmup-<hash>``, keyed by :func:`_warmup_key`; any rank count
reads it, checkpoints being partition independent) and read back by the next run
(:func:`warm_up`). :func:`advance_ep` steps it in chunks with a stop check between them, so
that a signal ends a long warm-up at a chunk end that a restart continues from exactly.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from parallel_gut.config import Config, to_dict
from parallel_gut.io import checkpoint, signals
from parallel_gut.mesh import mesh_dir, mesh_key

#: EP steps between two stop checks of the warm-up (EP alone, no outputs)
WARMUP_CHUNK_STEPS = 50


def _warmup_key(cfg: Config) -> dict:
    # Without ``ep.mef``: the warm-up is the EP alone on the reference configuration, where
    # the feedback is exactly inert (lambda = J = 1: no current, D_eff = D), so it is the same
    # warm-up with MEF on or off (and the keys stored before MEF existed still match).
    ep = {k: v for k, v in to_dict(cfg.ep).items() if k != "mef"}
    return {"geometry": to_dict(cfg.geometry), "ep": ep,
            "duration_s": cfg.warmup.duration_s, "mesh": mesh_key(cfg.geometry)}


def _warmup_folder(cfg: Config, ranks: int | None = None) -> Path:
    """Where the EP warm-up of this mesh, EP configuration and duration lives (any rank count
    reads it: checkpoints are partition independent). ``ranks``: the folder of earlier
    versions, one per rank count (format 1, read on that rank count only)."""
    key = _warmup_key(cfg)
    if ranks is not None:
        key["ranks"] = ranks
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return mesh_dir().parent / "checkpoints" / f"warmup-{digest}"


def advance_ep(integrator, t_end: float, dt_s: float, comm, progress=None) -> None:
    """The EP ``integrator`` alone (the warm-up) to ``t_end``, in chunks of
    :data:`WARMUP_CHUNK_STEPS` steps of ``dt_s`` (fixed chunk ends k * chunk, so a run
    continued from a chunk end steps alike) with a stop check between them; raises
    :class:`signals.StopRequested` at the end of a chunk when the ranks agreed to stop; the
    integrator's state holds the state reached. ``progress``: an
    :class:`~parallel_gut.io.progress.Progress` told of each chunk. Collective."""
    chunk = WARMUP_CHUNK_STEPS * dt_s
    while integrator.t < t_end - 1e-12:
        k = np.floor(integrator.t / chunk + 1e-9) + 1
        integrator.advance(min(k * chunk, t_end))
        if progress is not None:
            progress.update(integrator.t, f"steps {integrator.steps}")
        if integrator.t < t_end - 1e-12 and signals.stop_requested(comm):
            integrator.sync()
            raise signals.StopRequested(integrator.t)
    integrator.sync()


def warm_up(cfg: Config, integrator, mesh, comm, progress=None) -> dict:
    """EP alone from 0 to ``warmup.duration_s`` on ``mesh``: loaded from its checkpoint if
    one exists for the same mesh, EP parameters and duration (written on any rank count),
    else computed (``progress`` told of it, :func:`advance_ep`) and stored. Returns the
    summary's ``warmup`` entry."""
    folder = _warmup_folder(cfg)
    if cfg.warmup.reuse:
        for candidate in (folder, _warmup_folder(cfg, ranks=comm.size)):
            try:
                stored = checkpoint.reader(candidate, comm, mesh)
            except checkpoint.CheckpointError:   # none, another mesh, another partition
                continue
            integrator.restore(stored, stored.meta)
            if candidate != folder:              # an earlier version's: store it anew
                arrays, meta = integrator.checkpoint()
                checkpoint.save(folder, comm, arrays, meta, mesh=mesh)
            return {"reused": True, "folder": str(folder)}
    advance_ep(integrator, cfg.warmup.duration_s, cfg.ep.dt_s, comm,  # stop checks between
               progress)
    integrator.sync()
    if cfg.warmup.reuse:
        arrays, meta = integrator.checkpoint()
        try:
            checkpoint.save(folder, comm, arrays, meta, mesh=mesh)
        except checkpoint.CheckpointError as err:   # a cache: the run goes on without it
            if comm.rank == 0:
                print(f"note: EP warm-up not stored: {err}", file=sys.stderr, flush=True)
    return {"reused": False, "folder": str(folder), "steps": integrator.steps}
