"""``python -m parallel_gut results [--out docs/results.md] [--runs results] [--preset NAME]``:
the study that runs the paper's five scenes and writes their comparison page.

Runs each scene of :data:`parallel_gut.post.results.SCENES` (at the preset: coarse by
default, medium or full) into ``RUNS/<scene>`` unless a complete run of that preset is
already there (an interrupted or failed one is run again), then has
:func:`parallel_gut.post.results.write_page` write the page from the runs. A study, so it
lives with the benchmarks: it runs the model; post/ only reads what the runs wrote.
"""
from __future__ import annotations

import json
from pathlib import Path

from mpi4py import MPI

from parallel_gut import config, simulation
from parallel_gut.post.results import SCENES, stored_run, write_page


def run_missing(runs_dir: str | Path, comm=MPI.COMM_WORLD, preset: str = "") -> None:
    """Run the scenes whose complete run at ``preset`` ("" or "coarse": the default
    resolution) is not in ``runs_dir``; collective. A stored run of another preset is an
    error (the page would mix resolutions)."""
    runs_dir = Path(runs_dir)
    preset = "" if preset == "coarse" else preset
    sets = [f"scene.preset={preset}"] if preset else []
    cfgs = {name: config.load(name, sets) for name in SCENES}   # bad preset: fails first
    for name in SCENES:
        summary = runs_dir / name / "summary.json"
        stored, complete = comm.bcast(stored_run(summary) if comm.rank == 0 and summary.exists()
                                      else None, root=0) or (None, False)
        if stored is not None and (stored if stored != "coarse" else "") != preset:
            raise config.ConfigError(
                f"results: {summary.parent} was run at preset {stored or 'coarse'!r}, "
                f"not {preset or 'coarse'!r}; choose another --runs directory")
        if not complete:        # missing, interrupted or failed: run it (again) from the start
            if stored is not None and comm.rank == 0:
                print(f"results: {summary.parent} holds an incomplete run; running it again",
                      flush=True)
            simulation.run_scene(cfgs[name], runs_dir / name, comm)


def write(out_file: str | Path, runs_dir: str | Path, comm=MPI.COMM_WORLD,
          preset: str = "") -> Path:
    """Run the scenes missing in ``runs_dir`` at ``preset`` (:func:`run_missing`), then write
    the page on rank 0; returns its path (on every rank)."""
    run_missing(runs_dir, comm, preset)
    if comm.rank != 0:
        return Path(out_file)
    return write_page(out_file, runs_dir, preset, ablation=_ablation(preset))


#: ``bench ablation``'s committed runs (over the paper window)
ABLATION = Path("docs/bench/ablation.json")


def _ablation(preset: str) -> Path | None:
    """The committed ablation if it was run at ``preset`` (its table goes on that page)."""
    if not ABLATION.exists():
        return None
    settings = json.loads(ABLATION.read_text()).get("settings", [])
    return ABLATION if f"scene.preset={preset}" in settings else None
