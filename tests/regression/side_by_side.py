"""Wall time and answers of two checkouts' runs of one scene, side by side on one machine.

    .venv/bin/python tests/regression/side_by_side.py /work/baseline . --pairs 3 \
        --name default-vs-f9abbe2 [--ranks 2] [--scene mesentery] [-- extra CLI args]

A timing ratio means something only when both sides run on the same machine at the same time
of its load, so the runs alternate: baseline, current, baseline, current, ... (``--pairs``
of them), each from its own checkout (``python -m`` puts the working directory first on
``sys.path``, so each imports its own package), on one copy of one mesh cache (both sides
read the same mesh and partition it alike: ``SCOTCH_PTHREAD_NUMBER=1``). One untimed run of
each side first compiles its kernels and stores its EP warm-up. Extra CLI arguments after
``--`` go to the *current* side only (e.g. ``-- --set mechanics.element=P2-P1``), those of
``--baseline-args`` to the baseline.

Writes ``docs/bench/<name>.json`` (every run's phases and answers, the ratios of the means)
and ``<name>.png``; prints one line per run and the ratios. An EP-only scene (``--scene
ep-tube``) has no mechanics phase: its runs compare the EP and the whole run, with the EP's
CG iterations and first activation times as its answers.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[2]
PY = HERE / ".venv" / "bin" / "python"
ANSWERS = ("peak_displacement_cm", "peak_volume_defect", "smallest_gap_cm",
           "peak_contact_pressure_kPa")


def _run(checkout: Path, scene: str, ranks: int, args: list[str], out: Path, env) -> dict:
    cmd = ["mpirun", "-n", str(ranks), "-x", "PARALLEL_GUT_MESH_DIR", "-x",
           "SCOTCH_PTHREAD_NUMBER", str(PY), "-m", "parallel_gut", scene,
           "--set", "output.fields=false", *args, "--out", str(out)]
    proc = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"error: {checkout}: {shlex.join(cmd)} exited {proc.returncode}:\n"
                 f"{proc.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    phases, results = summary["phases"], summary["results"]
    mech = results.get("mechanics", {})
    activation = [p.get("first_activation_s") for p in results.get("probes", [])]
    return {"mechanics_wall_s": phases.get("mechanics", {}).get("wall_s", 0.0),   # EP scenes: 0
            "ep_wall_s": phases["ep"]["wall_s"], "total_wall_s": phases["total"]["wall_s"],
            "newton_its": mech.get("newton_its"), "krylov_its": mech.get("krylov_its"),
            "cutbacks": mech.get("cutbacks"), "dofs": mech.get("dofs"),
            "ep_linear_its": results.get("ep", {}).get("linear_its"),
            "first_activation_s": activation, **{k: results.get(k) for k in ANSWERS}}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("baseline", type=Path)
    parser.add_argument("current", type=Path)
    parser.add_argument("--scene", default="mesentery")
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--name", required=True)
    parser.add_argument("--baseline-args", default="")
    opts = parser.parse_args(argv)
    sides = {"baseline": (opts.baseline.resolve(), shlex.split(opts.baseline_args)),
             "current": (opts.current.resolve(), extra)}
    scratch = Path(tempfile.mkdtemp(prefix="side-by-side-"))
    shutil.copytree(HERE / "meshes", scratch / "meshes")
    env = {**os.environ, "PARALLEL_GUT_MESH_DIR": str(scratch / "meshes"),
           "SCOTCH_PTHREAD_NUMBER": "1", "OMPI_ALLOW_RUN_AS_ROOT": "1",
           "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    env.pop("PYTHONPATH", None)
    commits = {side: subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=path,
                                    capture_output=True, text=True).stdout.strip()
               for side, (path, _) in sides.items()}
    runs = {side: [] for side in sides}
    try:
        for side, (path, args) in sides.items():   # kernels and warm-up, untimed
            _run(path, opts.scene, opts.ranks, args + ["--set", "time.end_time_s=171"]
                 if opts.scene == "mesentery" else args, scratch / f"{side}-prime", env)
        for k in range(opts.pairs):
            for side, (path, args) in sides.items():
                row = _run(path, opts.scene, opts.ranks, args, scratch / f"{side}-{k}", env)
                runs[side].append(row)
                print(f"{side:8s} {k}: mechanics {row['mechanics_wall_s']:7.1f} s  EP "
                      f"{row['ep_wall_s']:6.1f} s  total {row['total_wall_s']:7.1f} s  Newton "
                      f"{row['newton_its']}  peak |u| {row['peak_displacement_cm']} cm  "
                      f"volume defect {row['peak_volume_defect']}  EP CG "
                      f"{row['ep_linear_its']}", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    mean = {side: {key: float(np.mean([r[key] for r in rows]))
                   for key in ("mechanics_wall_s", "ep_wall_s", "total_wall_s")}
            for side, rows in runs.items()}
    ratios = {key: mean["baseline"][key] / mean["current"][key] if mean["current"][key] else None
              for key in mean["current"]}
    result = {"scene": opts.scene, "ranks": opts.ranks, "pairs": opts.pairs,
              "commits": commits, "args": {s: a for s, (_, a) in sides.items()},
              "runs": runs, "mean": mean, "speedup_baseline_over_current": ratios}
    print("speed-up (baseline / current): " + ", ".join(
        f"{k.removesuffix('_wall_s')} {v:.2f}x" for k, v in ratios.items() if v))
    out = HERE / "docs" / "bench"
    (out / f"{opts.name}.json").write_text(json.dumps(result, indent=1) + "\n")
    _figure(result, out / f"{opts.name}.png")
    return 0


def _figure(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = [k for k in ("mechanics_wall_s", "ep_wall_s", "total_wall_s")
            if result["speedup_baseline_over_current"][k]]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.4 * len(keys), 4), layout="constrained")
    for ax, key in zip(axes, keys):
        for x, (side, rows) in enumerate(result["runs"].items()):
            values = [r[key] for r in rows]
            ax.scatter([x] * len(values), values, label=f"{side} ({result['commits'][side]})")
            ax.hlines(np.mean(values), x - 0.2, x + 0.2, color="k")
        ax.set_xticks([0, 1], list(result["runs"]))
        ax.set_xlim(-0.6, 1.6)
        ax.set_ylim(bottom=0)
        ax.set_title(f"{key.removesuffix('_wall_s')}: "
                     f"{result['speedup_baseline_over_current'][key]:.2f}x faster")
        ax.set_ylabel("wall time [s]")
    fig.suptitle(f"{result['scene']} on {result['ranks']} ranks, runs alternating "
                 f"(each dot one run; line: mean)")
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
