"""Verification problems for the electrophysiology, shared by the tests and the benchmarks.

* :func:`ep_manufactured_error` -- spatial accuracy. A manufactured solution, smooth in space
  with zero normal flux on the box, and *linear in time*, so that backward Euler carries no
  time error and the error at T is the spatial error alone; the source terms are the exact
  residual of the four equations, interpolated at the nodes like the reaction.
* :func:`ep_temporal_errors` -- temporal accuracy. The real EP dynamics on a small slab from a
  smooth non-uniform state, errors against a fine-step reference on the same mesh (same
  semi-discrete system), for a list of step sizes.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import mesh
from parallel_gut.config import EPConfig, GeometryConfig, SlabGeometry, StimulusConfig
from parallel_gut.ep import Electrophysiology, make_integrator
from parallel_gut.solvers.options import temporary


def slab_domain(comm, length: float, width: float, n_along: int, n_across: int):
    cfg = GeometryConfig(kind="slab", slab=SlabGeometry(length_cm=length, width_cm=width,
                                                        cells_along=n_along,
                                                        cells_across=n_across))
    return mesh.build(cfg, comm)


def integrate(ep: Electrophysiology, scheme: str, dt: float, t_end: float, adaptive=False,
              rtol=1e-3, options: dict | None = None):
    """Integrate ``ep`` from its current state with one scheme ('strang' or a TS type);
    the PETSc ``options`` (full names) hold for this integration only."""
    ep.cfg.dt_s, ep.cfg.adaptive, ep.cfg.rtol, ep.cfg.atol = dt, adaptive, rtol, rtol
    ep.cfg.scheme = "strang" if scheme == "strang" else "ts"
    opts = {"ep_ts_type": scheme} if scheme != "strang" else {}
    opts["ep_ts_adapt_type"] = "basic" if adaptive else "none"
    opts["ep_ts_rtol"], opts["ep_ts_atol"] = rtol, rtol
    opts.update(options or {})
    with temporary(opts):
        integrator = make_integrator(ep)
        integrator.advance(t_end)
    return integrator


# --------------------------------------------------------------------------------------------
# Spatial convergence: manufactured solution
MMS_MEAN = np.array([0.4, 0.1, 0.5, 0.2])
MMS_AMPLITUDE = np.array([0.3, 0.1, 0.2, -0.1])


def _mms_shape(ep: Electrophysiology, x, lib):
    """g(x) = cos(pi x/L) cos(pi y/w) cos(pi z/w): zero normal flux on the slab."""
    L, w = ep.domain.config.slab.length_cm, ep.domain.config.slab.width_cm
    return lib.cos(np.pi * x[0] / L) * lib.cos(np.pi * x[1] / w) * lib.cos(np.pi * x[2] / w)


def _mms(ep: Electrophysiology, x, t, lib):
    """Exact fields U_j = mean_j + amplitude_j g(x) (1 + t), j = u_s, v_s, u_i, v_i."""
    g = _mms_shape(ep, x, lib)
    return [MMS_MEAN[j] + MMS_AMPLITUDE[j] * g * (1.0 + t) for j in range(4)]


def _mms_source(ep: Electrophysiology):
    """Nodal sources S = dU/dt - D lap U - R(U) that make :func:`_mms` exact."""
    nodes = ep.V.tabulate_dof_coordinates()[: ep.n_owned].T
    L, w = ep.domain.config.slab.length_cm, ep.domain.config.slab.width_cm
    g = _mms_shape(ep, nodes, np)[:, None]
    lap_g = -np.pi**2 * (1 / L**2 + 2 / w**2) * g
    D = np.array([ep.cfg.smc.diffusivity_cm2_s, 0.0, ep.cfg.icc.diffusivity_cm2_s, 0.0])
    model = Electrophysiology.reaction

    def source(t):
        exact = MMS_MEAN + MMS_AMPLITUDE * g * (1.0 + t)
        dudt = MMS_AMPLITUDE * g
        diffusion = D * MMS_AMPLITUDE * lap_g * (1.0 + t)
        saved, ep.source = ep.source, None   # R without the source itself
        R = model(ep, t, exact)
        ep.source = saved
        return dudt - diffusion - R
    return source


def ep_manufactured_error(n: int, comm=MPI.COMM_WORLD, t_end: float = 0.5, dt: float = 0.1):
    """L2 errors of the four fields at t_end on an n x n x n slab of size 1 cm."""
    domain = slab_domain(comm, 1.0, 1.0, n, n)
    cfg = EPConfig(stimulus=StimulusConfig(amplitude=0.0))
    ep = Electrophysiology(domain, cfg)
    ep.source = _mms_source(ep)
    X = ep.V.tabulate_dof_coordinates().T
    ep.state.x.array[:] = np.stack(_mms(ep, X, 0.0, np), axis=1).ravel()
    integrator = integrate(ep, "beuler", dt, t_end, options={"ep_ksp_rtol": 1e-12,
                                                             "ep_snes_rtol": 1e-12,
                                                             "ep_snes_atol": 1e-14})
    integrator.sync()
    x = ufl.SpatialCoordinate(domain.mesh)
    exact = _mms(ep, x, integrator.t, ufl)
    dx = ufl.dx(metadata={"quadrature_degree": 6})
    errors = []
    for i in range(4):
        e = fem.assemble_scalar(fem.form((ep.state[i] - exact[i]) ** 2 * dx))
        errors.append(float(np.sqrt(domain.comm.allreduce(e, op=MPI.SUM))))
    return {"h": 1.0 / n, "errors": errors, "dofs": 4 * ep.V.dofmap.index_map.size_global}


def rates(h, e) -> np.ndarray:
    h, e = np.asarray(h, float), np.asarray(e, float)
    return np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:])


# --------------------------------------------------------------------------------------------
# Temporal convergence
def smooth_initial_state(ep: Electrophysiology) -> None:
    """A smooth, non-uniform state that starts a slow wave from the proximal end."""
    X = ep.V.tabulate_dof_coordinates()
    L = ep.domain.centreline.length
    ramp = 0.5 * (1 + np.cos(np.pi * X[:, 0] / L))
    U = np.zeros((len(X), 4))
    U[:, 0] = 0.3 * ramp
    U[:, 2] = 0.45 + 0.4 * ramp
    ep.state.x.array[:] = U.ravel()


def ep_temporal_errors(schemes, dts, comm=MPI.COMM_WORLD, t_end: float = 2.0,
                       reference_dt: float | None = None, n_along: int = 20,
                       cfg: EPConfig | None = None, prepare=None):
    """u_s L2 error at t_end for each scheme and step, against a fine CN reference.
    ``cfg``: the EP parameters (default Table A.1); ``prepare(ep, None)``: called on each
    model before its integrator is made (e.g. :func:`prescribed_stretch`)."""
    domain = slab_domain(comm, 4.0, 0.4, n_along, 1)
    cfg = cfg if cfg is not None else EPConfig()
    tight = {"ep_ksp_rtol": 1e-12, "ep_snes_rtol": 1e-12, "ep_snes_atol": 1e-14,
             "ep_split_ksp_rtol": 1e-12}

    def solve(scheme, dt):
        ep = Electrophysiology(domain, EPConfig(**{**cfg.__dict__}))
        smooth_initial_state(ep)
        if prepare is not None:
            prepare(ep, None)
        integrator = integrate(ep, scheme, dt, t_end, options=tight)
        return ep, ep.owned(integrator.x).copy()

    ref_dt = reference_dt or min(dts) / 16
    ep, ref = solve("cn", ref_dt)
    norm = ep.l2_norm_nodal(ref[:, 0])
    out = {}
    for scheme in schemes:
        errs = []
        for dt in dts:
            _, U = solve(scheme, dt)
            errs.append(ep.l2_norm_nodal(U[:, 0] - ref[:, 0]) / norm)
        out[scheme] = errs
    return out


# --------------------------------------------------------------------------------------------
# Activation times on a cable against the independent 1D reference
def plane_activation_times(ep: Electrophysiology, times: np.ndarray, probes_cm) -> np.ndarray:
    """Mean activation time over the nodes in each plane x = s (the probes must lie on node
    planes of the slab; its solution is uniform across up to the discretisation); collective,
    NaN where a node of the plane has not activated."""
    x = ep.V.tabulate_dof_coordinates()[: ep.n_owned, 0]
    tol = 1e-9 * ep.domain.centreline.length
    local = np.zeros((len(probes_cm), 2))
    for k, s in enumerate(probes_cm):
        at = np.abs(x - s) < tol
        local[k] = np.sum(times[at]), np.count_nonzero(at)
    total = np.empty_like(local)
    ep.domain.comm.Allreduce(local, total, op=MPI.SUM)
    if np.any(total[:, 1] == 0):
        raise ValueError(f"a probe of {list(probes_cm)} is not on a node plane of the slab")
    return total[:, 0] / total[:, 1]


def cable_activation_run(comm, h_cm: float, dt_s: float, t_end_s: float, probes_cm,
                         overrides=(), scene: str = "ep-cable", prepare=None) -> np.ndarray:
    """Activation times at ``probes_cm`` of the slab scene ``scene`` with cells of length h
    along it and EP step dt (default scheme unless ``overrides`` say otherwise).
    ``prepare(ep, integrator)``: called before the integration (e.g. :func:`prescribed_stretch`)."""
    from parallel_gut import config
    base = config.load(scene, list(overrides))
    cells = int(round(base.geometry.slab.length_cm / h_cm))
    cfg = config.load(scene, [f"geometry.slab.cells_along={cells}", f"ep.dt_s={dt_s}",
                              *overrides])
    domain = mesh.build(cfg.geometry, comm)
    ep = Electrophysiology(domain, cfg.ep)
    integrator = make_integrator(ep)
    if prepare is not None:
        prepare(ep, integrator)
    integrator.advance(t_end_s)
    return plane_activation_times(ep, integrator.activation.times, probes_cm)


def prescribed_stretch(displacement):
    """A ``prepare`` of :func:`cable_activation_run`: the wall held in the deformation
    ``displacement(x) -> (3, n)`` (a P1 field; slab fibres l = x, c = y), handed to the EP
    once through the mechano-electric transfer (``ep.mef`` must be enabled), as a mechanics
    solve would. The transfer is returned by the call, for inspection."""
    from dolfinx import fem

    from parallel_gut import compat
    from parallel_gut.mechanics import fibres
    from parallel_gut.mechano_electric import StretchFeedback

    def prepare(ep, integrator):
        u = fem.Function(compat.function_space(ep.domain.mesh, "Lagrange", 1, (3,)))
        u.interpolate(displacement)
        feedback = StretchFeedback(ep, integrator, u, fibres.uniform((1, 0, 0), (0, 1, 0), 0.0),
                                   ep.cfg.mef)
        feedback.transfer()
        return feedback
    return prepare


def uniform_stretch(lam: float):
    """The displacement of a uniform isochoric stretch ``lam`` along the slab (x), the
    cross-section contracted by lam^(-1/2): F = diag(lam, lam^-1/2, lam^-1/2), J = 1."""
    across = lam ** -0.5 - 1.0
    return lambda x: np.vstack([(lam - 1.0) * x[0], across * x[1], across * x[2]])


def cable_activation_errors(comm, hs, t_end_s: float, probes_cm, overrides=(),
                            scene: str = "ep-cable", reference_cells: int = 2000,
                            dt_per_h_s_cm: float = 1.0) -> dict:
    """Activation-time errors of the slab scene at cell lengths ``hs`` (dt = h x
    ``dt_per_h_s_cm``: h and dt halved together) against the independent 1D reference of
    :mod:`parallel_gut.verification.ep_reference` for the same configuration, and the
    reference's own error estimate (against half its cell width)."""
    from parallel_gut import config
    from parallel_gut.verification.ep_reference import cable_activation_reference
    cfg = config.load(scene, list(overrides))
    length = cfg.geometry.slab.length_cm
    ref = cable_activation_reference(cfg.ep, length, probes_cm, t_end_s, cells=reference_cells)
    coarse = cable_activation_reference(cfg.ep, length, probes_cm, t_end_s,
                                        cells=reference_cells // 2)
    rows = []
    for h in hs:
        t = cable_activation_run(comm, h, dt_per_h_s_cm * h, t_end_s, probes_cm, overrides,
                                 scene)
        err = t - ref
        rows.append({"h_cm": h, "dt_s": dt_per_h_s_cm * h, "activation_s": t.tolist(),
                     "error_s": err.tolist(),
                     "max_rel_error": float(np.max(np.abs(err) / ref))})
    max_rel = [r["max_rel_error"] for r in rows]
    return {"probes_cm": list(map(float, probes_cm)), "reference_s": ref.tolist(),
            "reference_cells": reference_cells,
            "reference_error_estimate_s": float(np.max(np.abs(ref - coarse)) / 3.0),
            "levels": rows, "orders": rates(hs, max_rel).tolist()}
