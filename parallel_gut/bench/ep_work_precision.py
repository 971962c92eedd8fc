"""``bench ep-work-precision``: error against wall time for the EP time integrators.

Problem: the ``ep-cable`` scene (10 cm slab, proximal ICC kick for 1 s) up to T = 12 s,
when the whole cable has activated, on two meshes. For each mesh, the reference is the
same semi-discrete system integrated with Strang splitting at dt = 0.0025 s (second order,
so its error is ~1e-3 of the coarsest runs'). Errors:

* ``activation_rel_error`` = max over nodes |t_act - t_act_ref| / (max t_act_ref - min t_act_ref),
  i.e. relative to the time the wave needs to cross the cable;
* ``l2_rel_error`` = ||u_s(T) - u_s_ref(T)||_L2 / ||u_s_ref(T)||_L2.

Wall time is that of the time integration alone (setup is the same for all); a step a scheme
refuses (the explicit reaction's stability guard) is recorded with ``failed`` and skipped. The cost of
each scheme at 1 % activation error is interpolated log-log between its runs; the default
scheme is the cheapest there on the finer mesh.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut import config, mesh
from parallel_gut.ep import Electrophysiology
from parallel_gut.failures import NumericalFailure
from parallel_gut.verification.ep import integrate
from parallel_gut.bench.common import prepare, pyplot, save

T_END = 12.0
TARGET = 0.01
# (label, TS type or 'strang', adaptive, list of dt or rtol)
SCHEMES = [
    ("beuler", "beuler", False, [0.05, 0.025, 0.0125, 0.00625]),
    ("cn", "cn", False, [0.4, 0.2, 0.1, 0.05]),
    # 0.4 s is beyond the explicit reaction's stability limit (~0.39 s at rest): refused
    ("arkimex", "arkimex", False, [0.3, 0.2, 0.1, 0.05]),
    ("arkimex-adaptive", "arkimex", True, [3e-2, 1e-2, 3e-3, 1e-3]),
    ("strang", "strang", False, [0.4, 0.2, 0.1, 0.05]),
]


def _errors(ep, integrator, ref_act, ref_us, ref_norm, comm):
    act = integrator.activation.times
    both = np.isfinite(act) & np.isfinite(ref_act)
    local = np.array([np.max(np.abs(act[both] - ref_act[both]), initial=0.0),
                      float(np.sum(~np.isfinite(act) & np.isfinite(ref_act)))])
    glob = np.empty_like(local)
    comm.Allreduce(local, glob, op=MPI.MAX)
    lo = comm.allreduce(np.nanmin(ref_act), op=MPI.MIN)
    hi = comm.allreduce(np.nanmax(ref_act), op=MPI.MAX)
    act_err = glob[0] / (hi - lo) if glob[1] == 0 else float("inf")
    us = ep.owned(integrator.x)[:, 0]
    return act_err, ep.l2_norm_nodal(us - ref_us) / ref_norm


def cost_at(target, errors, walls):
    """Wall time at error ``target``, log-log interpolated (None if not bracketed)."""
    e, w = np.asarray(errors, float), np.asarray(walls, float)
    ok = np.isfinite(e) & (e > 0)
    e, w = e[ok], w[ok]
    order = np.argsort(e)
    e, w = e[order], w[order]
    if len(e) < 2 or not (e[0] <= target <= e[-1]):
        return None
    return float(np.exp(np.interp(np.log(target), np.log(e), np.log(w))))


def _plot(runs, meshes, length_cm):
    """The figure: activation-time and u_s(T) errors against wall time, one curve per scheme
    and mesh (``meshes``: cells along the cable of ``length_cm``); refused steps left out."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, name in ((axes[0], "activation_rel_error", "activation time"),
                          (axes[1], "l2_rel_error", "u_s(T) L2")):
        for i, (label, *_) in enumerate(SCHEMES):
            for n_along, style in zip(meshes, ("o-", "s--")):
                h = length_cm / n_along
                rows = [r for r in runs if r["label"] == label and r["h"] == h
                        and "failed" not in r]
                ax.loglog([r["wall_s"] for r in rows], [r[key] for r in rows], style,
                          color=f"C{i}", label=f"{label}, h={h:g}")
        ax.axhline(TARGET, color="k", lw=0.5)
        ax.set(xlabel="wall time [s]", ylabel=f"relative error ({name})")
    axes[0].legend(fontsize=7)
    fig.suptitle("EP work-precision, ep-cable to T = 12 s")
    return fig


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    meshes = [50, 100] if quick else [100, 200]
    runs, costs = [], {}
    for n_along in meshes:
        cfg = config.load("ep-cable", [f"geometry.slab.cells_along={n_along}"])
        domain = mesh.build(cfg.geometry, comm)
        h = cfg.geometry.slab.length_cm / n_along

        def fresh():
            return Electrophysiology(domain, config.load("ep-cable").ep)

        ep = fresh()
        ref = integrate(ep, "strang", 0.0025, T_END)
        ref_act = ref.activation.times.copy()
        ref_us = ep.owned(ref.x)[:, 0].copy()
        ref_norm = ep.l2_norm_nodal(ref_us)
        for label, scheme, adaptive, values in SCHEMES:
            errs, walls = [], []
            for value in values:
                ep = fresh()
                dt = cfg.ep.dt_s if adaptive else value
                try:
                    integ = integrate(ep, scheme, dt, T_END, adaptive=adaptive,
                                      rtol=value if adaptive else 1e-3)
                except NumericalFailure as failure:
                    # a step the scheme refuses (stability guard): recorded, not plotted
                    runs.append({"label": label, "adaptive": adaptive, "h": h,
                                 "dt": None if adaptive else value,
                                 "rtol": value if adaptive else None,
                                 "failed": str(failure)})
                    if comm.rank == 0:
                        print(f"h={h:.3f} {label:17s} {'rtol' if adaptive else 'dt'}={value:<8g} "
                              f"refused: {failure}", flush=True)
                    continue
                act_err, l2_err = _errors(ep, integ, ref_act, ref_us, ref_norm, comm)
                wall = comm.allreduce(integ.wall_s, op=MPI.MAX)
                stats = integ.stats()
                row = {"scheme": stats["scheme"], "label": label, "adaptive": adaptive,
                       "dt": None if adaptive else value, "rtol": value if adaptive else None,
                       "h": h, "dofs": 4 * ep.V.dofmap.index_map.size_global,
                       "steps": stats["steps"], "activation_rel_error": act_err,
                       "l2_rel_error": l2_err, "wall_s": wall}
                if stats["scheme"] == "strang":
                    row["diffusion_ts_type"] = stats["diffusion_ts_type"]
                runs.append(row)
                errs.append(act_err)
                walls.append(wall)
                if comm.rank == 0:
                    print(f"h={h:.3f} {label:17s} {'rtol' if adaptive else 'dt'}={value:<8g} "
                          f"steps={stats['steps']:5d} act_err={act_err:.2e} l2_err={l2_err:.2e} "
                          f"wall={wall:.3f}s", flush=True)
            costs.setdefault(str(h), {})[label] = cost_at(TARGET, errs, walls)
    finest = costs[str(cfg.geometry.slab.length_cm / meshes[-1])]
    candidates = {k: v for k, v in finest.items() if v is not None}
    default_label = min(candidates, key=candidates.get)
    ratio = {h: {k: (v / c["beuler"] if v is not None and c.get("beuler") else None)
                 for k, v in c.items()} for h, c in costs.items()}
    if comm.rank == 0:
        print(f"cost at {TARGET:.0%} activation error [s]:", costs)
        print("cost relative to fixed-step backward Euler:", ratio)
        print(f"default scheme: {default_label}")
    fig = _plot(runs, meshes, cfg.geometry.slab.length_cm)
    return save(out, "ep-work-precision", {
        "problem": "ep-cable to T=12 s; reference strang dt=0.0025 on the same mesh",
        "target_activation_rel_error": TARGET, "default_scheme": default_label,
        "cost_at_target_s": costs, "cost_relative_to_beuler": ratio, "runs": runs}, comm, fig)
