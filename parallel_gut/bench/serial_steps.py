"""``bench serial-steps``: the steps of a run that execute on one rank, or whose work on one
rank grows with the problem, timed against the size of the mesh (issue 11, item 5).

Two mesh families of the default U-tube (the mesentery scene's geometry):

- gmsh: ``mesh_size_cm`` / ``contact_mesh_size_cm`` 0.35 / 0.25 (the default), 0.25 / 0.18,
  0.18 / 0.13 and 0.12 / 0.08 (the ``full`` preset's), meshed with gmsh on rank 0
  (``mesh.u_tube.gmsh_u_tube``: the gmsh model, then ``model_to_mesh`` distributes it);
- refined: the 0.35 cm mesh read from the cache and refined 1 and 2 times in parallel
  (``geometry.refinements``, ``mesh.refine``), which is how a large mesh is made without
  rank 0 meshing it.

Steps (CPU time -- the time on a dedicated core -- and wall time, max over ranks, and rank
0's peak resident memory after the step):

- ``gmsh``: gmsh meshing + distribution -- rank 0 only (the others wait);
- ``cache_write``: the XDMF cache written collectively (``mesh.cache.write``);
- ``mesh_read``: the XDMF cache read and partitioned (``mesh.cache.read``);
- ``refine``: uniform refinement (all ranks);
- ``probe_location``: the run's point probes located (``io.probes.PointProbes``: every rank
  searches its own cells with a bounding-box tree, one Allreduce decides the owners);
- ``summary``: the summary's collective part and its write on rank 0 (peak memory
  Allreduce, the JSON of a summary with the scene's probes).

Each step's growth is fitted as t = t0 + c n, n the cells it works on (all of them for a
step on one rank, cells per rank for a parallel one), and extrapolated to 1e7 cells: for a
step that runs on one rank that is its time at any rank count; for a parallel step, its time
at 1e7 / 256 cells per rank. (A power law fits badly: gmsh's OpenCASCADE model is a fixed
~3 s, the meshing is linear in the cells.)
"""
from __future__ import annotations

import dataclasses
import resource
import shutil
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.config import load
from parallel_gut.io.output import write_json
from parallel_gut.io.probes import PointProbes
from parallel_gut.mesh import cache
from parallel_gut.mesh.domain import Domain
from parallel_gut.mesh.refine import uniform
from parallel_gut.mesh.u_tube import gmsh_u_tube, tube_centreline
from parallel_gut.recorder import probe_points

#: (mesh_size_cm, contact_mesh_size_cm): the default scene's, two finer ones at its ratio,
#: and the ``full`` preset's
MESH_SIZES_CM = ((0.35, 0.25), (0.25, 0.18), (0.18, 0.13), (0.12, 0.08))
QUICK_MESH_SIZES_CM = ((0.5, 0.35), (0.35, 0.25))
REFINEMENTS = (1, 2)
QUICK_REFINEMENTS = (1,)
#: Which steps run on one rank (their time does not fall with the rank count)
SERIAL = {"gmsh": True, "cache_write": False, "mesh_read": False, "refine": False,
          "probe_location": False, "summary": True}
TARGET_CELLS = 1e7
TARGET_RANKS = 256


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class _Clock:
    """Wall and CPU time of each step, max over ranks. The CPU time is what the step costs
    on a dedicated core (this machine's cores are shared: wall time counts the others' jobs
    too); a rank waiting in MPI polls, so it counts its waiting too, as wall time would."""

    def __init__(self, comm):
        self.comm, self.times, self.wall, self.memory = comm, {}, {}, {}

    def __call__(self, name, fn, *args):
        self.comm.barrier()
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args)
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.times[name] = self.comm.allreduce(cpu, op=MPI.MAX)
        self.wall[name] = self.comm.allreduce(elapsed, op=MPI.MAX)
        self.memory[name] = self.comm.bcast(_peak_mib(), root=0)
        return out


def _probe_and_summary(clock, cfg, mesh, cell_tags, facet_tags, line, out: Path):
    domain = Domain(mesh, cell_tags, facet_tags, line, "u-tube", cfg.geometry)
    names, points, s_values = probe_points(domain, cfg)
    probes = clock("probe_location", PointProbes, mesh, points, names)
    missing = int(np.sum(probes.missing))

    def summary():
        comm = mesh.comm
        peak = comm.allreduce(_peak_mib(), op=MPI.MAX)
        data = {"mesh": {"cells": mesh.topology.index_map(3).size_global},
                "memory": {"peak_rss_per_rank_MiB": peak},
                "probes": [{"name": n, "point_cm": points[i].tolist(), "s_cm": float(s_values[i])}
                           for i, n in enumerate(names)]}
        if comm.rank == 0:
            write_json(out / "summary-probe.json", data)
        comm.barrier()

    clock("summary", summary)
    size = (out / "summary-probe.json").stat().st_size if mesh.comm.rank == 0 else 0
    return {"probes_missing": missing, "summary_bytes": mesh.comm.bcast(size, root=0)}


def _row(comm, clock, family, cfg, mesh, n_refine=0, extra=None):
    n_cells = mesh.topology.index_map(3).size_global
    n_vertices = mesh.topology.index_map(0).size_global
    row = {"family": family, "mesh_size_cm": cfg.geometry.tube.mesh_size_cm,
           "contact_mesh_size_cm": cfg.geometry.tube.contact_mesh_size_cm,
           "refinements": n_refine, "cells": n_cells, "vertices": n_vertices,
           "times_s": dict(clock.times), "wall_s": dict(clock.wall),
           "rank0_peak_MiB": dict(clock.memory), **(extra or {})}
    if comm.rank == 0:
        print(f"{family:8s} h={row['mesh_size_cm']:.2f} r={n_refine} cells={n_cells:8d} "
              + " ".join(f"{k}={v:.3g}s" for k, v in clock.times.items()), flush=True)
    return row


def _measure(comm, out: Path, sizes, refinements) -> list[dict]:
    scratch = out / "serial-steps-meshes"
    rows = []
    base = load("mesentery")
    coarse_folder = None
    for h, hc in sizes:
        cfg = dataclasses.replace(base)
        cfg.geometry = dataclasses.replace(base.geometry, tube=dataclasses.replace(
            base.geometry.tube, mesh_size_cm=h, contact_mesh_size_cm=hc))
        line = tube_centreline(cfg.geometry)
        folder = scratch / f"h{h:.3f}"
        if comm.rank == 0 and folder.exists():
            shutil.rmtree(folder)
        comm.barrier()
        clock = _Clock(comm)
        mesh, ct, ft = clock("gmsh", gmsh_u_tube, cfg.geometry, line, comm)
        clock("cache_write", cache.write, folder, mesh, ct, ft, cfg.geometry)
        del mesh, ct, ft
        mesh, ct, ft = clock("mesh_read", cache.read, folder, comm)
        extra = _probe_and_summary(clock, cfg, mesh, ct, ft, line, out)
        rows.append(_row(comm, clock, "gmsh", cfg, mesh, extra=extra))
        if coarse_folder is None:
            coarse_folder, coarse_cfg, coarse_line = folder, cfg, line
    for n in refinements:
        clock = _Clock(comm)
        mesh, ct, ft = clock("mesh_read", cache.read, coarse_folder, comm)
        mesh, ct, ft = clock("refine", uniform, mesh, ct, ft, n)
        extra = _probe_and_summary(clock, coarse_cfg, mesh, ct, ft, coarse_line, out)
        rows.append(_row(comm, clock, "refined", coarse_cfg, mesh, n, extra=extra))
        del mesh, ct, ft
    comm.barrier()
    if comm.rank == 0:
        shutil.rmtree(scratch, ignore_errors=True)
        (out / "summary-probe.json").unlink(missing_ok=True)
    return rows


def fit_growth(rows: list[dict], ranks: int) -> dict:
    """Per step: t = t0 + c n (least squares, t0, c >= 0), n the cells it works on (all cells
    for a serial step, cells per rank for a parallel one), the log-log slope between the two
    largest sizes, and the time at 1e7 cells (on one rank for a serial step, per rank at
    256 ranks for a parallel one)."""
    fits = {}
    steps = sorted({k for r in rows for k in r["times_s"]})
    for step in steps:
        pts = sorted((r["cells"], r["times_s"][step]) for r in rows if step in r["times_s"]
                     and (step != "mesh_read" or r["family"] == "gmsh"))
        if len(pts) < 2:
            continue
        cells, t = np.array(pts, float).T
        n = cells if SERIAL[step] else cells / ranks
        t0, c = _affine_fit(n, t)
        at = TARGET_CELLS if SERIAL[step] else TARGET_CELLS / TARGET_RANKS
        fits[step] = {"serial": SERIAL[step], "t0_s": t0, "s_per_cell": c,
                      "loglog_slope_largest": float(np.log(t[-1] / max(t[-2], 1e-12))
                                                    / np.log(n[-1] / n[-2])),
                      "cells_measured": cells.astype(int).tolist(),
                      "t_at_target_s": t0 + c * at, "evaluated_at_cells_per_rank": at}
    return fits


def _affine_fit(n: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    (t0, c), *_ = np.linalg.lstsq(np.stack([np.ones_like(n), n], axis=1), t, rcond=None)
    if c < 0:
        return float(np.mean(t)), 0.0
    if t0 < 0:
        return 0.0, float(np.dot(t, n) / np.dot(n, n))
    return float(t0), float(c)


def _figure(rows, fits, ranks):
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for step, fit in fits.items():
        pts = sorted((r["cells"], r["times_s"][step]) for r in rows if step in r["times_s"]
                     and (step != "mesh_read" or r["family"] == "gmsh"))
        n, t = np.array(pts).T
        line = axes[0].loglog(n, t, "o-" if fit["serial"] else "s--",
                              label=f"{step}{' (one rank)' if fit['serial'] else ''}")[0]
        grid = np.logspace(np.log10(n.min()), np.log10(TARGET_CELLS), 20)
        per = grid if fit["serial"] else grid / ranks
        axes[0].loglog(grid, fit["t0_s"] + fit["s_per_cell"] * per, ":",
                       color=line.get_color(), lw=0.8)
    axes[0].axvline(TARGET_CELLS, color="0.6", lw=0.8)
    axes[0].set_xlabel("cells")
    axes[0].set_ylabel(f"CPU time [s] (max over {ranks} rank(s))")
    axes[0].set_title("measured (markers), t0 + c N fits (dotted; parallel steps:\n"
                      f"N / {ranks} cells per rank, extrapolated on {ranks} rank(s))", fontsize=9)
    axes[0].legend(fontsize=7)
    names = list(fits)
    values = [max(fits[s]["t_at_target_s"], 1e-4) for s in names]
    axes[1].barh(names, values, color=["C3" if fits[s]["serial"] else "C0" for s in names])
    axes[1].set_xscale("log")
    axes[1].set_xlabel(f"projected CPU time at {TARGET_CELLS:.0e} cells [s]\n(red: on one "
                       f"rank; blue: per rank on {TARGET_RANKS} ranks)")
    fig.tight_layout()
    return fig


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    rows = _measure(comm, out, QUICK_MESH_SIZES_CM if quick else MESH_SIZES_CM,
                    QUICK_REFINEMENTS if quick else REFINEMENTS)
    fits = fit_growth(rows, comm.size)
    if comm.rank == 0:
        for step, fit in fits.items():
            print(f"{step:15s} t = {fit['t0_s']:.3g} s + {fit['s_per_cell']:.3g} s/cell x n"
                  f" (slope {fit['loglog_slope_largest']:.2f}); at 1e7 cells: "
                  f"{fit['t_at_target_s']:.3g} s "
                  f"({'one rank' if fit['serial'] else f'per rank on {TARGET_RANKS} ranks'})",
                  flush=True)
        fig = _figure(rows, fits, comm.size)
    else:
        fig = None
    return save(out, "serial-steps", {
        "note": "times_s: CPU time per step (max over ranks; a dedicated core's wall time), "
                "fitted; wall_s: wall time on this shared 2-core machine (other jobs "
                "included); memory: rank 0's peak RSS after each step (cumulative in a row)",
        "rows": rows, "fits": fits, "target_cells": TARGET_CELLS, "target_ranks": TARGET_RANKS},
        comm, fig)
