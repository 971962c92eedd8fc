"""A scene from start to finish: ``build(cfg) -> Simulation``, then ``run(sim, out_dir)``.

:func:`build` makes only the parts of the model the scene's ``scene.physics`` lists: the
tagged mesh, the electrophysiology and its time integrator, the mechanics on its mixed (u, p)
spaces with the self-contact on the same displacement space, the staggered coupling and the
recorder. :func:`run` starts from the EP warm-up (stored and reused) or a checkpoint, then
repeats :func:`advance` -- one coupled step, EP -> activation -> mechanics -- up to each
output time, records, checkpoints, and writes the summary. The Hertz benchmark is a scene of
its own (2-D, two bodies): :func:`run_scene` dispatches to it.

Data flow of one step (docs/architecture.md has the diagram):

    integrator.advance (PETSc TS)  ->  ep.smc_potential  ->  coupling.mechanics_due
        ->  mechanics.set_activation  ->  mechanics.solve (SNES; contact search, pairing
            rounds, partner tangent)  ->  recorder.record (probes, fields, diagnostics)
"""
from __future__ import annotations

import hashlib
import json
import resource
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut import compat, mesh
from parallel_gut.config import Config, to_dict
from parallel_gut.coupling import StaggeredCoupling
from parallel_gut.io import checkpoint
from parallel_gut.io.output import RunOutput
from parallel_gut.recorder import Recorder
from parallel_gut.timing import Timer


@dataclass
class Simulation:
    """The built models of one scene; parts a scene does not use are None."""
    cfg: Config
    comm: object
    timer: Timer
    domain: object
    coupling: StaggeredCoupling
    recorder: Recorder
    ep: object = None
    integrator: object = None
    mechanics: object = None
    contact: object = None


def build(cfg: Config, comm=MPI.COMM_WORLD, timer: Timer | None = None) -> Simulation:
    """Mesh, models, coupling and recorder of the scene ``cfg`` (collective)."""
    timer = timer or Timer(comm)
    physics = set(cfg.scene.physics)
    with timer.phase("geometry"):
        domain = mesh.build(cfg.geometry, comm)
    with timer.phase("setup"):
        ep = integrator = mechanics = contact = None
        if "ep" in physics:
            from parallel_gut.ep import Electrophysiology, make_integrator
            ep = Electrophysiology(domain, cfg.ep)
            integrator = make_integrator(ep, timer=timer)
        if "mechanics" in physics:
            from parallel_gut.mechanics import Mechanics, MixedSpaces
            spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
            if "contact" in physics and cfg.contact.enabled:
                contact = _self_contact(cfg, domain, spaces, timer)
            mechanics = Mechanics(domain, cfg.mechanics, spaces=spaces, contact=contact,
                                  timer=timer)
        coupling = StaggeredCoupling(cfg, comm, has_ep=ep is not None)
        recorder = Recorder(cfg, domain, ep, mechanics, contact)
    return Simulation(cfg, comm, timer, domain, coupling, recorder, ep, integrator,
                      mechanics, contact)


def _self_contact(cfg: Config, domain, spaces, timer):
    """Self-contact of the two facing walls on the mechanics' displacement space; the
    automatic penalty scales with E = 6 mu (incompressible, Psi = mu (I1 - 3))."""
    from parallel_gut.contact import SelfContact
    from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
    return SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2),
                       spaces.displacement_space, cfg.contact,
                       stiffness_kPa=6.0 * cfg.mechanics.material.healthy.mu_kPa,
                       jacobian_numbering=spaces.displacement_jacobian_numbering(),
                       timer=timer)


# --------------------------------------------------------------------------------------------
# One coupled step
def advance(sim: Simulation, t: float, t_output: float):
    """From ``t`` to the next output time: EP steps, and the mechanics whenever the coupling
    says it is due. Returns (t_output, the last mechanics StepReport or None)."""
    report = None
    while t < t_output - 1e-12:
        t_mech = sim.coupling.next_time(t, t_output)
        # 1. Electrophysiology: PETSc TS (or splitting) up to the next mechanics time.
        if sim.ep is not None:
            with sim.timer.phase("ep"):
                sim.integrator.advance(t_mech)
                sim.integrator.sync()
                sim.ep.update_outputs()
        # 2. Activation from the SMC potential (or prescribed), 3. mechanics (SNES) with
        #    springs and self-contact -- only when the activation moved.
        if sim.mechanics is not None:
            with sim.timer.phase("mechanics"):
                report = _mechanics_step(sim, t, t_mech) or report
        t = t_mech
    return t, report


def _mechanics_step(sim: Simulation, t: float, t_next: float):
    mech = sim.mechanics
    if sim.ep is None:
        mech.set_prescribed_activation(t_next)
        return mech.solve()
    if not sim.coupling.mechanics_due(sim.ep.smc_potential.x.array):
        return None
    mech.set_activation(sim.ep.smc_potential, dt=t_next - t)
    report = mech.solve()
    sim.coupling.solved()
    return report


# --------------------------------------------------------------------------------------------
# The run
def run(sim: Simulation, out_dir, restart: str | None = None) -> dict:
    """Run the built scene to its end time, write its outputs to ``out_dir`` and return the
    summary. ``restart``: a checkpoint directory of an earlier run of the same scene and rank
    count; the run continues from its time."""
    cfg, comm, timer, recorder = sim.cfg, sim.comm, sim.timer, sim.recorder
    t_start, warmup_info = 0.0, None
    if restart is not None:
        with timer.phase("restart"):
            t_start = restore(restart, sim)
    elif sim.ep is not None and cfg.warmup.duration_s > 0:
        with timer.phase("warmup"):
            warmup_info = warm_up(sim)
        t_start = cfg.warmup.duration_s
        sim.integrator.activation.reset()  # activation times of the coupled window only

    with RunOutput(out_dir, comm) as output:
        recorder.open(output)
        times = output_times(cfg, t_start)
        t, report = t_start, None
        if sim.mechanics is not None and sim.ep is None:  # prescribed activation at t_start
            with timer.phase("mechanics"):
                report = _mechanics_step(sim, t, t)
        with timer.phase("output"):
            recorder.record(output, t, report)
        for t_next in times[1:]:
            t, report = advance(sim, t, t_next)
            with timer.phase("output"):
                recorder.record(output, t, report)
            if _checkpoint_due(t, t_start, cfg):
                with timer.phase("checkpoint"):
                    save(output.path("checkpoint"), sim, t)
            steps = sim.integrator.steps if sim.integrator is not None \
                else sim.mechanics.stats()["steps"]
            output.progress(t, cfg.time.end_time_s, steps, recorder.progress_note(), t_start)
        with timer.phase("checkpoint"):
            save(output.path("checkpoint"), sim, t)
        summary = _summary(sim, recorder.results(sim.integrator, sim.coupling),
                           [t_start, t], warmup_info, restart)
        output.finish(summary)
        return summary


def run_scene(cfg: Config, out_dir, comm=MPI.COMM_WORLD, restart: str | None = None) -> dict:
    """Build and run the scene ``cfg`` (the Hertz benchmark scene included)."""
    if "hertz" in cfg.scene.physics:
        from parallel_gut.verification import hertz
        return hertz.run(cfg, out_dir, comm)
    return run(build(cfg, comm), out_dir, restart)


def output_times(cfg: Config, t_start: float) -> np.ndarray:
    """Output times from ``t_start`` to the end time, every output interval."""
    dt = cfg.time.output_interval_s
    n = max(1, int(round((cfg.time.end_time_s - t_start) / dt)))
    times = np.minimum(t_start + np.arange(n + 1) * dt, cfg.time.end_time_s)
    times[-1] = cfg.time.end_time_s
    return np.unique(times)


def _checkpoint_due(t: float, t0: float, cfg: Config) -> bool:
    """Whether the output at ``t`` is the first at or after a multiple of the interval."""
    interval = cfg.checkpoint.interval_s
    if interval <= 0:
        return False
    k = np.floor((t - t0) / interval + 1e-9)
    return k >= 1 and (t - cfg.time.output_interval_s - t0) / interval + 1e-9 < k


def _summary(sim: Simulation, results: dict, window, warmup_info, restart) -> dict:
    cfg, comm, domain = sim.cfg, sim.comm, sim.domain
    mesh_info = {"cells": domain.mesh.topology.index_map(3).size_global,
                 "vertices": domain.mesh.topology.index_map(0).size_global}
    if sim.ep is not None:
        mesh_info["ep_dofs"] = 4 * sim.ep.V.dofmap.index_map.size_global
    if sim.mechanics is not None:
        mesh_info["mechanics_dofs"] = sim.mechanics.dofs()
    peak_kib = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, op=MPI.MAX)
    return {"scene": cfg.scene.name, "description": cfg.scene.description,
            "config": to_dict(cfg), "ranks": comm.size, "versions": compat.versions(),
            "mesh": mesh_info, "time_window_s": [float(window[0]), float(window[1])],
            "warmup": warmup_info, "restart": restart, "results": results,
            "memory": {"peak_rss_per_rank_MiB": peak_kib / 1024.0},
            "phases": sim.timer.report()}


# --------------------------------------------------------------------------------------------
# Warm-up and checkpoints: each component checkpoints its own state; this only aggregates.
def _warmup_folder(cfg: Config, comm) -> Path:
    """Where the EP warm-up of this mesh, EP configuration, duration and rank count lives."""
    key = {"geometry": to_dict(cfg.geometry), "ep": to_dict(cfg.ep),
           "duration_s": cfg.warmup.duration_s, "ranks": comm.size,
           "mesh": mesh.mesh_key(cfg.geometry)}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return mesh.mesh_dir().parent / "checkpoints" / f"warmup-{digest}"


def warm_up(sim: Simulation) -> dict:
    """EP alone from 0 to ``warmup.duration_s``: loaded from its checkpoint if one exists
    for the same mesh, EP parameters, duration and rank count, else computed and stored."""
    cfg, comm, integrator = sim.cfg, sim.comm, sim.integrator
    folder = _warmup_folder(cfg, comm)
    mark = checkpoint.fingerprint(comm, sim.domain.mesh.geometry.x)
    if cfg.warmup.reuse and (folder / "meta.json").exists():
        arrays, meta = checkpoint.load(folder, comm)
        if meta.get("fingerprint") == mark:      # same mesh numbering and partition
            integrator.restore(arrays, meta)
            return {"reused": True, "folder": str(folder)}
    integrator.advance(cfg.warmup.duration_s)
    integrator.sync()
    if cfg.warmup.reuse:
        arrays, meta = integrator.checkpoint()
        checkpoint.save(folder, comm, arrays, {**meta, "fingerprint": mark})
    return {"reused": False, "folder": str(folder), "steps": integrator.steps}


def save(folder, sim: Simulation, t: float) -> None:
    """The whole state of the loop: EP, mechanics (with its contact), coupling."""
    arrays, meta = sim.coupling.checkpoint()
    meta = {"t": float(t), **meta,
            "fingerprint": checkpoint.fingerprint(sim.comm, sim.domain.mesh.geometry.x)}
    if sim.integrator is not None:
        a, m = sim.integrator.checkpoint()
        arrays.update(a)
        meta["ep"] = m
    if sim.mechanics is not None:
        a, m = sim.mechanics.checkpoint()
        arrays.update({f"mech_{k}": v for k, v in a.items()})
        meta["mechanics"] = m
    checkpoint.save(folder, sim.comm, arrays, meta)


def restore(folder, sim: Simulation) -> float:
    """Load a checkpoint of :func:`save` into the built models; returns its time."""
    arrays, meta = checkpoint.load(folder, sim.comm)
    if meta.get("fingerprint") != checkpoint.fingerprint(sim.comm, sim.domain.mesh.geometry.x):
        raise checkpoint.CheckpointError(
            f"{folder}: written for another mesh or partition (different scene settings, "
            "mesh cache or stack); restart with the settings and rank count that wrote it")
    if sim.integrator is not None:
        sim.integrator.restore(arrays, meta["ep"])
    if sim.mechanics is not None:
        sim.mechanics.restore({k[5:]: v for k, v in arrays.items() if k.startswith("mech_")},
                              meta["mechanics"])
    sim.coupling.restore(arrays, meta)
    return float(meta["t"])
