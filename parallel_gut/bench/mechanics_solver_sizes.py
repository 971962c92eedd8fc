"""Benchmark ``mechanics-solver-sizes``: direct LU against the Schur fieldsplit preconditioner
(the size sweep that ``mechanics-solvers`` ran until issue 11).

The problem is the scene ``mechanics-activation`` at the end of its ramp (a band of limb A
fully activated, clamped ends, mesentery springs), solved in one step from the reference
state on U-tube meshes of decreasing element size, for P1-P1 and P2-P1. For each run:
Newton iterations, Krylov iterations per Newton step, wall time of the solve (assembly
included, setup excluded) and of the setup.

Solvers (``mechanics.linear_solver``): ``direct`` = MUMPS LU of the whole saddle-point
Jacobian; ``fieldsplit-legacy`` = FGMRES with the lower Schur-complement fieldsplit (BoomerAMG
on u, -zeta L - M_p/(2 mu) with SOR on S), the ``fieldsplit`` of the table in
docs/mechanics.md (measured before issue 11). Direct runs above ``DIRECT_MAX_DOFS`` are skipped to keep
the benchmark within about 15 minutes on the 2-core development machine; skipped runs are
listed as such, not extrapolated.
"""
from __future__ import annotations

import numpy as np

from parallel_gut import config
from parallel_gut.mesh import build as build_domain
from parallel_gut.mechanics import Mechanics
from parallel_gut.mechanics.spaces import DISPLACEMENT_DEGREE
from parallel_gut.timing import Timer
from parallel_gut.bench.common import prepare, pyplot, save

NAME = "mechanics-solver-sizes"
SIZES = {"P1-P1": (0.35, 0.25, 0.18, 0.12), "P2-P1": (0.5, 0.35, 0.25, 0.18)}
QUICK_SIZES = {"P1-P1": (0.6, 0.5, 0.4), "P2-P1": (0.8, 0.7, 0.6)}
SOLVERS = ("direct", "fieldsplit-legacy")
ITERATIVE = "fieldsplit-legacy"
DIRECT_MAX_DOFS = 200_000


def _one(domain, cfg, element: str, solver: str) -> dict:
    mcfg = cfg.mechanics
    mcfg.element, mcfg.linear_solver = element, solver
    timer = Timer(domain.comm)
    with timer.phase("setup"):
        mech = Mechanics(domain, mcfg, timer=timer)
    mech.set_prescribed_activation(mcfg.prescribed.ramp_time_s)
    report = mech.solve()                          # timed as "mechanics.solve"
    times = timer.report()
    wall, setup = times["mechanics.solve"]["wall_s"], times["setup"]["wall_s"]
    return {"element": element, "solver": solver, "dofs": mech.dofs(),
            "newton_its": report.newton_its, "krylov_its": report.krylov_its,
            "krylov_its_per_newton": report.krylov_its_per_newton, "cutbacks": report.cutbacks,
            "wall_s": wall, "setup_s": setup, "max_displacement_cm": mech.max_displacement()}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    sizes = QUICK_SIZES if quick else SIZES
    runs = []
    for element, hs in sizes.items():
        for h in hs:
            cfg = config.load("mechanics-activation", [f"geometry.tube.mesh_size_cm={h}",
                                                       f"geometry.tube.contact_mesh_size_cm={h}"])
            domain = build_domain(cfg.geometry, comm)
            dofs = _dofs(domain.mesh, element)
            for solver in SOLVERS:
                if solver == "direct" and dofs > DIRECT_MAX_DOFS:
                    row = {"element": element, "solver": solver, "dofs": dofs,
                           "skipped": f"direct above {DIRECT_MAX_DOFS} dofs"}
                else:
                    row = _one(domain, cfg, element, solver)
                row["h_cm"] = h
                runs.append(row)
                if comm.rank == 0:
                    print(_line(row), flush=True)
    crossover = _crossover(runs)
    summary = {"problem": "mechanics-activation at full activation, one step from rest",
               "runs": runs, "crossover": crossover}
    if comm.rank == 0:
        for element, c in crossover.items():
            print(f"{element}: {c}", flush=True)
    return save(out, NAME, summary, comm, figure=_figure(runs) if comm.rank == 0 else None)


def _dofs(mesh, element: str) -> int:
    """Global size of the mixed space without building it."""
    from parallel_gut import compat
    n_u = compat.function_space(mesh, "Lagrange", DISPLACEMENT_DEGREE[element]
                                ).dofmap.index_map.size_global
    return 3 * n_u + mesh.topology.index_map(0).size_global


def _line(row) -> str:
    if row.get("skipped"):
        return (f"{row['element']} {row['solver']:>10} h={row['h_cm']:.2f}: "
                f"skipped ({row['skipped']})")
    return (f"{row['element']} {row['solver']:>10} h={row['h_cm']:.2f} dofs={row['dofs']:7d} "
            f"Newton {row['newton_its']:2d} Krylov/Newton {row['krylov_its_per_newton']:6.1f} "
            f"solve {row['wall_s']:7.2f} s (setup {row['setup_s']:.2f} s)")


def _crossover(runs) -> dict:
    """Per element: at each size measured with both solvers, which was faster."""
    result = {}
    for element in {r["element"] for r in runs}:
        pairs = {}
        for r in runs:
            if r["element"] == element and not r.get("skipped"):
                pairs.setdefault(r["h_cm"], {})[r["solver"]] = r
        rows = []
        for h, p in sorted(pairs.items(), key=lambda kv: -kv[0]):
            if "direct" in p and ITERATIVE in p:
                speedup = p["direct"]["wall_s"] / p[ITERATIVE]["wall_s"]
                rows.append({"dofs": p[ITERATIVE]["dofs"], "speedup_fieldsplit": speedup})
        faster = [r["dofs"] for r in rows if r["speedup_fieldsplit"] > 1.0]
        result[element] = {"sizes": rows, "fieldsplit_faster_from_dofs": min(faster) if faster
                           else None}
    return result


def _figure(runs):
    plt = pyplot()
    fig, (ax_t, ax_k) = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {("P1-P1", "direct"): "o--", ("P1-P1", ITERATIVE): "o-",
              ("P2-P1", "direct"): "s--", ("P2-P1", ITERATIVE): "s-"}
    for (element, solver), style in styles.items():
        rows = [r for r in runs if r["element"] == element and r["solver"] == solver
                and not r.get("skipped")]
        if not rows:
            continue
        dofs = np.array([r["dofs"] for r in rows])
        ax_t.loglog(dofs, [r["wall_s"] for r in rows], style, label=f"{element} {solver}")
        if solver == ITERATIVE:
            ax_k.semilogx(dofs, [r["krylov_its_per_newton"] for r in rows], style,
                          label=element)
    ax_t.axvline(1e5, color="0.7", lw=0.8)
    ax_t.set_xlabel("dofs")
    ax_t.set_ylabel("wall time of the solve [s]")
    ax_t.legend()
    ax_t.set_title("U-tube, full activation, one step")
    ax_k.set_xlabel("dofs")
    ax_k.set_ylabel("FGMRES iterations per Newton step")
    ax_k.set_ylim(bottom=0)
    ax_k.legend()
    ax_k.set_title("fieldsplit: mesh robustness")
    fig.tight_layout()
    return fig
