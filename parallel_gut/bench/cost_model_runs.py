"""The runs of ``bench cost-model``: which scenes it runs, how, and what it keeps of them.

Each run is ``python -m parallel_gut SCENE`` in a subprocess, under ``mpirun -n P`` for P > 1,
one at a time; ``<out>/cost-model-runs/NAME/`` keeps each run's summary and its wall and CPU
time, and a later call reuses a run that is there -- delete the folder to measure anew.
Before its first timed run a scene's mesh is gmshed and its kernels compiled, untimed, so
that the set-up measured is what every later run pays:

=============================  ===============================  =====  ===========
name                           scene                            ranks  role
=============================  ===============================  =====  ===========
mesentery-1, -2                mesentery (coarse, warm-up kept)  1, 2  calibration
mechanics-1, -2                mechanics-activation, 2 s ramp    1, 2  calibration
mechanics-h025-1               the same on the 0.25 cm mesh         1  calibration
mechanics-refined-1, -2        mechanics-refined (0.25 cm x8)    1, 2  validation
=============================  ===============================  =====  ===========

Timings on this shared 2-core machine are turned into dedicated-core timings by the run's
CPU time: ``load = wall / (CPU time / ranks)`` (> 1 when other jobs share the cores); the
model (:mod:`parallel_gut.bench.cost_model`) divides every phase by it. :func:`measure`
returns the run's record with the digest of its summary (:func:`digest`: the counts and
phase times the model uses).
"""
from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

from parallel_gut.config import load

RUNS = {
    "mesentery-1": ("mesentery", ["output.fields=false"], 1),
    "mesentery-2": ("mesentery", ["output.fields=false"], 2),
    "mechanics-1": ("mechanics-activation", ["time.end_time_s=2.0", "output.fields=false"], 1),
    "mechanics-2": ("mechanics-activation", ["time.end_time_s=2.0", "output.fields=false"], 2),
    "mechanics-h025-1": ("mechanics-activation", [
        "time.end_time_s=2.0", "output.fields=false", "geometry.tube.mesh_size_cm=0.25",
        "geometry.tube.contact_mesh_size_cm=0.175"], 1),
    "mechanics-refined-1": ("mechanics-refined", [], 1),
    "mechanics-refined-2": ("mechanics-refined", [], 2),
}
QUICK_RUNS = ("mechanics-1", "mechanics-2")
CALIBRATION = ("mesentery-1", "mesentery-2", "mechanics-1", "mechanics-2", "mechanics-h025-1")
VALIDATION = ("mechanics-refined-1", "mechanics-refined-2")


def measure(name: str, out: Path) -> dict:
    """The run ``name`` of :data:`RUNS` (made now, or reused from ``out``): its record
    (command, ranks, wall and CPU time, load) with the digest of its summary."""
    folder = out / "cost-model-runs" / name
    record = folder / "run.json"
    scene, sets, ranks = RUNS[name]
    if record.exists() and (folder / "run" / "summary.json").exists():
        data = json.loads(record.read_text())
        if data.get("command") == [scene, *sets, ranks]:
            summary = json.loads((folder / "run" / "summary.json").read_text())
            return {**data, "summary": digest(summary)}
    folder.mkdir(parents=True, exist_ok=True)
    # yield_when_idle: a rank waiting in MPI gives its core away instead of polling, so that
    # its CPU time is its work when other jobs share the cores (the load factor below)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               SCOTCH_PTHREAD_NUMBER="1", OMPI_MCA_mpi_yield_when_idle="1")
    for key in list(env):      # a bench under mpirun must not hand its MPI setup on
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")):
            env.pop(key)
    cmd = [sys.executable, "-m", "parallel_gut", scene, "--out", str(folder / "run")]
    for s in sets:
        cmd += ["--set", s]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe", *cmd]
    _cache_mesh(scene, sets)
    _compile(scene, sets, folder, env)
    print(f"cost-model: running {name}: {' '.join(cmd)}", flush=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"cost-model run {name} failed ({proc.returncode}): "
                           f"{proc.stderr.strip().splitlines()[-1:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads((folder / "run" / "summary.json").read_text())
    data = {"command": [scene, *sets, ranks], "ranks": ranks, "wall_s": wall, "cpu_s": cpu,
            "load": max(wall / (cpu / ranks), 1.0)}
    record.write_text(json.dumps(data, indent=1))
    return {**data, "summary": digest(summary)}


#: the scenes whose kernels this process has compiled (:func:`_compile`)
_COMPILED: set[str] = set()


def _compile(scene: str, sets: list[str], folder: Path, env: dict) -> None:
    """Run the scene over its first output interval, untimed and on one rank, so that no
    timed run's set-up includes the form compilation and the COO loop's build, which only
    the first run of a scene pays on a machine with a cold cache (on a fresh machine they
    put 6 s of one-off set-up into the first calibration run). Once per scene: the kernels
    do not depend on the mesh size."""
    if scene in _COMPILED:
        return
    cfg = load(scene, sets)
    end = cfg.warmup.duration_s + cfg.time.output_interval_s
    cmd = [sys.executable, "-m", "parallel_gut", scene, "--out", str(folder / "compile"),
           *(x for s in sets for x in ("--set", s)), "--set", f"time.end_time_s={end:g}",
           "--set", "output.fields=false"]
    print(f"cost-model: compiling {scene}'s kernels (untimed): {' '.join(cmd)}", flush=True)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"cost-model: compiling {scene} failed ({proc.returncode}): "
                           f"{proc.stderr.strip().splitlines()[-1:]}")
    shutil.rmtree(folder / "compile", ignore_errors=True)
    _COMPILED.add(scene)


def _cache_mesh(scene: str, sets: list[str]) -> None:
    """gmsh the run's (coarse) mesh into the cache first, so that no run's set-up includes
    gmsh (which only the first run of a mesh pays)."""
    import dataclasses

    from mpi4py import MPI

    from parallel_gut.mesh import build
    cfg = load(scene, sets)
    if cfg.geometry.kind == "u-tube":
        build(dataclasses.replace(cfg.geometry, refinements=0), MPI.COMM_SELF)


def _phase(summary: dict, name: str) -> float:
    return float(summary["phases"].get(name, {}).get("wall_s", 0.0))


def digest(s: dict) -> dict:
    """What the model uses from a summary.json: counts and phase times."""
    mech = s["results"].get("mechanics", {})
    cfg = s["config"]
    window = s["time_window_s"][1] - s["time_window_s"][0]
    ep_steps = round(window / cfg["ep"]["dt_s"]) if "ep" in cfg["scene"]["physics"] else 0
    contact = s["results"].get("contact", {}) or {}
    return {
        "cells": s["mesh"]["cells"], "vertices": s["mesh"]["vertices"],
        "ep_dofs": s["mesh"].get("ep_dofs", 0),
        "mechanics_dofs": s["mesh"].get("mechanics_dofs", 0),
        "peak_displacement_cm": s["results"].get("peak_displacement_cm"),
        "ep_steps": ep_steps, "outputs": _calls(s, "output"),
        "newton": mech.get("newton_its", 0), "krylov": mech.get("krylov_its", 0),
        "mech_solves": mech.get("steps", 0),
        "contact_points": contact.get("paired_points"),
        "contact_updates": _calls(s, "contact.update"),
        # without the EP warm-up (computed by the first run of a mesh, then reused)
        "t_total": _phase(s, "total") - _phase(s, "warmup"), "t_setup": _phase(s, "setup"),
        "t_warmup": _phase(s, "warmup"),
        "t_ep": _phase(s, "ep"), "t_mechanics": _phase(s, "mechanics"),
        "t_krylov": _phase(s, "KSPSolve") - _phase(s, "PCSetUp"),
        "t_output": _phase(s, "output") + _phase(s, "checkpoint"),
        "t_contact": sum(_phase(s, p) for p in ("contact.update", "contact.tangent",
                                                 "contact.refresh")),
        "peak_rss_MiB": s["memory"]["peak_rss_per_rank_MiB"],
    }


def _calls(s: dict, name: str) -> int:
    return int(s["phases"].get(name, {}).get("calls", 0))
