"""``bench coupling-multirate``: what updating the mechanics only every N EP steps costs in
accuracy, and what it saves in time.

The ``mesentery`` scene on a coarse mesh, a 4 s coupled window after a 20 s EP warm-up,
N = 1, 2, 5, 10 (EP step 0.1 s, so mechanics every 0.1 ... 1 s). The reference is N = 1.
Error: the largest difference of the probe displacements at the output times (every 1 s),
relative to the largest reference displacement; also the peak displacement itself.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from parallel_gut import config
from parallel_gut import simulation
from parallel_gut.bench.common import ISOCHORIC_LAW_03, prepare, pyplot, save

SETTINGS = ["geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35",
            "output.fields=false", "output.lumen_probes=8", "warmup.duration_s=20",
            "time.end_time_s=24", "time.output_interval_s=1.0", *ISOCHORIC_LAW_03]


def _displacements(folder) -> np.ndarray:
    header = open(f"{folder}/probes.csv").readline().strip().split(",")
    rows = np.loadtxt(f"{folder}/probes.csv", delimiter=",", skiprows=1, ndmin=2)
    cols = [i for i, h in enumerate(header) if h.rsplit(".", 1)[-1] in ("u_x", "u_y", "u_z")]
    return rows[:, cols]


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    # The scene runs are scratch (only their probes are compared): not left next to the JSON.
    scratch = Path(comm.bcast(tempfile.mkdtemp(prefix="multirate-") if comm.rank == 0 else None))
    try:
        return _measure(out, scratch, comm, quick)
    finally:
        comm.barrier()
        if comm.rank == 0:
            shutil.rmtree(scratch, ignore_errors=True)


def _measure(out: Path, scratch: Path, comm, quick: bool) -> dict:
    values = (1, 5, 10) if quick else (1, 2, 5, 10)
    rows, ref = [], None
    for n in values:
        folder = scratch / f"N{n}"
        summary = simulation.run_scene(config.load("mesentery", SETTINGS + [f"coupling.mechanics_every={n}"]),
                             folder, comm)
        u = _displacements(folder)
        if ref is None:
            ref = u
        err = float(np.max(np.abs(u - ref)) / max(np.max(np.abs(ref)), 1e-300))
        mech = summary["results"]["mechanics"]
        rows.append({"mechanics_every": n, "mechanics_dt_s": n * summary["config"]["ep"]["dt_s"],
                     "mechanics_solves": mech["steps"], "newton_its": mech["newton_its"],
                     "probe_displacement_rel_error": err,
                     "peak_displacement_cm": summary["results"]["peak_displacement_cm"],
                     "wall_s": summary["phases"]["total"]["wall_s"],
                     "mechanics_wall_s": summary["phases"]["mechanics"]["wall_s"]})
        if comm.rank == 0:
            print(f"N={n:3d}: {mech['steps']} mechanics solves, error {err:.3e}, "
                  f"peak |u| {rows[-1]['peak_displacement_cm']:.4f} cm, wall {rows[-1]['wall_s']:.1f} s",
                  flush=True)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    a1.plot([r["mechanics_every"] for r in rows[1:]], [r["probe_displacement_rel_error"] for r in rows[1:]], "o-")
    a1.set(xlabel="N (EP steps per mechanics update)", ylabel="relative probe displacement error",
           xscale="log", yscale="log")
    a2.plot([r["mechanics_every"] for r in rows], [r["wall_s"] for r in rows], "s-")
    a2.set(xlabel="N", ylabel="wall time [s]", xscale="log")
    fig.suptitle("multirate staggering, mesentery (coarse), reference N = 1")
    return save(out, "coupling-multirate", {"settings": SETTINGS, "rows": rows}, comm, fig)
