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

The presets (``coarse``, ``medium``, ``medium-contact``, ``paper``, ``full``) are points
(``PRESETS``): their mesh, contact facets and mechanics interval, read from the scene's
``[presets]`` tables, at the frontier's window, outputs and penalty; a preset that coincides
with a ladder point is that point. ``bench work-precision-presets`` runs only the presets
(and the reference, unless an earlier JSON stands for it) and merges them into an existing
``work-precision-coupled.json`` as a series of their own (each run records when it ended
and its commit); the reference's series are stored in the JSON, so that a later merge can
do without its run.

Runs are in-process into ``results/work-precision-runs`` (a complete run there is reused:
an interrupted bench resumes). ``--quick``: two coarse levels over a short window, for the
test of the machinery.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut import config, mesh, simulation
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.config import ConfigError
from parallel_gut.solvers.options import temporary
from parallel_gut.bench.coupled_convergence import (CONTACT_RATIO, PENALTY_LENGTH_CM, QOIS,
                                                    SCALARS, WINDOW_S, errors, quantities,
                                                    richardson, scalar_errors)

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
#: the presets that are points on the frontier (their discretisation: element, mesh size,
#: contact facets, mechanics interval; their own warm-up, window and outputs are not, so
#: ``paper`` is the coarse default's point)
PRESETS = ("coarse", "medium", "medium-contact", "paper", "full")
#: PETSc options of single points: the reference inserts its Jacobian with dolfinx's own
#: assembly, as the COO arrays (about 28 bytes per entry, several GiB at 1.2 M dofs) would
#: not fit beside its 8.7 GiB per rank on a 24 GiB machine; the answers are the same
POINT_OPTIONS = {REFERENCE: {"mech_jacobian_coo": "0"}}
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


def _padded(point: tuple) -> tuple:
    """(element, h, wall layers, zeta_factor, contact facets or None, interval or None)."""
    return tuple(point) + (0, 0.1, None, None)[len(point) - 2:]


def preset_point(name: str) -> tuple:
    """The frontier point of the scene's preset ``name``: its element, mesh size, wall
    layers, zeta factor, and its contact facet size and mechanics interval (None where they
    are the frontier's own: 0.714 h, the scene's interval)."""
    cfg = config.load(SCENE, [f"scene.preset={name}"])
    tube = cfg.geometry.tube
    every = cfg.coupling.mechanics_every
    return (cfg.mechanics.element, tube.mesh_size_cm, tube.wall_layers,
            cfg.mechanics.zeta_factor,
            None if np.isclose(tube.contact_mesh_size_cm, _contact_cm(tube.mesh_size_cm))
            else tube.contact_mesh_size_cm,
            None if every == config.load(SCENE, []).coupling.mechanics_every else every)


def preset_points(points) -> dict:
    """{preset name: its point}: the point of ``points`` it coincides with, else its own."""
    out = {}
    for name in PRESETS:
        own = preset_point(name)
        out[name] = next((p for p in points if _padded(p) == own), own)
    return out


def _run(point: tuple, comm, quick: bool) -> Path:
    folder = WORK / (_name(*point) + ("-quick" if quick else ""))
    if not (folder / "summary.json").exists():
        cfg = config.load(SCENE, _sets(point[0], point[1], quick, *point[2:]))
        gmsh = cfg.geometry.kind == "u-tube" and not cfg.geometry.tube.wall_layers
        if gmsh and comm.rank == 0:   # a new mesh is gmshed untimed: the wall is the window's
            mesh.build(dataclasses.replace(cfg.geometry, refinements=0), MPI.COMM_SELF)
        comm.barrier()
        with temporary(POINT_OPTIONS.get(point, {})):
            simulation.run_scene(cfg, folder, comm)
    return folder


def _made(folder: Path) -> dict:
    """When the run in ``folder`` ended (its summary's time) and the commit it ran on."""
    summary = folder / "summary.json"
    commit = json.loads(summary.read_text()).get("provenance", {}).get("git", {}).get("commit")
    return {"measured": time.strftime("%Y-%m-%d %H:%M", time.gmtime(summary.stat().st_mtime)),
            "commit": (commit or "")[:7]}


def _window_times(folder: Path) -> dict:
    """The run's wall time without its EP warm-up [s] (a warm-up is made once per mesh and
    reused by every later run on it, so only some of the bench's runs would pay for it),
    and of its mechanics and their Krylov solves."""
    phases = json.loads((folder / "summary.json").read_text())["phases"]
    wall = {name: phases.get(name, {}).get("wall_s", 0.0)
            for name in ("total", "warmup", "mechanics", "KSPSolve")}
    return {"wall_s": wall["total"] - wall["warmup"], "mechanics_s": wall["mechanics"],
            "krylov_s": wall["KSPSolve"]}


def run(out_dir, comm, quick: bool = False, presets_only: bool = False) -> dict:
    out = prepare(out_dir, comm)
    previous = _previous(out) if presets_only else None
    points = QUICK_POINTS if quick else POINTS
    reference = points[-1] if quick else REFERENCE
    others = () if quick else (*LAYERED, *VARIED)
    presets = {} if quick else preset_points((*points, *others))
    todo = dict.fromkeys(presets.values() if presets_only else (*points, *others,
                                                                *presets.values()))
    q = {}
    stored = _stored_reference(previous, reference)
    last = () if stored or reference in todo else (reference,)
    for point in (*todo, *last):   # the reference last
        folder = _run(point, comm, quick)
        q[point] = v = quantities(folder)
        v.update(_window_times(folder), **_made(folder))
        if comm.rank == 0:
            print(f"bench work-precision-coupled: {_name(*point)}: peak |u| "
                  f"{v['peak_displacement']:.4f} cm, volume defect {v['volume_defect']:.4f}, "
                  f"wall {v['wall_s']:.0f} s", flush=True)
    ref = stored or q[reference]
    runs = [_record(p, v, ref, reference, presets) for p, v in q.items()]
    data = {"scene": SCENE, "window_s": list(ref["window_s"]),
            "points": [list(p) for p in points],
            "reference": {"element": reference[0], "mesh_size_cm": reference[1],
                          "contact_mesh_size_cm": _contact_cm(reference[1],
                                                              (reference[4:] or (None,))[0])},
            "penalty_length_cm": PENALTY_LENGTH_CM, "qois": list(QOIS),
            "presets": {name: list(_padded(p)) for name, p in presets.items()},
            "reference_series": _series(ref) if "t" in ref else None,
            "note": "errors relative to the finest P2-P1 run (the volume defect: its own "
                    "value, 0 for an incompressible wall); one penalised problem (K0 = E / "
                    "penalty_length_cm); P2-P1 at quadrature degree 2; wall times without "
                    "the EP warm-up (made once per mesh and reused), side by side within "
                    "one bench run (a run's 'measured' time names it) on this machine (2 "
                    "cores)"}
    if presets_only:
        data.update(_merged(previous, runs, ref))
    else:
        data.update(runs=runs, richardson_p2=_richardson(points, q, ref))
    return save(out, "work-precision-coupled", data, comm,
                _figure(data["runs"]) if comm.rank == 0 else None)


def _record(p: tuple, v: dict, ref: dict, reference: tuple, presets: dict) -> dict:
    """The JSON record of the run of point ``p``."""
    element, h, layers, zeta, contact, every = _padded(p)
    return {"element": element, "mesh_size_cm": h, "wall_layers": layers, "zeta_factor": zeta,
            "contact_mesh_size_cm": _contact_cm(h, contact),
            "mechanics_every": every or config.load(SCENE, []).coupling.mechanics_every,
            "reference": p == reference, "kind": _kind(p),
            "presets": [name for name, point in presets.items() if point == p],
            "measured": v["measured"], "commit": v["commit"],
            "dofs": v["dofs"], "wall_s": v["wall_s"], "mechanics_s": v["mechanics_s"],
            "krylov_s": v["krylov_s"], "peak_rss_MiB": v["peak_rss_MiB"],
            "newton_its": v["newton_its"], "values": {k: v[k] for k in SCALARS},
            "slice_volume_change": v["slice_volume_change"],
            "errors": None if p == reference else
            errors(v, ref) if "t" in ref else scalar_errors(v, ref)}


def _richardson(points, q: dict, ref: dict) -> dict:
    """Richardson over the ladder's three finest P2-P1 levels, and the reference's distance
    from each extrapolated limit."""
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
    return rich


#: the figures of a run that the errors compare (:func:`errors`): stored for the reference
_SERIES = ("t", "t_history", "contact_force", "first_activation", "window_s", *SCALARS)


def _series(ref: dict) -> dict:
    out = {k: np.asarray(ref[k], float).tolist() if k not in SCALARS else ref[k]
           for k in _SERIES}
    out["probe_displacement"] = {p: np.asarray(s).tolist()
                                 for p, s in ref["probe_displacement"].items()}
    return out


def _stored_reference(previous: dict | None, reference: tuple) -> dict | None:
    """The reference's figures from an earlier JSON (``reference_series``; from a JSON made
    before they were stored, its scalars only, and the series' errors are None), if its run
    is not in WORK; None where it is: then it is reused."""
    if previous is None or (WORK / _name(*reference) / "summary.json").exists():
        return None
    stored = previous.get("reference_series")
    if stored is None:      # an earlier JSON without the series: the scalars' errors only
        return {**next(r for r in previous["runs"] if r["reference"])["values"],
                "window_s": previous["window_s"]}
    ref = {k: (np.asarray(v, float) if k not in SCALARS else v) for k, v in stored.items()
           if k != "probe_displacement"}
    ref["probe_displacement"] = {p: np.asarray(s, float)
                                 for p, s in stored["probe_displacement"].items()}
    return ref


def _previous(out: Path) -> dict:
    path = out / "work-precision-coupled.json"
    if not path.exists():
        raise ConfigError(f"bench work-precision-presets merges into {path}, which does not "
                          "exist: run bench work-precision-coupled first (or copy "
                          "docs/bench/work-precision-coupled.json there)")
    return json.loads(path.read_text())


def _key(run: dict) -> tuple:
    return tuple(run[k] for k in ("element", "mesh_size_cm", "wall_layers", "zeta_factor",
                                  "contact_mesh_size_cm", "mechanics_every"))


def _merged(previous: dict, runs: list[dict], ref: dict) -> dict:
    """The earlier JSON's runs and this bench run's presets, as a series of their own
    (kind "preset"): their wall times compare with each other, not with the earlier runs',
    made on another day (the coarse point, in both, says by how much). Earlier presets
    records are replaced; a rerun reference replaces the earlier one, and its new values are
    compared with the earlier's."""
    old_ref = next(r for r in previous["runs"] if r["reference"])
    rerun = any(r["reference"] for r in runs)
    kept = [{**r, "presets": [], "measured": r.get("measured", previous["date"][:16])}
            for r in previous["runs"] if r["kind"] != "preset" and not (rerun and r["reference"])]
    new = [{**r, "kind": "preset"} if not r["reference"] else r for r in runs]
    return {"runs": kept + new, "richardson_p2": previous.get("richardson_p2", {}),
            "reference_rerun_rel_diff": scalar_errors(ref, old_ref["values"]) if rerun
            else None}


def _kind(point: tuple) -> str:
    """"gmsh" (the ladder), "layered", or "varied" (contact facets or mechanics interval)."""
    if (point[2:] or (0,))[0]:
        return "layered"
    return "varied" if any(x is not None for x in point[4:]) else "gmsh"


#: (element, kind) -> the line style of its series in the figure (only the ladder is a
#: line; layered and varied points are markers)
SERIES_MARKERS = {("P1-P1", "gmsh"): "o-", ("P2-P1", "gmsh"): "s-", ("P1-P1", "layered"): "^",
                  ("P2-P1", "layered"): "D", ("P1-P1", "varied"): "v", ("P2-P1", "varied"): "x",
                  ("P1-P1", "preset"): "*", ("P2-P1", "preset"): "P"}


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
            when = f" (measured {sel[0]['measured']})" if kind == "preset" else ""
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker,
                      label=f"{element} {kind}{when}")
            for w, e, r in pts:
                label = f"{r['mesh_size_cm']:g}" + \
                    (f" L{r['wall_layers']}" if r["wall_layers"] else "") + \
                    (f" z{r['zeta_factor']:g}" if r["zeta_factor"] != 0.1 else "") + \
                    (f" c{r['contact_mesh_size_cm']:g}" if kind == "varied" else "") + \
                    (f" e{r['mechanics_every']}" if r["mechanics_every"] != every else "") + \
                    (f" [{', '.join(r['presets'])}]" if r.get("presets") else "")
                ax.annotate(label, (w, e), fontsize=6, textcoords="offset points",
                            xytext=(3, 3))
        ax.axhline(0.01 if key in values else 0.05, color="grey", ls=":", lw=0.8)
        ax.set_title(key.replace("_", " ") + (" (value)" if key in values else ""), fontsize=9)
        ax.set_xlabel("wall time of the window [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("relative error against the finest P2-P1")
    axes.ravel()[len(keys) - 1].legend(fontsize=7, loc="best")   # every series has a value
    return fig
