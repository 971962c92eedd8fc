"""``bench work-precision-coupled``: wall time against error for P1-P1 and P2-P1 walls.

The page a user reads to pick an element and a mesh size. The healthy scene (``mesentery``)
over the coupled-convergence ladder's window (its first 11 s, the first proximal
contraction with contact events), at one penalised problem (K0 = E / 0.14665 cm on every
run, as in the ladder), contact facets at 0.714 h as in the scene. Each element runs over
mesh sizes, in one bench run so that the wall times compare side by side; the reference is
P2-P1 at 0.2 cm with 0.07 cm contact facets (``REFERENCE``), and where the ladder's three
finest P2-P1 levels are monotone a Richardson estimate says how far the reference itself is
from the limit. The figures are those of
``bench coupled-convergence`` (:func:`~parallel_gut.bench.coupled_convergence.quantities`):
peak |u|, |u|(t) at the paper's probes, the smallest gap, the peak contact pressure and
force, the contact force history, the first activation, the wave delay, and the volume
defect (an absolute figure: 0 for an incompressible wall).

P2-P1 runs at quadrature degree 2 (``mechanics.quadrature_degree``), its best
configuration: against the default 4 it changes the coupled answers by 0.03 % (peak |u|)
to 1.4 % (the smallest gap) in the same Newton iterations (docs/accuracy.md), for half
the Jacobian's kernel work.

Runs are in-process into ``results/work-precision-runs`` (a complete run there is reused:
an interrupted bench resumes). ``--quick``: two coarse levels over a short window, for the
test of the machinery.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from parallel_gut import config, simulation
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.bench.coupled_convergence import (CONTACT_RATIO, PENALTY_LENGTH_CM, QOIS,
                                                    SCALARS, WINDOW_S, errors, quantities,
                                                    richardson)

WORK = Path("results") / "work-precision-runs"
SCENE = "mesentery"
#: (element, mesh size [cm]) of every gmsh run, cheapest first
POINTS = (("P1-P1", 0.35), ("P1-P1", 0.25), ("P1-P1", 0.2),
          ("P2-P1", 0.6), ("P2-P1", 0.5), ("P2-P1", 0.35), ("P2-P1", 0.25))
#: the reference: the finest run this machine makes, P2-P1 at 0.2 cm with 0.07 cm contact
#: facets (element, h, wall layers, zeta_factor, contact facet size [cm]); the ladder's
#: three finest P2-P1 levels, at one contact ratio, estimate by Richardson how far it is
#: from the limit
REFERENCE = ("P2-P1", 0.2, 0, 0.1, 0.07)
#: the contact facet size and the mechanics interval, each varied alone at the coarse
#: default's mesh and at P2-P1's coarsest useful one: (element, h, wall layers, zeta_factor,
#: contact facet size [cm] or None for 0.714 h, EP steps per mechanics solve or None for the
#: scene's 10)
VARIED = (("P1-P1", 0.35, 0, 0.1, 0.175), ("P1-P1", 0.35, 0, 0.1, 0.125),
          ("P1-P1", 0.35, 0, 0.1, None, 5), ("P1-P1", 0.35, 0, 0.1, None, 20),
          ("P2-P1", 0.5, 0, 0.1, 0.25), ("P2-P1", 0.5, 0, 0.1, None, 5))
QUICK_POINTS = (("P1-P1", 0.5), ("P2-P1", 0.6))
#: (element, mesh size [cm], wall layers, zeta_factor) of the structured tubes
#: (geometry.tube.wall_layers, mesh/layered_u_tube.py): what the layers through the wall buy
LAYERED = (("P1-P1", 0.35, 2, 0.1), ("P1-P1", 0.35, 4, 0.1), ("P1-P1", 0.35, 4, 0.01),
           ("P1-P1", 0.25, 4, 0.1), ("P2-P1", 0.5, 2, 0.1))
#: element -> its --set options beyond the element itself
ELEMENT_SETS = {"P1-P1": (), "P2-P1": ("mechanics.quadrature_degree=2",)}


def _contact_cm(h: float, contact_cm: float | None = None) -> float:
    return contact_cm if contact_cm is not None else round(CONTACT_RATIO * h, 3)


def _sets(element: str, h: float, quick: bool, layers: int = 0, zeta: float = 0.1,
          contact_cm: float | None = None, every: int | None = None) -> list[str]:
    warmup = 20.0 if quick else config.load(SCENE, []).warmup.duration_s
    window = 4.0 if quick else WINDOW_S
    return [f"warmup.duration_s={warmup:g}", f"time.end_time_s={warmup + window:g}",
            f"geometry.tube.mesh_size_cm={h:g}",
            f"geometry.tube.contact_mesh_size_cm={_contact_cm(h, contact_cm):g}",
            f"geometry.tube.wall_layers={layers}", f"mechanics.zeta_factor={zeta:g}",
            f"mechanics.element={element}", *ELEMENT_SETS[element],
            f"contact.penalty_length_cm={PENALTY_LENGTH_CM:g}", "output.fields=false",
            *([f"coupling.mechanics_every={every}"] if every is not None else [])]


def _name(element: str, h: float, layers: int = 0, zeta: float = 0.1,
          contact_cm: float | None = None, every: int | None = None) -> str:
    """The run's folder and label (the gmsh runs keep their earlier names)."""
    return (f"{element}-h{h:g}" + (f"-L{layers}" if layers else "")
            + (f"-zeta{zeta:g}" if zeta != 0.1 else "")
            + (f"-c{contact_cm:g}" if contact_cm is not None else "")
            + (f"-e{every}" if every is not None else ""))


def _run(point: tuple, comm, quick: bool) -> Path:
    folder = WORK / (_name(*point) + ("-quick" if quick else ""))
    if not (folder / "summary.json").exists():
        simulation.run_scene(config.load(SCENE, _sets(point[0], point[1], quick, *point[2:])),
                             folder, comm)
    return folder


def _window_times(folder: Path) -> dict:
    """The run's wall time without its EP warm-up [s] (a warm-up is made once per mesh and
    reused by every later run on it, so only some of the bench's runs would pay for it),
    and of its mechanics and their Krylov solves."""
    phases = json.loads((folder / "summary.json").read_text())["phases"]
    wall = {name: phases.get(name, {}).get("wall_s", 0.0)
            for name in ("total", "warmup", "mechanics", "KSPSolve")}
    return {"wall_s": wall["total"] - wall["warmup"], "mechanics_s": wall["mechanics"],
            "krylov_s": wall["KSPSolve"]}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    points = QUICK_POINTS if quick else POINTS
    reference = points[-1] if quick else REFERENCE
    q = {}
    for point in (*points, *(() if quick else (*LAYERED, *VARIED, REFERENCE))):
        folder = _run(point, comm, quick)
        q[point] = v = quantities(folder)
        v.update(_window_times(folder))
        if comm.rank == 0:
            print(f"bench work-precision-coupled: {_name(*point)}: peak |u| "
                  f"{v['peak_displacement']:.4f} cm, volume defect {v['volume_defect']:.4f}, "
                  f"wall {v['wall_s']:.0f} s", flush=True)
    ref = q[reference]
    every = config.load(SCENE, []).coupling.mechanics_every
    runs = [{"element": p[0], "mesh_size_cm": p[1], "wall_layers": (p[2:] or (0,))[0],
             "zeta_factor": (p[3:] or (0.1,))[0],
             "contact_mesh_size_cm": _contact_cm(p[1], (p[4:] or (None,))[0]),
             "mechanics_every": (p[5:] or (every,))[0], "reference": p == reference,
             "kind": _kind(p),
             "dofs": v["dofs"], "wall_s": v["wall_s"], "mechanics_s": v["mechanics_s"],
             "krylov_s": v["krylov_s"], "peak_rss_MiB": v["peak_rss_MiB"],
             "newton_its": v["newton_its"], "values": {k: v[k] for k in SCALARS},
             "slice_volume_change": v["slice_volume_change"],
             "errors": errors(v, ref) if p != reference else None}
            for p, v in q.items()]
    rich = {}
    p2 = [h for element, h in points if element == "P2-P1"][-3:]
    if len(p2) == 3 and np.isclose(p2[0] / p2[1], p2[1] / p2[2], rtol=0.05):
        for key in SCALARS:
            vals = [q["P2-P1", h][key] for h in p2]
            if all(v is not None for v in vals):
                rich[key] = richardson(vals, p2[1] / p2[2])
                limit = rich[key].get("extrapolated")
                if limit and ref[key] is not None:   # the reference's distance from it
                    rich[key]["reference_rel_diff"] = abs(ref[key] - limit) / abs(limit)
    data = {"scene": SCENE, "window_s": ref["window_s"], "points": [list(p) for p in points],
            "reference": {"element": reference[0], "mesh_size_cm": reference[1],
                          "contact_mesh_size_cm": _contact_cm(reference[1],
                                                              (reference[4:] or (None,))[0])},
            "penalty_length_cm": PENALTY_LENGTH_CM, "qois": list(QOIS), "runs": runs,
            "richardson_p2": rich,
            "note": "errors relative to the finest P2-P1 run (the volume defect: its own "
                    "value, 0 for an incompressible wall); one penalised problem (K0 = E / "
                    "penalty_length_cm); P2-P1 at quadrature degree 2; wall times of one "
                    "bench run on this machine (2 cores), without the EP warm-up (made once "
                    "per mesh and reused)"}
    return save(out, "work-precision-coupled", data, comm,
                _figure(runs) if comm.rank == 0 else None)


def _kind(point: tuple) -> str:
    """"gmsh" (the ladder), "layered", or "varied" (contact facets or mechanics interval)."""
    if (point[2:] or (0,))[0]:
        return "layered"
    return "varied" if any(x is not None for x in point[4:]) else "gmsh"


#: (element, kind) -> the line style of its series in the figure (only the ladder is a
#: line; layered and varied points are markers)
SERIES_MARKERS = {("P1-P1", "gmsh"): "o-", ("P2-P1", "gmsh"): "s-", ("P1-P1", "layered"): "^",
                  ("P2-P1", "layered"): "D", ("P1-P1", "varied"): "v", ("P2-P1", "varied"): "x"}


def _figure(runs):
    plt = pyplot()
    fig, axes = plt.subplots(2, 5, figsize=(19, 7.5), sharex=True, layout="constrained")
    keys = [k for k in QOIS if k != "volume_defect"] + ["volume_defect", "slice_volume_change"]
    every = next(r["mechanics_every"] for r in runs if r["reference"])   # the scene's
    values = {"volume_defect": lambda r: r["values"]["volume_defect"],   # absolute figures
              "slice_volume_change": lambda r: r.get("slice_volume_change")}
    for ax, key in zip(axes.ravel(), keys):
        for (element, kind), marker in SERIES_MARKERS.items():
            sel = [r for r in runs if r["element"] == element and r["kind"] == kind]
            value = values.get(key, lambda r: (r["errors"] or {}).get(key))
            pts = [(r["wall_s"], max(value(r), 1e-6), r) for r in sel if value(r) is not None]
            if not pts:
                continue
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker,
                      label=f"{element} {kind}")
            for w, e, r in pts:
                label = f"{r['mesh_size_cm']:g}" + \
                    (f" L{r['wall_layers']}" if r["wall_layers"] else "") + \
                    (f" z{r['zeta_factor']:g}" if r["zeta_factor"] != 0.1 else "") + \
                    (f" c{r['contact_mesh_size_cm']:g}" if kind == "varied" else "") + \
                    (f" e{r['mechanics_every']}" if r["mechanics_every"] != every else "")
                ax.annotate(label, (w, e), fontsize=6, textcoords="offset points",
                            xytext=(3, 3))
        ax.axhline(0.01 if key in values else 0.05, color="grey", ls=":", lw=0.8)
        ax.set_title(key.replace("_", " ") + (" (value)" if key in values else ""), fontsize=9)
        ax.set_xlabel("wall time of the window [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("relative error against the finest P2-P1")
    axes.ravel()[len(keys) - 1].legend(fontsize=7, loc="best")   # every series has a value
    return fig
