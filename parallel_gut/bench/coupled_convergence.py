"""``bench coupled-convergence``: how far are the coupled scene's figures from converged?

The healthy scene (``mesentery``: EP + active mechanics + springs + self-contact) on a ladder
of mesh sizes from the coarse default down to the finest that fits, plus levels of the EP
step, of ``coupling.mechanics_every`` and of the penalty stiffness at the middle mesh, and
the coarse default as shipped. Every level but the last two solves one penalised problem:
K0 = E / ``PENALTY_LENGTH_CM`` on every mesh (the scenes' default, K0 = E / h, would change
the problem with the mesh, and the contact figures with it). For every run the quantities a
user reads off the scene -- peak |u|, |u|(t) at the paper's probes, the smallest gap, the
peak contact pressure, the contact force (its peak, and its history as a relative L2 over
the window: integrals of the pressure, where the gap and pressure are pointwise extremes),
the first activation times along the tube, the wave delay and the volume defect -- and
their relative errors against the finest mesh level (the time levels against the middle
mesh at the default dt, which is what they vary). Where the three finest
mesh levels are monotone, a Richardson estimate of the observed order and of the finest
level's own error is given; where they are not, the JSON says so (``asymptotic: false``).

Each run is in-process on the bench's communicator, into ``results/coupled-convergence-runs``
(a complete run there is reused: an interrupted ladder resumes). ``--quick`` runs two coarse
levels with a short window, for the test of the machinery.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut import config, simulation
from parallel_gut.bench.common import prepare, pyplot, save

WORK = Path("results") / "coupled-convergence-runs"
SCENE = "mesentery"
CONTACT_RATIO = 0.25 / 0.35        # contact-surface size / mesh size, as in the scene
MESHES = (0.35, 0.25, 0.2, 0.15)
#: the time levels at the middle mesh: the EP step halved and doubled at a fixed mechanics
#: interval of 1 s, and the mechanics interval halved and doubled at dt 0.1 s. The mechanics
#: also stops at every output, so the 2 s interval needs outputs every 2 s (its series are
#: compared at the times both runs have)
TIME_LEVELS = ({"dt_s": 0.2, "mechanics_every": 5}, {"dt_s": 0.05, "mechanics_every": 20},
               {"dt_s": 0.1, "mechanics_every": 5}, {"dt_s": 0.1, "mechanics_every": 20})
OUTPUT_INTERVAL_S = 1.0
#: the length L of the penalty K0 = E / L, the same on every level: with the mesh's own facet
#: size the ladder would compare different penalised problems (K0 60-138 kPa/cm over the
#: meshes), and the contact figures follow K0. 0.14665 cm is the medium preset's
#: (scenes/mesentery.toml: its mesh's mean contact facet size), so the medium preset solves
#: the ladder's problem.
PENALTY_LENGTH_CM = 0.14665
#: the penalty level at the middle mesh: K0 doubled -- how much the contact figures depend
#: on the penalty itself (a model choice, not a discretisation error)
PENALTY_LEVEL_CM = PENALTY_LENGTH_CM / 2
#: the coarse default as shipped: its own facet size as L (K0 60 kPa/cm), 0 = automatic
COARSE_AS_SHIPPED = (MESHES[0], 0.1, 10, 0.0)
PROBES = ("paper_1", "paper_2")
QOIS = ("peak_displacement", "probe_displacement_l2", "smallest_gap", "peak_contact_pressure",
        "peak_contact_force", "contact_force_l2", "first_activation", "wave_delay",
        "volume_defect")
SCALARS = ("peak_displacement", "smallest_gap", "peak_contact_pressure", "peak_contact_force",
           "wave_delay", "volume_defect")


#: the medium preset's mesh size [cm], where the time, penalty and contact-size levels are
MEDIUM_CM = 0.2
#: ``bench contact-resolution``: the contact facet sizes at the medium mesh -- the medium
#: preset's own (CONTACT_RATIO x 0.2 = 0.143 cm) and finer, the bulk mesh unchanged
CONTACT_SIZES = (0.143, 0.1, 0.07)

#: the window: the first 11 s of the scene's coupled window (its first full proximal
#: contraction with contact events); the whole 35 s window at 0.15 cm would not fit here
WINDOW_S = 11.0


def _sets(h: float, dt: float, every: int, length: float, extra=()) -> list[str]:
    warmup = config.load(SCENE, []).warmup.duration_s
    interval = max(OUTPUT_INTERVAL_S, every * dt)
    return [f"time.end_time_s={warmup + WINDOW_S:g}", f"geometry.tube.mesh_size_cm={h:g}",
            f"time.output_interval_s={interval:g}",
            f"geometry.tube.contact_mesh_size_cm={round(CONTACT_RATIO * h, 3):g}",
            f"ep.dt_s={dt:g}", f"coupling.mechanics_every={every}", "output.fields=false",
            f"contact.penalty_length_cm={length:g}", *extra]   # 0: the facet size


def _run(h, dt, every, length, comm, extra=(), suffix="") -> Path:
    folder = WORK / f"h{h:g}-dt{dt:g}-every{every}-L{length:g}{suffix}"
    if not (folder / "summary.json").exists():
        simulation.run_scene(config.load(SCENE, _sets(h, dt, every, length, extra)), folder,
                             comm)
    return folder


def smallest_rest_gap(h: float, comm, facing_edge: bool) -> float:
    """The smallest gap the contact search finds at rest between the straight limbs' facing
    walls, on the ladder's mesh of size ``h`` [cm]: S - 2 R_o = 0.03 cm where a vertex lies
    on the line of closest approach, more where the nearest vertices are off it."""
    from parallel_gut import compat
    from parallel_gut.contact import SelfContact
    from parallel_gut.mesh import build
    from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
    sets = _sets(h, 0.1, 10, PENALTY_LENGTH_CM,
                 ("geometry.tube.facing_edge=true",) if facing_edge else ())
    cfg = config.load(SCENE, sets)
    domain = build(cfg.geometry, comm)
    V = compat.function_space(domain.mesh, "Lagrange", 1, shape=(3,))
    walls = SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2), V, cfg.contact,
                        stiffness_kPa=1.0)
    smallest = np.inf
    for pairs in walls.rest_pairing().surfaces:
        x, g = pairs.paired()
        limb = (x[:, 1] > 0.5) & (x[:, 1] < cfg.geometry.tube.limb_length_cm - 0.5)
        smallest = min(smallest, float(np.min(g[limb], initial=np.inf)))
    return comm.allreduce(smallest, op=MPI.MIN)


def _table(folder: Path, name: str):
    header = open(folder / name).readline().strip().split(",")
    return header, np.loadtxt(folder / name, delimiter=",", skiprows=1, ndmin=2)


def quantities(folder: Path) -> dict:
    """The figures of one run: scalars, and the series the errors compare."""
    summary = json.loads((folder / "summary.json").read_text())
    res = summary["results"]
    header, rows = _table(folder, "probes.csv")
    series = {}
    for p in PROBES:
        cols = [header.index(f"{p}.u_{c}") for c in "xyz"]
        series[p] = np.linalg.norm(rows[:, cols], axis=1)
    lumen = [q for q in res["probes"] if q["name"].startswith("s")]
    history = res["mechanics"]["history"]
    return {"t": rows[:, 0], "probe_displacement": series,
            "t_history": np.array([h["t_s"] for h in history]),
            "contact_force": np.array([h.get("contact_force_kPa_cm2", np.nan) for h in history]),
            "peak_contact_force": res.get("peak_contact_force_kPa_cm2"),
            "peak_displacement": res["peak_displacement_cm"],
            "smallest_gap": res.get("smallest_gap_cm"),
            "peak_contact_pressure": res.get("peak_contact_pressure_kPa"),
            "first_activation": np.array([np.nan if q.get("first_activation_s") is None
                                          else q["first_activation_s"] for q in lumen], float),
            "wave_delay": res.get("activation_delay_s"),
            "volume_defect": res.get("peak_volume_defect"),
            "slice_volume_change": res.get("peak_slice_volume_change"),
            "dofs": summary["mesh"].get("mechanics_dofs", 0) + summary["mesh"].get("ep_dofs", 0),
            "wall_s": summary["phases"]["total"]["wall_s"],
            "peak_rss_MiB": summary["memory"]["peak_rss_per_rank_MiB"],
            "window_s": summary["time_window_s"],
            "newton_its": res.get("mechanics", {}).get("newton_its"),
            "K0": res.get("contact", {}).get("K0_kPa_per_cm")}


def _rel(a, b) -> float | None:
    if a is None or b is None or not np.isfinite(a) or not np.isfinite(b) or b == 0:
        return None
    return float(abs(a - b) / abs(b))


def scalar_errors(q: dict, ref: dict) -> dict:
    """Relative errors of the run ``q``'s scalar figures (SCALARS) against ``ref``'s."""
    return {k: _rel(q[k], ref[k]) for k in SCALARS}


def errors(q: dict, ref: dict) -> dict:
    """Relative errors of the run ``q`` against the reference run ``ref``."""
    out = scalar_errors(q, ref)
    l2 = [_series_l2(q["t"], q["probe_displacement"][p], ref["t"], ref["probe_displacement"][p])
          for p in PROBES]
    l2 = [e for e in l2 if e is not None]
    out["probe_displacement_l2"] = float(max(l2)) if l2 else None
    out["contact_force_l2"] = _series_l2(q["t_history"], q["contact_force"],
                                         ref["t_history"], ref["contact_force"])
    # activation times: the largest error over the tube relative to the reference's delay
    # since the window's start (an absolute time would make any error look small)
    t0 = ref["window_s"][0]
    a, b = q["first_activation"], ref["first_activation"]
    both = np.isfinite(a) & np.isfinite(b) & (b - t0 > 1e-9)
    out["first_activation"] = float(np.max(np.abs(a[both] - b[both]) / (b[both] - t0))) \
        if np.any(both) else None
    return out


def _series_l2(t, a, t_ref, b) -> float | None:
    """||a - b|| / ||b|| over the output times both series have (to 1e-6 s)."""
    _, i, j = np.intersect1d(np.round(t, 6), np.round(t_ref, 6), return_indices=True)
    a, b = np.asarray(a)[i], np.asarray(b)[j]
    keep = np.isfinite(a) & np.isfinite(b)
    norm = np.linalg.norm(b[keep])
    return float(np.linalg.norm(a[keep] - b[keep]) / norm) if norm > 0 else None


#: below this observed order a Richardson extrapolation is not trusted
MIN_ORDER = 0.5


def richardson(values: list[float], ratio: float) -> dict:
    """Observed order and the finest value's error from three levels h, h/r, h/r^2 (coarse
    first); ``asymptotic`` False where the differences do not shrink monotonically, or
    shrink at an observed order below MIN_ORDER."""
    q1, q2, q3 = values
    d1, d2 = q2 - q1, q3 - q2
    if d1 == 0 or d2 == 0 or np.sign(d1) != np.sign(d2) or abs(d2) >= abs(d1):
        return {"asymptotic": False}
    p = float(np.log(abs(d1 / d2)) / np.log(ratio))
    if p < MIN_ORDER:
        # differences that barely shrink: the extrapolation d2 / (r^p - 1) is unbounded
        return {"asymptotic": False, "order": p}
    extrapolated = q3 + d2 / (ratio ** p - 1.0)
    return {"asymptotic": True, "order": p,
            "finest_rel_error": _rel(q3, extrapolated), "extrapolated": float(extrapolated)}


def _levels(meshes, middle, every: int, with_time_and_penalty: bool) -> list[tuple]:
    """The runs of the ladder as (mesh size [cm], EP dt [s], mechanics_every, penalty length
    [cm]): the mesh levels at ``every``; for ``every`` < 10 (and > 1) the middle mesh at half
    that interval and at the default 10; for the full ladder at the default interval
    (``with_time_and_penalty``) the time levels and the penalty level at the middle mesh
    and the coarse default as shipped."""
    L = PENALTY_LENGTH_CM
    levels = [(h, 0.1, every, L) for h in meshes]
    if every != 10 and every > 1:   # the time levels of the peaks: half, and the default 10
        levels += [(middle, 0.1, every // 2, L), (middle, 0.1, 10, L)]
    if with_time_and_penalty and every == 10:
        levels += [(middle, t["dt_s"], t["mechanics_every"], L) for t in TIME_LEVELS]
        levels += [(middle, 0.1, 10, PENALTY_LEVEL_CM), COARSE_AS_SHIPPED]
    return levels


def run(out_dir, comm, quick: bool = False, facing_edge: bool = False,
        mechanics_every: int = 10, meshes=MESHES, contact_sizes=None) -> dict:
    """``facing_edge``: the mesh levels only, on meshes with a line of vertices where the
    limbs' rest gap is smallest (``geometry.tube.facing_edge``), into
    ``coupled-convergence-facing-edge.json``: whether the contact figures converge once
    every mesh resolves the rest gap exactly. ``mechanics_every`` < 10: the mesh levels
    with the mechanics solved that often (0.1 s EP steps; outputs still every 1 s, the
    peaks taken at every solve), plus the medium mesh at half that interval and at the
    default 10, into
    ``coupled-convergence-every<N>.json``: whether the contact extremes converge once their
    events are resolved in time. ``meshes``: the mesh levels. ``contact_sizes``: instead,
    the contact facet size alone refined at the medium mesh (:func:`run_contact_sizes`)."""
    if contact_sizes is not None:      # () = CONTACT_SIZES
        return run_contact_sizes(out_dir, comm, tuple(contact_sizes) or CONTACT_SIZES, quick)
    out = prepare(out_dir, comm)
    extra = ("warmup.duration_s=20", "time.end_time_s=24") if quick else ()
    suffix = "-quick" if quick else ""
    if facing_edge:
        extra, suffix = (*extra, "geometry.tube.facing_edge=true"), suffix + "-edge"
    meshes = (0.5, 0.4) if quick else tuple(meshes)
    L, every = PENALTY_LENGTH_CM, mechanics_every
    # the time and penalty levels at the medium preset's mesh
    middle = MEDIUM_CM if MEDIUM_CM in meshes else meshes[len(meshes) // 2]
    levels = _levels(meshes, middle, every, with_time_and_penalty=not (quick or facing_edge))
    q = {}
    for level in levels:
        q[level] = v = quantities(_run(*level, comm, extra, suffix))
        if comm.rank == 0:
            h, dt, level_every, length = level
            print(f"bench coupled-convergence: h = {h:g} cm, dt = {dt:g} s, every "
                  f"{level_every}, L = {length:g} cm: peak |u| {v['peak_displacement']:.4f} "
                  f"cm, wall {v['wall_s']:.0f} s", flush=True)
    finest = q[(meshes[-1], 0.1, every, L)]
    runs = []
    for (h, dt, level_every, length), v in q.items():
        # the mesh levels and the coarse preset as shipped against the finest mesh, the
        # time and penalty levels against the middle mesh they vary
        against_finest = (dt, level_every) == (0.1, every) and length in (L, 0.0)
        ref = finest if against_finest else q[(middle, 0.1, every, L)]
        runs.append({"mesh_size_cm": h, "dt_s": dt, "mechanics_every": level_every,
                     "penalty_length_cm": length, "K0_kPa_per_cm": v["K0"],
                     "reference": "finest mesh" if ref is finest else
                     f"h = {middle:g}, dt 0.1, every {every}, L {L:g}",
                     "dofs": v["dofs"], "wall_s": v["wall_s"], "peak_rss_MiB": v["peak_rss_MiB"],
                     "newton_its": v["newton_its"],
                     "values": {k: v[k] for k in SCALARS},
                     "errors": errors(v, ref) if v is not ref else None})
    rich = {}
    if len(meshes) >= 3:
        ratio = meshes[-2] / meshes[-1]
        for key in SCALARS:
            vals = [q[(h, 0.1, every, L)][key] for h in meshes[-3:]]
            if all(v is not None for v in vals):
                rich[key] = richardson(vals, ratio)
    if facing_edge:    # the rest gap the contact starts from, on either kind of mesh
        for r in runs:
            r["smallest_rest_gap_cm"] = smallest_rest_gap(r["mesh_size_cm"], comm, True)
            r["smallest_rest_gap_without_edge_cm"] = smallest_rest_gap(r["mesh_size_cm"],
                                                                       comm, False)
    scene = config.load(SCENE, [])
    data_conditioning = conditioning([q[(h, 0.1, every, L)] for h in meshes], meshes,
                                     scene.contact.d_tol_cm, scene.geometry.tube.outer_radius_cm)
    data = {"scene": SCENE, "window_s": finest["window_s"], "meshes_cm": list(meshes),
            "conditioning": data_conditioning,
            "facing_edge": facing_edge, "mechanics_every": every,
            "peaks_sampled": "at every mechanics solve",
            "penalty_length_cm": L, "qois": list(QOIS), "runs": runs, "richardson": rich,
            "note": "every level solves the same penalised problem (K0 = E / penalty_length_cm); "
                    "errors relative to the finest mesh (time and penalty levels: to the "
                    f"middle mesh at dt 0.1 s, every {every}); wall times are of this machine "
                    "(2 cores, 2 ranks)"}
    name = "coupled-convergence-facing-edge" if facing_edge else "coupled-convergence"
    if every != 10:
        name += f"-every{every}"
    return save(out, name, data, comm,
                _figure(runs, every) if comm.rank == 0 else None)


def run_contact_sizes(out_dir, comm, contact_sizes=CONTACT_SIZES, quick: bool = False) -> dict:
    """``bench contact-resolution``: the medium mesh (0.2 cm) with only the contact facet
    size refined, into ``contact-resolution.json``. The pressed strip across the facing
    walls is 0.23-0.27 cm wide on the mesh ladder (:func:`conditioning`), one to two and a
    half contact facets: if its resolution is what keeps the contact figures from
    converging, they converge here, at fixed bulk mesh, as the strip gets more facets."""
    out = prepare(out_dir, comm)
    h, L = (0.5, PENALTY_LENGTH_CM) if quick else (MEDIUM_CM, PENALTY_LENGTH_CM)
    extra = ("warmup.duration_s=20", "time.end_time_s=24") if quick else ()
    sizes = (0.35, 0.25) if quick else tuple(contact_sizes)
    q = {}
    for hc in sizes:
        folder = _run(h, 0.1, 10, L, comm,
                      (*extra, f"geometry.tube.contact_mesh_size_cm={hc:g}"),
                      f"-hc{hc:g}" + ("-quick" if quick else ""))
        q[hc] = v = quantities(folder)
        if comm.rank == 0:
            print(f"bench contact-resolution: h = {h:g} cm, contact {hc:g} cm: peak pressure "
                  f"{v['peak_contact_pressure']:.4f} kPa, wall {v['wall_s']:.0f} s", flush=True)
    finest = q[sizes[-1]]
    runs = [{"mesh_size_cm": h, "contact_mesh_size_cm": hc, "dt_s": 0.1, "mechanics_every": 10,
             "penalty_length_cm": L, "K0_kPa_per_cm": v["K0"],
             "reference": f"contact facets {sizes[-1]:g} cm",
             "dofs": v["dofs"], "wall_s": v["wall_s"], "peak_rss_MiB": v["peak_rss_MiB"],
             "newton_its": v["newton_its"], "values": {k: v[k] for k in SCALARS},
             "errors": errors(v, finest) if v is not finest else None}
            for hc, v in q.items()]
    scene = config.load(SCENE, [])
    table = conditioning([q[hc] for hc in sizes], [h] * len(sizes), scene.contact.d_tol_cm,
                         scene.geometry.tube.outer_radius_cm, contact_sizes=sizes)
    rich = {}
    if len(sizes) >= 3 and np.isclose(sizes[-3] / sizes[-2], sizes[-2] / sizes[-1], rtol=0.02):
        for key in SCALARS:
            vals = [q[hc][key] for hc in sizes[-3:]]
            if all(v is not None for v in vals):
                rich[key] = richardson(vals, sizes[-2] / sizes[-1])
    data = {"scene": SCENE, "window_s": finest["window_s"], "mesh_size_cm": h,
            "contact_sizes_cm": list(sizes), "penalty_length_cm": L, "qois": list(QOIS),
            "runs": runs, "conditioning": table, "richardson": rich,
            "note": "the bulk mesh fixed at the medium preset's 0.2 cm, the contact facets "
                    "refined; errors relative to the finest contact size; one penalised "
                    "problem (K0 = E / penalty_length_cm); wall times of this machine (2 "
                    "cores, 2 ranks), the EP warm-up of each new mesh included"}
    return save(out, "contact-resolution", data, comm,
                _contact_figure(runs) if comm.rank == 0 else None)


def _contact_figure(runs):
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    hc = [r["contact_mesh_size_cm"] for r in runs]
    colour = {"peak_contact_pressure": "C0", "peak_contact_force": "C1",
              "contact_force_l2": "C2", "peak_displacement": "C3"}
    for key in ("peak_contact_pressure", "peak_contact_force", "peak_displacement"):
        vals = [r["values"][key] for r in runs]
        left.plot(hc, np.array(vals) / vals[-1], "o-", color=colour[key],
                  label=key.replace("_", " "))
    left.set_xlabel("contact facet size [cm] (bulk mesh 0.2 cm)")
    left.set_ylabel("value / value at the finest facets")
    left.invert_xaxis()
    left.legend(fontsize=7)
    sel = [r for r in runs if r["errors"]]
    for key in ("peak_contact_pressure", "peak_contact_force", "contact_force_l2",
                "peak_displacement"):
        pts = [(r["wall_s"], r["errors"][key]) for r in sel if r["errors"].get(key)]
        if pts:
            right.loglog(*zip(*pts), "o-", color=colour[key], label=key.replace("_", " "))
    right.axhline(0.05, color="grey", ls=":", lw=0.8)
    right.set_xlabel("wall time [s]")
    right.set_ylabel("relative error against the finest")
    right.legend(fontsize=7)
    fig.tight_layout()
    return fig


def conditioning(levels: list[dict], meshes, d_tol: float, radius: float,
                 contact_sizes=None) -> dict:
    """Why the contact figures converge slower than the displacement: every one of them is
    set by how far the walls press into the penalty band, the overlap d_tol - g_min
    (p_max = K0 x overlap; the force grows with overlap and patch), a small difference of
    the walls' large displacements. Per mesh level: the overlap [cm], and against the
    finest level the change of the overlap and of peak |u| [cm], and the overlap's change
    as a fraction of the finest overlap (what the relative errors of the smallest gap's
    band, of the peak pressure and of the force inherit). And how many contact facets the
    pressed strip is wide: two facing cylinders of radius R have the gap g_min + y^2 / R at
    a distance y across the line of closest approach, so the penalty presses where
    y < sqrt(R x overlap) (rest geometry; the contracted walls are flatter, so this is a
    lower bound of the width)."""
    finest = levels[-1]
    rows = []
    contact_sizes = contact_sizes or [round(CONTACT_RATIO * h, 3) for h in meshes]
    for h, contact_h, v in zip(meshes, contact_sizes, levels):
        if v["smallest_gap"] is None or finest["smallest_gap"] is None:
            continue
        overlap, ref = d_tol - v["smallest_gap"], d_tol - finest["smallest_gap"]
        half_width = float(np.sqrt(radius * max(overlap, 0.0)))
        rows.append({"mesh_size_cm": h, "contact_mesh_size_cm": contact_h,
                     "overlap_cm": overlap, "pressed_half_width_cm": half_width,
                     "contact_facets_across": 2.0 * half_width / contact_h,
                     "overlap_change_cm": abs(overlap - ref),
                     "peak_displacement_change_cm": abs(v["peak_displacement"]
                                                        - finest["peak_displacement"]),
                     "overlap_change_rel": abs(overlap - ref) / ref if ref > 0 else None})
    return {"d_tol_cm": d_tol, "levels": rows}


def _figure(runs, every: int = 10):
    plt = pyplot()
    fig, axes = plt.subplots(2, 5, figsize=(19, 7), sharex=True)

    def kind_of(r):
        if r["penalty_length_cm"] == 0.0:
            return "coarse preset"
        if r["penalty_length_cm"] != PENALTY_LENGTH_CM:
            return "penalty"
        return "mesh" if (r["dt_s"], r["mechanics_every"]) == (0.1, every) else "time"

    for ax, key in zip(axes.ravel(), QOIS):
        for kind, marker in (("mesh", "o-"), ("time", "s"), ("penalty", "^"),
                             ("coarse preset", "D")):
            sel = [r for r in runs if r["errors"] and r["errors"].get(key) is not None
                   and kind_of(r) == kind]
            if sel:
                ax.loglog([r["wall_s"] for r in sel], [max(r["errors"][key], 1e-6) for r in sel],
                          marker, label=kind)
                for r in sel:
                    ax.annotate(f"{r['mesh_size_cm']:g}" if kind == "mesh" else
                                f"dt {r['dt_s']:g}/{r['mechanics_every']}" if kind == "time"
                                else "2 K0" if kind == "penalty" else "coarse",
                                (r["wall_s"], max(r["errors"][key], 1e-6)), fontsize=6,
                                textcoords="offset points", xytext=(3, 3))
        ax.axhline(0.05, color="grey", ls=":", lw=0.8)
        ax.set_title(key.replace("_", " "), fontsize=9)
        ax.set_xlabel("wall time [s]")
    axes[0, 0].set_ylabel("relative error")
    axes[1, 0].set_ylabel("relative error")
    axes[0, 0].legend(fontsize=7)
    axes.ravel()[-1].axis("off")
    fig.tight_layout()
    return fig
