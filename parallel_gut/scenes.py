"""Running a scene: geometry -> models -> time loop -> outputs -> summary.

One output interval of a scene reads top to bottom in :func:`run`. A scene builds only the
parts of the model its ``scene.physics`` lists.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from . import analysis, compat, geometry
from .config import Config, to_dict
from .electrophysiology import Electrophysiology, make_integrator
from .output import RunOutput
from .probes import PointProbes
from .timing import PhaseTimer


def probe_points(domain: geometry.Domain, cfg: Config):
    """Names, points (N, 3) and arc lengths of the configured probes.

    A probe given by arc length sits at mid-wall on the theta = 0 side (+z) of the tube, or
    on the centreline of a slab."""
    line = domain.centreline
    tube = cfg.geometry.tube
    mid_wall = tube.outer_radius_cm - 0.5 * tube.wall_thickness_cm

    def at_s(s):
        p = line.point(s)
        return p if domain.kind == "slab" else p + mid_wall * np.array([0.0, 0.0, 1.0])

    names, points = [], []
    for probe in cfg.output.probes:
        names.append(probe.name)
        points.append(np.array(probe.point_cm, float) if probe.point_cm else at_s(probe.s_cm)[0])
    n = cfg.output.lumen_probes
    for s in (np.arange(n) + 0.5) * line.length / max(n, 1):
        names.append(f"s{s:.2f}")
        points.append(at_s(s)[0])
    points = np.array(points).reshape(-1, 3)
    s_values = line.locate(points)["s"] if len(points) else np.zeros(0)
    return names, points, s_values


def _output_times(cfg: Config) -> np.ndarray:
    n = max(1, int(round(cfg.time.end_time_s / cfg.time.output_interval_s)))
    times = np.minimum(np.arange(n + 1) * cfg.time.output_interval_s, cfg.time.end_time_s)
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


def run(cfg: Config, out_dir, comm=MPI.COMM_WORLD) -> dict:
    """Run the scene ``cfg``, write its outputs to ``out_dir``, return its summary."""
    physics = set(cfg.scene.physics)
    if "hertz" in physics:  # the contact benchmark is a scene of its own (2-D, two bodies)
        from . import hertz
        return hertz.run(cfg, out_dir, comm)
    if physics == {"mechanics"}:  # mechanics alone, driven by a prescribed u_s (no EP)
        return _run_mechanics(cfg, out_dir, comm)
    timer = PhaseTimer(comm)

    with timer("geometry"):
        domain = geometry.build(cfg.geometry, comm)
    with timer("setup"):
        ep = integrator = None
        if "ep" in physics:
            ep = Electrophysiology(domain, cfg.ep)
            integrator = make_integrator(ep)
        names, points, s_probes = probe_points(domain, cfg)
        probes = PointProbes(domain.mesh, points, names)
        fields = [ep.smc_potential] if ep is not None else []
        columns = [f"{name}.smc_potential" for name in names] if ep is not None else []

    output = RunOutput(out_dir, comm)
    try:
        if cfg.output.fields:
            output.open_fields(domain.mesh, fields)
        output.open_probes(columns)
        history = []

        def record(t):
            ep.update_outputs()
            values = probes.evaluate(ep.smc_potential)[:, 0]
            history.append(values)
            output.write_probes(t, values)
            output.write_fields(t)

        times = _output_times(cfg)
        with timer("output"):
            record(0.0)
        for t_next in times[1:]:
            # 1. Electrophysiology: PETSc TS (or splitting) up to the next output time.
            with timer("ep"):
                integrator.advance(t_next)
                integrator.sync()
            # 2. Outputs: probes, fields, progress.
            with timer("output"):
                record(t_next)
            output.progress(t_next, cfg.time.end_time_s, integrator.steps)

        history = np.array(history)
        activation = _nodal_at_probes(ep, probes, integrator.activation.times)
        threshold = cfg.ep.activation_threshold
        probe_results = [
            {"name": name, "point_cm": points[i].tolist(), "s_cm": float(s_probes[i]),
             "first_activation_s": float(activation[i]),
             "period_s": analysis.mean_period(times, history[:, i], threshold)}
            for i, name in enumerate(names)]
        summary = {
            "scene": cfg.scene.name,
            "description": cfg.scene.description,
            "config": to_dict(cfg),
            "ranks": comm.size,
            "versions": compat.versions(),
            "mesh": {"cells": domain.mesh.topology.index_map(3).size_global,
                     "vertices": domain.mesh.topology.index_map(0).size_global,
                     "ep_dofs": 4 * ep.V.dofmap.index_map.size_global},
            "results": {"probes": probe_results, "ep": integrator.stats()},
        }
        summary["phases"] = timer.report()
        output.finish(summary)
        return summary
    except BaseException:
        output.abort()
        raise


def _run_mechanics(cfg: Config, out_dir, comm) -> dict:
    """Quasi-static mechanics under the prescribed activation ramp (cfg.mechanics.prescribed):
    one equilibrium per output time."""
    from .mechanics import Mechanics
    timer = PhaseTimer(comm)
    with timer("geometry"):
        domain = geometry.build(cfg.geometry, comm)
    with timer("setup"):
        mech = Mechanics(domain, cfg.mechanics)
        names, points, s_probes = probe_points(domain, cfg)
        probes = PointProbes(domain.mesh, points, names)
        columns = [f"{n}.{q}" for n in names for q in ("u_x", "u_y", "u_z", "pressure")]
    output = RunOutput(out_dir, comm)
    try:
        if cfg.output.fields:
            output.open_fields(domain.mesh, mech.output_functions() + [mech.smc_potential])
        output.open_probes(columns)
        history = []
        for t in _output_times(cfg):
            with timer("mechanics"):
                mech.set_prescribed_activation(t)
                report = mech.solve()
            with timer("output"):
                mech.update_outputs()
                values = np.hstack([probes.evaluate(mech.displacement_out),
                                    probes.evaluate(mech.pressure_out)]).ravel()
                output.write_probes(t, values)
                output.write_fields(t)
                history.append({"t_s": float(t), "max_displacement_cm": mech.max_displacement(),
                                "volume_defect": mech.volume_change(),
                                "newton_its": report.newton_its, "cutbacks": report.cutbacks,
                                "krylov_its_per_newton": report.krylov_its_per_newton})
            output.progress(t, cfg.time.end_time_s, mech.totals["steps"],
                            f"max|u| {history[-1]['max_displacement_cm']:.4f} cm, "
                            f"Newton {report.newton_its}")
        summary = {
            "scene": cfg.scene.name, "description": cfg.scene.description,
            "config": to_dict(cfg), "ranks": comm.size, "versions": compat.versions(),
            "mesh": {"cells": domain.mesh.topology.index_map(3).size_global,
                     "vertices": domain.mesh.topology.index_map(0).size_global,
                     "mechanics_dofs": mech.dofs()},
            "results": {"probes": [{"name": n, "point_cm": points[i].tolist(),
                                    "s_cm": float(s_probes[i])} for i, n in enumerate(names)],
                        "mechanics": {"history": history, **mech.stats()}},
        }
        summary["phases"] = timer.report()
        output.finish(summary)
        return summary
    except BaseException:
        output.abort()
        raise
