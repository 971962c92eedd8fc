"""Benchmark ``mechanics-solvers``: the mechanics' Newton-Krylov loop before and after issue 11,
lever by lever, on the coarse mesentery window.

Every run is the default ``mesentery`` scene (coarse preset: the same mesh, window 100-111 s
after the stored EP warm-up, coupling and contact), field output off, on the ranks the
benchmark is given, one after another in one process. Only the mechanics' solver options
differ: the preset ``mechanics.linear_solver`` and PETSc options set for that run as if given
on the command line (:func:`parallel_gut.solvers.options.temporary`). The levers
(mechanics/solver.py):

- ``pattern``: P = J + M_p updated by array copies on J's pattern (``pmat_reuse_pattern``)
  instead of a row-by-row MatCopy and MatAXPY at every Jacobian;
- ``lag``: the preconditioner rebuilt at every third Jacobian, across solves
  (``-snes_lag_preconditioner 3 -snes_lag_preconditioner_persists``);
- ``ew``: Eisenstat-Walker Krylov tolerances (rtol0 1e-3, capped at 1e-2) instead of 1e-8;
- ``gamg``: GAMG with the rigid-body modes on u instead of BoomerAMG's defaults;
- ``boomeramg``: BoomerAMG for 3-D elasticity (HMIS, ext+i, threshold 0.5, P_max 4, nodal).

Each lever is measured switched on in the legacy configuration and (``RUNS``: lag, ew, gamg)
switched off in the new default. ``PG_BENCH_FULL=1`` adds the BoomerAMG-settings and
pattern levers' other halves and repeats legacy and default at the end (on a shared machine
the spread of the repeats shows the noise of the wall times); the speed-up is the ratio of
the mean mechanics wall times of the legacy and default runs. The answers are compared with
the first legacy run: peak |u| over the window, the probe displacements at the output
times, the smallest gap and the largest contact pressure. Counts (Newton, Krylov, PCSetUp calls in the mechanics stage) do not depend
on the machine's load; wall times do.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from parallel_gut import config, simulation
from parallel_gut.bench.common import ISOCHORIC_LAW_03, prepare, probe_displacements, pyplot, save
from parallel_gut.solvers.options import temporary

NAME = "mechanics-solvers"
SCENE = "mesentery"
#: the window the committed figures were measured on (the default scene's before it became
#: 170-205 s): the first proximal contraction after a 100 s warm-up
SETTINGS = ["output.fields=false", "warmup.duration_s=100", "time.end_time_s=111",
            *ISOCHORIC_LAW_03]
PREFIX = "mech_"
LEGACY, DEFAULT = "fieldsplit-legacy", "fieldsplit"

_LAG_ON = {"snes_lag_preconditioner": 3, "snes_lag_preconditioner_persists": 1}
_LAG_OFF = {"snes_lag_preconditioner": 1, "snes_lag_preconditioner_persists": 0}
_EW_ON = {"snes_ksp_ew": 1, "snes_ksp_ew_rtol0": 1e-3, "snes_ksp_ew_rtolmax": 1e-2}
_GAMG = {"fieldsplit_u_pc_type": "gamg", "fieldsplit_u_pc_gamg_type": "agg",
         "fieldsplit_u_pc_gamg_threshold": 0.01, "fieldsplit_u_pc_gamg_square_graph": 1,
         "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
         "fieldsplit_u_mg_levels_pc_type": "jacobi", "fieldsplit_u_mg_levels_ksp_max_it": 4}
_BOOMERAMG = {"fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
              "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
              "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5,
              "fieldsplit_u_pc_hypre_boomeramg_P_max": 4,
              "fieldsplit_u_pc_hypre_boomeramg_nodal_coarsen": 1}

# (label, preset, options, lever, lever on?)
RUNS = [
    ("legacy", LEGACY, {}, None, None),
    ("default", DEFAULT, {}, None, None),
    ("legacy + pattern", LEGACY, {"pmat_reuse_pattern": 1}, "pattern", True),
    ("legacy + lag", LEGACY, _LAG_ON, "lag", True),
    ("legacy + ew", LEGACY, _EW_ON, "ew", True),
    ("legacy + gamg", LEGACY, _GAMG, "gamg", True),
    ("default - lag", DEFAULT, _LAG_OFF, "lag", False),
    ("default - ew", DEFAULT, {"snes_ksp_ew": 0}, "ew", False),
    ("default, boomeramg", "fieldsplit-boomeramg", {}, "gamg", False),
]
# More runs: each lever's other half, and the repeats that show the noise of a shared machine.
FULL_RUNS = RUNS + [
    ("legacy + boomeramg", LEGACY, _BOOMERAMG, "boomeramg", True),
    ("default - pattern", DEFAULT, {"pmat_reuse_pattern": 0}, "pattern", False),
    ("default (repeat)", DEFAULT, {}, None, None),
    ("legacy (repeat)", LEGACY, {}, None, None),
]
QUICK_RUNS = [r for r in RUNS if r[3] is None]


def _in_stage(phases: dict, event: str, key: str, stage: str = "coupled.mechanics"):
    """``key`` (calls, wall_s) of ``event`` in the log ``stage``, else over the run."""
    entry = phases.get(event, {})
    return entry.get("stages", {}).get(stage, {}).get(key, entry.get(key))


def _one(label, preset, options, folder: Path, comm) -> tuple[dict, np.ndarray]:
    cfg = config.load(SCENE, SETTINGS + [f"mechanics.linear_solver={preset}"])
    with temporary({PREFIX + k: str(v) for k, v in options.items()}):
        summary = simulation.run_scene(cfg, folder, comm)
    results, phases = summary["results"], summary["phases"]
    mech = results["mechanics"]
    row = {"label": label, "preset": preset, "options": {f"-{PREFIX}{k}": v
                                                        for k, v in options.items()},
           "mechanics_wall_s": phases["mechanics"]["wall_s"],
           "total_wall_s": phases["total"]["wall_s"],
           "newton_its": mech["newton_its"], "krylov_its": mech["krylov_its"],
           "krylov_its_per_newton": mech["krylov_its_per_newton"],
           "cutbacks": mech["cutbacks"],
           "pc_setup_calls": _in_stage(phases, "PCSetUp", "calls"),
           "jacobian_wall_s": _in_stage(phases, "SNESJacobianEval", "wall_s"),
           "ksp_wall_s": _in_stage(phases, "KSPSolve", "wall_s"),
           "peak_displacement_cm": results["peak_displacement_cm"],
           "smallest_gap_cm": results["smallest_gap_cm"],
           "peak_contact_pressure_kPa": results["peak_contact_pressure_kPa"]}
    return row, probe_displacements(folder)


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    scratch = Path(comm.bcast(tempfile.mkdtemp(prefix="mech-solvers-") if comm.rank == 0
                              else None))
    try:
        full = os.environ.get("PG_BENCH_FULL") == "1"
        return _measure(out, scratch, comm, QUICK_RUNS if quick else FULL_RUNS if full
                        else RUNS)
    finally:
        comm.barrier()
        if comm.rank == 0:
            shutil.rmtree(scratch, ignore_errors=True)


def _measure(out: Path, scratch: Path, comm, runs) -> dict:
    rows, ref, ref_u = [], None, None
    for i, (label, preset, options, lever, on) in enumerate(runs):
        row, u = _one(label, preset, options, scratch / f"run{i}", comm)
        row["lever"], row["lever_on"] = lever, on
        if ref is None:
            ref, ref_u = row, u
        row["peak_u_rel_diff"] = abs(row["peak_displacement_cm"]
                                     / ref["peak_displacement_cm"] - 1.0)
        row["probe_u_rel_diff"] = float(np.max(np.abs(u - ref_u))
                                        / max(np.max(np.abs(ref_u)), 1e-300))
        row["smallest_gap_diff_cm"] = abs(row["smallest_gap_cm"] - ref["smallest_gap_cm"])
        row["contact_pressure_rel_diff"] = abs(
            row["peak_contact_pressure_kPa"] / max(ref["peak_contact_pressure_kPa"], 1e-300)
            - 1.0)
        rows.append(row)
        if comm.rank == 0:
            print(_line(row), flush=True)
    result = {"scene": SCENE, "settings": SETTINGS, "reference": LEGACY, "runs": rows,
              **_speedups(rows)}
    if comm.rank == 0:
        print(f"mechanics speed-up, default against legacy (mean of the repeats): "
              f"{result['speedup']:.2f}x; largest peak |u| difference "
              f"{result['max_peak_u_rel_diff']:.1e}", flush=True)
        for lever, s in result["levers"].items():
            print(f"  {lever:10s} on in legacy: {s.get('on_in_legacy', float('nan')):.2f}x   "
                  f"off in default: {s.get('off_in_default', float('nan')):.2f}x slower",
                  flush=True)
    return save(out, NAME, result, comm, figure=_figure(rows, result) if comm.rank == 0
                else None)


def _line(row) -> str:
    return (f"{row['label']:22s} mechanics {row['mechanics_wall_s']:7.2f} s  Newton "
            f"{row['newton_its']:3d}  Krylov {row['krylov_its']:5d} "
            f"({row['krylov_its_per_newton']:5.1f}/Newton)  PCSetUp {row['pc_setup_calls']}  "
            f"peak |u| {row['peak_displacement_cm']:.6f} cm (rel. diff "
            f"{row['peak_u_rel_diff']:.1e}, probes {row['probe_u_rel_diff']:.1e})")


def _speedups(rows) -> dict:
    """Mechanics wall-time ratios: default against legacy (means of all their runs), each
    lever on in legacy (legacy / legacy + lever) and off in default (default - lever /
    default)."""
    def mean(preset):
        walls = [r["mechanics_wall_s"] for r in rows if r["lever"] is None
                 and r["preset"] == preset]
        return float(np.mean(walls)) if walls else float("nan")
    legacy, default = mean(LEGACY), mean(DEFAULT)
    levers = {}
    for r in rows:
        if r["lever"] is None:
            continue
        entry = levers.setdefault(r["lever"], {})
        if r["lever_on"]:
            entry["on_in_legacy"] = legacy / r["mechanics_wall_s"]
        else:
            entry["off_in_default"] = r["mechanics_wall_s"] / default
    return {"legacy_mechanics_wall_s": legacy, "default_mechanics_wall_s": default,
            "speedup": legacy / default, "levers": levers,
            "max_peak_u_rel_diff": max(r["peak_u_rel_diff"] for r in rows),
            "max_probe_u_rel_diff": max(r["probe_u_rel_diff"] for r in rows)}


def _figure(rows, result):
    plt = pyplot()
    fig, (ax_t, ax_k) = plt.subplots(1, 2, figsize=(13, 4.8))
    labels = [r["label"] for r in rows]
    y = np.arange(len(rows))
    colours = ["0.5" if r["preset"] == LEGACY else "tab:blue" for r in rows]
    ax_t.barh(y, [r["mechanics_wall_s"] for r in rows], color=colours)
    for k, r in enumerate(rows):
        ratio = result["legacy_mechanics_wall_s"] / r["mechanics_wall_s"]
        ax_t.text(r["mechanics_wall_s"], k, f" {ratio:.2f}x", va="center", fontsize=8)
    ax_t.set_yticks(y, labels)
    ax_t.invert_yaxis()
    ax_t.set_xlabel("mechanics wall time of the window [s]")
    ax_t.set_title(f"coarse mesentery window: default {result['speedup']:.2f}x faster than "
                   "legacy")
    ax_k.barh(y - 0.2, [r["newton_its"] for r in rows], height=0.4, label="Newton")
    ax_k.barh(y + 0.2, [r["krylov_its"] / 10 for r in rows], height=0.4,
              label="Krylov / 10")
    ax_k.barh(y + 0.2, [(r["pc_setup_calls"] or 0) / 10 for r in rows], height=0.15,
              color="k", label="PCSetUp calls / 10")
    ax_k.set_yticks(y, [f"{r['peak_u_rel_diff']:.0e}" for r in rows])
    ax_k.invert_yaxis()
    ax_k.set_ylabel("peak |u| rel. difference vs legacy")
    ax_k.set_xlabel("iterations")
    ax_k.legend(fontsize=8)
    fig.tight_layout()
    return fig
