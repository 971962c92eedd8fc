"""``bench contact-search``: gap computation time, k-d tree against brute force (the paper's
Fig. "Timec"), with the MPI gather/scatter, on 1 and 2 ranks; and the contact update
against one mechanics Newton iteration on the U-tube.

Surfaces: two stacked 3-D blocks (one cell layer each, P1, non-matching facets), the upper
one pushed into the lower one with a wavy displacement; ``n_points`` is the number of contact
points per surface. Per row (times: max over ranks, median of repeats):

- ``t_kdtree_s``: the paper's algorithm -- a cKDTree of the opposite surface's nodes and the
  nearest node of every point (``distance_upper_bound`` = search radius), both surfaces;
- ``t_bruteforce_s``: the same nearest nodes by brute force (all pairs, chunked BLAS); where
  that exceeds 2e9 pairs per rank a sample of the points is timed and scaled linearly (exact
  for this O(N M) loop), and ``bruteforce_sample_fraction`` < 1 says so; null if skipped;
- ``t_search_s``: what :class:`~parallel_gut.contact.SelfContact` does instead (k-d tree of
  facet centroids + exact point-to-facet projection + exclusions);
- ``t_gather_scatter_s``: its MPI part (box Allgather, pruned Alltoallv, ghost updates);
- ``t_update_s``: the whole ``update`` (also the nodal normals and the data writes);
- ``records_sent`` / ``records_unpruned``: facet records exchanged with the bounding-box
  pruning and what sending every facet to every rank would have cost.

With one rank, the 2-rank rows come from ``mpirun -n 2`` of this module (``--worker``).
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from scipy.spatial import cKDTree

from parallel_gut import compat
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.config import ContactConfig
from parallel_gut.contact import SelfContact
from parallel_gut.contact.closest_point import brute_force_nearest_nodes
from parallel_gut.io.output import write_json
from parallel_gut.mesh.blocks import two_blocks_mesh
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2

SIZES = (1000, 3000, 10000, 30000, 100000)
QUICK_SIZES = (1000, 3000)
MAX_BRUTE_PAIRS = 2e9
REPEATS = 3


def _tmax(comm, value: float) -> float:
    return comm.allreduce(float(value), op=MPI.MAX)


def _nearest_nodes_times(comm, sc: SelfContact):
    """Paper-style nearest-node gap on the full opposite surface: k-d tree vs brute force."""
    x = sc.positions()
    clouds = [np.concatenate(comm.allgather(x[sc.points[s]])) for s in (0, 1)]
    t_kd = t_bf = 0.0
    fraction = 1.0
    for s in (0, 1):
        queries, nodes = x[sc.points[s]], clouds[1 - s]
        t0 = time.perf_counter()
        tree = cKDTree(nodes)
        d_kd, _ = tree.query(queries, distance_upper_bound=sc.radius)
        t_kd += time.perf_counter() - t0
        n_sample = int(min(len(queries), max(1, MAX_BRUTE_PAIRS // max(len(nodes), 1))))
        if len(queries):
            fraction = min(fraction, n_sample / len(queries))
        sample = queries[:n_sample]
        t0 = time.perf_counter()
        _, d_bf = brute_force_nearest_nodes(sample, nodes, chunk=512)
        t_bf += (time.perf_counter() - t0) * len(queries) / max(n_sample, 1)
        within = np.isfinite(d_kd[:n_sample])
        assert np.allclose(d_kd[:n_sample][within], d_bf[within], atol=1e-12)
    return _tmax(comm, t_kd), _tmax(comm, t_bf), comm.allreduce(fraction, op=MPI.MIN)


def measure(comm, n_points: int) -> dict:
    m = max(int(round(np.sqrt(n_points))) - 1, 2)
    mesh, _, ft = two_blocks_mesh(comm, 3, (m, m, 1), (m + 1, m + 1, 1), gap=0.01,
                                        height=0.1)
    V = compat.function_space(mesh, "Lagrange", 1, (3,))
    sc = SelfContact(mesh, ft, (CONTACT_1, CONTACT_2), V, ContactConfig(), stiffness_kPa=1000.0)
    u = fem.Function(V)
    u.interpolate(lambda x: np.vstack([0 * x[0], 0 * x[0], np.where(
        x[2] > 0.105, -0.012 + 0.004 * np.sin(15 * x[0]) * np.cos(11 * x[1]), 0.0)]))
    u.x.scatter_forward()
    sc.update(u)  # warm-up
    samples = []
    for _ in range(REPEATS):
        sc.update(u)
        st = sc.stats()
        samples.append((st["update_wall_s"], st["search_wall_s"], st["gather_scatter_wall_s"]))
    t_update, t_search, t_gather = np.median(np.array(samples), axis=0)
    t_kd, t_bf, fraction = _nearest_nodes_times(comm, sc)
    st = sc.stats()
    n_surface = [comm.allreduce(len(p)) for p in sc.points]
    return {"ranks": comm.size, "n_points": int(np.mean(n_surface)), "n_points_surfaces": n_surface,
            "n_dofs": V.dofmap.index_map.size_global * 3,
            "t_kdtree_s": t_kd, "t_bruteforce_s": t_bf, "bruteforce_sample_fraction": fraction,
            "t_search_s": float(t_search), "t_gather_scatter_s": float(t_gather),
            "t_update_s": float(t_update),
            "speedup_kdtree": t_bf / t_kd if t_kd > 0 else None,
            "speedup_search": t_bf / t_search if t_search > 0 else None,
            "time_saving_percent": 100.0 * (t_bf - t_kd) / t_bf if t_bf > 0 else None,
            "records_sent": st["records_sent"] // st["updates"],
            "records_unpruned": st["records_unpruned"] // st["updates"],
            "paired_points": st["paired_points"]}


def rows_for(comm, sizes) -> list:
    rows = []
    for n in sizes:
        row = measure(comm, n)
        rows.append(row)
        if comm.rank == 0:
            print(f"bench contact-search: ranks {row['ranks']} n {row['n_points']:7d}  k-d "
                  f"{row['t_kdtree_s']:.4f} s  brute {row['t_bruteforce_s']:.3f} s "
                  f"(x{row['speedup_kdtree']:.0f})  exact search {row['t_search_s']:.3f} s  "
                  f"gather/scatter {row['t_gather_scatter_s']:.4f} s  update "
                  f"{row['t_update_s']:.3f} s  records {row['records_sent']}/"
                  f"{row['records_unpruned']}", flush=True)
    return rows


def _spawn_two_ranks(sizes, out: Path) -> list:
    """Run the 2-rank rows in a child ``mpirun -n 2`` (this process is a singleton)."""
    target = out / "contact-search.2ranks.json"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    for key in list(env):
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")):
            env.pop(key)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    cmd = ["mpirun", "-n", "2", sys.executable, "-m", "parallel_gut.bench.contact_search",
           "--worker", str(target), *map(str, sizes)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200)
    for line in proc.stdout.splitlines():
        if line.startswith("bench contact-search"):
            print(line, flush=True)
    if proc.returncode != 0 or not target.exists():
        print(f"bench contact-search: 2-rank run failed ({proc.returncode}): "
              f"{proc.stderr[-2000:]}", flush=True)
        return []
    rows = json.loads(target.read_text())["rows"]
    target.unlink()  # merged into contact-search.json
    return rows


def utube_fraction(comm) -> dict:
    """Contact update against one Newton iteration (assemble + solve) of the mechanics on
    the default U-tube, if parallel_gut.mechanics is usable."""
    from parallel_gut import config as config_mod
    from parallel_gut.mesh import build
    cfg = config_mod.load("ep-tube")
    domain = build(cfg.geometry, comm)
    try:
        from parallel_gut.mechanics import Mechanics, MixedSpaces
    except Exception as err:  # pragma: no cover - depends on the state of the checkout
        return {"available": False, "reason": f"mechanics not importable: {err}"}
    try:
        spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
        sc = SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2),
                         spaces.displacement_space, cfg.contact, stiffness_kPa=10.0,
                         jacobian_numbering=spaces.displacement_jacobian_numbering())
        mech = Mechanics(domain, dataclasses.replace(cfg.mechanics, lumen_pressure_kPa=0.5),
                         spaces=spaces, contact=sc)
        mech.set_lumen_pressure(0.5)
        before = sc.stats()
        t0 = time.perf_counter()
        report = mech.solve()
        wall = time.perf_counter() - t0
        after = sc.stats()
    except Exception as err:  # pragma: no cover
        return {"available": False, "reason": f"mechanics solve failed: {err}"}
    updates = []
    for _ in range(REPEATS):
        sc.update(mech.displacement)
        updates.append(sc.stats()["update_wall_s"])
    newton = max(report.newton_its, 1)
    spent = {k: after[k] - before[k] for k in ("update_wall_total_s", "refresh_wall_total_s",
                                                 "tangent_wall_total_s")}
    contact_in_solve = sum(spent.values())
    per_newton = _tmax(comm, (wall - contact_in_solve) / newton)
    t_update = float(np.median(updates))
    overhead = _tmax(comm, (spent["refresh_wall_total_s"] + spent["tangent_wall_total_s"]) /
                     newton)
    return {"available": True, "element": cfg.mechanics.element, "dofs": mech.dofs(),
            "contact_points": sum(comm.allreduce(len(p)) for p in sc.points),
            "newton_its": report.newton_its,
            "contact_updates_in_solve": after["updates"] - before["updates"],
            "partner_tangent": bool(cfg.contact.partner_tangent),
            "wall_per_newton_s": per_newton, "t_contact_update_s": t_update,
            "fraction": t_update / per_newton,
            "t_refresh_and_tangent_per_newton_s": overhead,
            "fraction_refresh_and_tangent": overhead / per_newton,
            "note": "per-Newton time = (wall of a lumen-pressure step - everything the contact "
                    "did in it) / its Newton iterations: assembly, linear solve, line search"}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    sizes = QUICK_SIZES if quick else SIZES
    rows = rows_for(comm, sizes)
    if comm.size == 1:
        rows += _spawn_two_ranks(sizes, out)
    utube = utube_fraction(comm)
    if comm.rank == 0:
        if utube.get("available"):
            print(f"bench contact-search: U-tube contact update {utube['t_contact_update_s']:.4f} s"
                  f" = {100 * utube['fraction']:.1f} % of a Newton iteration "
                  f"({utube['wall_per_newton_s']:.2f} s, {utube['dofs']} dofs); partner refresh "
                  f"+ tangent {100 * utube['fraction_refresh_and_tangent']:.1f} % per iteration",
                  flush=True)
        else:
            print(f"bench contact-search: U-tube comparison skipped: {utube['reason']}",
                  flush=True)
    result = {"rows": rows, "utube": utube,
              "targets": {"speedup_at_1e5": 100, "utube_fraction": 0.05}}
    return save(out, "contact-search", result, comm,
                _figure(rows) if comm.rank == 0 else None)


def _figure(rows):
    """Wall time and time saving against the number of contact points, 1 and 2 ranks."""
    fig, (ax1, ax2) = pyplot().subplots(1, 2, figsize=(11, 4.2))
    for ranks, marker in ((1, "o"), (2, "s")):
        sel = [r for r in rows if r["ranks"] == ranks]
        if not sel:
            continue
        n = [r["n_points"] for r in sel]
        ax1.loglog(n, [r["t_bruteforce_s"] for r in sel], marker + "-", color="C3",
                   label=f"brute force, {ranks} rank(s)")
        ax1.loglog(n, [r["t_kdtree_s"] for r in sel], marker + "-", color="C0",
                   label=f"k-d tree (nearest node), {ranks}")
        ax1.loglog(n, [r["t_search_s"] for r in sel], marker + "--", color="C2",
                   label=f"exact search (k-d + projection), {ranks}")
        ax1.loglog(n, [max(r["t_gather_scatter_s"], 1e-6) for r in sel], marker + ":",
                   color="C7", label=f"MPI gather/scatter, {ranks}")
        ax2.semilogx(n, [r["time_saving_percent"] for r in sel], marker + "-",
                     label=f"k-d tree vs brute force, {ranks}")
        ax2.semilogx(n, [100 * (1 - r["t_search_s"] / r["t_bruteforce_s"]) for r in sel],
                     marker + "--", label=f"exact search vs brute force, {ranks}")
    ax1.set_xlabel("contact points per surface")
    ax1.set_ylabel("wall time [s]")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("contact points per surface")
    ax2.set_ylabel("time saving [%]")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _worker(argv) -> None:
    target, sizes = Path(argv[0]), [int(a) for a in argv[1:]]
    comm = MPI.COMM_WORLD
    rows = rows_for(comm, sizes)
    if comm.rank == 0:
        write_json(target, {"rows": rows})


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        _worker(sys.argv[2:])
