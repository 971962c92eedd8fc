"""Hertz-type contact benchmark (paper Sec. 3.1, after Wriggers, Schroeder, Schwarz 2013).

Plane strain. An upper body with the parabolic bottom y = 1.1 + 0.3 x^2 (x in [-1, 1], up to
y = 2; apex radius R = 1 / (2 * 0.3) = 5/3 cm) rests 0.1 cm above a foundation [-2, 2] x [0, 1]
whose bottom is clamped; the top of the upper body is moved down in steps (u = (0, -delta)).
Both bodies are linear elastic (small strain),

    sigma = lambda tr(eps) I + 2 mu eps,   eps = sym(grad u),

E_u = 7000, nu_u = 0.3, E_f = 70000, nu_f = 0.45, and they meet through the unbiased penalty
contact of :mod:`parallel_gut.contact` (upper bottom = CONTACT_1, foundation top = CONTACT_2).

Hertz line contact (Johnson 1985, Sec. 4.2) at the measured load P per unit thickness:

    1/E* = (1 - nu_u^2)/E_u + (1 - nu_f^2)/E_f,   a = sqrt(4 P R / (pi E*)),
    p0 = 2 P / (pi a),   p(x) = p0 sqrt(1 - x^2 / a^2).

It assumes half-spaces and a << R; the bodies here are finite (foundation depth 1 cm,
clamped), so a few per cent of difference is the model, not the method.

The module also holds the small solver the contact tests and benchmarks share:
:class:`ElasticContactProblem` (linear elasticity per cell tag + contact, Newton via
:class:`parallel_gut.nonlinear.NonlinearProblem` with the prefix ``hertz_``) and
:func:`two_blocks_mesh`, a structured mesh of two stacked blocks with non-matching facets.
"""
from __future__ import annotations

import time

import numpy as np
import ufl
from dolfinx import fem, mesh as dmesh
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config import Config, ContactConfig, HertzConfig, to_dict
from parallel_gut.contact.self_contact import CONTACT_1, CONTACT_2, SelfContact
from parallel_gut.solvers.snes import NonlinearProblem
from parallel_gut.io.output import RunOutput, write_json
from parallel_gut.io.probes import PointProbes
from parallel_gut.timing import PhaseTimer

TOP, BOTTOM, SIDES = 1, 2, 5  # facet tags besides CONTACT_1 (upper) and CONTACT_2 (lower)
UPPER, FOUNDATION = 1, 2      # cell tags
GAP_CM = 0.1                  # initial apex-to-foundation gap
CURVATURE = 0.3               # y = 1.1 + CURVATURE x^2
RADIUS_CM = 1.0 / (2.0 * CURVATURE)


# --------------------------------------------------------------------------------------------
# Hertz line contact
def effective_modulus(E1, nu1, E2, nu2) -> float:
    """E* of two bodies in plane strain contact [kPa]."""
    return 1.0 / ((1.0 - nu1 ** 2) / E1 + (1.0 - nu2 ** 2) / E2)


def hertz_line_contact(load, radius, E_star):
    """Half-width a [cm] and peak pressure p0 [kPa] for a load per unit thickness [kPa cm]."""
    a = np.sqrt(4.0 * load * radius / (np.pi * E_star))
    return float(a), float(2.0 * load / (np.pi * a))


def hertz_pressure(x, a, p0):
    return p0 * np.sqrt(np.clip(1.0 - (np.asarray(x) / a) ** 2, 0.0, None))


# --------------------------------------------------------------------------------------------
# Geometry
def hertz_mesh(hc: HertzConfig, comm):
    """gmsh plane-strain model of the two bodies -> (mesh, cell_tags, facet_tags).

    The element size is mesh_size_contact_cm within refine_radius_cm of (0, 1.05) and grows
    linearly to mesh_size_far_cm over the same distance again."""
    import gmsh
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        if comm.rank == 0:
            gmsh.model.add("hertz")
            geo = gmsh.model.geo
            # foundation [-2, 2] x [0, 1]
            f = [geo.addPoint(x, y, 0) for x, y in ((-2, 0), (2, 0), (2, 1), (-2, 1))]
            f_bottom, f_right = geo.addLine(f[0], f[1]), geo.addLine(f[1], f[2])
            f_top, f_left = geo.addLine(f[2], f[3]), geo.addLine(f[3], f[0])
            foundation = geo.addPlaneSurface([geo.addCurveLoop([f_bottom, f_right, f_top, f_left])])
            # upper body: parabola from (-1, 1.4) to (1, 1.4), sides, top at y = 2
            xs = np.linspace(-1.0, 1.0, 81)
            para = [geo.addPoint(x, 1.0 + GAP_CM + CURVATURE * x * x, 0) for x in xs]
            t_right, t_left = geo.addPoint(1, 2, 0), geo.addPoint(-1, 2, 0)
            u_bottom = geo.addSpline(para)
            u_right, u_top = geo.addLine(para[-1], t_right), geo.addLine(t_right, t_left)
            u_left = geo.addLine(t_left, para[0])
            upper = geo.addPlaneSurface([geo.addCurveLoop([u_bottom, u_right, u_top, u_left])])
            geo.synchronize()
            gmsh.model.addPhysicalGroup(2, [upper], UPPER)
            gmsh.model.addPhysicalGroup(2, [foundation], FOUNDATION)
            gmsh.model.addPhysicalGroup(1, [u_top], TOP)
            gmsh.model.addPhysicalGroup(1, [f_bottom], BOTTOM)
            gmsh.model.addPhysicalGroup(1, [u_bottom], CONTACT_1)
            gmsh.model.addPhysicalGroup(1, [f_top], CONTACT_2)
            gmsh.model.addPhysicalGroup(1, [f_left, f_right, u_left, u_right], SIDES)
            hc_, hf, r = hc.mesh_size_contact_cm, hc.mesh_size_far_cm, hc.refine_radius_cm
            field = gmsh.model.mesh.field
            field.add("MathEval", 1)
            field.setString(1, "F", f"Min({hf}, Max({hc_}, {hc_} + ({hf} - {hc_}) * "
                                    f"(Sqrt(x*x + (y - 1.05)*(y - 1.05)) - {r}) / {r}))")
            field.setAsBackgroundMesh(1)
            for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints",
                        "Mesh.MeshSizeFromCurvature"):
                gmsh.option.setNumber(opt, 0)
            gmsh.model.mesh.generate(2)
        mesh, cell_tags, facet_tags = compat.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    finally:
        gmsh.finalize()
    return mesh, cell_tags, facet_tags


def _structured_block(lo, hi, cells):
    """Vertices and simplices (triangles / Kuhn tetrahedra) of a structured box."""
    dim = len(lo)
    axes = [np.linspace(lo[d], hi[d], cells[d] + 1) for d in range(dim)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    shape = [c + 1 for c in cells]
    idx = np.arange(len(grid)).reshape(shape)
    if dim == 2:
        v00, v10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        v01, v11 = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
        simplices = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
        return grid, simplices
    corner = {}
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                corner[(i, j, k)] = idx[i:idx.shape[0] - 1 + i, j:idx.shape[1] - 1 + j,
                                        k:idx.shape[2] - 1 + k].ravel()
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        path = [(0, 0, 0)]
        for axis in perm:
            step = list(path[-1])
            step[axis] = 1
            path.append(tuple(step))
        tets.append(np.stack([corner[p] for p in path], 1))
    return grid, np.concatenate(tets)


def two_blocks_mesh(comm, gdim=2, lower_cells=(5, 3), upper_cells=(7, 3), width=1.0,
                    height=1.0, gap=0.05, depth=None):
    """Two stacked blocks: lower [0, w] x [0, H] (x [0, depth] in 3-D), upper starting ``gap``
    above it, with different cell counts so the facing facets do not match.

    Facet tags: CONTACT_1 upper block's bottom, CONTACT_2 lower block's top, TOP, BOTTOM,
    SIDES; cell tags UPPER, FOUNDATION (the lower block)."""
    depth = width if depth is None else depth
    if comm.rank == 0:
        lo_l = [0.0, 0.0] if gdim == 2 else [0.0, 0.0, 0.0]
        hi_l = [width, height] if gdim == 2 else [width, depth, height]
        axis = gdim - 1  # the stacking direction: y in 2-D, z in 3-D
        lo_u, hi_u = list(lo_l), list(hi_l)
        lo_u[axis], hi_u[axis] = height + gap, 2 * height + gap
        x1, c1 = _structured_block(lo_l, hi_l, lower_cells)
        x2, c2 = _structured_block(lo_u, hi_u, upper_cells)
        x = np.concatenate([x1, x2])
        cells = np.concatenate([c1, c2 + len(x1)])
    else:
        x = np.zeros((0, gdim))
        cells = np.zeros((0, gdim + 1), dtype=np.int64)
    mesh = compat.create_mesh(comm, cells, x, "triangle" if gdim == 2 else "tetrahedron")
    tdim = mesh.topology.dim
    axis = gdim - 1
    top, eps = 2 * height + gap, 1e-9 * max(width, height)
    markers = [
        (CONTACT_1, lambda p: np.isclose(p[axis], height + gap, atol=eps)),
        (CONTACT_2, lambda p: np.isclose(p[axis], height, atol=eps)),
        (TOP, lambda p: np.isclose(p[axis], top, atol=eps)),
        (BOTTOM, lambda p: np.isclose(p[axis], 0.0, atol=eps)),
    ]
    mesh.topology.create_connectivity(tdim - 1, tdim)
    boundary = dmesh.locate_entities_boundary(mesh, tdim - 1, lambda p: np.full(p.shape[1], True))
    values = np.full(len(boundary), SIDES, dtype=np.int32)
    for tag, marker in markers:
        hits = dmesh.locate_entities_boundary(mesh, tdim - 1, marker)
        values[np.isin(boundary, hits)] = tag
    order = np.argsort(boundary)
    facet_tags = dmesh.meshtags(mesh, tdim - 1, boundary[order].astype(np.int32), values[order])
    upper = dmesh.locate_entities(mesh, tdim, lambda p: p[axis] > height + 0.5 * gap)
    all_cells = np.arange(mesh.topology.index_map(tdim).size_local +
                          mesh.topology.index_map(tdim).num_ghosts, dtype=np.int32)
    cvalues = np.where(np.isin(all_cells, upper), UPPER, FOUNDATION).astype(np.int32)
    cell_tags = dmesh.meshtags(mesh, tdim, all_cells, cvalues)
    return mesh, cell_tags, facet_tags


# --------------------------------------------------------------------------------------------
# Small-strain elasticity with contact
def lame(E, nu):
    """(lambda, mu) [kPa]; plane strain uses the 3-D constants directly."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


class ContactNewton(NonlinearProblem):
    """NonlinearProblem plus calls ``before_residual(state)`` before each residual and
    Jacobian evaluation (contact: refresh the partner points) and ``after_jacobian(A)``
    after each Jacobian assembly (contact: add the partner tangent). A stand-in until
    :class:`parallel_gut.nonlinear.NonlinearProblem` offers these two hooks itself."""
    after_jacobian = None
    before_residual = None

    def _residual(self, snes, x, b):
        if self.before_residual is not None:
            self._copy_in(x)
            self.before_residual(self.state)
        super()._residual(snes, x, b)

    def _jacobian(self, snes, x, A, P):
        if self.before_residual is not None:
            self._copy_in(x)
            self.before_residual(self.state)
        super()._jacobian(snes, x, A, P)
        if self.after_jacobian is not None:
            self.after_jacobian(A)


class ElasticContactProblem:
    """Linear elasticity (one material per cell tag) with unbiased penalty contact.

    ``materials``: {cell_tag: (E_kPa, nu)}; ``dirichlet``: [(facet_tag, component or None,
    value)], value a float or fem.Constant (component None: all components, value a float);
    the contact is :class:`SelfContact` with ``contact_cfg``. One load step is solved by
    :meth:`solve_step`: pairing updates per Newton iteration or per solve
    (``contact_cfg.update``), the augmented-Lagrangian loop if enabled, and the partner-side
    tangent if ``contact_cfg.partner_tangent``."""

    def __init__(self, mesh, cell_tags, facet_tags, materials: dict, dirichlet: list,
                 contact_cfg: ContactConfig, stiffness_kPa: float, degree: int = 1,
                 prefix: str = "hertz_", surface_tags=(CONTACT_1, CONTACT_2),
                 cell_size_cm=None, petsc_options: dict | None = None):
        self.mesh = mesh
        self.comm = mesh.comm
        self.gdim = gdim = mesh.geometry.dim
        self.facet_tags = facet_tags
        self.contact_cfg = contact_cfg
        self.V = V = compat.function_space(mesh, "Lagrange", degree, (gdim,))
        self.u = fem.Function(V, name="displacement")
        DG0 = compat.function_space(mesh, "DG", 0)
        self.lam, self.mu = fem.Function(DG0), fem.Function(DG0)
        for tag, (E, nu) in materials.items():
            cells = cell_tags.find(tag)
            lam, mu = lame(E, nu)
            self.lam.x.array[cells] = lam
            self.mu.x.array[cells] = mu
        self.lam.x.scatter_forward()
        self.mu.x.scatter_forward()

        fdim = mesh.topology.dim - 1
        self.bcs, bc_dofs = [], []
        for tag, comp, value in dirichlet:
            facets = facet_tags.find(tag)
            if comp is None:
                dofs = fem.locate_dofs_topological(V, fdim, facets)
                bc = fem.dirichletbc(np.full(gdim, float(value), dtype=PETSc.ScalarType), dofs, V)
            else:
                dofs = fem.locate_dofs_topological(V.sub(comp), fdim, facets)
                const = value if isinstance(value, fem.Constant) else \
                    fem.Constant(mesh, PETSc.ScalarType(value))
                bc = fem.dirichletbc(const, dofs, V.sub(comp))
            self.bcs.append(bc)
            bc_dofs.append(bc.dof_indices()[0])
        self.bc_dofs = np.unique(np.concatenate(bc_dofs)) if bc_dofs else np.zeros(0, np.int32)

        self.contact = SelfContact(mesh, facet_tags, surface_tags, V, contact_cfg, stiffness_kPa,
                                   cell_size_cm)
        v = ufl.TestFunction(V)
        eps = lambda w: ufl.sym(ufl.grad(w))  # noqa: E731
        sigma = 2 * self.mu * eps(self.u) + self.lam * ufl.tr(eps(self.u)) * ufl.Identity(gdim)
        self.sigma = sigma
        self.internal = ufl.inner(sigma, eps(v)) * ufl.dx
        residual = self.internal + self.contact.residual(self.u, v)
        hooks = {}
        if contact_cfg.update == "newton":
            hooks["before_iteration"] = self.contact.update
        defaults = {"snes_linesearch_type": "basic", "snes_rtol": 1e-10, "snes_atol": 1e-9,
                    "snes_stol": 0.0, "snes_max_it": 60, "ksp_type": "preonly",
                    "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
                    **(petsc_options or {})}
        self.problem = ContactNewton(residual, self.u, self.bcs, prefix=prefix,
                                     defaults=defaults, **hooks)
        if contact_cfg.partner_tangent:
            self.problem.after_jacobian = self._add_partner_tangent
            self.problem.before_residual = self.contact.refresh_partners
        self._internal_form = fem.form(self.internal)

    def _add_partner_tangent(self, A):
        self.contact.add_partner_tangent(A, self.u, self.bc_dofs)

    def solve_step(self) -> dict:
        """Solve the current load step; returns iteration counts and convergence."""
        c, cfg = self.contact, self.contact_cfg
        info = {"newton_its": 0, "solves": 0, "al_iterations": 0, "converged": True,
                "al_history": []}
        c.al_history = []
        while True:
            if not self._solve_pairing(info):
                info["converged"] = False
                break
            if not c.augmented_lagrangian_update(self.u):  # multipliers / stale pairing
                break
            info["al_iterations"] += 1
        info["al_history"] = list(c.al_history)
        c.update(self.u)
        return info

    def _solve_pairing(self, info) -> bool:
        """Newton solves until the pairing of the solution is the pairing it was solved with."""
        c, cfg = self.contact, self.contact_cfg
        reference = None
        for round_ in range(cfg.max_pairing_iterations):
            c.update(self.u)
            norm = self.problem.residual_norm()
            reference = norm if reference is None else reference
            if round_ > 0 and norm <= max(1e-9 * reference, 1e-9):
                return True
            result = self.problem.solve()
            info["newton_its"] += result.newton_its
            info["solves"] += 1
            if not result.converged:
                return False
        c.update(self.u)
        return self.problem.residual_norm() <= max(1e-9 * reference, 1e-9)

    def reaction(self, tag: int) -> np.ndarray:
        """Discrete reaction force on the Dirichlet dofs of facet ``tag``: the sum of the
        internal-force vector there (per unit thickness in 2-D) [kPa cm^(d-1)]."""
        b = fem.petsc.assemble_vector(self._internal_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fdim = self.mesh.topology.dim - 1
        dofs = fem.locate_dofs_topological(self.V, fdim, self.facet_tags.find(tag))
        dofs = dofs[dofs < self.V.dofmap.index_map.size_local]
        arr = b.array_r.reshape(-1, self.gdim)
        local = arr[dofs].sum(axis=0)
        total = np.empty_like(local)
        self.comm.Allreduce(local, total, op=MPI.SUM)
        b.destroy()
        return total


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


def simulate(cfg: Config, comm, timer: PhaseTimer | None = None) -> dict:
    """Build and solve the benchmark; returns results (profiles on rank 0 only)."""
    timer = timer or PhaseTimer(comm)
    hc = cfg.hertz
    with timer("geometry"):
        mesh, cell_tags, facet_tags = hertz_mesh(hc, comm)
    E_star = effective_modulus(hc.upper_E_kPa, hc.upper_nu, hc.foundation_E_kPa, hc.foundation_nu)
    stiffness = {"effective": E_star, "upper": hc.upper_E_kPa,
                 "foundation": hc.foundation_E_kPa}[hc.stiffness]
    delta = fem.Constant(mesh, PETSc.ScalarType(0.0))
    with timer("setup"):
        problem = ElasticContactProblem(
            mesh, cell_tags, facet_tags,
            {UPPER: (hc.upper_E_kPa, hc.upper_nu), FOUNDATION: (hc.foundation_E_kPa, hc.foundation_nu)},
            [(BOTTOM, None, 0.0), (TOP, 0, 0.0), (TOP, 1, delta)],
            cfg.contact, stiffness, degree=hc.degree, cell_size_cm=hc.mesh_size_contact_cm)
        probes = PointProbes(mesh, np.array([[0.0, 1.0 - 1e-9, 0.0],
                                             [0.0, 1.0 + GAP_CM + 1e-9, 0.0]]),
                             ["foundation_top", "upper_apex"])
    schedule = [0.5 * GAP_CM, GAP_CM] + [GAP_CM + hc.indentation_cm * (k + 1) / hc.steps
                                         for k in range(hc.steps)]
    steps = []
    t0 = time.perf_counter()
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
            print(f"hertz: delta = {d:.4f} cm, load {-reaction[1]:9.3f}, Newton "
                  f"{info['newton_its']:3d} in {info['solves']} solves, AL {info['al_iterations']}, "
                  f"penetration {stats['max_penetration_cm']:.2e} cm", flush=True)
    wall = time.perf_counter() - t0
    load = steps[-1]["load"]
    a, p0 = hertz_line_contact(load, RADIUS_CM, E_star)
    lower = _gather_profile(problem.contact, 1, comm)
    upper = _gather_profile(problem.contact, 0, comm)
    forces = problem.contact.stats()["contact_force"]
    result = {"E_star_kPa": E_star, "radius_cm": RADIUS_CM, "load": load,
              "force_imbalance": (forces[0][1] + forces[1][1]) / load if load else 0.0,
              "hertz": {"a_cm": a, "p0_kPa": p0}, "steps": steps, "wall_s": wall,
              "h_cm": hc.mesh_size_contact_cm, "contact": problem.contact.stats(),
              "dofs": problem.V.dofmap.index_map.size_global * 2,
              "cells": mesh.topology.index_map(2).size_global}
    metrics = None
    if comm.rank == 0:
        p_num = float(lower[:, 4].max())
        a_num = contact_half_width(lower[:, 0], lower[:, 4])
        metrics = {
            "p0_kPa": p_num, "a_cm": a_num,
            "p0_rel_error": abs(p_num - p0) / p0, "a_rel_error": abs(a_num - a) / a,
            "a_error_over_h": abs(a_num - a) / hc.mesh_size_contact_cm,
            "upper_p0_kPa": float(upper[:, 4].max()),
            "max_penetration_over_h": steps[-1]["max_penetration_cm"] / hc.mesh_size_contact_cm}
    result.update(comm.bcast(metrics, root=0))
    if comm.rank == 0:
        result["profile_foundation"], result["profile_upper"] = lower, upper
    return result


def plot(result: dict, path) -> None:
    """p(x) against Hertz and the displacement curve (rank 0)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a, p0 = result["hertz"]["a_cm"], result["hertz"]["p0_kPa"]
    xs = np.linspace(-1.3 * a, 1.3 * a, 400)
    ax1.plot(xs, hertz_pressure(xs, a, p0), "k-", label=f"Hertz (P = {result['load']:.1f})")
    for key, style, name in (("profile_foundation", "o", "foundation nodes"),
                             ("profile_upper", "x", "upper-body nodes")):
        table = result[key]
        near = np.abs(table[:, 0]) < 2.0 * a
        ax1.plot(table[near, 0], table[near, 4], style, ms=4, label=name)
    ax1.set_xlabel("x [cm]")
    ax1.set_ylabel("contact pressure [kPa]")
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
    timer = PhaseTimer(comm)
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
