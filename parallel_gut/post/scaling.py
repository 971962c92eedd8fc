"""``python -m parallel_gut scaling collect DIR... [--out FILE]``: a scaling study's runs ->
JSON + PNG (docs/scaling.md).

Each DIR is a run directory (summary.json, probes.csv) of the same scene on some number of
ranks. Runs on one mesh form a *strong* study; runs on a mesh family with about constant
dofs per rank (:func:`weak_mesh_sets`) a *weak* one. From each summary the study takes

* wall times: the whole run, the coupled window (the ``coupled.*`` log stages: the EP
  warm-up and the set-up -- mesh, JIT forms -- left out, since they are cached or done
  once), and the mechanics; per stage, and for the mechanics PETSc's own events of its
  Newton-Krylov solve in the ``coupled.mechanics`` stage (parallel_gut/timing.py);
* speed-up S = t_base / t_N against the run on the fewest ranks n_base, and parallel
  efficiency E = S n_base / N (strong) or t_base / t_N (weak, the dofs per rank held;
  ``efficiency_per_dof`` corrects it by the ratio of dofs per rank, which a gmsh family
  keeps only to about 15 %);
* counts, which do not depend on the machine: Newton and Krylov iterations (Krylov per
  Newton against the mechanics' dofs, and its growth per doubling of dofs), contact records
  each rank sent and received per search against the surface's sub-facets, and peak memory
  per rank;
* agreement: every run against the run on fewest ranks of the same mesh (its own study's
  base, or one of the ``references``: 1-rank runs of the weak study's meshes): the largest
  probe difference relative to the largest probe value, and peak |u|.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from parallel_gut.config import ConfigError
from parallel_gut.post.report import read_table

#: Stage groups of the coupled window (parallel_gut/timing.py STAGES)
COUPLED_STAGES = ("coupled.ep", "coupled.mechanics", "coupled.output")
#: PETSc events of the mechanics' solve reported per run (their coupled.mechanics stage) and
#: this package's phases inside the mechanics
MECHANICS_EVENTS = ("SNESSolve", "SNESFunctionEval", "SNESJacobianEval", "KSPSolve",
                    "PCSetUp", "PCApply", "MatAXPY")
MECHANICS_PHASES = ("mechanics.residual", "mechanics.jacobian", "contact.update",
                    "contact.search", "contact.exchange", "contact.tangent", "contact.refresh")


# --------------------------------------------------------------------------------------------
# The weak study's mesh family
def weak_mesh_sets(ranks: int, mesh_size_cm: float = 0.5, contact_mesh_size_cm: float = 0.35,
                   mode: str = "size", exponent: float = 0.5) -> list[str]:
    """The ``--set`` overrides of the weak study's mesh on ``ranks`` ranks.

    ``mode = "size"``: the U-tube's element sizes h = h_1 ranks^(-exponent) (the facing
    walls' size likewise). Cells ~ h^-2 while h exceeds the wall thickness (0.3 cm: one cell
    through the wall, the mesh is a meshed surface), ~ h^-3 once the wall is resolved; the
    default exponent 1/2 fits the first regime, where the studies of this machine are
    (measured with h_1 = 0.5 cm: 8 012, 15 272, 30 276, 74 192 mechanics dofs on 1, 2, 4,
    8 ranks, i.e. 7 600-9 300 per rank; with 1/3 the dofs per rank fell to 3 785 on 8).
    Use 1/3 for meshes finer than the wall. Every rank count gets its own gmsh mesh (made
    on rank 0, cached in meshes/).
    ``mode = "refine"``: the stored coarse mesh refined uniformly in parallel,
    ``geometry.refinements = k`` with 8^k = ranks (once that option exists; exactly 8x the
    cells per level, and no gmsh of the large mesh on one rank)."""
    if ranks < 1:
        raise ConfigError(f"scaling: ranks must be >= 1, not {ranks}")
    if mode == "size":
        f = ranks ** (-exponent)
        return ["--set", f"geometry.tube.mesh_size_cm={mesh_size_cm * f:.6g}",
                "--set", f"geometry.tube.contact_mesh_size_cm={contact_mesh_size_cm * f:.6g}"]
    if mode == "refine":
        k = round(math.log(ranks, 8))
        if 8 ** k != ranks:
            raise ConfigError(f"scaling: mode 'refine' needs ranks = 8^k (1, 8, 64, ...), "
                              f"not {ranks}")
        return ["--set", f"geometry.tube.mesh_size_cm={mesh_size_cm:.6g}",
                "--set", f"geometry.tube.contact_mesh_size_cm={contact_mesh_size_cm:.6g}",
                "--set", f"geometry.refinements={k}"]
    raise ConfigError(f"scaling: unknown mesh mode {mode!r} (size, refine)")


# --------------------------------------------------------------------------------------------
# One run
def _read(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.exists():
        raise ConfigError(f"{folder}: not a run directory (no summary.json)")
    summary = json.loads(path.read_text())
    if summary.get("interrupted") or "phases" not in summary:
        raise ConfigError(f"{folder}: the run did not finish (summary.json)")
    return summary


def _stage_value(phases: dict, name: str, key: str, stage: str | None = None):
    """``key`` (wall_s, calls) of phase ``name``, over the run or in one log ``stage``;
    0 where the phase (or its stage) is absent."""
    entry = phases.get(name)
    if entry is None:
        return 0
    if stage is None:
        return entry[key]
    return entry.get("stages", {}).get(stage, {}).get(key, 0)


def _wall(phases: dict, name: str, stage: str | None = None) -> float:
    return float(_stage_value(phases, name, "wall_s", stage))


def _calls(phases: dict, name: str, stage: str | None = None) -> int:
    return int(_stage_value(phases, name, "calls", stage))


def _sum_lists(lists):
    """Element-wise sum of per-rank lists; None if any is missing."""
    lists = list(lists)
    if not lists or any(v is None for v in lists):
        return None
    return [int(x) for x in np.sum(np.array(lists, dtype=np.int64), axis=0)]


def run_record(folder) -> dict:
    """The study's numbers of one run directory (see the module docstring)."""
    folder = Path(folder)
    s = _read(folder)
    phases, results = s["phases"], s.get("results", {})
    stages = phases["total"].get("stages", {})
    mech = results.get("mechanics", {})
    contact = results.get("contact", {})
    ranks = int(s["ranks"])
    dofs = int(s["mesh"].get("mechanics_dofs", 0))
    searches = max(int(contact.get("updates", 0)) - int(contact.get("skipped", 0)), 0)
    pairs = list(contact.get("pairs", {}).values()) or [contact]   # several contact pairs:
    sent = _sum_lists(p.get("records_sent_per_rank") for p in pairs)   # their records add up
    received = _sum_lists(p.get("records_received_per_rank") for p in pairs)
    if sent is not None:
        contact = {**contact, "surface_sub_facets": sum(p.get("surface_sub_facets") or 0
                                                        for p in pairs)}
    record = {
        "folder": str(folder), "ranks": ranks, "scene": s.get("scene"),
        "cells": int(s["mesh"]["cells"]), "vertices": int(s["mesh"]["vertices"]),
        "mechanics_dofs": dofs, "dofs_per_rank": dofs / ranks,
        "mesh_size_cm": s["config"]["geometry"]["tube"]["mesh_size_cm"],
        "wall_s": {"total": float(phases["total"]["wall_s"]),
                   "coupled": sum(stages.get(k, {}).get("wall_s", 0.0) for k in COUPLED_STAGES),
                   "mechanics": _wall(phases, "mechanics"), "ep": _wall(phases, "ep")},
        "stages_wall_s": {k: v["wall_s"] for k, v in stages.items()},
        "mechanics_events": {n: {"wall_s": _wall(phases, n, "coupled.mechanics"),
                                 "calls": _calls(phases, n, "coupled.mechanics")}
                             for n in MECHANICS_EVENTS if n in phases},
        "mechanics_phases": {n: {"wall_s": _wall(phases, n), "calls": _calls(phases, n)}
                             for n in MECHANICS_PHASES if n in phases},
        "newton_its": int(mech.get("newton_its", 0)), "krylov_its": int(mech.get("krylov_its", 0)),
        "krylov_its_per_newton": float(mech.get("krylov_its", 0)) / max(mech.get("newton_its", 0), 1),
        "peak_rss_per_rank_MiB": float(s.get("memory", {}).get("peak_rss_per_rank_MiB", 0.0)),
        "peak_displacement_cm": results.get("peak_displacement_cm"),
    }
    if sent is not None:
        per = max(searches, 1)
        record["contact"] = {
            "searches": searches, "surface_sub_facets": contact.get("surface_sub_facets"),
            "records_sent_per_rank_per_search": [v / per for v in sent],
            "records_received_per_rank_per_search": [v / per for v in received],
            "max_sent_per_search": max(sent) / per, "max_received_per_search": max(received) / per,
            "records_unpruned": contact.get("records_unpruned")}
        if contact.get("surface_sub_facets"):
            record["contact"]["max_received_over_surface"] = (
                max(received) / per / contact["surface_sub_facets"])
    return record


def agreement(folder, reference) -> dict:
    """``folder`` against ``reference`` (the same scene and mesh): the largest probe
    difference over the common output times relative to the largest |value| of the
    reference, and the relative difference of peak |u|."""
    a, b = (read_table(Path(f) / "probes.csv") for f in (folder, reference))
    out = {"reference": str(reference)}
    if a[0] and a[0] == b[0] and len(a[1]) and len(b[1]):
        common, ia, ib = np.intersect1d(np.round(a[1][:, 0], 9), np.round(b[1][:, 0], 9),
                                        return_indices=True)
        if len(common):
            da, db = a[1][ia, 1:], b[1][ib, 1:]
            scale = max(float(np.nanmax(np.abs(db))), 1e-300)
            out["max_probe_difference_rel"] = float(np.nanmax(np.abs(da - db)) / scale)
            out["common_output_times"] = int(len(common))
    pa = json.loads((Path(folder) / "summary.json").read_text())["results"].get(
        "peak_displacement_cm")
    pb = json.loads((Path(reference) / "summary.json").read_text())["results"].get(
        "peak_displacement_cm")
    if pa is not None and pb:
        out["peak_displacement_rel"] = abs(pa - pb) / abs(pb)
    return out


# --------------------------------------------------------------------------------------------
# The study
def collect(folders, references=()) -> dict:
    """The study of run directories ``folders`` (plus ``references`` for agreement only)."""
    if not folders:
        raise ConfigError("scaling collect: no run directories given")
    runs = sorted((run_record(f) for f in folders), key=lambda r: (r["ranks"], r["cells"]))
    refs = [run_record(f) for f in references]
    if len({r["scene"] for r in runs + refs}) > 1:
        raise ConfigError("scaling collect: the runs are of different scenes")
    kind = "strong" if len({(r["cells"], r["vertices"]) for r in runs}) == 1 else "weak"
    if kind == "weak" and len({r["ranks"] for r in runs}) < len(runs):
        raise ConfigError("scaling collect: a weak study has one run per rank count (give "
                          "runs of the same meshes on fewer ranks as --reference)")
    base = runs[0]
    for r in runs:
        speedup = {k: base["wall_s"][k] / r["wall_s"][k] if r["wall_s"][k] > 0 else None
                   for k in base["wall_s"]}
        r["speedup"] = speedup
        r["efficiency"] = {k: (None if v is None else
                               v * base["ranks"] / r["ranks"] if kind == "strong" else v)
                           for k, v in speedup.items()}
        if kind == "weak":   # the dofs per rank of a gmsh family are only about constant
            ratio = r["dofs_per_rank"] / base["dofs_per_rank"]
            r["efficiency_per_dof"] = {k: None if v is None else v * ratio
                                       for k, v in speedup.items()}
        same_mesh = [q for q in runs + refs if (q["cells"], q["vertices"]) ==
                     (r["cells"], r["vertices"]) and q["ranks"] < r["ranks"]]
        if same_mesh:
            ref = min(same_mesh, key=lambda q: q["ranks"])
            r["agreement"] = {"reference_ranks": ref["ranks"],
                              **agreement(r["folder"], ref["folder"])}
    growth = []
    for prev, r in zip(runs, runs[1:]):
        if r["mechanics_dofs"] > prev["mechanics_dofs"] and prev["krylov_its_per_newton"] > 0:
            doublings = math.log2(r["mechanics_dofs"] / prev["mechanics_dofs"])
            growth.append((r["krylov_its_per_newton"] / prev["krylov_its_per_newton"])
                          ** (1.0 / doublings))
    return {"kind": kind, "scene": base["scene"], "base_ranks": base["ranks"],
            "runs": runs, "references": refs,
            "krylov_growth_per_dof_doubling": growth,
            "timings_note": "wall times are of the machine the runs ran on; iteration, "
                            "record and memory figures are counts"}


def _legend_below(ax, ncol: int = 2, below: float = 0.15) -> None:
    """The axes' legend under its x axis labels (``below``: axes heights down from the
    axes' bottom), off the data; constrained layout makes room."""
    ax.legend(fontsize=8, ncol=ncol, loc="upper center", bbox_to_anchor=(0.5, -below),
              frameon=False)


def _mark_oversubscribed(ax, x, y, over) -> None:
    """Ring the points of runs with more ranks than the machine has cores."""
    x, y, over = np.asarray(x, float), np.asarray(y, float), np.asarray(over, bool)
    if over.any():
        ax.plot(x[over], y[over], "o", ms=13, mfc="none", mec="crimson", mew=1.5,
                label="oversubscribed", zorder=5)


def _rank_axis(ax, ranks) -> None:
    ax.set_xscale("log", base=2)
    ax.set_xticks(ranks, [str(n) for n in ranks])
    ax.minorticks_off()
    ax.set_xlabel("ranks")


def _speedup_panel(ax, study, ranks, over) -> None:
    runs = study["runs"]
    key = "speedup" if study["kind"] == "strong" else "efficiency"
    for measure, style in (("total", "o-"), ("coupled", "s-"), ("mechanics", "^-")):
        values = [r[key][measure] or np.nan for r in runs]
        ax.plot(ranks, values, style, label=measure)
    ideal = ranks / ranks[0] if study["kind"] == "strong" else np.ones_like(ranks, float)
    ax.plot(ranks, ideal, "k--", lw=0.8, label="ideal")
    _mark_oversubscribed(ax, ranks, [r[key]["total"] or np.nan for r in runs], over)
    ax.set(ylabel="speed-up" if key == "speedup" else "weak efficiency",
           title=f"{study['kind']} scaling: {study['scene']} (timings)")
    _rank_axis(ax, ranks)
    _legend_below(ax, 3)


def _bar_labels(runs, over) -> list[str]:
    return [f"{r['ranks']}r{' *' if o else ''}\n{r['mechanics_dofs'] // 1000}k"
            for r, o in zip(runs, over)]


def _stage_panel(ax, runs, over) -> None:
    bottom = np.zeros(len(runs))
    x = np.arange(len(runs))
    for stage in ("setup", "warmup", *COUPLED_STAGES):
        vals = np.array([r["stages_wall_s"].get(stage, 0.0) for r in runs])
        ax.bar(x, vals, bottom=bottom, label=stage)
        bottom += vals
    ax.set_xticks(x, _bar_labels(runs, over))
    ax.set(ylabel="wall [s]", title="wall time per log stage (timings)")
    _legend_below(ax, 3, 0.12)


def _events_panel(ax, runs, over) -> None:
    """Nested events overlap (PCSetUp partly inside PCApply): side by side, not stacked."""
    names = ["mechanics", "SNESJacobianEval", "SNESFunctionEval", "KSPSolve", "PCSetUp",
             "PCApply", "contact.update"]
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        vals = [r["wall_s"]["mechanics"] if name == "mechanics" else
                r["mechanics_events"].get(name, r["mechanics_phases"].get(name, {}))
                .get("wall_s", 0.0) for r in runs]
        ax.bar(np.arange(len(runs)) + (j - len(names) / 2 + 0.5) * width, vals, width,
               label=name)
    ax.set_xticks(np.arange(len(runs)), _bar_labels(runs, over))
    ax.set(ylabel="wall [s]", title="mechanics: phase and PETSc events (timings)")
    _legend_below(ax, 3, 0.12)


def _krylov_panel(ax, study, ranks, over) -> None:
    """Against ranks for a strong study (one mesh: the dofs do not change), against the
    dofs for a weak one (the growth per doubling of dofs), each point named by its ranks."""
    runs = study["runs"]
    its = [r["krylov_its_per_newton"] for r in runs]
    if study["kind"] == "strong":
        ax.plot(ranks, its, "o-", label=f"{runs[0]['mechanics_dofs']} mechanics dofs")
        _mark_oversubscribed(ax, ranks, its, over)
        _rank_axis(ax, ranks)
    else:
        dofs = [r["mechanics_dofs"] for r in runs]
        ax.plot(dofs, its, "o-", label="one mesh per rank count")
        _mark_oversubscribed(ax, dofs, its, over)
        for r, d, k in zip(runs, dofs, its):
            ax.annotate(f"{r['ranks']}r", (d, k), xytext=(4, -10), textcoords="offset points",
                        fontsize=8)
        ax.set(xscale="log", xlabel="mechanics dofs")
    ax.margins(x=0.1)
    ax.set(ylabel="Krylov its per Newton", ylim=(0, max(its) * 1.15),
           title="Krylov iterations per Newton (counts)")
    _legend_below(ax, 2)


def _contact_panel(ax, runs, over) -> None:
    with_contact = [(r, o) for r, o in zip(runs, over) if "contact" in r]
    if with_contact:
        cr = np.array([r["ranks"] for r, _ in with_contact])
        c = [r["contact"] for r, _ in with_contact]
        ax.plot(cr, [x["max_sent_per_search"] for x in c], "o-", label="max sent / rank")
        ax.plot(cr, [np.mean(x["records_sent_per_rank_per_search"]) for x in c], "s-",
                label="mean sent / rank")
        ax.plot(cr, [x["max_received_per_search"] for x in c], "^-",
                label="max received / rank")
        ax.plot(cr, [x["surface_sub_facets"] for x in c], "k--", lw=0.8,
                label="surface sub-facets (all)")
        _mark_oversubscribed(ax, cr, [x["max_sent_per_search"] for x in c],
                             [o for _, o in with_contact])
        _rank_axis(ax, cr)
        _legend_below(ax, 2)
    else:
        ax.text(0.5, 0.5, "no contact in this scene", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set(ylabel="records per search", title="contact records per rank (counts)")


def _memory_panel(ax, runs, ranks, over) -> None:
    rss = [r["peak_rss_per_rank_MiB"] for r in runs]
    ax.plot(ranks, rss, "o-", label="peak RSS")
    _mark_oversubscribed(ax, ranks, rss, over)
    ax.set(ylabel="MiB", ylim=(0, max(rss) * 1.15 if rss else None),
           title="peak memory per rank (max over ranks)")
    _rank_axis(ax, ranks)
    _legend_below(ax, 2)


def plot(study: dict, out_png, cores: int | None = None) -> None:
    """Speed-up / efficiency, per-stage breakdown, mechanics events, Krylov per Newton
    (against ranks, strong; against dofs, weak), contact records per rank, peak memory per
    rank. Runs on more ranks than ``cores`` (default: the study's ``cores`` if it records
    them, else this machine's, where ``scaling collect`` runs beside the runs) are marked
    oversubscribed: ringed, and ``*`` on the bar labels."""
    import os
    from parallel_gut.post.plotting import pyplot
    plt = pyplot()
    runs = study["runs"]
    ranks = np.array([r["ranks"] for r in runs])
    cores = cores or study.get("cores") or os.cpu_count() or 1
    over = ranks > cores
    fig, axes = plt.subplots(2, 3, figsize=(15, 10), layout="constrained")
    _speedup_panel(axes[0, 0], study, ranks, over)
    _stage_panel(axes[0, 1], runs, over)
    _events_panel(axes[0, 2], runs, over)
    _krylov_panel(axes[1, 0], study, ranks, over)
    _contact_panel(axes[1, 1], runs, over)
    _memory_panel(axes[1, 2], runs, ranks, over)
    if over.any():
        fig.suptitle(f"ringed / *: oversubscribed, more ranks than the {cores} cores of the "
                     "machine (their timings do not measure scaling; their counts do)",
                     fontsize=10)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def write(folders, out_file, references=()) -> Path:
    """collect + plot: ``out_file`` (JSON) and the PNG beside it."""
    study = collect(folders, references)
    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(study, indent=1) + "\n")
    plot(study, out.with_suffix(".png"))
    return out
