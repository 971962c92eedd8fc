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

import dataclasses
import hashlib
import json
import resource
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut import compat, guards, mesh
from parallel_gut.config import Config, to_dict
from parallel_gut.coupling import StaggeredCoupling
from parallel_gut.failures import Interrupted, NumericalFailure
from parallel_gut.io import checkpoint, signals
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
    last_good: object = None    # guards.LastGood: the state a failure checkpoint holds


def build(cfg: Config, comm=MPI.COMM_WORLD, timer: Timer | None = None) -> Simulation:
    """Mesh, models, coupling and recorder of the scene ``cfg`` (collective)."""
    timer = timer or Timer(comm)
    physics = set(cfg.scene.physics)
    with timer.phase("geometry"):
        domain = mesh.build(cfg.geometry, comm)
        if "mechanics" in physics and cfg.mechanics.constriction.enabled:  # hernia ring
            from parallel_gut.mechanics.constriction import with_lumen_halves
            domain = with_lumen_halves(domain)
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
    walls = SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2),
                        spaces.displacement_space, cfg.contact,
                        stiffness_kPa=6.0 * cfg.mechanics.material.healthy.mu_kPa,
                        jacobian_numbering=spaces.displacement_jacobian_numbering(),
                        timer=timer)
    if cfg.contact.tie_zone:        # the adhesion binding the facing walls to each other
        from parallel_gut.mesh.tags import ZONE_ID
        nodes = spaces.displacement_space.tabulate_dof_coordinates()
        walls.tie(domain.zone_of_points(nodes) == ZONE_ID[cfg.contact.tie_zone])
    ring = cfg.mechanics.constriction
    if not (ring.enabled and ring.lumen_contact):
        return walls
    from parallel_gut.contact.self_contact import ContactPairs   # + the hernia's closed lumen
    from parallel_gut.mechanics.constriction import lumen_contact
    return ContactPairs({"walls": walls, "lumen": lumen_contact(
        domain, spaces, cfg.contact, ring, 6.0 * cfg.mechanics.material.healthy.mu_kPa, timer)},
        cfg=dataclasses.replace(cfg.contact, max_pairing_iterations=ring.pairing_rounds))


# --------------------------------------------------------------------------------------------
# One coupled step
def advance(sim: Simulation, t: float, t_output: float, stop=None):
    """From ``t`` to the next output time: EP steps, and the mechanics whenever the coupling
    says it is due. Returns (t_output, the last mechanics StepReport or None). ``stop``: a
    collective callable asked after each coupled step short of ``t_output``; when it says
    True the call returns early, with the time reached in place of t_output."""
    report = None
    guards.keep_last_good(sim, t)
    while t < t_output - 1e-12:
        t_mech = sim.coupling.next_time(t, t_output)
        # 1. Electrophysiology: PETSc TS (or splitting) up to the next mechanics time, the
        #    SMC potential traced at the probes after every EP step on the way.
        if sim.ep is not None:
            for t_ep in _ep_stops(sim, t, t_mech):
                with sim.timer.phase("ep"):
                    sim.integrator.advance(t_ep)
                    sim.integrator.sync()
                    sim.ep.update_outputs()
                if t_ep < t_mech - 1e-12:
                    with sim.timer.phase("output"):
                        sim.recorder.trace(t_ep, mechanics=False)
            guards.check_ep(sim, t_mech)
        # 2. Activation from the SMC potential (or prescribed), 3. mechanics (SNES) with
        #    springs and self-contact -- only when the activation moved.
        if sim.mechanics is not None:
            with sim.timer.phase("mechanics"):
                solved = _mechanics_step(sim, t, t_mech)
            report = solved or report
        with sim.timer.phase("output"):
            sim.recorder.trace(t_mech, mechanics=sim.mechanics is not None)
            if sim.mechanics is not None and solved is not None and t_mech < t_output - 1e-12:
                sim.recorder.sample_peaks()     # (at t_output, record() takes them)
        t = t_mech
        if stop is not None and t < t_output - 1e-12 and stop():
            break
    return t, report


def _ep_stops(sim: Simulation, t: float, t_mech: float) -> list[float]:
    """Where the EP stops on its way from ``t`` to ``t_mech``: after every EP step when the
    probes are traced (``output.traces``; a fixed-step integrator takes the same steps
    either way), else only at ``t_mech``."""
    dt = sim.cfg.ep.dt_s
    n = int(round((t_mech - t) / dt))
    if not sim.cfg.output.traces or n <= 1:
        return [t_mech]
    return [t + k * dt for k in range(1, n)] + [t_mech]


def _mechanics_step(sim: Simulation, t: float, t_next: float):
    mech = sim.mechanics
    if sim.ep is None:
        mech.set_prescribed_activation(t_next)
        return guards.solve_mechanics(sim, t_next)
    if not sim.coupling.mechanics_due(sim.ep.smc_potential.x.array):
        return None
    mech.set_activation(sim.ep.smc_potential, dt=t_next - t)
    mech.predict(t_next)             # the first Newton guess (mechanics.predictor)
    report = guards.solve_mechanics(sim, t_next)
    sim.coupling.solved()
    return report


# --------------------------------------------------------------------------------------------
# The run
def run(sim: Simulation, out_dir, restart: str | None = None) -> dict:
    """Run the built scene to its end time, write its outputs to ``out_dir`` and return the
    summary. ``restart``: a checkpoint directory of an earlier run of the same scene and rank
    count; the run continues from its time (inside the warm-up too), its outputs on the same
    time grid as the run that wrote it (output times count from the run's original start,
    carried in the checkpoint as ``output_origin_s``).

    A stop signal (SIGTERM, SIGINT, SIGUSR1: :mod:`parallel_gut.io.signals`) ends the run at
    the next step boundary all ranks agree on -- after the coupled step it is in, after an
    output, or between chunks of EP steps in the warm-up --: ``checkpoint/`` of the state
    there, ``summary.json`` with ``"interrupted": true`` and ``"time_reached_s"``, the output
    moved into place, and :class:`parallel_gut.failures.Interrupted` raised (exit status 75)."""
    cfg, comm, timer = sim.cfg, sim.comm, sim.timer
    has_warmup = sim.ep is not None and cfg.warmup.duration_s > 0
    origin = cfg.warmup.duration_s if has_warmup else 0.0   # where the output grid starts
    t_start, warmup_info = 0.0, None
    if restart is not None:
        with timer.phase("restart"):
            t_start = restore(restart, sim)
        origin = _checkpoint_origin(restart, origin)
    state = {"t_start": t_start, "warmup": warmup_info}
    with signals.handled(), RunOutput(out_dir, comm) as output:
        try:
            return _run_in(sim, output, restart, origin, state)
        except signals.StopRequested as stop:
            t_stop = stop.t
            summary = _end_interrupted(sim, output, t_stop, origin, state, restart)
        except NumericalFailure as failure:  # exit 3: checkpoint of the last good state
            guards.end_failed(sim, output, failure, lambda t: _failed_summary(
                sim, t, state, restart), lambda folder, s, t: save(
                folder, s, t, {"output_origin_s": origin}))
            raise
    raise Interrupted(t_stop, str(Path(out_dir) / "checkpoint"), summary)


def _run_in(sim: Simulation, output: RunOutput, restart, origin: float, state: dict) -> dict:
    """The body of :func:`run` inside its output directory: warm-up, time loop, end."""
    cfg, comm, timer, recorder = sim.cfg, sim.comm, sim.timer, sim.recorder
    t_start = state["t_start"]
    stop = lambda: signals.stop_requested(comm)  # noqa: E731 -- collective
    if t_start < origin - 1e-12:     # the EP warm-up: from 0, or continued from a checkpoint
        with timer.phase("warmup"):
            if restart is None:
                state["warmup"] = warm_up(sim)
            else:
                advance_ep(sim, origin)
                state["warmup"] = {"reused": False, "continued_from_s": t_start}
        state["t_start"] = t_start = origin
        sim.integrator.activation.reset()  # activation times of the coupled window only
    ring = sim.mechanics.forms.ring if sim.mechanics is not None else None
    if ring is not None:  # the hernia ring closes before the coupled window starts
        with timer.phase("mechanics"):
            ring.close(sim.mechanics) if t_start <= origin + 1e-12 else ring.set_closed()
    if stop():
        raise signals.StopRequested(t_start)

    recorder.open(output)
    grid = output_times(cfg, origin)
    times = grid[grid > t_start + 1e-12]
    t, report = t_start, None
    if sim.mechanics is not None and sim.ep is None:  # prescribed activation at t_start
        with timer.phase("mechanics"):
            report = _mechanics_step(sim, t, t)
    if np.any(np.abs(grid - t_start) <= 1e-9 * max(1.0, abs(t_start))):
        with timer.phase("output"):    # (a restart between output times records none here)
            recorder.record(output, t, report)
    for t_next in times:
        t, report = advance(sim, t, t_next, stop=stop)
        if t < t_next - 1e-12:           # stopped after a coupled step between outputs
            raise signals.StopRequested(t)
        with timer.phase("output"):
            recorder.record(output, t, report)
        if _checkpoint_due(t, origin, cfg):
            with timer.phase("checkpoint"):
                save(output.path("checkpoint"), sim, t, {"output_origin_s": origin})
        steps = sim.integrator.steps if sim.integrator is not None \
            else sim.mechanics.stats()["steps"]
        output.progress(t, cfg.time.end_time_s, steps, recorder.progress_note(), t_start)
        if t_next < times[-1] and stop():
            raise signals.StopRequested(t)
    with timer.phase("checkpoint"):
        save(output.path("checkpoint"), sim, t, {"output_origin_s": origin})
    summary = _summary(sim, recorder.results(sim.integrator, sim.coupling),
                       [t_start, t], state["warmup"], restart)
    summary.update(interrupted=False, time_reached_s=float(t))
    output.finish(summary)
    return summary


def _end_interrupted(sim: Simulation, output: RunOutput, t: float, origin: float,
                     state: dict, restart) -> dict:
    """The clean ending of a stopped run at ``t``: checkpoint, summary, output in place."""
    with sim.timer.phase("checkpoint"):
        save(output.path("checkpoint"), sim, t, {"output_origin_s": origin})
    results = sim.recorder.results(sim.integrator, sim.coupling) if sim.recorder.times else {}
    summary = _summary(sim, results, [state["t_start"], t], state["warmup"], restart)
    summary.update(interrupted=True, time_reached_s=float(t), signal=signals.stop_signal())
    output.finish(summary)
    return summary


def _failed_summary(sim: Simulation, t, state: dict, restart) -> dict:
    """The summary of a run stopped by a NumericalFailure; ``t``: the last good time."""
    results = sim.recorder.results(sim.integrator, sim.coupling) if sim.recorder.times else {}
    t = state["t_start"] if t is None else t
    summary = _summary(sim, results, [state["t_start"], t], state["warmup"], restart)
    summary.update(interrupted=False, time_reached_s=float(t))
    return summary


def _checkpoint_origin(folder, default: float) -> float:
    """Where the output-time grid of the run that wrote the checkpoint ``folder`` starts
    (its meta key ``output_origin_s``; ``default`` for a checkpoint without one)."""
    try:
        meta = json.loads((checkpoint.find(folder)[0] / "meta.json").read_text())
    except (OSError, ValueError, checkpoint.CheckpointError):
        return default
    return float(meta.get("output_origin_s", default))


#: EP steps between two stop checks of the warm-up (EP alone, no outputs)
WARMUP_CHUNK_STEPS = 50


def advance_ep(sim: Simulation, t_end: float) -> None:
    """The EP alone (the warm-up) to ``t_end``, in chunks of :data:`WARMUP_CHUNK_STEPS` steps
    of ``ep.dt_s`` (fixed chunk ends k * chunk, so a run continued from a chunk end steps
    alike) with a stop check between them; raises :class:`signals.StopRequested` at the end
    of a chunk when the ranks agreed to stop; ``ep.state`` holds the state reached.
    Collective."""
    integrator = sim.integrator
    chunk = WARMUP_CHUNK_STEPS * sim.cfg.ep.dt_s
    while integrator.t < t_end - 1e-12:
        k = np.floor(integrator.t / chunk + 1e-9) + 1
        integrator.advance(min(k * chunk, t_end))
        if integrator.t < t_end - 1e-12 and signals.stop_requested(sim.comm):
            integrator.sync()
            raise signals.StopRequested(integrator.t)
    integrator.sync()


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
def _warmup_key(cfg: Config) -> dict:
    return {"geometry": to_dict(cfg.geometry), "ep": to_dict(cfg.ep),
            "duration_s": cfg.warmup.duration_s, "mesh": mesh.mesh_key(cfg.geometry)}


def _warmup_folder(cfg: Config, ranks: int | None = None) -> Path:
    """Where the EP warm-up of this mesh, EP configuration and duration lives (any rank count
    reads it: checkpoints are partition independent). ``ranks``: the folder of earlier
    versions, one per rank count (format 1, read on that rank count only)."""
    key = _warmup_key(cfg)
    if ranks is not None:
        key["ranks"] = ranks
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return mesh.mesh_dir().parent / "checkpoints" / f"warmup-{digest}"


def warm_up(sim: Simulation) -> dict:
    """EP alone from 0 to ``warmup.duration_s``: loaded from its checkpoint if one exists
    for the same mesh, EP parameters and duration (written on any rank count), else computed
    and stored."""
    cfg, comm, integrator = sim.cfg, sim.comm, sim.integrator
    folder = _warmup_folder(cfg)
    if cfg.warmup.reuse:
        for candidate in (folder, _warmup_folder(cfg, ranks=comm.size)):
            try:
                stored = checkpoint.reader(candidate, comm, sim.domain.mesh)
            except checkpoint.CheckpointError:   # none, another mesh, another partition
                continue
            integrator.restore(stored, stored.meta)
            if candidate != folder:              # an earlier version's: store it anew
                arrays, meta = integrator.checkpoint()
                checkpoint.save(folder, comm, arrays, meta, mesh=sim.domain.mesh)
            return {"reused": True, "folder": str(folder)}
    advance_ep(sim, cfg.warmup.duration_s)   # in chunks, stop checks between them
    integrator.sync()
    if cfg.warmup.reuse:
        arrays, meta = integrator.checkpoint()
        try:
            checkpoint.save(folder, comm, arrays, meta, mesh=sim.domain.mesh)
        except checkpoint.CheckpointError as err:   # a cache: the run goes on without it
            if comm.rank == 0:
                print(f"note: EP warm-up not stored: {err}", file=sys.stderr, flush=True)
    return {"reused": False, "folder": str(folder), "steps": integrator.steps}


def _drive_space(sim: Simulation):
    """The space of the potential the coupling compares (None without EP)."""
    return sim.ep.smc_potential.function_space if sim.ep is not None else None


def save(folder, sim: Simulation, t: float, extra_meta: dict | None = None) -> None:
    """The whole state of the loop: EP, mechanics (with its contact), coupling; keyed by the
    mesh's input numbering, so that it restarts on any rank count (io/checkpoint.py).
    ``extra_meta``: keys of the run passed through to meta.json (``output_origin_s``)."""
    arrays, meta = sim.coupling.checkpoint(_drive_space(sim))
    meta = {**(extra_meta or {}), "t": float(t), "scene": sim.cfg.scene.name, **meta}
    if sim.integrator is not None:
        a, m = sim.integrator.checkpoint()
        arrays.update(a)
        meta["ep"] = m
    if sim.mechanics is not None:
        a, m = sim.mechanics.checkpoint()
        arrays.update({f"mech_{k}": v for k, v in a.items()})
        meta["mechanics"] = m
    checkpoint.save(folder, sim.comm, arrays, meta, mesh=sim.domain.mesh)


def restore(folder, sim: Simulation) -> float:
    """Load a checkpoint of :func:`save` (written on any rank count; refused for another mesh
    or scene) into the built models; returns its time."""
    stored = checkpoint.reader(folder, sim.comm, sim.domain.mesh, scene=sim.cfg.scene.name)
    meta = stored.meta
    if sim.integrator is not None:
        sim.integrator.restore(stored, meta["ep"])
    if sim.mechanics is not None:
        sim.mechanics.restore(stored.sub("mech_"), meta["mechanics"])
    sim.coupling.restore(stored, meta, _drive_space(sim))
    return float(meta["t"])
