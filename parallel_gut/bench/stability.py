"""``bench stability``: where the solvers of the default coupled scene hold, where they fail,
and how (issue 12; refreshed on today's defaults in issue 26).

Sweeps around the default ``mesentery`` scene, one parameter at a time. The centre of every
sweep is the scene as users run it: :data:`DEFAULTS` is read from its configuration (law,
beta, solver, element, Newton tolerance, mesh; tests/test_stability.py fails when the two
differ); only the window is the bench's own (the stored 100 s EP warm-up, a coupled window
100 -> :data:`END_TIME_S` s, no field output). The sweeps:

* ``contact.penalty_scale`` over four decades (0.01 ... 100; default 1),
* ``ep.dt_s`` over two decades (0.01 ... 1 s; default 0.1) with the mechanics interval held
  at 1 s (``coupling.mechanics_every`` = 1 s / dt), so that only the EP step changes,
* ``coupling.mechanics_every`` 1 ... 20 (default 10),
* the activation strength ``beta_l``, ``beta_c`` and both together, doubled from the
  default until a run fails (:data:`BETAS`); the strains saturate at
  ``mechanics.activation.max_shortening`` (0.5), so a last series raises that cap to its
  bound 0.9 at beta = 2.4,
* the mesh size ``geometry.tube.mesh_size_cm`` from 0.5 cm over the coarse 0.35 cm to a
  medium 0.2 cm (the contact-surface size scaled alike),
* ``contact.augmented_lagrangian`` on (default off; also with penalty_scale 0.01),
* ``mechanics.linear_solver`` direct, fieldsplit-boomeramg and fieldsplit-legacy,
* ``mechanics.element`` P2-P1,
* the time-step cut-back: ``mechanics.increments.max_cutbacks`` 0 and 2 (default 8),
* ``mechanics.newton_rtol`` 1e-9 and 1e-4.

Every run is a subprocess, ``python -m parallel_gut mesentery --set ... --out DIR``, and is
classified from its exit status and outputs:

``converged``       exit 0, no cut-backs, no shortened EP step, no model violation
``recovered``       exit 0 after mechanics cut-backs or sub-stepped EP reaction steps
``flagged``         exit 0 but ``results.violations`` is not empty (interpenetration or
                    volume loss beyond the stated tolerances, docs/stability.md): finite
                    but not a valid answer, so not converged
``failed_cleanly``  exit 3, a message naming step, time and quantity, ``summary.json`` with
                    ``failed`` and a readable checkpoint with finite arrays
and anything else, each a bug to fix: ``nan_in_output`` (exit 0 with NaN in probes.csv or
the summary), ``failed_unclean`` (exit 3 without message, summary or a finite checkpoint),
``hang`` (no end within :data:`TIMEOUT_S`), ``crash`` (exit 1, a traceback, a signal),
``refused_input`` (exit 2: the sweep asked for an invalid value).

Results go to ``stability.json`` (``runs``: swept parameters, outcome, wall_s, newton_its,
cutbacks, max_penetration_over_h, volume_defect, ...) and ``stability.png`` (the map) in the
output directory, rewritten after every run; runs not yet done are listed as ``pending``.
The run directories live in ``results/stability-runs/``; a run whose directory already holds
a ``record.json`` for the same settings is not repeated (an interrupted sweep resumes).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from parallel_gut.bench.common import prepare, pyplot, save

NAME = "stability"
SCENE = "mesentery"
END_TIME_S = 106.0
#: the window: the first 6 coupled seconds after a 100 s warm-up (the law, solver, element,
#: tolerances and mesh are the default scene's, read from it below)
BASE = ["warmup.duration_s=100", f"time.end_time_s={END_TIME_S:g}", "output.fields=false"]
#: swept parameter -> its configuration key
KEYS = {"penalty_scale": "contact.penalty_scale", "dt_s": "ep.dt_s",
        "mechanics_every": "coupling.mechanics_every",
        "beta_l": "mechanics.activation.beta_l", "beta_c": "mechanics.activation.beta_c",
        "max_shortening": "mechanics.activation.max_shortening",
        "mesh_size_cm": "geometry.tube.mesh_size_cm",
        "augmented_lagrangian": "contact.augmented_lagrangian",
        "linear_solver": "mechanics.linear_solver", "element": "mechanics.element",
        "max_cutbacks": "mechanics.increments.max_cutbacks",
        "newton_rtol": "mechanics.newton_rtol"}


def scene_defaults() -> dict:
    """Every swept parameter's value in the default scene, read from its configuration (so
    that the sweep's centre is the code users run; tests/test_stability.py checks it)."""
    from parallel_gut import config
    table = config.to_dict(config.load(SCENE, []))

    def value(key):
        node = table
        for part in key.split("."):
            node = node[part]
        return node
    return {name: value(key) for name, key in KEYS.items()}


DEFAULTS = scene_defaults()
CONTACT_MESH_RATIO = 0.25 / 0.35      # contact-surface size / mesh size of the scene
TIMEOUT_S = 3600
WORK = Path("results") / "stability-runs"
ROOT = Path(__file__).resolve().parents[2]


def _settings(p: dict) -> list[str]:
    """The --set list of one run's parameters (only those that differ from the scene's)."""
    out = list(BASE)
    for name, key in KEYS.items():
        if name != "mesh_size_cm" and p[name] != DEFAULTS[name]:
            value = str(p[name]).lower() if isinstance(p[name], bool) else p[name]
            out.append(f"{key}={value}")
    if p["mesh_size_cm"] != DEFAULTS["mesh_size_cm"]:
        h = p["mesh_size_cm"]
        out += [f"geometry.tube.mesh_size_cm={h:g}",
                f"geometry.tube.contact_mesh_size_cm={round(CONTACT_MESH_RATIO * h, 3):g}"]
    return out


def _case(sweep: str, **changes) -> dict:
    return {"sweep": sweep, **DEFAULTS, **changes}


def plan(quick: bool = False) -> list[dict]:
    """The fixed part of the sweep (the beta series are extended while they hold)."""
    if quick:
        return [_case("default"), _case("ep_dt", dt_s=1.0, mechanics_every=1),
                _case("penalty_scale", penalty_scale=0.01)]
    cases = [_case("default")]
    cases += [_case("penalty_scale", penalty_scale=v)
              for v in (0.01, 0.03, 0.1, 0.2, 0.3, 3.0, 10.0, 30.0, 100.0)]
    cases += [_case("ep_dt", dt_s=dt, mechanics_every=max(1, round(1.0 / dt)))
              for dt in (0.01, 0.02, 0.05, 0.2, 0.5, 1.0)]
    cases += [_case("mechanics_every", mechanics_every=n) for n in (1, 2, 5, 20)]
    cases += [_case("augmented_lagrangian", augmented_lagrangian=True),
              _case("augmented_lagrangian", augmented_lagrangian=True, penalty_scale=0.01)]
    cases += [_case("linear_solver", linear_solver=v)
              for v in ("direct", "fieldsplit-boomeramg", "fieldsplit-legacy")]
    cases += [_case("mesh_size", mesh_size_cm=h) for h in (0.5, 0.3, 0.25, 0.2)]
    cases += [_case("element", element="P2-P1")]
    cases += [_case("max_cutbacks", max_cutbacks=n) for n in (0, 2)]
    cases += [_case("newton_rtol", newton_rtol=v) for v in (1e-9, 1e-4)]
    return cases


#: the activation strength doubled from the default's until a run fails
BETAS = tuple(DEFAULTS["beta_l"] * 2 ** k for k in range(1, 6))
#: the series run in order while they hold: each ends at its first run that fails (the
#: activation strength "until the wall fails"); beyond beta ~ 1 the strains saturate at
#: max_shortening, so the last series raises that cap (at beta = 2.4) towards its bound 0.9
SERIES = {"beta_l": [{"beta_l": b} for b in BETAS],
          "beta_c": [{"beta_c": b} for b in BETAS],
          "beta_both": [{"beta_l": b, "beta_c": b} for b in BETAS],
          "max_shortening": [{"beta_l": 2.4, "beta_c": 2.4, "max_shortening": m}
                             for m in (0.6, 0.7, 0.8, 0.9)]}


# --------------------------------------------------------------------------------------------
# One run
def _env() -> dict:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for key in list(env):   # the parent's MPI singleton must not leak into the child's
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_", "OMPI_MCA_ess",
                           "OMPI_FILE_LOCATION", "OMPI_UNIVERSE_SIZE", "OMPI_APP_CTX",
                           "OMPI_FIRST_RANKS", "OMPI_NUM_APP_CTX", "OMPI_ARGV",
                           "OMPI_MCA_pmix", "OMPI_MCA_initial_wdir", "OMPI_MCA_orte_ess")):
            env.pop(key)
    return env


def _case_id(case: dict) -> str:
    parts = [case["sweep"]] + [f"{k}={case[k]}" for k in DEFAULTS if case[k] != DEFAULTS[k]]
    return "_".join(parts).replace("=", "-").replace(".", "p")


def run_case(case: dict, work: Path, timeout: float = TIMEOUT_S) -> dict:
    """Run one case in a subprocess and classify it (the record also lands in
    ``DIR/record.json``; an existing record for the same settings is returned as is)."""
    folder = work / _case_id(case)
    sets = _settings(case)
    record_file = folder.with_name(folder.name + ".record.json")
    if record_file.exists():
        old = json.loads(record_file.read_text())
        if old.get("set") == sets:
            return {**{k: case[k] for k in ("sweep", *DEFAULTS)}, **old}
    cmd = [sys.executable, "-m", "parallel_gut", SCENE]
    for s in sets:
        cmd += ["--set", s]
    cmd += ["--out", str(folder)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
        status = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)      # the run's own process group
        stdout, stderr = proc.communicate()
        status = None
    wall = time.perf_counter() - t0
    record = {**{k: case[k] for k in ("sweep", *DEFAULTS)}, "set": sets,
              "exit_status": status, "wall_s": wall,
              **classify(status, folder, stdout, stderr)}
    record_file.parent.mkdir(parents=True, exist_ok=True)
    record_file.write_text(json.dumps(record, indent=1) + "\n")
    return record


def _finite_checkpoint(folder: Path) -> tuple[bool, str]:
    """Whether ``folder`` is a checkpoint that loads and holds finite arrays only."""
    try:
        from mpi4py import MPI
        from parallel_gut.io import checkpoint
        arrays, meta = checkpoint.load(folder, MPI.COMM_SELF)
    except Exception as err:  # noqa: BLE001 -- any reason it cannot be read is the answer
        return False, f"unreadable checkpoint: {type(err).__name__}: {err}"
    from parallel_gut.guards import nonfinite_arrays
    bad = nonfinite_arrays(arrays)
    return (not bad), (f"non-finite arrays in the checkpoint: {bad}" if bad else "")


def _nan_in_probes(folder: Path) -> bool:
    path = folder / "probes.csv"
    if not path.exists():
        return False
    text = path.read_text().lower()
    return "nan" in text.split("\n", 1)[-1] or "inf" in text.split("\n", 1)[-1]


def classify(status, folder: Path, stdout: str, stderr: str) -> dict:
    """Outcome and figures of one finished (or killed) run, from its exit status, summary,
    probes and checkpoint."""
    tail = "\n".join((stderr or "").strip().splitlines()[-3:])
    out = {"outcome": None, "message": None, "newton_its": None, "cutbacks": None,
           "max_penetration_over_h": None, "volume_defect": None, "smallest_gap_cm": None,
           "peak_displacement_cm": None, "ep_shortened_steps": None, "violations": [],
           "failed": None, "time_reached_s": None}
    summary_file = folder / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else None
    if summary is not None:
        r = summary.get("results", {})
        mech = r.get("mechanics", {})
        out.update(newton_its=mech.get("newton_its"), cutbacks=mech.get("cutbacks"),
                   max_penetration_over_h=r.get("max_penetration_over_h"),
                   volume_defect=r.get("peak_volume_defect"),
                   smallest_gap_cm=r.get("smallest_gap_cm"),
                   peak_displacement_cm=r.get("peak_displacement_cm"),
                   ep_shortened_steps=r.get("ep", {}).get("reaction", {}).get("shortened_steps"),
                   violations=[v["kind"] for v in r.get("violations", [])],
                   time_reached_s=summary.get("time_reached_s"))
    if status is None:
        out.update(outcome="hang", message=f"no end within {TIMEOUT_S} s; killed")
    elif status == 0:
        if summary is None:
            out.update(outcome="crash", message="exit 0 without summary.json")
        elif _nan_in_probes(folder) or "NaN" in summary_file.read_text():
            out.update(outcome="nan_in_output", message="NaN in probes.csv or summary.json")
        elif out["violations"]:
            out.update(outcome="flagged", message="; ".join(
                v["message"] for v in summary["results"]["violations"]))
        elif (out["cutbacks"] or 0) > 0 or (out["ep_shortened_steps"] or 0) > 0:
            out.update(outcome="recovered")
        else:
            out.update(outcome="converged")
    elif status == 3:
        failed = (summary or {}).get("failed")
        ok, why = _finite_checkpoint(folder / "checkpoint") if failed and failed.get(
            "checkpoint") else (False, "no checkpoint")
        message = next((line for line in (stderr or "").splitlines()
                        if line.startswith("failed:")), None)
        if failed and ok and message and not _nan_in_probes(folder):
            out.update(outcome="failed_cleanly", message=failed["message"], failed=failed)
        else:
            out.update(outcome="failed_unclean", failed=failed,
                       message=why or message or tail)
    elif status == 2:
        out.update(outcome="refused_input", message=tail)
    else:
        out.update(outcome="crash", message=tail)
    if "Traceback" in (stderr or "") and out["outcome"] in ("converged", "recovered",
                                                             "flagged", "failed_cleanly"):
        out.update(outcome="crash", message="traceback on stderr: " + tail)
    return out


# --------------------------------------------------------------------------------------------
# The sweep
def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    if comm.rank != 0:       # the runs are subprocesses of rank 0
        comm.barrier()
        return {}
    work = WORK / ("quick" if quick else "full")
    work.mkdir(parents=True, exist_ok=True)
    cases = plan(quick)
    series = {} if quick else SERIES
    runs: list[dict] = []
    pending = [dict(c) for c in cases] + [
        _case(name, **changes) for name, steps in series.items() for changes in steps]

    def write() -> dict:
        return _write(out, runs, pending, comm, quick)

    for case in cases:
        runs.append(_report(run_case(case, work)))
        pending.remove(case)
        write()
    for name, steps in series.items():
        for changes in steps:
            case = _case(name, **changes)
            runs.append(_report(run_case(case, work)))
            pending.remove(case)
            if runs[-1]["outcome"] not in ("converged", "recovered", "flagged"):
                pending = [c for c in pending if c["sweep"] != name]   # failed: series ends
            write()
            if not any(c["sweep"] == name for c in pending):
                break
    data = write()
    comm.barrier()
    return data


def _report(record: dict) -> dict:
    changed = {k: record[k] for k in DEFAULTS if record[k] != DEFAULTS[k]}
    print(f"{record['sweep']:22s} {str(changed):44s} -> {record['outcome']:15s} "
          f"{record['wall_s']:7.1f} s  newton {record['newton_its']}  cutbacks "
          f"{record['cutbacks']}  pen/h {_fmt(record['max_penetration_over_h'])}  "
          f"dV {_fmt(record['volume_defect'])}"
          + (f"  | {record['message'][:120]}" if record["message"] else ""), flush=True)
    return record


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def _write(out: Path, runs: list[dict], pending: list[dict], comm, quick: bool) -> dict:
    from parallel_gut.recorder import PENETRATION_TOLERANCE_H, VOLUME_DEFECT_BOUND
    outcomes = {}
    for r in runs:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    data = {"scene": SCENE, "window_s": [100.0, END_TIME_S], "defaults": DEFAULTS,
            "quick": quick, "tolerances": {"penetration_over_h": PENETRATION_TOLERANCE_H,
                                           "volume_defect": VOLUME_DEFECT_BOUND},
            "outcomes": outcomes, "runs": runs,
            "pending": [{k: c[k] for k in ("sweep", *DEFAULTS)} for c in pending]}
    fig = _figure(runs) if runs else None
    saved = save(out, NAME, data, comm, fig)
    if fig is not None:
        pyplot().close(fig)
    return saved


COLOURS = {"converged": "tab:green", "recovered": "tab:olive", "flagged": "tab:orange",
           "failed_cleanly": "tab:blue", "nan_in_output": "tab:red", "failed_unclean": "tab:red",
           "hang": "black", "crash": "tab:red", "refused_input": "tab:gray"}
SWEEP_AXIS = {"penalty_scale": "penalty_scale", "ep_dt": "dt_s",
              "mechanics_every": "mechanics_every", "beta_l": "beta_l", "beta_c": "beta_c",
              "beta_both": "beta_l", "mesh_size": "mesh_size_cm",
              "max_shortening": "max_shortening", "newton_rtol": "newton_rtol"}


def _figure(runs: list[dict]):
    """The stability map: one row per swept parameter, the value relative to its default
    on a log axis, a marker per run coloured by outcome."""
    plt = pyplot()
    rows = ["penalty_scale", "ep_dt", "mechanics_every", "beta_l", "beta_c", "beta_both",
            "max_shortening", "mesh_size", "newton_rtol"]
    fig, ax = plt.subplots(figsize=(10.5, 6.4), layout="constrained")
    default = next((r for r in runs if r["sweep"] == "default"), None)
    for y, sweep in enumerate(rows):
        key = SWEEP_AXIS[sweep]
        pts = [r for r in runs if r["sweep"] == sweep] + ([default] if default else [])
        for i, r in enumerate(pts):
            x = r[key] / DEFAULTS[key]
            ax.scatter(x, y, s=90, color=COLOURS.get(r["outcome"], "tab:red"),
                       edgecolor="k", zorder=3)
            if r is not default:   # labels alternate above and below: close points
                ax.annotate(f"{r[key]:g}", (x, y), textcoords="offset points",
                            xytext=(0, 8 if i % 2 == 0 else -15), ha="center", fontsize=7)
    # the switches and choices as extra rows: one square per variant, spaced along x
    extra = [("augmented_lagrangian", lambda r: "AL on" + (
                  "" if r["penalty_scale"] == DEFAULTS["penalty_scale"]
                  else f", penalty {r['penalty_scale']:g}")),
             ("linear_solver", lambda r: r["linear_solver"]),
             ("element", lambda r: r["element"]),
             ("max_cutbacks", lambda r: f"{r['max_cutbacks']} cut-backs")]
    for i, (sweep, label) in enumerate(extra):
        y = len(rows) + i
        for j, r in enumerate(r for r in runs if r["sweep"] == sweep):
            x = 5.0 ** j
            ax.scatter(x, y, s=90, color=COLOURS.get(r["outcome"], "tab:red"), edgecolor="k",
                       marker="s", zorder=3)
            ax.annotate(label(r), (x, y), textcoords="offset points",
                        xytext=(0, 8 if j % 2 == 0 else -15), ha="center", fontsize=7)
    labels = ["penalty_scale", "ep.dt_s (mech. every 1 s)", "mechanics_every",
              "beta_l", "beta_c", "beta_l = beta_c", "max_shortening (beta 2.4)",
              "mesh_size_cm", "newton_rtol"] + \
        ["augmented Lagrangian", "linear solver", "element", "cut-backs allowed"]
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xscale("log")
    ax.axvline(1.0, color="0.6", ls="--", lw=1)
    d = DEFAULTS
    ax.set_xlabel(f"value / default (defaults: penalty {d['penalty_scale']:g}, dt "
                  f"{d['dt_s']:g} s, every {d['mechanics_every']}, beta {d['beta_l']:g}, "
                  f"max_shortening {d['max_shortening']:g}, h {d['mesh_size_cm']:g} cm, "
                  f"Newton rtol {d['newton_rtol']:g}, {d['element']}, "
                  f"{d['linear_solver']});\nsquare rows: one variant each, spaced along x")
    ax.set_ylim(-0.7, len(labels) - 0.3)
    for outcome, colour in COLOURS.items():
        if any(r["outcome"] == outcome for r in runs):
            ax.scatter([], [], color=colour, edgecolor="k", label=outcome)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(f"stability map, {SCENE} (coarse), window 100-{END_TIME_S:g} s")
    ax.grid(axis="x", which="both", alpha=0.3)
    return fig
