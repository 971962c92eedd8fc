r"""Against fenicsx-pulse: the same passive problem solved by parallel_gut and by
fenicsx-pulse (0.5.x, dolfinx 0.9) in one process on one mesh, timed side by side.

The problem is the inflation benchmark of :mod:`parallel_gut.verification.inflation`: a
1 cm straight tube of the U-tube's cross-section (R_o = 1 cm, wall 0.3 cm), incompressible
neo-Hookean wall, follower lumen pressure 0.5 kPa, plane strain (u_x = 0 on the end faces,
u_z = 0 on the plane z = 0, u_y = 0 on y = 0), fibres, springs and activation off, against
Rivlin's closed form. Per mesh size the tube is meshed once (``parallel_gut.mesh``, gmsh) and
the same dolfinx mesh and facet tags go to both codes:

* ours: :func:`~parallel_gut.verification.inflation.inflate` (P2-P1 Taylor-Hood and the
  stabilised P1-P1; linear solver ``fieldsplit``, the default, and ``direct``, MUMPS LU);
  Psi = mu (I1 - 3 - 2 ln J) - p (J - 1) with mu = 2.5 kPa (G = 2 mu = 5 kPa), quadrature
  degree 4 (P2-P1) / 2 (P1-P1), SNES Newton with line search to ||R|| <= 1e-9 ||R_0||;
* pulse: ``pulse.StaticProblem`` with ``NeoHookean(mu = G)`` (pulse's Psi = mu/2 (I1 - 3),
  so its mu is our G), ``Incompressible()`` (p (J - 1), on the isochoric C), a
  ``NeumannBC`` of 0.5 kPa on the lumen (pulse's traction is a follower pressure,
  t J F^-T N), the same three Dirichlet conditions (``BoundaryConditions.dirichlet``),
  u_space P_2, p_space P_1, its default solver (Newton on the monolithic block system,
  MUMPS LU, update-norm tolerances rtol 1e-10 / atol 1e-6) and the quadrature degree 4 of
  all its demos (its Geometry's default, UFL's estimate, is degree 26 here). pulse has no
  stabilised P1-P1 (p_space P_1 with u_space P_1 is the unstable pair), so P1-P1 is ours
  alone.

Each configuration is solved from rest, REPEATS times per size, the codes alternating (the
order rotated every round), after one untimed warm-up of each (JIT, library loading); the
solve's wall time excludes set-up (spaces, forms, solver objects), which is reported apart.
Answers of both codes are measured by the same functions: u_r at the lumen and mid-wall
against Rivlin, the relative L2 error, the volume defect ||J - 1||_L2/|Omega|^(1/2) on the
mechanics' quadrature; and the codes' difference ||u_pulse - u_ours||_L2 / ||u_exact||_L2.

Run (inside the Debian 13 root, 1 rank, from the checkout at /src there; ``DEBIAN13_ROOT``
picks another root)::

    ../shared/tools/debian13-root .venv-deb13/bin/python scaling/pulse_inflation.py \
        --out docs/bench

(``make VENV=.venv-deb13 setup`` first, then ``.venv-deb13/bin/pip install --no-deps
fenicsx-pulse==0.5.3 pint flexcache flexparser rich-argparse`` and
``apt-get install python3-scifem``.) ``--quick`` runs the coarsest size once.

Writes OUT/pulse-inflation.json (per configuration and size: dofs, Newton iterations, the
REPEATS solve and set-up wall times and their medians, time per Newton iteration, the
answers; per size the best of each code, the speed ratio pulse/ours per solve and per
Newton iteration, and the ratio at pulse's L2 error with our configurations interpolated
to it, ``at_equal_l2_error``; ``goal_met``: every ratio >= 1.5) and
OUT/pulse-inflation.png (time per solve against the error, time per Newton iteration
against dofs).
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import statistics
import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.mesh import END_DISTAL, END_PROXIMAL, LUMEN
from parallel_gut.verification.inflation import (InflationCase, displacement_errors,
                                                 exact_solution, inflate, inflation_domain,
                                                 integral)

SIZES = (0.35, 0.25, 0.175, 0.125)
REPEATS = 3
PRESSURE_KPA = 0.5
#: the mechanics' quadrature degree per element (parallel_gut.mechanics.forms.measures)
QUADRATURE = {"P2-P1": 4, "P1-P1": 2}
#: label -> (code, element, solver)
CONFIGS = {
    "ours P2-P1 fieldsplit": ("ours", "P2-P1", "fieldsplit"),
    "pulse P2-P1 MUMPS": ("pulse", "P2-P1", "default"),
    "ours P2-P1 direct": ("ours", "P2-P1", "direct"),
    "ours P1-P1 fieldsplit": ("ours", "P1-P1", "fieldsplit"),
    "ours P1-P1 direct": ("ours", "P1-P1", "direct"),
}
TARGET_RATIO = 1.5


# --------------------------------------------------------------------------------------------
# The two codes on one domain
def _case(h: float, element: str, solver: str) -> InflationCase:
    """The inflation case (``solver``: our linear-solver preset; pulse's "default" keeps
    ours at its default, unused)."""
    return InflationCase(mesh_size_cm=h, element=element, pressure_kPa=PRESSURE_KPA,
                         linear_solver=solver if solver != "default" else "fieldsplit")


def solve_ours(case: InflationCase, domain) -> dict:
    """Our mechanics on ``domain``: displacement, Newton its, set-up and solve wall [s]."""
    start = time.perf_counter()
    mech, report, zone = inflate(case, domain)
    total = time.perf_counter() - start
    return {"u": mech.displacement, "zone": zone, "newton_its": report.newton_its,
            "krylov_its": report.krylov_its, "solve_s": report.wall_s,
            "setup_s": total - report.wall_s, "dofs": mech.dofs(),
            "volume_defect_own": mech.volume_change()}


def _pulse_plane_strain(facet_tags):
    """V -> the inflation's Dirichlet conditions on pulse's displacement space V: u_x = 0 on
    the end faces, u_z = 0 on z = 0, u_y = 0 on y = 0 (as ours, on W's u part)."""
    def make(V):
        fdim = V.mesh.topology.dim - 1
        Vx = V.sub(0).collapse()[0]
        ends = np.concatenate([facet_tags.find(END_PROXIMAL),
                               facet_tags.find(END_DISTAL)]).astype(np.int32)
        out = [fem.dirichletbc(fem.Function(Vx), fem.locate_dofs_topological(
            (V.sub(0), Vx), fdim, ends), V.sub(0))]
        for component in (2, 1):
            Vi = V.sub(component).collapse()[0]
            dofs = fem.locate_dofs_geometrical(
                (V.sub(component), Vi), lambda x, k=component: np.abs(x[k]) < 1e-9)
            out.append(fem.dirichletbc(fem.Function(Vi), dofs, V.sub(component)))
        return out
    return make


def solve_pulse(case: InflationCase, domain, shear_modulus_kPa: float) -> dict:
    """fenicsx-pulse on ``domain``: its NeoHookean with mu = G, incompressible, the lumen
    pressure as its NeumannBC, P2-P1, its default solver (MUMPS LU)."""
    import pulse
    mesh = domain.mesh
    start = time.perf_counter()
    geometry = pulse.Geometry(mesh=mesh, facet_tags=domain.facet_tags,
                              markers={"LUMEN": (LUMEN, 2)},
                              metadata={"quadrature_degree": QUADRATURE["P2-P1"]})
    model = pulse.CardiacModel(
        material=pulse.NeoHookean(mu=pulse.Variable(shear_modulus_kPa, "kPa")),
        active=pulse.active_model.Passive(), compressibility=pulse.Incompressible())
    pressure = pulse.Variable(fem.Constant(mesh, PETSc.ScalarType(case.pressure_kPa)), "kPa")
    bcs = pulse.BoundaryConditions(neumann=(pulse.NeumannBC(traction=pressure, marker=LUMEN),),
                                   dirichlet=(_pulse_plane_strain(domain.facet_tags),))
    problem = pulse.StaticProblem(model=model, geometry=geometry, bcs=bcs,
                                  parameters={"u_space": "P_2", "p_space": "P_1"})
    setup = time.perf_counter() - start
    # pulse writes its solver options unprefixed into the global database; they were read
    # by its KSP just now, and must not leak into the next solver made in this process
    options = PETSc.Options()
    for key in problem.parameters["petsc_options"]:
        options.delValue(key)
    start = time.perf_counter()
    its = problem.solve()
    solve = time.perf_counter() - start
    dofs = sum(s.function_space.dofmap.index_map.size_global
               * s.function_space.dofmap.index_map_bs for s in problem.states)
    return {"u": problem.u, "newton_its": int(its), "krylov_its": int(its), "solve_s": solve,
            "setup_s": setup, "dofs": dofs}


# --------------------------------------------------------------------------------------------
# Answers, measured alike for both codes
def volume_defect(u, element: str, comm) -> float:
    """||det(I + grad u) - 1||_L2 / |Omega|^(1/2) on the mechanics' quadrature of ``element``."""
    dx = ufl.Measure("dx", domain=u.function_space.mesh,
                     metadata={"quadrature_degree": QUADRATURE[element]})
    J = ufl.det(ufl.Identity(3) + ufl.grad(u))
    return float(np.sqrt(integral((J - 1.0) ** 2 * dx, comm) / integral(1.0 * dx, comm)))


def difference(u, reference, exact, comm) -> float:
    """||u - reference||_L2 / ||u_exact||_L2 (``u`` interpolated into reference's space: the
    same element on the same mesh, so exactly)."""
    same = fem.Function(reference.function_space)
    same.interpolate(u)
    mesh = reference.function_space.mesh
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 6})
    X = ufl.SpatialCoordinate(mesh)
    R = ufl.sqrt(X[1]**2 + X[2]**2)
    u_r = ufl.sqrt(exact.a**2 + R**2 - exact.A**2) - R
    diff = same - reference
    return float(np.sqrt(integral(ufl.inner(diff, diff) * dx, comm)
                         / integral(u_r**2 * dx, comm)))


# --------------------------------------------------------------------------------------------
# The measurement
def _run(label: str, h: float, domain, comm) -> tuple[dict, object]:
    code, element, solver = CONFIGS[label]
    case = _case(h, element, solver)
    load = os.getloadavg()[0]
    if code == "ours":
        out = solve_ours(case, domain)
    else:
        out = solve_pulse(case, domain, shear_modulus_kPa=_shear_modulus())
    exact = exact_solution(case, _zone())
    answers = displacement_errors(case, domain, out["u"], exact, comm)
    answers["volume_defect"] = volume_defect(out["u"], element, comm)
    run = {k: v for k, v in out.items() if k not in ("u", "zone")}
    run.update(answers, load_1min=load)
    return run, out["u"]


def _zone():
    from parallel_gut import config
    return config.MechanicsConfig().material.healthy


def _shear_modulus() -> float:
    """G = 2 mu of our zone (our Psi = mu (I1 - 3)); pulse's mu."""
    return 2.0 * _zone().mu_kPa


def _copy(u):
    c = fem.Function(u.function_space)
    c.x.array[:] = u.x.array
    return c


def _summary(label: str, h: float, runs: list[dict]) -> dict:
    code, element, solver = CONFIGS[label]
    solve = [r["solve_s"] for r in runs]
    first = runs[0]
    med = statistics.median(solve)
    keys = ("inner_ur_cm", "mid_wall_ur_cm", "inner_ur_rel_error", "mid_wall_ur_rel_error",
            "l2_rel_error", "volume_defect")
    return {"config": label, "code": code, "element": element, "solver": solver,
            "mesh_size_cm": h, "dofs": first["dofs"], "newton_its": first["newton_its"],
            "newton_its_all": [r["newton_its"] for r in runs],
            "krylov_its": first["krylov_its"],
            "solve_wall_s": solve, "solve_wall_s_median": med,
            "setup_wall_s_median": statistics.median(r["setup_s"] for r in runs),
            "time_per_newton_s": med / first["newton_its"],
            "load_1min": [r["load_1min"] for r in runs],
            **{k: first[k] for k in keys},
            "volume_defect_own": first.get("volume_defect_own"),
            "difference_to_ours_P2P1_fieldsplit": first.get("difference")}


def measure(sizes, repeats: int, comm) -> list[dict]:
    """Every configuration at every size, ``repeats`` rounds alternating the codes."""
    labels = list(CONFIGS)
    warm = inflation_domain(_case(sizes[0], "P2-P1", "fieldsplit"), comm)
    for label in labels:                          # JIT and library loading, untimed
        _run(label, sizes[0], warm, comm)
    summaries = []
    for h in sizes:
        domain = inflation_domain(_case(h, "P2-P1", "fieldsplit"), comm)
        exact = exact_solution(_case(h, "P2-P1", "fieldsplit"), _zone())
        runs = {label: [] for label in labels}
        reference = None
        for r in range(repeats):
            order = labels[r % len(labels):] + labels[:r % len(labels)]
            for label in order:
                run, u = _run(label, h, domain, comm)
                if label == labels[0] and reference is None:
                    reference = _copy(u)
                runs[label].append((run, u))
            for label in labels:            # the reference exists after round one
                run, u = runs[label][-1]
                if CONFIGS[label][1] == "P2-P1":
                    run["difference"] = difference(u, reference, exact, comm)
                runs[label][-1] = (run, None)
            print(f"pulse-inflation: h = {h} round {r + 1}: " + ", ".join(
                f"{label} {runs[label][-1][0]['solve_s']:.2f} s" for label in labels),
                flush=True)
        for label in labels:
            summaries.append(_summary(label, h, [run for run, _ in runs[label]]))
    return summaries


def time_at_error(series: list[dict], error: float, reach: float = 0.1) -> float | None:
    """The median solve time of a configuration at the L2 ``error``, interpolated log-log
    between its sizes; beyond its ends only by ``reach`` (relative) along the end segment,
    else None."""
    pts = sorted((s["l2_rel_error"], s["solve_wall_s_median"]) for s in series)
    if len(pts) < 2 or not pts[0][0] / (1 + reach) <= error <= pts[-1][0] * (1 + reach):
        return None
    e, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    i = int(np.clip(np.searchsorted(e, np.log(error)) - 1, 0, len(e) - 2))
    slope = (t[i + 1] - t[i]) / (e[i + 1] - e[i])
    return float(np.exp(t[i] + slope * (np.log(error) - e[i])))


def equal_accuracy(summaries: list[dict], pulse: dict) -> dict:
    """Our fastest configuration (any element) at the L2 error of the ``pulse`` run."""
    best = None
    for label, (code, _, _) in CONFIGS.items():
        if code != "ours":
            continue
        t = time_at_error([s for s in summaries if s["config"] == label],
                          pulse["l2_rel_error"])
        if t is not None and (best is None or t < best[1]):
            best = (label, t)
    if best is None:
        return {}
    return {"l2_rel_error": pulse["l2_rel_error"], "ours_config": best[0],
            "ours_solve_wall_s": best[1],
            "speed_ratio_pulse_over_ours": pulse["solve_wall_s_median"] / best[1]}


def compare(summaries: list[dict]) -> list[dict]:
    """Per size: the fastest configuration of each code (median solve), the ratio
    pulse/ours, how far the two answers are apart, and the ratio at pulse's error
    (our configurations interpolated to it)."""
    out = []
    for h in dict.fromkeys(s["mesh_size_cm"] for s in summaries):
        at = [s for s in summaries if s["mesh_size_cm"] == h and s["element"] == "P2-P1"]
        ours = min((s for s in at if s["code"] == "ours"), key=lambda s: s["solve_wall_s_median"])
        pulse = min((s for s in at if s["code"] == "pulse"),
                    key=lambda s: s["solve_wall_s_median"])
        out.append({
            "mesh_size_cm": h, "dofs": ours["dofs"], "best_ours": ours["config"],
            "best_pulse": pulse["config"],
            "solve_wall_s": {"ours": ours["solve_wall_s_median"],
                             "pulse": pulse["solve_wall_s_median"]},
            "time_per_newton_s": {"ours": ours["time_per_newton_s"],
                                  "pulse": pulse["time_per_newton_s"]},
            "newton_its": {"ours": ours["newton_its"], "pulse": pulse["newton_its"]},
            "speed_ratio_pulse_over_ours": pulse["solve_wall_s_median"]
            / ours["solve_wall_s_median"],
            "per_newton_ratio_pulse_over_ours": pulse["time_per_newton_s"]
            / ours["time_per_newton_s"],
            "inner_ur_rel_error": {"ours": ours["inner_ur_rel_error"],
                                   "pulse": pulse["inner_ur_rel_error"]},
            "l2_rel_error": {"ours": ours["l2_rel_error"], "pulse": pulse["l2_rel_error"]},
            "volume_defect": {"ours": ours["volume_defect"], "pulse": pulse["volume_defect"]},
            "inner_ur_difference_rel": abs(pulse["inner_ur_cm"] - ours["inner_ur_cm"])
            / abs(ours["inner_ur_cm"]),
            "l2_difference": pulse["difference_to_ours_P2P1_fieldsplit"],
            "at_equal_l2_error": equal_accuracy(summaries, pulse)})
    return out


def figure(summaries: list[dict]):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), layout="constrained")
    styles = {"ours P2-P1 fieldsplit": ("tab:blue", "s", "-"),
              "ours P2-P1 direct": ("tab:cyan", "D", "--"),
              "pulse P2-P1 MUMPS": ("tab:red", "o", "-"),
              "ours P1-P1 fieldsplit": ("tab:green", "^", "-"),
              "ours P1-P1 direct": ("tab:olive", "v", "--")}
    for label in CONFIGS:
        sel = [s for s in summaries if s["config"] == label]
        colour, marker, ls = styles[label]
        style = dict(color=colour, marker=marker, ls=ls, label=label)
        t = [s["solve_wall_s_median"] for s in sel]
        axes[0].loglog(t, [s["l2_rel_error"] for s in sel], **style)
        axes[1].loglog(t, [abs(s["inner_ur_rel_error"]) for s in sel], **style)
        axes[2].loglog([s["dofs"] for s in sel], [s["time_per_newton_s"] for s in sel],
                       **style)
        if label.startswith("ours P2-P1 f") or label.startswith("pulse"):
            below = label.startswith("ours")       # ours below-left, pulse above-right
            for s in sel:
                axes[0].annotate(f"h={s['mesh_size_cm']:g}", (s["solve_wall_s_median"],
                                                              s["l2_rel_error"]),
                                 fontsize=7, xytext=(-5, -11) if below else (5, 4),
                                 ha="right" if below else "left",
                                 textcoords="offset points", color=colour)
    axes[0].set(xlabel="solve wall time [s] (median of 3)", ylabel="relative L2 error of u",
                title="error vs time per solve")
    axes[1].set(xlabel="solve wall time [s] (median of 3)",
                ylabel="|relative error of u_r at the lumen|", title="u_r at the lumen")
    axes[2].set(xlabel="dofs", ylabel="wall time per Newton iteration [s]",
                title="time per Newton iteration")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=5, fontsize=9)
    fig.suptitle("Straight-tube inflation, 1 rank, dolfinx 0.9: parallel_gut vs fenicsx-pulse")
    return fig


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="results/pulse-inflation")
    parser.add_argument("--quick", action="store_true", help="coarsest size, one round")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    import pulse
    sizes, repeats = (SIZES[:1], 1) if args.quick else (SIZES, REPEATS)
    summaries = measure(sizes, repeats, comm)
    comparison = compare(summaries)
    zone = _zone()
    result = {
        "problem": {"pressure_kPa": PRESSURE_KPA, "outer_radius_cm": 1.0,
                    "wall_thickness_cm": 0.3, "length_cm": 1.0,
                    "ours_mu_kPa": zone.mu_kPa, "shear_modulus_kPa": _shear_modulus(),
                    "pulse_mu_kPa": _shear_modulus(),
                    "quadrature_degree": QUADRATURE,
                    "pulse_default_quadrature_degree_estimate": 26},
        "versions_pulse": {"fenicsx-pulse": pulse.__version__,
                           "scifem": importlib.metadata.version("scifem")},
        "configs": {k: {"code": c, "element": e, "solver": s} for k, (c, e, s) in
                    CONFIGS.items()},
        "repeats": repeats, "runs": summaries, "comparison": comparison,
        "target_ratio": TARGET_RATIO,
        "goal_met": all(c["speed_ratio_pulse_over_ours"] >= TARGET_RATIO
                        and c["at_equal_l2_error"].get("speed_ratio_pulse_over_ours", 0)
                        >= TARGET_RATIO for c in comparison)}
    out = prepare(args.out, comm)
    save(out, "pulse-inflation", result, comm, figure(summaries) if comm.rank == 0 else None)
    for c in comparison:
        print(f"pulse-inflation: h = {c['mesh_size_cm']}: ours ({c['best_ours']}) "
              f"{c['solve_wall_s']['ours']:.2f} s, {c['newton_its']['ours']} its; pulse "
              f"{c['solve_wall_s']['pulse']:.2f} s, {c['newton_its']['pulse']} its; ratio "
              f"{c['speed_ratio_pulse_over_ours']:.2f}; u_r differs by "
              f"{100 * c['inner_ur_difference_rel']:.3f} %, L2 difference "
              f"{100 * c['l2_difference']:.3f} %; at pulse's L2 error "
              f"{c['at_equal_l2_error']}", flush=True)


if __name__ == "__main__":
    main()
