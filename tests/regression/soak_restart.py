"""Soak by restart chain (issue 26, item 7): ten consecutive restarts of the coupled scene,
each continuing the last one's checkpoint, on alternating 1 and 2 ranks, against the single
uninterrupted run.

    .venv/bin/python tests/regression/soak_restart.py [--restarts 10]

The scene is the coarse mesentery on the tests' small mesh (0.5 cm, 20 s warm-up stored),
window 20-31 s, one output and one checkpoint a second, Newton to 1e-9: the uninterrupted
run once on 1 and once on 2 ranks, then the chain 20 -> 21 (1 rank), and ten restarts
21 -> 22 (2 ranks), 22 -> 23 (1 rank), ..., 30 -> 31 (2 ranks). Every output row of every piece (the probes' |u|, potentials and pressures, probes.csv)
is compared with the uninterrupted runs' row at the same time, relative to the largest
value. Writes docs/bench/soak-restart.json and .png; exits 1 when a piece differs by more
than 1e-8.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[2]
PY = HERE / ".venv" / "bin" / "python"
SETTINGS = ["geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35",
            "output.fields=false", "output.lumen_probes=8", "coupling.mechanics_every=10",
            "warmup.duration_s=20", "time.output_interval_s=1.0", "checkpoint.interval_s=1.0",
            "mechanics.newton_rtol=1e-9"]
START, TOLERANCE = 20.0, 1e-8


def _run(ranks: int, end: float, out: Path, env, restart: Path | None = None) -> None:
    sets = [a for s in SETTINGS + [f"time.end_time_s={end}"] for a in ("--set", s)]
    cmd = ["mpirun", "-n", str(ranks), "--oversubscribe", "-x", "PARALLEL_GUT_MESH_DIR",
           "-x", "SCOTCH_PTHREAD_NUMBER", str(PY), "-m", "parallel_gut", "mesentery", *sets,
           "--out", str(out)]
    if restart is not None:
        cmd += ["--restart", str(restart)]
    proc = subprocess.run(cmd, cwd=HERE, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"error: {' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")


def _probes(folder: Path) -> np.ndarray:
    return np.loadtxt(folder / "probes.csv", delimiter=",", skiprows=1, ndmin=2)


def _difference(piece: np.ndarray, whole: np.ndarray) -> float:
    rows = [np.flatnonzero(np.isclose(whole[:, 0], t, atol=1e-9)) for t in piece[:, 0]]
    if not all(len(r) == 1 for r in rows):
        return float("inf")
    ref = whole[[r[0] for r in rows]]
    scale = max(1.0, float(np.max(np.abs(ref[:, 1:]))))
    return float(np.max(np.abs(piece[:, 1:] - ref[:, 1:])) / scale)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--restarts", type=int, default=10)
    opts = parser.parse_args(argv)
    scratch = Path(tempfile.mkdtemp(prefix="soak-"))
    if (HERE / "meshes").is_dir():
        shutil.copytree(HERE / "meshes", scratch / "meshes")
    env = {**os.environ, "PARALLEL_GUT_MESH_DIR": str(scratch / "meshes"),
           "SCOTCH_PTHREAD_NUMBER": "1", "OMPI_ALLOW_RUN_AS_ROOT": "1",
           "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    env.pop("PYTHONPATH", None)
    end = START + opts.restarts + 1     # piece 0 and the restarts, 1 s each
    try:
        whole = {}
        for ranks in (1, 2):
            _run(ranks, end, scratch / f"whole{ranks}", env)
            whole[ranks] = _probes(scratch / f"whole{ranks}")
        pieces, previous = [], None
        for k in range(opts.restarts + 1):
            ranks = 1 + k % 2
            folder = scratch / f"piece{k}"
            _run(ranks, START + k + 1, folder, env,
                 restart=previous / "checkpoint" if previous is not None else None)
            rows = _probes(folder)
            pieces.append({"piece": k, "ranks": ranks, "restarted": previous is not None,
                           "window_s": [float(rows[0, 0]), float(rows[-1, 0])],
                           **{f"difference_to_whole_on_{n}": _difference(rows, whole[n])
                              for n in (1, 2)}})
            print(f"piece {k:2d} on {ranks} rank(s), t = {rows[0, 0]:g}-{rows[-1, 0]:g} s: "
                  f"differs from the whole run on 1 rank by "
                  f"{pieces[-1]['difference_to_whole_on_1']:.1e}, on 2 ranks by "
                  f"{pieces[-1]['difference_to_whole_on_2']:.1e}", flush=True)
            previous = folder
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    worst = max(max(p["difference_to_whole_on_1"], p["difference_to_whole_on_2"])
                for p in pieces)
    result = {"scene": "mesentery", "settings": SETTINGS, "restarts": opts.restarts,
              "tolerance": TOLERANCE, "pieces": pieces, "worst_difference": worst,
              "whole_runs_differ_by": _difference(whole[2], whole[1]),
              "passed": worst <= TOLERANCE}
    out = HERE / "docs" / "bench"
    (out / "soak-restart.json").write_text(json.dumps(result, indent=1) + "\n")
    _figure(result, out / "soak-restart.png")
    print(f"worst difference {worst:.1e} (tolerance {TOLERANCE:g}); the two uninterrupted "
          f"runs differ by {result['whole_runs_differ_by']:.1e}")
    return 0 if result["passed"] else 1


def _figure(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    floor = 1e-17
    for n, marker in ((1, "o"), (2, "s")):
        ax.semilogy([p["window_s"][1] for p in result["pieces"]],
                    [max(p[f"difference_to_whole_on_{n}"], floor) for p in result["pieces"]],
                    marker, label=f"against the uninterrupted run on {n} rank(s)")
    ax.axhline(result["tolerance"], color="k", ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("end of the piece [s] (pieces alternate 1 and 2 ranks)")
    ax.set_ylabel("largest difference of probes.csv, relative")
    ax.set_title(f"{result['restarts']} consecutive restarts of the coarse mesentery scene")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
