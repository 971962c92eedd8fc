"""Hertz-type contact benchmark (paper Sec. 3.1, after Wriggers, Schroeder, Schwarz 2013).

Plane strain. An upper body with the parabolic bottom y = 1.1 + 0.3 x^2 (x in [-1, 1], up to
y = 2; apex radius R = 1 / (2 * 0.3) = 5/3 cm) rests 0.1 cm above a foundation [-2, 2] x [0, 1]
whose bottom is clamped (mesh: :mod:`parallel_gut.mesh.hertz`); the top of the upper body is
moved down in steps (u = (0, -delta)). Both bodies are linear elastic (small strain,
:mod:`parallel_gut.mechanics.linear_elasticity`),

    sigma = lambda tr(eps) I + 2 mu eps,   eps = sym(grad u),

E_u = 7000, nu_u = 0.3, E_f = 70000, nu_f = 0.45, and they meet through the unbiased penalty
contact of :mod:`parallel_gut.contact` (upper bottom = CONTACT_1, foundation top = CONTACT_2).

Hertz line contact (Johnson 1985, Sec. 4.2) at the measured load P per unit thickness:

    1/E* = (1 - nu_u^2)/E_u + (1 - nu_f^2)/E_f,   a = sqrt(4 P R / (pi E*)),
    p0 = 2 P / (pi a),   p(x) = p0 sqrt(1 - x^2 / a^2).

It assumes half-spaces and a << R; the bodies here are finite (foundation depth 1 cm,
clamped), so a few per cent of difference is the model, not the method.
"""
from __future__ import annotations

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config import Config, to_dict
from parallel_gut.contact import SelfContact
from parallel_gut.io import signals
from parallel_gut.io.output import RunOutput, write_json
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics.linear_elasticity import ElasticContactProblem
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, TOP, UPPER
from parallel_gut.mesh.hertz import GAP_CM, RADIUS_CM, hertz_mesh
from parallel_gut.timing import Timer


# --------------------------------------------------------------------------------------------
# Hertz line contact
def effective_modulus(E1, nu1, E2, nu2) -> float:
    """E* of two bodies in plane strain contact [unit of E]."""
    return 1.0 / ((1.0 - nu1 ** 2) / E1 + (1.0 - nu2 ** 2) / E2)


def hertz_line_contact(load, radius, E_star):
    """Half-width a [cm] and peak pressure p0 [unit of E*] for a load per unit thickness
    [unit of E* x cm]."""
    a = np.sqrt(4.0 * load * radius / (np.pi * E_star))
    return float(a), float(2.0 * load / (np.pi * a))


def hertz_pressure(x, a, p0):
    return p0 * np.sqrt(np.clip(1.0 - (np.asarray(x) / a) ** 2, 0.0, None))


# --------------------------------------------------------------------------------------------
# The scene
def _gather_profile(contact: SelfContact, surface: int, comm):
    data = contact.surface_data(surface)
    local = np.column_stack([data["X"], data["x"], data["pressure"], data["gap"],
                             data["paired"].astype(float)])
    parts = comm.gather(local, root=0)
    if comm.rank != 0:
        return None
    table = np.concatenate(parts)
    return table[np.argsort(table[:, 0])]


def contact_half_width(x, pressure):
    """Half-width of the loaded zone: midway between the outermost loaded node and the next
    node, averaged over the two sides [cm]."""
    order = np.argsort(x)
    x, p = np.asarray(x)[order], np.asarray(pressure)[order]
    loaded = np.nonzero(p > 1e-12 * max(p.max(initial=0.0), 1e-300))[0]
    if len(loaded) == 0:
        return 0.0
    i, j = loaded[0], loaded[-1]
    left = x[i] if i == 0 else 0.5 * (x[i] + x[i - 1])
    right = x[j] if j == len(x) - 1 else 0.5 * (x[j] + x[j + 1])
    return 0.5 * (right - left)


def simulate(cfg: Config, comm, timer: Timer | None = None) -> dict:
    """Build and solve the benchmark; returns results (profiles on rank 0 only)."""
    timer = timer or Timer(comm)
    hc = cfg.hertz
    with timer("geometry"):
        mesh, cell_tags, facet_tags = hertz_mesh(hc, comm)
    signals.check("meshing", comm)   # a stop signal: nothing to keep (no checkpoints here)
    # The benchmark is solved in MPa (stresses, pressures and the penalty all in the unit of
    # E): with E ~ 1e7 kPa the residual's round-off would stall Newton's relative test.
    upper_E, foundation_E = hc.upper_E_MPa, hc.foundation_E_MPa
    E_star = effective_modulus(upper_E, hc.upper_nu, foundation_E, hc.foundation_nu)
    stiffness = {"effective": E_star, "upper": upper_E, "foundation": foundation_E}[hc.stiffness]
    delta = fem.Constant(mesh, PETSc.ScalarType(0.0))
    with timer("setup"):
        problem = ElasticContactProblem(
            mesh, cell_tags, facet_tags,
            {UPPER: (upper_E, hc.upper_nu), FOUNDATION: (foundation_E, hc.foundation_nu)},
            [(BOTTOM, None, 0.0), (TOP, 0, 0.0), (TOP, 1, delta)],
            cfg.contact, stiffness, degree=hc.degree, cell_size_cm=hc.mesh_size_contact_cm,
            timer=timer)
        probes = PointProbes(mesh, np.array([[0.0, 1.0 - 1e-9, 0.0],
                                             [0.0, 1.0 + GAP_CM + 1e-9, 0.0]]),
                             ["foundation_top", "upper_apex"])
    signals.check("setting up", comm)
    schedule = [0.5 * GAP_CM, GAP_CM] + [GAP_CM + hc.indentation_cm * (k + 1) / hc.steps
                                         for k in range(hc.steps)]
    steps = []
    t0 = timer.elapsed()
    for d in schedule:
        delta.value = -d
        with timer("solve"):
            info = problem.solve_step()
        stats = problem.contact.stats()
        uy = probes.evaluate(problem.u)[:, 1]
        reaction = problem.reaction(TOP)
        steps.append({"top_displacement_cm": d, "foundation_uy_cm": float(uy[0]),
                      "upper_apex_uy_cm": float(uy[1]), "load": float(-reaction[1]),
                      "newton_its": info["newton_its"], "solves": info["solves"],
                      "al_iterations": info["al_iterations"], "converged": info["converged"],
                      "al_history_cm": info["al_history"],
                      "max_penetration_cm": stats["max_penetration_cm"],
                      "max_violation_cm": stats["max_violation_cm"],
                      "active_points": stats["active_points"],
                      "contact_force": stats["contact_force"]})
        if comm.rank == 0:
            print(f"hertz: delta = {d:.4f} cm, load {-reaction[1]:9.3f} MPa cm, Newton "
                  f"{info['newton_its']:3d} in {info['solves']} solves, AL {info['al_iterations']}, "
                  f"penetration {stats['max_penetration_cm']:.2e} cm", flush=True)
        signals.check("load steps", comm)
    wall = timer.elapsed() - t0
    load = steps[-1]["load"]
    a, p0 = hertz_line_contact(load, RADIUS_CM, E_star)
    lower = _gather_profile(problem.contact, 1, comm)
    upper = _gather_profile(problem.contact, 0, comm)
    forces = problem.contact.stats()["contact_force"]
    result = {"E_star_MPa": E_star, "radius_cm": RADIUS_CM, "load": load,
              "force_imbalance": (forces[0][1] + forces[1][1]) / load if load else 0.0,
              "hertz": {"a_cm": a, "p0_MPa": p0}, "steps": steps, "wall_s": wall,
              "h_cm": hc.mesh_size_contact_cm, "contact": problem.contact.stats(),
              "dofs": problem.V.dofmap.index_map.size_global * 2,
              "cells": mesh.topology.index_map(2).size_global}
    metrics = _metrics(lower, upper, a, p0, hc.mesh_size_contact_cm, steps) \
        if comm.rank == 0 else None
    result.update(comm.bcast(metrics, root=0))
    if comm.rank == 0:
        result["profile_foundation"], result["profile_upper"] = lower, upper
    return result


def _metrics(lower, upper, a, p0, h, steps) -> dict:
    """The numerical p0 and a (foundation profile) against Hertz's a and p0 (rank 0)."""
    p_num = float(lower[:, 4].max())
    a_num = contact_half_width(lower[:, 0], lower[:, 4])
    return {"p0_MPa": p_num, "a_cm": a_num,
            "p0_rel_error": abs(p_num - p0) / p0, "a_rel_error": abs(a_num - a) / a,
            "a_error_over_h": abs(a_num - a) / h, "upper_p0_MPa": float(upper[:, 4].max()),
            "max_penetration_over_h": steps[-1]["max_penetration_cm"] / h}


def plot(result: dict, path) -> None:
    """p(x) against Hertz and the displacement curve (rank 0)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a, p0 = result["hertz"]["a_cm"], result["hertz"]["p0_MPa"]
    xs = np.linspace(-1.3 * a, 1.3 * a, 400)
    ax1.plot(xs, hertz_pressure(xs, a, p0), "k-", label=f"Hertz (P = {result['load']:.1f})")
    for key, style, name in (("profile_foundation", "o", "foundation nodes"),
                             ("profile_upper", "x", "upper-body nodes")):
        table = result[key]
        near = np.abs(table[:, 0]) < 2.0 * a
        ax1.plot(table[near, 0], table[near, 4], style, ms=4, label=name)
    ax1.set_xlabel("x [cm]")
    ax1.set_ylabel("contact pressure [MPa]")
    ax1.set_title(f"h = {result['h_cm']:g} cm: p0 error {100 * result['p0_rel_error']:.1f} %")
    ax1.legend(fontsize=8)
    d = [s["top_displacement_cm"] for s in result["steps"]]
    ax2.plot(d, [-s["foundation_uy_cm"] for s in result["steps"]], "o-", label="foundation top")
    ax2.plot(d, [-s["upper_apex_uy_cm"] for s in result["steps"]], "s-", label="upper apex")
    ax2.set_xlabel("top displacement of the upper body [cm]")
    ax2.set_ylabel("downward displacement [cm]")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(cfg: Config, out_dir, comm=MPI.COMM_WORLD) -> dict:
    """The ``hertz`` scene: solve, write hertz.json, hertz.png, profile.csv, summary.json."""
    timer = Timer(comm)
    with RunOutput(out_dir, comm) as output:
        result = simulate(cfg, comm, timer)
        summary = {"scene": cfg.scene.name, "description": cfg.scene.description,
                   "config": to_dict(cfg), "ranks": comm.size, "versions": compat.versions()}
        if comm.rank == 0:
            plot(result, output.path("hertz.png"))
            header = "X,Y,x,y,pressure,gap,paired"
            np.savetxt(output.path("profile.csv"), result["profile_foundation"], delimiter=",",
                       header=header, comments="")
            results = {k: v for k, v in result.items() if not k.startswith("profile")}
            write_json(output.path("hertz.json"), results)
            summary["results"] = results
        summary["phases"] = timer.report()
        output.finish(summary)
        return summary
