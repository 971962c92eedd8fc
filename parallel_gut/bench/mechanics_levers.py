"""Benchmark ``mechanics-levers``: the cost levers of the coarse default, each switched
alone against the default, side by side in one process (fast-and-accurate issue, item 1).

Every run is the default ``mesentery`` scene (coarse preset, the 170-205 s window after the
stored EP warm-up, field output off) on the ranks the benchmark is given. A run differs
from the default by ``--set`` keys and PETSc options only (set as if given on the command
line, :func:`parallel_gut.solvers.options.temporary`). The levers the default takes, each
switched back to what it replaced ("before: ..."):

- ``quadrature``: the P1-P1 energy at four points per tetrahedron instead of one
  (``mechanics.quadrature_degree=2``; the displacement gradient is constant per cell, the
  fibres and the active strains are P1);
- ``pc-persists``: the lagged preconditioner kept across Newton solves
  (``-mech_snes_lag_preconditioner_persists 1``) instead of rebuilt at each solve's first
  iteration;
- ``ew-rtol0``: a first Eisenstat-Walker forcing term of 1e-3 instead of 1e-2;
- ``newton-rtol``: Newton stopped at a residual reduction of 1e-9 (f9abbe2's) instead of
  1e-4 (the coarse preset's discretisation error in peak |u| is about 2 %); ``newton-1e-6``
  is the 1e-6 of sessions 14-19;
- ``gamg-cycle``: GAMG's smoothed aggregation and four Chebyshev sweeps per level on the
  displacement block instead of plain aggregation and two sweeps;
- ``coo-assembly``: the Jacobian assembled by dolfinx (MatSetValuesLocal of each cell
  matrix) instead of the kernels' matrices put in by one MatSetValuesCOO
  (``-mech_jacobian_coo 0``, solvers/coo_assembly.py);
- ``before``: all of these at once: f9abbe2's solver settings on today's code.

The levers measured and not taken: ``jit`` (kernels compiled with ``-O3 -march=native``
instead of dolfinx's ``-O2``), ``predictor`` (Newton started from the linear extrapolation
of the last two equilibria), ``lag-jacobian`` (the Jacobian re-assembled at every second
Newton iteration), ``ep-rtol`` (the EP diffusion's CG stopped at 1e-6 instead of 1e-10: its
answers would then differ between rank counts at about 1e-7), ``ep-jacobi`` (a Jacobi
preconditioner for the EP's CG instead of block Jacobi / ILU).

The answers are compared with the first default run: peak |u| over the window, the probe
displacements, the smallest gap and the peak contact pressure, the volume defect and the
first activation times. Wall times are the ``mechanics`` and ``ep`` phases of each run; the
default runs first, in the middle and last, so that the spread of its three runs shows the
machine's noise. The kernels of a new flag set are compiled in a short run before it is
timed.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from parallel_gut import config, simulation
from parallel_gut.bench.common import prepare, probe_displacements, pyplot, save
from parallel_gut.solvers.options import temporary

NAME = "mechanics-levers"
SCENE = "mesentery"
SETTINGS = ["output.fields=false"]
O3 = {"jit_cflags": "-O3 -march=native -g0"}

# (label, lever, --set keys, PETSc options (full names))
DEFAULT = ("default", None, [], {})
#: what each lever the default takes replaced
BEFORE = {"quadrature": (["mechanics.quadrature_degree=2"], {}),
          "pc-persists": ([], {"mech_snes_lag_preconditioner_persists": "1"}),
          "ew-rtol0": ([], {"mech_snes_ksp_ew_rtol0": "1e-3"}),
          "newton-rtol": (["mechanics.newton_rtol=1e-9"], {}),
          "gamg-cycle": ([], {"mech_fieldsplit_u_pc_gamg_agg_nsmooths": "1",
                              "mech_fieldsplit_u_mg_levels_ksp_max_it": "4"}),
          "coo-assembly": ([], {"mech_jacobian_coo": "0"})}
RUNS = [
    DEFAULT,
    ("before: quadrature degree 2", "quadrature", *BEFORE["quadrature"]),
    ("before: PC kept across solves", "pc-persists", *BEFORE["pc-persists"]),
    ("before: EW rtol0 1e-3", "ew-rtol0", *BEFORE["ew-rtol0"]),
    ("before: Newton rtol 1e-9", "newton-rtol", *BEFORE["newton-rtol"]),
    ("before: Newton rtol 1e-6", "newton-1e-6", ["mechanics.newton_rtol=1e-6"], {}),
    ("before: smoothed aggregation, 4 sweeps", "gamg-cycle", *BEFORE["gamg-cycle"]),
    ("before: dolfinx's cell-by-cell insertion", "coo-assembly", *BEFORE["coo-assembly"]),
    ("default (repeat)", None, [], {}),
    ("jit -O3 -march=native", "jit", [], O3),
    ("predictor linear", "predictor", ["mechanics.predictor=linear"], {}),
    ("Jacobian every 2nd it", "lag-jacobian", [], {"mech_snes_lag_jacobian": "2"}),
    ("EP CG rtol 1e-6", "ep-rtol", [], {"ep_split_ksp_rtol": "1e-6"}),
    ("EP CG + Jacobi", "ep-jacobi", [], {"ep_split_pc_type": "jacobi"}),
    ("before: all of them", "before", [k for keys, _ in BEFORE.values() for k in keys],
     {k: v for _, opts in BEFORE.values() for k, v in opts.items()}),
    ("default (repeat 2)", None, [], {}),
]
#: --quick: the default and one lever over the window's first 4 s (a smoke run of the bench)
QUICK_RUNS = [DEFAULT, RUNS[3]]   # the default and the first EW forcing term
QUICK_SETTINGS = ["time.end_time_s=174"]
#: a window of one output interval, to compile a run's kernels before it is timed
COMPILE_ONLY = ["time.end_time_s=171"]


def _first_activation(results: dict) -> np.ndarray:
    """First activation time at each probe [s] (NaN where the wave did not arrive)."""
    return np.array([np.nan if p.get("first_activation_s") is None
                     else float(p["first_activation_s"]) for p in results.get("probes", [])])


def _run(settings, options, folder: Path, comm) -> dict:
    cfg = config.load(SCENE, SETTINGS + settings)
    with temporary(options):
        return simulation.run_scene(cfg, folder, comm)


def _one(label, settings, options, folder: Path, comm, compiled: set) -> tuple[dict, dict]:
    key = (tuple(settings), options.get("jit_cflags"))
    if key not in compiled:          # the kernels of this run, compiled once, untimed
        _run(settings + COMPILE_ONLY, options, folder.with_name(folder.name + "-jit"), comm)
        compiled.add(key)
    summary = _run(settings, options, folder, comm)
    results, phases = summary["results"], summary["phases"]
    mech = results["mechanics"]
    row = {"label": label, "settings": settings,
           "options": {f"-{k}": v for k, v in options.items()},
           "mechanics_wall_s": phases["mechanics"]["wall_s"],
           "ep_wall_s": phases["ep"]["wall_s"],
           "total_wall_s": phases["total"]["wall_s"],
           "newton_its": mech["newton_its"], "krylov_its": mech["krylov_its"],
           "cutbacks": mech["cutbacks"], "steps": mech["steps"],
           "ep_linear_its": results.get("ep", {}).get("linear_its"),
           "peak_displacement_cm": results["peak_displacement_cm"],
           "smallest_gap_cm": results["smallest_gap_cm"],
           "peak_contact_pressure_kPa": results["peak_contact_pressure_kPa"],
           "peak_volume_defect": results.get("peak_volume_defect")}
    return row, {"u": probe_displacements(folder), "activation": _first_activation(results)}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    scratch = Path(comm.bcast(tempfile.mkdtemp(prefix="mech-levers-") if comm.rank == 0
                              else None))
    try:
        if quick:
            return _measure(out, scratch, comm, [(label, lever, QUICK_SETTINGS + settings,
                                                  options) for label, lever, settings, options
                                                 in QUICK_RUNS])
        return _measure(out, scratch, comm, RUNS)
    finally:
        comm.barrier()
        if comm.rank == 0:
            shutil.rmtree(scratch, ignore_errors=True)


def _differences(row: dict, series: dict, ref: dict, ref_series: dict) -> dict:
    def rel(key):
        a, b = row[key], ref[key]
        return abs(a / b - 1.0) if b else abs(a - b)
    u, u0 = series["u"], ref_series["u"]
    a, a0 = series["activation"], ref_series["activation"]
    both = np.isfinite(a) & np.isfinite(a0) if a.shape == a0.shape else np.zeros(0, bool)
    return {"peak_u_rel_diff": rel("peak_displacement_cm"),
            "probe_u_rel_diff": float(np.max(np.abs(u - u0)) / max(np.max(np.abs(u0)), 1e-300))
            if u.shape == u0.shape else float("nan"),
            "smallest_gap_diff_cm": abs(row["smallest_gap_cm"] - ref["smallest_gap_cm"]),
            "contact_pressure_rel_diff": rel("peak_contact_pressure_kPa"),
            "volume_defect_diff": abs((row["peak_volume_defect"] or 0.0)
                                      - (ref["peak_volume_defect"] or 0.0)),
            "first_activation_max_diff_s": float(np.max(np.abs(a[both] - a0[both])))
            if both.any() else 0.0}


def _measure(out: Path, scratch: Path, comm, runs) -> dict:
    rows, ref, ref_series, compiled = [], None, None, set()
    for i, (label, lever, settings, options) in enumerate(runs):
        row, series = _one(label, settings, options, scratch / f"run{i}", comm, compiled)
        row["lever"] = lever
        if ref is None:
            ref, ref_series = row, series
        row.update(_differences(row, series, ref, ref_series))
        rows.append(row)
        if comm.rank == 0:
            print(_line(row), flush=True)
    result = {"scene": SCENE, "settings": SETTINGS, "runs": rows, **_ratios(rows)}
    if comm.rank == 0:
        for lever, s in result["levers"].items():
            print(f"  {lever:13s} mechanics {s['mechanics_speedup']:.2f}x  EP "
                  f"{s['ep_speedup']:.2f}x  peak |u| {s['peak_u_rel_diff']:.1e}", flush=True)
        print(f"  default's spread over its repeats: mechanics "
              f"{result['default_mechanics_spread']:.1%}, EP {result['default_ep_spread']:.1%}",
              flush=True)
    return save(out, NAME, result, comm, figure=_figure(rows, result) if comm.rank == 0
                else None)


def _line(row) -> str:
    return (f"{row['label']:24s} mechanics {row['mechanics_wall_s']:7.2f} s  EP "
            f"{row['ep_wall_s']:6.2f} s  Newton {row['newton_its']:4d}  Krylov "
            f"{row['krylov_its']:5d}  cut-backs {row['cutbacks']}  peak |u| "
            f"{row['peak_displacement_cm']:.6f} cm ({row['peak_u_rel_diff']:.1e}; probes "
            f"{row['probe_u_rel_diff']:.1e})  p_c {row['contact_pressure_rel_diff']:.1e}")


def _ratios(rows) -> dict:
    """Speed-ups of each lever against the mean of the default's runs."""
    defaults = [r for r in rows if r["lever"] is None]
    mech0 = float(np.mean([r["mechanics_wall_s"] for r in defaults]))
    ep0 = float(np.mean([r["ep_wall_s"] for r in defaults]))
    spread = lambda key: (max(r[key] for r in defaults) - min(r[key] for r in defaults)) / \
        float(np.mean([r[key] for r in defaults]))  # noqa: E731
    levers = {r["lever"]: {"mechanics_speedup": mech0 / r["mechanics_wall_s"],
                           "ep_speedup": ep0 / r["ep_wall_s"],
                           "newton_its": r["newton_its"],
                           "peak_u_rel_diff": r["peak_u_rel_diff"],
                           "contact_pressure_rel_diff": r["contact_pressure_rel_diff"]}
              for r in rows if r["lever"] is not None}
    return {"default_mechanics_wall_s": mech0, "default_ep_wall_s": ep0,
            "default_mechanics_spread": spread("mechanics_wall_s"),
            "default_ep_spread": spread("ep_wall_s"), "levers": levers}


def _figure(rows, result):
    plt = pyplot()
    fig, (ax_m, ax_e, ax_d) = plt.subplots(1, 3, figsize=(15, 5), sharey=True,
                                           layout="constrained")
    y = np.arange(len(rows))
    colours = ["0.55" if r["lever"] is None else "tab:green" if r["lever"] == "before"
               else "tab:blue" for r in rows]
    for ax, key, base, title in (
            (ax_m, "mechanics_wall_s", result["default_mechanics_wall_s"], "mechanics"),
            (ax_e, "ep_wall_s", result["default_ep_wall_s"], "EP")):
        ax.barh(y, [r[key] for r in rows], color=colours)
        for k, r in enumerate(rows):
            ax.text(r[key], k, f" {base / r[key]:.2f}x", va="center", fontsize=8)
        ax.set_xlabel(f"{title} wall time of the 35 s window [s]")
        ax.margins(x=0.2)
    ax_m.set_yticks(y, [r["label"] for r in rows])
    ax_m.invert_yaxis()
    floor = 1e-12
    ax_d.barh(y - 0.2, [max(r["peak_u_rel_diff"], floor) for r in rows], height=0.4,
              label="peak |u|")
    ax_d.barh(y + 0.2, [max(r["contact_pressure_rel_diff"], floor) for r in rows],
              height=0.4, label="peak contact pressure")
    ax_d.axvline(1e-3, color="k", lw=0.8, ls="--")
    ax_d.set_xscale("log")
    ax_d.set_xlim(floor, 1.0)
    ax_d.set_xlabel("relative change against the first default run")
    ax_d.legend(loc="lower right", fontsize=8)
    fig.suptitle("coarse mesentery window (170-205 s): each lever alone against the default "
                 f"(default's own spread: mechanics {result['default_mechanics_spread']:.0%})")
    return fig
