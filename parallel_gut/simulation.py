"""Running a scene: geometry -> models -> time loop -> outputs -> summary.

One output interval of a scene reads top to bottom in :func:`run`. A scene builds only the
parts of the model its ``scene.physics`` lists.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut.post import analysis
from parallel_gut.io import checkpoint
from parallel_gut import compat
from parallel_gut.mesh import geometry
from parallel_gut.config import Config, to_dict
from parallel_gut.ep.model import Electrophysiology, make_integrator
from parallel_gut.io.output import RunOutput
from parallel_gut.io.probes import PointProbes
from parallel_gut.timing import PhaseTimer


def probe_points_at_s(domain: geometry.Domain, cfg: Config, s) -> np.ndarray:
    """Mid-wall points on the theta = 0 side (+z) of the tube at arc lengths ``s`` (on the
    centreline for a slab)."""
    p = domain.centreline.point(s)
    if domain.kind == "slab":
        return p
    tube = cfg.geometry.tube
    return p + (tube.outer_radius_cm - 0.5 * tube.wall_thickness_cm) * np.array([0.0, 0.0, 1.0])


def probe_points(domain: geometry.Domain, cfg: Config):
    """Names, points (N, 3) and arc lengths of the configured probes.

    A probe given by arc length sits at mid-wall on the theta = 0 side (+z) of the tube, or
    on the centreline of a slab."""
    line = domain.centreline
    names, points = [], []
    for probe in cfg.output.probes:
        names.append(probe.name)
        points.append(np.array(probe.point_cm, float) if probe.point_cm
                      else probe_points_at_s(domain, cfg, probe.s_cm)[0])
    n = cfg.output.lumen_probes
    for s in (np.arange(n) + 0.5) * line.length / max(n, 1):
        names.append(f"s{s:.2f}")
        points.append(probe_points_at_s(domain, cfg, s)[0])
    points = np.array(points).reshape(-1, 3)
    s_values = line.locate(points)["s"] if len(points) else np.zeros(0)
    return names, points, s_values


def _output_times(cfg: Config, t_start: float) -> np.ndarray:
    """Output times from ``t_start`` to the end time, every output interval."""
    dt = cfg.time.output_interval_s
    n = max(1, int(round((cfg.time.end_time_s - t_start) / dt)))
    times = np.minimum(t_start + np.arange(n + 1) * dt, cfg.time.end_time_s)
    times[-1] = cfg.time.end_time_s
    return np.unique(times)


def _nodal_at_probes(ep: Electrophysiology, probes: PointProbes, nodal: np.ndarray) -> np.ndarray:
    """A nodal field with NaN holes, evaluated at the probes (NaN where any node is NaN)."""
    from dolfinx import fem
    value, known = fem.Function(ep.V0), fem.Function(ep.V0)
    n = ep.n_owned
    value.x.array[:n] = np.nan_to_num(nodal, nan=0.0)
    known.x.array[:n] = np.isfinite(nodal)
    value.x.scatter_forward()
    known.x.scatter_forward()
    v = probes.evaluate(value)[:, 0]
    k = probes.evaluate(known)[:, 0]
    return np.where(k > 1 - 1e-9, v, np.nan)


def _warmup_folder(cfg: Config, comm) -> Path:
    """Where the EP warm-up of this mesh, EP configuration, duration and rank count lives."""
    key = {"geometry": to_dict(cfg.geometry), "ep": to_dict(cfg.ep),
           "duration_s": cfg.warmup.duration_s, "ranks": comm.size,
           "mesh": geometry.mesh_key(cfg.geometry)}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return geometry.mesh_dir().parent / "checkpoints" / f"warmup-{digest}"


def warm_up(cfg: Config, integrator, comm) -> dict:
    """EP alone from 0 to ``warmup.duration_s``: loaded from its checkpoint if one exists
    for the same mesh, EP parameters, duration and rank count, else computed and stored."""
    folder = _warmup_folder(cfg, comm)
    mark = checkpoint.fingerprint(comm, integrator.ep.domain.mesh.geometry.x)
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


def _activation_delay(ep, probes_delay, recorder) -> float:
    """Time a slow wave of the run needs from the first delay point to the second."""
    crossings = np.array([_nodal_at_probes(ep, probes_delay, recorder.crossings[:, k])
                          for k in range(recorder.crossings.shape[1])])  # (K, 2)
    return analysis.wave_delay(crossings[:, 0], crossings[:, 1])


def run(cfg: Config, out_dir, comm=MPI.COMM_WORLD, restart: str | None = None) -> dict:
    """Run the scene ``cfg``, write its outputs to ``out_dir``, return its summary.

    ``restart``: a checkpoint directory of an earlier run of the same scene and rank count;
    the run continues from its time."""
    physics = set(cfg.scene.physics)
    if "hertz" in physics:  # the contact benchmark is a scene of its own (2-D, two bodies)
        from parallel_gut.verification import hertz
        return hertz.run(cfg, out_dir, comm)
    timer = PhaseTimer(comm)

    # Set-up: only what the scene's physics needs is built.
    with timer("geometry"):
        domain = geometry.build(cfg.geometry, comm)
    with timer("setup"):
        ep = integrator = mech = contact = None
        if "ep" in physics:
            ep = Electrophysiology(domain, cfg.ep)
            integrator = make_integrator(ep)
        if "mechanics" in physics:
            from parallel_gut.mechanics.problem import Mechanics
            factory = None
            if "contact" in physics and cfg.contact.enabled:
                factory = _contact_factory(cfg, domain)
            mech = Mechanics(domain, cfg.mechanics, contact=factory)
            contact = mech.contact
        names, points, s_probes = probe_points(domain, cfg)
        probes = PointProbes(domain.mesh, points, names)
        fields, quantities = [], []
        if ep is not None:
            fields.append(ep.smc_potential)
            quantities.append(("smc_potential", lambda: probes.evaluate(ep.smc_potential)))
        if mech is not None:
            fields += mech.output_functions()
            quantities.append(("u", lambda: probes.evaluate(mech.displacement_out)))
            quantities.append(("pressure", lambda: probes.evaluate(mech.pressure_out)))
        columns = [f"{name}.{q}" for name in names for q in _columns(quantities)]

    t_start = 0.0
    warmup_info = None
    if ep is not None and cfg.warmup.duration_s > 0 and restart is None:
        with timer("warmup"):
            warmup_info = warm_up(cfg, integrator, comm)
        t_start = cfg.warmup.duration_s
        integrator.activation.reset()  # activation times of the coupled window only
    last_drive = None   # the activation drive <u_s - u_th>_+ the mechanics last solved for
    if restart is not None:
        with timer("restart"):
            t_start, last_drive = _restore(restart, comm, integrator, mech)

    with RunOutput(out_dir, comm) as output:
        if cfg.output.fields:
            output.open_fields(domain.mesh, fields)
        output.open_probes(columns)
        history, series = [], []
        peaks = {"peak_displacement_cm": 0.0, "smallest_gap_cm": float("inf"),
                 "peak_contact_pressure_kPa": 0.0}

        def record(t, report=None):
            if ep is not None:
                ep.update_outputs()
            if mech is not None:
                mech.update_outputs()
            values = np.hstack([f() for _, f in quantities]) if quantities else np.zeros((len(names), 0))
            series.append(values)
            output.write_probes(t, values.ravel())
            output.write_fields(t)
            if mech is not None:
                entry = {"t_s": float(t), "max_displacement_cm": mech.max_displacement(),
                         "volume_defect": mech.volume_change()}
                if report is not None:
                    entry.update(newton_its=report.newton_its, cutbacks=report.cutbacks,
                                 krylov_its_per_newton=report.krylov_its_per_newton)
                if contact is not None:
                    st = contact.stats()
                    entry.update(smallest_gap_cm=st["smallest_gap_cm"],
                                 max_penetration_cm=st["max_penetration_cm"],
                                 max_contact_pressure_kPa=st["max_pressure_kPa"],
                                 active_contact_points=st["active_points"])
                    if st["smallest_gap_cm"] is not None:
                        peaks["smallest_gap_cm"] = min(peaks["smallest_gap_cm"], st["smallest_gap_cm"])
                    peaks["peak_contact_pressure_kPa"] = max(peaks["peak_contact_pressure_kPa"],
                                                             st["max_pressure_kPa"])
                peaks["peak_displacement_cm"] = max(peaks["peak_displacement_cm"],
                                                    entry["max_displacement_cm"])
                history.append(entry)

        times = _output_times(cfg, t_start)
        t = t_start
        report = None
        if mech is not None and ep is None:    # prescribed activation: equilibrium at t_start
            with timer("mechanics"):
                mech.set_prescribed_activation(t)
                report = mech.solve()
        with timer("output"):
            record(t, report)
        mech_dt = (cfg.coupling.mechanics_every * cfg.ep.dt_s) if ep is not None else None
        skipped = 0
        for t_next in times[1:]:
            report = None
            while t < t_next - 1e-12:
                t_mech = min(t + mech_dt, t_next) if mech_dt else t_next
                # 1. Electrophysiology: PETSc TS (or splitting) up to the next mechanics time.
                if ep is not None:
                    with timer("ep"):
                        integrator.advance(t_mech)
                        integrator.sync()
                        ep.update_outputs()
                # 2. Activation: from the SMC potential, or prescribed (no EP).
                # 3. Mechanics (SNES) with Robin springs and self-contact, only when the
                #    activation moved.
                if mech is not None:
                    with timer("mechanics"):
                        if ep is not None:
                            drive = np.maximum(ep.smc_potential.x.array
                                               - cfg.mechanics.activation.threshold, 0.0)
                            change = np.max(np.abs(drive - last_drive), initial=0.0) \
                                if last_drive is not None else np.inf
                            change = comm.allreduce(change, op=MPI.MAX)
                            if change > cfg.coupling.activation_tolerance:
                                mech.set_activation(ep.smc_potential, dt=t_mech - t)
                                report = mech.solve()
                                last_drive = drive
                            else:
                                skipped += 1
                        else:
                            mech.set_prescribed_activation(t_mech)
                            report = mech.solve()
                t = t_mech
            # 4. Outputs: probes, fields, diagnostics, checkpoints, progress.
            with timer("output"):
                record(t, report)
            if cfg.checkpoint.interval_s > 0 and _crossed(t, t_start, cfg.checkpoint.interval_s,
                                                          cfg.time.output_interval_s):
                with timer("checkpoint"):
                    _save(output.path("checkpoint"), comm, t, integrator, mech, last_drive)
            steps = integrator.steps if integrator is not None else mech.totals["steps"]
            extra = ""
            if history:
                extra = f"max|u| {history[-1]['max_displacement_cm']:.3f} cm"
                if contact is not None and history[-1].get("smallest_gap_cm") is not None:
                    extra += f", gap {history[-1]['smallest_gap_cm']:.3f} cm"
            output.progress(t, cfg.time.end_time_s, steps, extra, t_start)
        with timer("checkpoint"):
            _save(output.path("checkpoint"), comm, t, integrator, mech, last_drive)

        results = {"probes": [{"name": n, "point_cm": points[i].tolist(),
                               "s_cm": float(s_probes[i])} for i, n in enumerate(names)]}
        if ep is not None:
            us = np.array([v[:, 0] for v in series])
            first = _nodal_at_probes(ep, probes, integrator.activation.times)
            for i, p in enumerate(results["probes"]):
                p["first_activation_s"] = float(first[i])
                p["period_s"] = analysis.mean_period(times, us[:, i], cfg.ep.activation_threshold)
            results["ep"] = integrator.stats()
            delay_points = probe_points_at_s(domain, cfg, np.array(cfg.output.delay_s_cm))
            results["activation_delay_s"] = _activation_delay(
                ep, PointProbes(domain.mesh, delay_points, ["a", "b"]), integrator.activation)
        if mech is not None:
            results["mechanics"] = {"history": history, **mech.stats(),
                                    "skipped_unchanged_activation": skipped}
            results["peak_displacement_cm"] = peaks["peak_displacement_cm"]
        if contact is not None:
            results["smallest_gap_cm"] = peaks["smallest_gap_cm"] if np.isfinite(peaks["smallest_gap_cm"]) else None
            results["peak_contact_pressure_kPa"] = peaks["peak_contact_pressure_kPa"]
            results["contact"] = contact.stats()
        mesh_info = {"cells": domain.mesh.topology.index_map(3).size_global,
                     "vertices": domain.mesh.topology.index_map(0).size_global}
        if ep is not None:
            mesh_info["ep_dofs"] = 4 * ep.V.dofmap.index_map.size_global
        if mech is not None:
            mesh_info["mechanics_dofs"] = mech.dofs()
        summary = {"scene": cfg.scene.name, "description": cfg.scene.description,
                   "config": to_dict(cfg), "ranks": comm.size, "versions": compat.versions(),
                   "mesh": mesh_info, "time_window_s": [float(t_start), float(t)],
                   "warmup": warmup_info, "restart": restart, "results": results,
                   "memory": _peak_memory(comm)}
        summary["phases"] = timer.report()
        output.finish(summary)
        return summary


def _columns(quantities):
    """Column names of the probe quantities (a vector "u" has three)."""
    for name, _ in quantities:
        yield from (("u_x", "u_y", "u_z") if name == "u" else (name,))


def _crossed(t, t0, interval, dt_out) -> bool:
    """Whether an output at ``t`` is the first at or after a multiple of ``interval``."""
    k = np.floor((t - t0) / interval + 1e-9)
    return k >= 1 and (t - dt_out - t0) / interval + 1e-9 < k


def _contact_factory(cfg: Config, domain):
    """SelfContact on the mechanics' displacement space, penalty scaled with E ~ 6 mu."""
    from parallel_gut.contact.self_contact import SelfContact

    def make(V):
        E = 6.0 * cfg.mechanics.material.healthy.mu_kPa   # incompressible, Psi = mu (I1 - 3)
        return SelfContact(domain.mesh, domain.facet_tags, (geometry.CONTACT_1, geometry.CONTACT_2),
                           V, cfg.contact, stiffness_kPa=E)
    return make


def _save(folder, comm, t, integrator, mech, last_drive) -> None:
    """The whole state of the loop: EP, mechanics, and the activation the mechanics last
    saw (so that a restarted run skips or solves exactly where the continuous one does)."""
    domain = integrator.ep.domain if integrator is not None else mech.domain
    arrays, meta = {}, {"t": float(t), "has_drive": last_drive is not None,
                        "fingerprint": checkpoint.fingerprint(comm, domain.mesh.geometry.x)}
    if last_drive is not None:
        arrays["coupling_last_drive"] = last_drive
    if integrator is not None:
        a, m = integrator.checkpoint()
        arrays.update(a)
        meta["ep"] = m
    if mech is not None:
        a, m = mech.checkpoint()
        arrays.update({f"mech_{k}": v for k, v in a.items()})
        meta["mechanics"] = m
    checkpoint.save(folder, comm, arrays, meta)


def _restore(folder, comm, integrator, mech):
    """Load a checkpoint of :func:`_save`: returns (time, last activation drive)."""
    arrays, meta = checkpoint.load(folder, comm)
    domain = integrator.ep.domain if integrator is not None else mech.domain
    if meta.get("fingerprint") != checkpoint.fingerprint(comm, domain.mesh.geometry.x):
        raise checkpoint.CheckpointError(
            f"{folder}: written for another mesh or partition (different scene settings, "
            "mesh cache or stack); restart with the settings and rank count that wrote it")
    if integrator is not None:
        integrator.restore(arrays, meta["ep"])
    if mech is not None:
        mech.restore({k[5:]: v for k, v in arrays.items() if k.startswith("mech_")},
                     meta["mechanics"])
    return float(meta["t"]), (arrays["coupling_last_drive"] if meta["has_drive"] else None)


def _peak_memory(comm) -> dict:
    import resource
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    peak = comm.allreduce(kib, op=MPI.MAX)
    return {"peak_rss_per_rank_MiB": peak / 1024.0}
