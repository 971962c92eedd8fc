"""A scene from start to finish: ``build(cfg) -> Simulation``, then ``run(sim, out_dir)``.

:func:`build` makes only the parts of the model the scene's ``scene.physics`` lists: the
tagged mesh, the electrophysiology and its time integrator, the mechanics on its mixed (u, p)
spaces with the self-contact on the same displacement space, the staggered coupling and the
recorder, and the imposed pathologies the configuration asks for
(:func:`parallel_gut.pathology.configured`: their retagging, contact pairs and residual
terms go in where the protocol says; nothing here names one). :func:`run` starts from the EP
warm-up (:mod:`parallel_gut.warmup`) or a checkpoint, lets the pathologies prepare, then
repeats :func:`advance` -- one coupled step, EP -> activation -> mechanics -- up to each
output time, records, checkpoints, and writes the summary. The Hertz benchmark is a scene of
its own (2-D, two bodies): :func:`run_scene` dispatches to it.

One state: :meth:`Simulation.state` / :meth:`Simulation.set_state` -- the components'
``checkpoint()`` aggregated -- are what a checkpoint file holds (:func:`save`,
:func:`restore`), what a restart reads, and the last good state kept at the start of every
output interval, which a run stopped by a NumericalFailure writes as its checkpoint. The
two abnormal endings, interrupted (exit 75) and failed (exit 3), sit side by side at the end
of :func:`run`.

Data flow of one step (docs/architecture.md has the diagram):

    integrator.advance (PETSc TS)  ->  ep.smc_potential  ->  coupling.mechanics_due
        ->  mechanics.set_activation  ->  mechanics.solve (SNES; contact search, pairing
            rounds, partner tangent)  ->  recorder.record (probes, fields, diagnostics)
"""
from __future__ import annotations

import copy
import resource
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut import compat, guards, mechano_electric, mesh, pathology
from parallel_gut.config import Config, to_dict
from parallel_gut.coupling import StaggeredCoupling
from parallel_gut.failures import Interrupted, NumericalFailure
from parallel_gut.io import checkpoint, signals
from parallel_gut.io.output import RunOutput
from parallel_gut.io.progress import Progress
from parallel_gut.recorder import Recorder, memory_after_first_contact
from parallel_gut.schedule import checkpoint_due, checkpoint_origin, output_times
from parallel_gut.timing import Timer
from parallel_gut.warmup import advance_ep, warm_up


#: the least wall time between two progress lines of the meshing, set-up and warm-up [s]
#: (the window prints one line per output time)
PROGRESS_INTERVAL_S = 5.0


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
    pathologies: list = field(default_factory=list)   # parallel_gut.pathology.Pathology
    #: (arrays, meta) of :meth:`state` at the start of the output interval: what the
    #: checkpoint of a run stopped by a NumericalFailure holds
    last_good: tuple | None = None
    #: the progress lines of the run's phases (rank 0), each with its own ETA
    progress: Progress | None = None

    def _drive_space(self):
        """The space of the potential the coupling compares (None without EP)."""
        return self.ep.smc_potential.function_space if self.ep is not None else None

    def state(self, t: float) -> tuple[dict, dict]:
        """The whole state of the loop at ``t``: (arrays, meta) of the coupling, EP,
        mechanics (with its contact; arrays ``mech_*``) and the pathologies that have one
        (``<name>_*``, ``meta["pathology"][name]``), each array an io.checkpoint Field keyed
        by the mesh's input numbering, so that it restarts on any rank count."""
        arrays, meta = self.coupling.checkpoint(self._drive_space())
        meta = {"t": float(t), "scene": self.cfg.scene.name, **meta}
        if self.integrator is not None:
            a, m = self.integrator.checkpoint()
            arrays.update(a)
            meta["ep"] = m
        if self.mechanics is not None:
            a, m = self.mechanics.checkpoint()
            arrays.update({f"mech_{k}": v for k, v in a.items()})
            meta["mechanics"] = m
        for p in self.pathologies:
            a, m = p.checkpoint()
            if a or m:
                arrays.update({f"{p.name}_{k}": v for k, v in a.items()})
                meta.setdefault("pathology", {})[p.name] = m
        return arrays, meta

    def set_state(self, arrays, meta: dict) -> float:
        """Put a :meth:`state` back into the models (``arrays``: its dict or a checkpoint
        read back, io.checkpoint.reader); returns its time."""
        if self.integrator is not None:
            self.integrator.restore(arrays, meta["ep"])
        if self.mechanics is not None:
            self.mechanics.restore(_prefixed(arrays, "mech_"), meta["mechanics"])
        for p in self.pathologies:
            if p.name in meta.get("pathology", {}):
                p.restore(_prefixed(arrays, f"{p.name}_"), meta["pathology"][p.name])
        self.coupling.restore(arrays, meta, self._drive_space())
        return float(meta["t"])

    def keep_last_good(self, t: float) -> None:
        """Remember the state at ``t`` (a good state: it passed the guards) as a copy."""
        self.last_good = copy.deepcopy(self.state(t))


def _prefixed(arrays, prefix: str):
    """The arrays named ``prefix + name``, under ``name``."""
    if hasattr(arrays, "sub"):                   # a checkpoint read back
        return arrays.sub(prefix)
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def build(cfg: Config, comm=MPI.COMM_WORLD, timer: Timer | None = None) -> Simulation:
    """Mesh, models, coupling, recorder and imposed pathologies of the scene ``cfg``
    (collective)."""
    timer = timer or Timer(comm)
    progress = Progress(comm, min_interval_s=PROGRESS_INTERVAL_S)
    physics = set(cfg.scene.physics)
    pathologies = pathology.configured(cfg)
    # Stop checks (collective, io/signals.py): a signal before the warm-up ends the run with
    # nothing to keep (failures.Stopped) at the next check: after each phase, and after each
    # model of the set-up (whose forms a first run compiles).
    progress.begin("meshing", what=f"({cfg.geometry.kind}; a first run on this mesh meshes "
                   "with gmsh, later ones read meshes/)")
    with timer.phase("geometry"):
        domain = mesh.build(cfg.geometry, comm)      # (a gmsh mesh is cached by then)
        for p in pathologies:
            domain = p.retag(domain)
    signals.check("meshing", comm)
    progress.begin("setting up", what="(models and forms; a first run compiles the forms)")
    set_up = lambda: signals.check("setting up", comm)  # noqa: E731 -- after each model
    with timer.phase("setup"):
        ep = integrator = mechanics = contact = None
        if "ep" in physics:
            from parallel_gut.ep import Electrophysiology, make_integrator
            ep = Electrophysiology(domain, cfg.ep)
            set_up()
            integrator = make_integrator(ep, timer=timer)
            set_up()
        if "mechanics" in physics:
            from parallel_gut.mechanics import Mechanics, MixedSpaces
            spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
            if "contact" in physics and cfg.contact.enabled:
                contact = _self_contact(cfg, domain, spaces, pathologies, timer)
                set_up()
            mechanics = Mechanics(domain, cfg.mechanics, spaces=spaces, contact=contact,
                                  timer=timer,
                                  extra_terms=[p.residual_terms for p in pathologies])
        feedback = mechano_electric.configured(cfg, ep, integrator, mechanics, timer)  # ep.mef
        coupling = StaggeredCoupling(cfg, comm, has_ep=ep is not None, feedback=feedback)
        recorder = Recorder(cfg, domain, ep, mechanics, contact)
    set_up()
    return Simulation(cfg, comm, timer, domain, coupling, recorder, ep, integrator,
                      mechanics, contact, pathologies, progress=progress)


def _self_contact(cfg: Config, domain, spaces, pathologies, timer):
    """Self-contact of the two facing walls on the mechanics' displacement space, with what
    the pathologies do to it and the pairs they add (several pairs: one ContactPairs, the
    walls first); the automatic penalty scales with E = 6 mu (incompressible,
    Psi = mu (I1 - 3))."""
    from parallel_gut.contact import SelfContact
    from parallel_gut.contact.self_contact import ContactPairs
    from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
    stiffness_kPa = 6.0 * cfg.mechanics.material.healthy.mu_kPa
    walls = SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2),
                        spaces.displacement_space, cfg.contact, stiffness_kPa=stiffness_kPa,
                        jacobian_numbering=spaces.displacement_jacobian_numbering(),
                        timer=timer)
    pairs, loop_cfg = {"walls": walls}, cfg.contact
    for p in pathologies:
        pairs.update(p.contact_pairs(walls, domain, spaces, stiffness_kPa, timer))
        loop_cfg = p.contact_settings(loop_cfg)
    if len(pairs) == 1 and loop_cfg == cfg.contact:
        return walls
    return ContactPairs(pairs, cfg=loop_cfg)


# --------------------------------------------------------------------------------------------
# One coupled step
def advance(sim: Simulation, t: float, t_output: float, stop=None):
    """From ``t`` to the next output time: EP steps, and the mechanics whenever the coupling
    says it is due. Returns (t_output, the last mechanics StepReport or None). ``stop``: a
    collective callable asked after each coupled step short of ``t_output``; when it says
    True the call returns early, with the time reached in place of t_output."""
    report = None
    sim.keep_last_good(t)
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
            guards.check_ep(sim.ep, sim.integrator, t_mech, sim.comm)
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
        return guards.solve_mechanics(mech, t_next)
    if not sim.coupling.mechanics_due(sim.ep.smc_potential.x.array):
        return None
    mech.set_activation(sim.ep.smc_potential, dt=t_next - t)
    mech.predict(t_next)             # the first Newton guess (mechanics.predictor)
    report = guards.solve_mechanics(mech, t_next)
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

    Two abnormal endings, each with ``checkpoint/``, ``summary.json`` and the output moved
    into place: a stop signal (SIGTERM, SIGINT, SIGUSR1: :mod:`parallel_gut.io.signals`)
    ends the run at the next step boundary all ranks agree on -- after the coupled step it
    is in, after an output, or between chunks of EP steps in the warm-up -- with
    :func:`_end_interrupted` (the state there; ``"interrupted": true``; then
    :class:`parallel_gut.failures.Interrupted`, exit status 75); a
    :class:`~parallel_gut.failures.NumericalFailure` with :func:`_end_failed` (the last good
    state; ``"failed"``; then re-raised, exit status 3)."""
    cfg, comm, timer = sim.cfg, sim.comm, sim.timer
    has_warmup = sim.ep is not None and cfg.warmup.duration_s > 0
    origin = cfg.warmup.duration_s if has_warmup else 0.0   # where the output grid starts
    t_start = 0.0
    if restart is not None:
        with timer.phase("restart"):
            t_start = restore(restart, sim)
        origin = checkpoint_origin(restart, origin)
    window = {"t_start": t_start, "warmup": None, "origin": origin, "restart": restart}
    with signals.handled(), RunOutput(out_dir, comm) as output:
        try:
            return _run_in(sim, output, window)
        except signals.StopRequested as stop:
            t_stop = stop.t
            summary = _end_interrupted(sim, output, t_stop, window)
        except NumericalFailure as failure:
            _end_failed(sim, output, failure, window)
            raise
    raise Interrupted(t_stop, str(Path(out_dir) / "checkpoint"), summary,
                      phase="warm-up" if t_stop < window["origin"] - 1e-12 else "window")


def _run_in(sim: Simulation, output: RunOutput, window: dict) -> dict:
    """The body of :func:`run` inside its output directory: warm-up, the pathologies'
    preparation, time loop, end. ``window``: where the run starts (``t_start``, ``origin`` of
    the output grid, ``restart``), and the warm-up's summary entry once it is known."""
    cfg, comm, timer, recorder = sim.cfg, sim.comm, sim.timer, sim.recorder
    t_start, origin = window["t_start"], window["origin"]
    stop = lambda: signals.stop_requested(comm)  # noqa: E731 -- collective
    progress = sim.progress or Progress(comm)
    if t_start < origin - 1e-12:     # the EP warm-up: from 0, or continued from a checkpoint
        progress.begin("warm-up", t_start, origin, "(EP alone, stored and reused)")
        with timer.phase("warmup"):
            if window["restart"] is None:
                window["warmup"] = warm_up(cfg, sim.integrator, sim.domain.mesh, comm,
                                           progress)
            else:
                advance_ep(sim.integrator, origin, cfg.ep.dt_s, comm, progress)
                window["warmup"] = {"reused": False, "continued_from_s": t_start}
        window["t_start"] = t_start = origin
        sim.integrator.activation.reset()  # activation times of the coupled window only
    if sim.mechanics is not None and sim.pathologies:   # e.g. a load imposed before it
        progress.begin("preparing", what=f"({', '.join(p.name for p in sim.pathologies)})")
        with timer.phase("mechanics"):
            for p in sim.pathologies:
                p.prepare(sim.mechanics, t_start, first=t_start <= origin + 1e-12)
    if stop():
        raise signals.StopRequested(t_start)

    recorder.open(output)
    progress.begin("window", t_start, cfg.time.end_time_s, min_interval_s=0.0)  # every output
    grid = output_times(cfg, origin)
    times = grid[grid > t_start + 1e-12]
    t, report = t_start, None
    if sim.mechanics is not None and sim.ep is None:  # prescribed activation at t_start
        sim.keep_last_good(t)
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
        if checkpoint_due(t, origin, cfg):
            with timer.phase("checkpoint"):
                save(output.path("checkpoint"), sim, t, {"output_origin_s": origin})
        steps = sim.integrator.steps if sim.integrator is not None \
            else sim.mechanics.stats()["steps"]
        progress.update(t, f"steps {steps}" + (f" | {recorder.progress_note()}"
                                               if recorder.progress_note() else ""))
        if t_next < times[-1] and stop():
            raise signals.StopRequested(t)
    with timer.phase("checkpoint"):
        save(output.path("checkpoint"), sim, t, {"output_origin_s": origin})
    summary = _summary(sim, recorder.results(sim.integrator, sim.coupling), [t_start, t],
                       window["warmup"], window["restart"])
    summary.update(interrupted=False, time_reached_s=float(t))
    output.finish(summary)
    return summary


def _ending_summary(sim: Simulation, t: float, window: dict, interrupted: bool = False) -> dict:
    """The summary of a run that ends early at ``t`` (a stop, the last good state); the
    results of what was recorded, if anything was."""
    results = sim.recorder.results(sim.integrator, sim.coupling) if sim.recorder.times else {}
    summary = _summary(sim, results, [window["t_start"], t], window["warmup"],
                       window["restart"])
    summary.update(interrupted=interrupted, time_reached_s=float(t))
    return summary


def _end_interrupted(sim: Simulation, output: RunOutput, t: float, window: dict) -> dict:
    """The clean ending of a stopped run at ``t``: checkpoint of the state there, summary,
    output in place."""
    with sim.timer.phase("checkpoint"):
        save(output.path("checkpoint"), sim, t, {"output_origin_s": window["origin"]})
    summary = _ending_summary(sim, t, window, interrupted=True)
    summary["signal"] = signals.stop_signal()
    output.finish(summary)
    return summary


def _end_failed(sim: Simulation, output: RunOutput, failure: NumericalFailure,
                window: dict) -> dict:
    """The clean ending of a run stopped by ``failure`` (collective): the summary up to the
    last good state (the time reached: its time; the run's start if none was kept),
    ``checkpoint/`` of that state -- finite fields that ``--restart`` can continue from,
    e.g. with a smaller step --, ``summary["failed"]``, the output in place. Returns the
    summary; the caller re-raises (exit status 3)."""
    good = sim.last_good
    t_good = good[1]["t"] if good is not None else None
    summary = _ending_summary(sim, window["t_start"] if t_good is None else t_good, window)
    if good is not None:
        _write(output.path("checkpoint"), sim, *good, {"output_origin_s": window["origin"]})
    summary["failed"] = {**failure.as_dict(), "last_good_time_s": t_good,
                         "checkpoint": "checkpoint" if good is not None else None}
    output.finish(summary)
    return summary


def run_scene(cfg: Config, out_dir, comm=MPI.COMM_WORLD, restart: str | None = None) -> dict:
    """Build and run the scene ``cfg`` (the Hertz benchmark scene included). A stop signal
    that came before (the command line notes them from its start) ends it here."""
    signals.check("start-up", comm)
    if "hertz" in cfg.scene.physics:
        from parallel_gut.verification import hertz
        return hertz.run(cfg, out_dir, comm)
    return run(build(cfg, comm), out_dir, restart)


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
            "memory": {"peak_rss_per_rank_MiB": peak_kib / 1024.0,
                       **memory_after_first_contact(
                           results.get("mechanics", {}).get("history", []))},
            "phases": sim.timer.report()}


# --------------------------------------------------------------------------------------------
# Checkpoint files: the simulation's state() on disk (io/checkpoint/ is the format).
def save(folder, sim: Simulation, t: float, extra_meta: dict | None = None) -> None:
    """:meth:`Simulation.state` at ``t`` as the checkpoint ``folder``, readable on any rank
    count. ``extra_meta``: keys of the run passed through to meta.json (``output_origin_s``)."""
    _write(folder, sim, *sim.state(t), extra_meta)


def _write(folder, sim: Simulation, arrays: dict, meta: dict, extra_meta: dict | None) -> None:
    checkpoint.save(folder, sim.comm, arrays, {**(extra_meta or {}), **meta},
                    mesh=sim.domain.mesh)


def restore(folder, sim: Simulation) -> float:
    """Load a checkpoint of :func:`save` (written on any rank count; refused for another mesh
    or scene) into the built models; returns its time."""
    stored = checkpoint.reader(folder, sim.comm, sim.domain.mesh, scene=sim.cfg.scene.name)
    return sim.set_state(stored, stored.meta)
