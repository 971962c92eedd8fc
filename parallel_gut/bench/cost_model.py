"""``bench cost-model``: a cost model for the paper's scale (issue 11, item 6), calibrated on
runs made here, checked against runs made here, and projected to the ``full`` preset.

The runs (five calibration runs of the coarse meshes on 1 and 2 ranks, two validation runs
of the refined mesh) and how they are measured: :mod:`parallel_gut.bench.cost_model_runs`;
the figure: :mod:`parallel_gut.bench.cost_model_figure`. This module is the model, its
calibration, validation and projection.

Model (``predict``): the wall time of a run on P ranks is the sum of

- EP: ``steps x c_ep x N_ep / P / eff(P, N_ep / P)``;
- mechanics: ``newton x N_m x (a + b k) / P / eff(P, N_m / P)``, k = Krylov iterations per
  Newton iteration, a = everything per Newton iteration but the Krylov iterations
  (assembly, PC set-up, line search), b = one Krylov iteration (PC apply, MatMult, the
  orthogonalisation), both per dof;
  with self-contact, a is a_c, calibrated on the contact scene: it includes the searches,
  partner refreshes, contact tangent and extra pairing rounds per Newton iteration (whole-
  system work, hence per dof: the contact tangent itself, O(contact points), is a small part);
- output: ``outputs x c_out x N_m / P``;
- network (P > 2 only; nothing to measure on one host): per Krylov iteration two
  Allreduces of ``LATENCY_S x log2 P`` and ``2 x AMG_LEVELS`` neighbour messages of
  ``LATENCY_S``; per contact update one Allgather of the ranks' boxes ``LATENCY_S x log2 P``
  and an Alltoallv of the facet records at ``BANDWIDTH_B_S``.

``eff(P, n) = 1 / (1 + w (P - 1)^(1/2) n^(-1/3))``: the parallel overhead is the ghost
layer (surface over volume of a subdomain of n dofs) times the number of neighbours' growth;
w is calibrated per component from the 1 -> 2 rank runs of the coarse mesh. With the cores
shared (load 4-12 while these were measured), a 2-rank run also waits for its partner rank
whenever that one is descheduled, which no load factor removes: the measured w are upper
bounds. The projection uses ``PROJECTION_W`` = 0.8, from the 1 -> 2 speed-up of the mechanics
measured on an idle machine (issue 11: 1.92x at 15 260 dofs, i.e. 7 630 per rank), and gives
the totals with the w measured here too (``total_s_with_measured_w``).

Calibration: c_ep from mesentery-1 (EP phase / EP steps / EP dofs); a, b from mechanics-1
(its mechanics phase, Newton and Krylov counts); a_c from mesentery-1 (its mechanics phase
less b at its own Krylov count); c_out from the output phases; w from the 2-rank runs; the
Krylov growth per doubling of dofs, the growth of a and b per dof (a ~ N^alpha_a, b ~
N^alpha_b: caches, AMG levels) and the set-up's fixed and per-cell parts (t_setup = s0 +
s1 cells / P) from mechanics-1 and mechanics-h025-1 (2x the dofs).
Timings on this shared 2-core machine are turned into dedicated-core timings by the run's
CPU time: ``load = wall / (CPU time / ranks)`` (> 1 when other jobs share the cores), and every
phase is divided by it (assumption: the load is even over the run). Counts (Newton and Krylov
iterations, dofs, cells, steps) are not timings and are used as measured.

Validation: the model predicts the calibration runs (in-sample) and the refined runs
(out-of-sample: 8x the dofs) on 1 and 2 ranks, both with the Krylov and Newton counts
extrapolated from the coarse runs (the Krylov growth per doubling of dofs measured between
the 0.35 and 0.25 cm meshes, the Newton iterations per solve of the coarse run) and with the
run's own counts; ``within_20_percent`` says whether every prediction is.

Projection: the ``full`` preset (mesh 0.12 / 0.08 cm, 640 s warm-up + 40 s coupled, EP dt 0.1 s,
mechanics every 2 EP steps, output every 0.2 s) and a 10x larger mesh, on 1 and 2 ranks
(this machine) and on 16, 64, 256.
Its cells: ``mesh.estimate.estimate_cells`` times the measured ratio of actual to estimated cells
of the default mesh. Memory per rank: a base (the 1-rank coarse run's peak RSS less its
cells' share) + (cells / P + ghost layer) x bytes per cell (the mechanics' calibrated between
mechanics-1 and -h025-1, the EP's mesh/estimate.py's constant).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from parallel_gut.bench.common import prepare, save
from parallel_gut.bench.cost_model_figure import figure
from parallel_gut.bench.cost_model_runs import CALIBRATION, QUICK_RUNS, RUNS, measure
from parallel_gut.config import ConfigError, load
from parallel_gut.mesh.estimate import (BASE_BYTES_PER_RANK, BYTES_PER_CELL, bytes_per_cell,
                                         estimate_cells)

#: Assumptions of the projection (not measurable on one 2-core host)
LATENCY_S = 2e-6           # one MPI message / one Allreduce stage on the cluster's network
BANDWIDTH_B_S = 5e9        # per rank
PROJECTION_W = (2 / 1.92 - 1) * 7630 ** (1 / 3)   # = 0.82, see above
AMG_LEVELS = 8             # BoomerAMG levels at 1e6-1e7 dofs (halo exchanges per V-cycle x 2)
CONTACT_RECORD_BYTES = 200  # one facet record of the contact exchange (coordinates, ids)
VERTICES_PER_CELL = 1 / 4.0  # gmsh tube meshes (bench serial-steps: 1/3.0 at 0.35, 1/3.6 at 0.18)
CELLS_OVER_ESTIMATE = 1.22   # actual / estimated cells at 0.18 cm (bench serial-steps)
#: the projection's rank counts: this machine (1 and 2) and a cluster's
RANKS = (1, 2, 16, 64, 256)
TOLERANCE = 0.2


# --------------------------------------------------------------------------------------------
# Model
def _dedicated(run: dict) -> dict:
    """The run's phase times as on dedicated cores (divided by its load factor)."""
    d = dict(run["summary"])
    for key in list(d):
        if key.startswith("t_"):
            d[key] = d[key] / run["load"]
    return d


def calibrate(runs: dict) -> dict:
    m1, m2 = _dedicated(runs["mechanics-1"]), _dedicated(runs["mechanics-2"])
    p = {}
    # a, b: mechanics without contact, per dof
    p["b"] = m1["t_krylov"] / (m1["krylov"] * m1["mechanics_dofs"])
    p["a"] = (m1["t_mechanics"] - m1["t_krylov"]) / (m1["newton"] * m1["mechanics_dofs"])
    p["k0"], p["N0"] = m1["krylov"] / m1["newton"], m1["mechanics_dofs"]
    p["newton_per_solve"] = m1["newton"] / m1["mech_solves"]
    p["c_out"] = m1["t_output"] / max(m1["outputs"] * m1["mechanics_dofs"], 1)
    p["w_mech"] = _overhead(m1["t_mechanics"], m2["t_mechanics"], m1["mechanics_dofs"] / 2)
    # Krylov growth per doubling of dofs and the set-up's fixed and per-cell parts: from the
    # two mesh sizes (0.35 and 0.25 cm) on one rank
    p["krylov_growth"], p["setup_fixed_s"], p["alpha_a"], p["alpha_b"] = 1.0, 0.0, 0.0, 0.0
    p["setup_per_cell"] = m1["t_setup"] / m1["cells"]
    if "mechanics-h025-1" in runs:
        h = _dedicated(runs["mechanics-h025-1"])
        doublings = math.log2(h["mechanics_dofs"] / m1["mechanics_dofs"])
        # measured, but never below 1 in the model: a count that falls with the dofs (inexact
        # Newton adapts the Krylov tolerance) is not extrapolated downwards
        p["krylov_growth_measured"] = ((h["krylov"] / h["newton"]) / p["k0"]) ** (1 / doublings)
        p["krylov_growth"] = max(p["krylov_growth_measured"], 1.0)
        # per-dof costs that grow with the problem (caches, AMG levels): a ~ N^alpha_a,
        # b ~ N^alpha_b between the two sizes
        a_h = (h["t_mechanics"] - h["t_krylov"]) / (h["newton"] * h["mechanics_dofs"])
        b_h = h["t_krylov"] / (h["krylov"] * h["mechanics_dofs"])
        p["alpha_a"] = math.log(a_h / p["a"]) / math.log(h["mechanics_dofs"] / p["N0"])
        p["alpha_b"] = math.log(b_h / p["b"]) / math.log(h["mechanics_dofs"] / p["N0"])
        p["setup_per_cell"] = max(h["t_setup"] - m1["t_setup"], 0.0) / (h["cells"] - m1["cells"])
        p["setup_fixed_s"] = max(m1["t_setup"] - p["setup_per_cell"] * m1["cells"], 0.0)
    if "mechanics-h025-1" in runs:
        # the mechanics' memory per cell between the two mesh sizes, as this code takes it
        # (the COO assembly's arrays, about 7 KiB per P1-P1 cell, are not in mesh/estimate.py's
        # floor)
        lo, hi = runs["mechanics-1"]["summary"], runs["mechanics-h025-1"]["summary"]
        p["mechanics_bytes_per_cell"] = (hi["peak_rss_MiB"] - lo["peak_rss_MiB"]) * 2**20 \
            / (hi["cells"] - lo["cells"])
    p["base_MiB"] = {}
    for name in ("mechanics-1", "mesentery-1"):
        if name in runs:
            cfg = load(RUNS[name][0], RUNS[name][1])
            d = runs[name]["summary"]
            p["base_MiB"][_memory_kind(cfg)] = d["peak_rss_MiB"] \
                - d["cells"] * _bytes_per_cell(p, cfg) / 2**20
    p["w_setup"] = _overhead(m1["t_setup"] - p["setup_fixed_s"],
                             m2["t_setup"] - p["setup_fixed_s"], m1["cells"] / 2)
    if "mesentery-1" in runs:
        e1, e2 = _dedicated(runs["mesentery-1"]), _dedicated(runs["mesentery-2"])
        p["c_ep"] = e1["t_ep"] / (e1["ep_steps"] * e1["ep_dofs"])
        p["w_ep"] = _overhead(e1["t_ep"], e2["t_ep"], e1["ep_dofs"] / 2)
        # with contact: the per-Newton cost but the Krylov iterations, contact work included
        # (searches, partner refreshes, the contact tangent, the extra pairing rounds)
        n1 = e1["mechanics_dofs"]
        p["a_contact"] = (e1["t_mechanics"] - p["b"] * e1["krylov"] * n1) / (e1["newton"] * n1)
        p["w_mech_contact"] = _overhead(e1["t_mechanics"], e2["t_mechanics"], n1 / 2)
        p["contact_points0"], p["ep_dofs0"] = _contact_points(e1), e1["ep_dofs"]
        p["mesentery_newton_per_solve"] = e1["newton"] / e1["mech_solves"]
        p["mesentery_contact_updates_per_newton"] = e1["contact_updates"] / e1["newton"]
    return p


def _contact_points(d: dict) -> float:
    """Contact points of a run: the points paired at its end (results.contact.paired_points)."""
    return float(d.get("contact_points") or 0.0)


def _overhead(t1: float, t2: float, n_per_rank: float) -> float:
    """w of eff(2, n) = t1 / (2 t2) = 1 / (1 + w n^(-1/3)) (0 if the 2-rank run was faster
    than ideal)."""
    if t1 <= 0 or t2 <= 0:
        return 0.0
    eff = t1 / (2 * t2)
    return max(1 / eff - 1, 0.0) * n_per_rank ** (1 / 3)


def _eff(w: float, ranks: int, n_per_rank: float) -> float:
    if ranks == 1:
        return 1.0
    return 1.0 / (1.0 + w * math.sqrt(ranks - 1) * max(n_per_rank, 1.0) ** (-1 / 3))


def predict(p: dict, *, ranks: int, cells: float, mechanics_dofs: float, ep_dofs: float = 0,
            ep_steps: int = 0, mech_solves: int = 0, outputs: int = 0, contact_points: float = 0,
            newton: float | None = None, krylov: float | None = None,
            newton_per_solve: float | None = None, w: float | None = None) -> dict:
    """Predicted dedicated-core wall time [s] by component. ``w``: one parallel-overhead
    coefficient for every component instead of the calibrated ones."""
    n = mechanics_dofs
    if newton is None:
        newton = mech_solves * (newton_per_solve or p["newton_per_solve"])
    if krylov is None:
        k = p["k0"] * p["krylov_growth"] ** math.log2(max(n, 1) / p["N0"])
        krylov = newton * k
    t = {}
    t["setup"] = p["setup_fixed_s"] + p["setup_per_cell"] * cells / ranks \
        / _eff(p["w_setup"] if w is None else w, ranks, cells / ranks)
    a, w_mech = (p["a_contact"], p["w_mech_contact"]) if contact_points else (p["a"], p["w_mech"])
    if w is not None:
        w_mech = w
    # the per-dof growth goes with the dofs per rank (caches), never below the calibration's
    size = max(n / ranks / p["N0"], 1.0)
    a, b = a * size ** p["alpha_a"], p["b"] * size ** p["alpha_b"]
    t["mechanics"] = (newton * n * a + krylov * n * b) / ranks / _eff(w_mech, ranks, n / ranks)
    if ep_steps:
        t["ep"] = ep_steps * p["c_ep"] * ep_dofs / ranks \
            / _eff(p["w_ep"] if w is None else w, ranks, ep_dofs / ranks)
    t["output"] = outputs * p["c_out"] * n / ranks
    if ranks > 2:
        hops = math.log2(ranks)
        per_krylov = 2 * LATENCY_S * hops + 2 * AMG_LEVELS * LATENCY_S
        updates = newton * p.get("mesentery_contact_updates_per_newton", 0) if contact_points else 0
        records = contact_points / ranks ** (2 / 3)
        t["network"] = krylov * per_krylov + newton * 4 * LATENCY_S * hops \
            + ep_steps * 10 * 2 * LATENCY_S * hops \
            + updates * (LATENCY_S * hops + records * CONTACT_RECORD_BYTES / BANDWIDTH_B_S)
    t["stepping"] = sum(v for k, v in t.items() if k != "setup")
    t["total"] = t["stepping"] + t["setup"]
    t["newton"], t["krylov"] = newton, krylov
    return t


def memory_per_rank_MiB(p: dict, cfg, cells: float, ranks: int) -> float:
    """Peak RSS per rank: a base (calibrated: the 1-rank coarse run less its cells) and the
    cells' share (the mechanics' bytes per cell calibrated between two mesh sizes, the EP's
    from mesh/estimate.py), with one layer of ghost cells round a cube-like subdomain."""
    per_cell = _bytes_per_cell(p, cfg)
    own = cells / ranks
    ghost = 6.0 * own ** (2 / 3) if ranks > 1 else 0.0
    base = p.get("base_MiB", {}).get(_memory_kind(cfg), BASE_BYTES_PER_RANK / 2**20)
    return base + (own + ghost) * per_cell / 2**20


def _bytes_per_cell(p: dict, cfg) -> float:
    """mesh/estimate.py's bytes per cell, with the mechanics' as calibrated where it is."""
    per_cell, _ = bytes_per_cell(cfg)
    if "mechanics" in cfg.scene.physics and "mechanics_bytes_per_cell" in p:
        per_cell += p["mechanics_bytes_per_cell"] - BYTES_PER_CELL["mechanics"]
    return per_cell


def _memory_kind(cfg) -> str:
    return "+".join(sorted(set(cfg.scene.physics) & {"ep", "mechanics"}))


# --------------------------------------------------------------------------------------------
def _validation(p: dict, runs: dict) -> list[dict]:
    rows = []
    for name, run in runs.items():
        d = _dedicated(run)
        scene, sets, _ = RUNS[name]
        cfg = load(scene, sets)
        common = dict(ranks=run["ranks"], cells=d["cells"], mechanics_dofs=d["mechanics_dofs"],
                      ep_dofs=d["ep_dofs"], ep_steps=d["ep_steps"], mech_solves=d["mech_solves"],
                      outputs=d["outputs"],
                      contact_points=_contact_points(d) if "contact" in cfg.scene.physics else 0)
        nps = p.get("mesentery_newton_per_solve") if "contact" in cfg.scene.physics else None
        extrapolated = predict(p, newton_per_solve=nps, **common)
        own = predict(p, newton=d["newton"], krylov=d["krylov"], **common)
        measured = {"total": d["t_total"], "stepping": d["t_total"] - d["t_setup"],
                    "setup": d["t_setup"]}
        row = {"run": name, "role": "calibration" if name in CALIBRATION else "validation",
               "ranks": run["ranks"], "load": run["load"], "wall_s": run["wall_s"],
               "measured_s": measured, "measured_peak_rss_MiB": d["peak_rss_MiB"],
               "predicted_peak_rss_MiB": memory_per_rank_MiB(p, cfg, d["cells"], run["ranks"]),
               "predicted_s": {k: extrapolated[k] for k in ("total", "stepping", "setup")},
               "predicted_with_own_counts_s": {k: own[k] for k in ("total", "stepping")},
               "peak_displacement_cm": d["peak_displacement_cm"],
               "counts": {"newton": d["newton"], "krylov": d["krylov"],
                          "predicted_newton": extrapolated["newton"],
                          "predicted_krylov": extrapolated["krylov"]}}
        row["error"] = {k: row["predicted_s"][k] / measured[k] - 1 for k in ("total", "stepping")}
        row["error_own_counts"] = {k: row["predicted_with_own_counts_s"][k] / measured[k] - 1
                                   for k in ("total", "stepping")}
        row["within_20_percent"] = all(abs(e) <= TOLERANCE for e in row["error"].values())
        rows.append(row)
    return rows


def _full_mesh(out: Path, full) -> dict:
    """Cells and vertices of the full preset's mesh: measured by ``bench serial-steps`` (which
    gmshes it) if its JSON is in ``out`` or docs/bench, else estimated
    (mesh.estimate.estimate_cells x CELLS_OVER_ESTIMATE, VERTICES_PER_CELL)."""
    tube = full.geometry.tube
    for folder in (out, Path(__file__).resolve().parents[2] / "docs" / "bench"):
        path = folder / "serial-steps.json"
        if not path.exists():
            continue
        for row in json.loads(path.read_text()).get("rows", []):
            if (row["family"] == "gmsh" and abs(row["mesh_size_cm"] - tube.mesh_size_cm) < 1e-9
                    and abs(row["contact_mesh_size_cm"] - tube.contact_mesh_size_cm) < 1e-9):
                return {"cells": row["cells"], "vertices": row["vertices"],
                        "source": f"measured ({path})"}
    cells = estimate_cells(full) * CELLS_OVER_ESTIMATE
    return {"cells": cells, "vertices": cells * VERTICES_PER_CELL,
            "source": "estimated (mesh.estimate.estimate_cells x CELLS_OVER_ESTIMATE)"}


def _projection(p: dict, out_dir: Path) -> dict:
    full = load("mesentery", ["scene.preset=full"])
    coarse = load("mesentery")
    mesh = _full_mesh(out_dir, full)
    out = {"full_mesh": mesh, "assumptions": {
        "krylov_growth_per_doubling": p["krylov_growth"], "latency_s": LATENCY_S,
        "parallel_overhead_w": PROJECTION_W,
        "bandwidth_B_s": BANDWIDTH_B_S, "amg_levels": AMG_LEVELS,
        "contact_ranks": "P^(2/3)",
        "newton_per_solve": p.get("mesentery_newton_per_solve"),
        "x10 mesh": "10x the full mesh's cells and vertices; contact points x 10^(2/3)",
        "every mechanics solve is done (none skipped as unchanged)": True,
        "contact points scale as (contact size)^-2": True}, "cases": []}
    steps_warm = round(full.warmup.duration_s / full.ep.dt_s)
    steps_coupled = round((full.time.end_time_s - full.warmup.duration_s) / full.ep.dt_s)
    solves = steps_coupled // full.coupling.mechanics_every
    outputs = round((full.time.end_time_s - full.warmup.duration_s) / full.time.output_interval_s)
    contact_scale = (coarse.geometry.tube.contact_mesh_size_cm
                     / full.geometry.tube.contact_mesh_size_cm) ** 2
    for label, factor in (("full", 1.0), ("full x10 cells", 10.0)):
        cells = mesh["cells"] * factor
        dofs = 4 * mesh["vertices"] * factor
        points = p["contact_points0"] * contact_scale * factor ** (2 / 3)
        for ranks in RANKS:
            args = dict(ranks=ranks, cells=cells, mechanics_dofs=dofs, ep_dofs=dofs,
                        ep_steps=steps_coupled, mech_solves=solves, outputs=outputs,
                        contact_points=points, newton_per_solve=p["mesentery_newton_per_solve"])
            coupled = predict(p, w=PROJECTION_W, **args)
            warm = predict(p, w=PROJECTION_W, ranks=ranks, cells=cells, mechanics_dofs=0,
                           ep_dofs=dofs, ep_steps=steps_warm)
            loaded = predict(p, **args)["total"] + predict(
                p, ranks=ranks, cells=cells, mechanics_dofs=0, ep_dofs=dofs,
                ep_steps=steps_warm)["ep"]
            out["cases"].append({
                "case": label, "ranks": ranks, "cells": cells, "dofs_mechanics": dofs,
                "ep_steps_warmup": steps_warm, "ep_steps_coupled": steps_coupled,
                "mechanics_solves": solves, "contact_points": points,
                "warmup_s": warm["ep"], "coupled_s": coupled["stepping"],
                "setup_s": coupled["setup"], "total_s": warm["ep"] + coupled["total"],
                "coupled_breakdown_s": {k: v for k, v in coupled.items()
                                        if k not in ("total", "stepping", "newton", "krylov")},
                "total_s_with_measured_w": loaded,
                "parallel_efficiency_mechanics": _eff(PROJECTION_W, ranks, dofs / ranks),
                "newton": coupled["newton"], "krylov": coupled["krylov"],
                "memory_per_rank_MiB": memory_per_rank_MiB(p, full, cells, ranks)})
    return out


def run(out_dir, comm, quick: bool = False) -> dict:
    if comm.size > 1:
        raise ConfigError("bench cost-model runs on one rank (it starts its 2-rank runs itself)")
    out = prepare(out_dir, comm)
    names = QUICK_RUNS if quick else tuple(RUNS)
    runs = {name: measure(name, out) for name in names}
    params = calibrate(runs)
    validation = _validation(params, runs)
    for r in validation:
        print(f"{r['run']:22s} {r['role']:11s} load {r['load']:.2f}: measured "
              f"{r['measured_s']['total']:.1f} s, model {r['predicted_s']['total']:.1f} s "
              f"({100 * r['error']['total']:+.0f} %; own counts "
              f"{100 * r['error_own_counts']['total']:+.0f} %), rss "
              f"{r['measured_peak_rss_MiB']:.0f} vs {r['predicted_peak_rss_MiB']:.0f} MiB",
              flush=True)
    projection = _projection(params, out) if "c_ep" in params else {"cases": []}
    for c in projection["cases"]:
        print(f"{c['case']:15s} {c['ranks']:4d} ranks: {c['cells']:.3g} cells, total "
              f"{c['total_s'] / 3600:.2f} h (warm-up {c['warmup_s'] / 3600:.2f} h, coupled "
              f"{c['coupled_s'] / 3600:.2f} h), {c['memory_per_rank_MiB']:.0f} MiB/rank",
              flush=True)
    ok = all(r["within_20_percent"] for r in validation)
    fig = figure(validation, projection, RANKS) if projection["cases"] else None
    return save(out, "cost-model", {
        "note": "times: this shared 2-core machine's wall times divided by each run's load "
                "(wall / CPU per rank), i.e. dedicated-core seconds; counts as measured; "
                "projection: model assumptions listed under projection.assumptions",
        "parameters": params, "validation": validation, "within_20_percent": ok,
        "projection": projection}, comm, fig)
