"""The EP reaction's stiffness and the state's finiteness: what the integrators check
around an explicit reaction step, and what their failures report.

The nodal reaction R is integrated explicitly (RK4 in the Strang splitting, the explicit
part of ARKIMEX), so a step h is stable only while h * rho stays within the scheme's limit on
the negative real axis, rho bounding the spectral radius of dR/dU. :func:`reaction_stiffness`
gives rho (and the count of NaN/Inf values) over all ranks in one Allreduce, from the
closed-form bound :func:`jacobian_norm_bound`; :func:`first_nonfinite_field` and
:func:`state_note` say, collectively, which field went non-finite and how large the state
is, for the :class:`parallel_gut.failures.NumericalFailure` messages. Rates in 1/s.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut.ep.model import FIELDS, Electrophysiology

#: |h lambda| at which classical RK4 stops being stable on the negative real axis
RK4_REAL_LIMIT = 2.785
#: |h lambda| at which the explicit part of ARKIMEX (2 stages) stops being stable
ERK2_REAL_LIMIT = 2.0
#: fraction of the RK4 limit a reaction (sub-)step may use: margin for the state changing
#: within the step and for the bound's estimate. At the default dt (0.1 s, half-steps of
#: 0.05 s) h * rho stays below 0.7 in the scenes measured (docs/stability.md), far from this.
REACTION_SAFETY = 0.5
#: most sub-steps of one reaction half-step before the step is given up as non-finite
MAX_REACTION_SUBSTEPS = 1024


def jacobian_norm_bound(ep: Electrophysiology, U: np.ndarray) -> float:
    """An upper bound of max over the nodes of || dR/dU ||_inf (the largest row sum of
    |ep.reaction_jacobian(U)|) from the ranges of u_s and u_i alone, in closed form: only the
    diagonal entries k u (u - a)(1 - u)' + c of the two potentials depend on the state, and
    a parabola's modulus over an interval peaks at an end or at the vertex. About 30 times
    cheaper than evaluating the Jacobian at every node (tests/test_stability.py checks the
    bound against reaction_jacobian)."""
    if not len(U):
        return 0.0
    cfg, smc, icc = ep.cfg, ep.cfg.smc, ep.cfg.icc

    def peak(layer, u, c):
        lo, hi = float(np.min(u)), float(np.max(u))
        vertex = (1.0 + layer.a) / 3.0
        points = [lo, hi] + ([vertex] if lo < vertex < hi else [])
        return max(abs(layer.k * (-3 * v * v + 2 * (1 + layer.a) * v - layer.a) + c)
                   for v in points)

    # the stretch-activated current's -g_sac <lambda - 1>_+ on the u_s diagonal (ep.mef)
    sac = ep.sac.max_conductance() if ep.sac is not None else 0.0
    rows = [peak(smc, U[:, 0], ep.c_s) + 1.0 + abs(ep.c_s) + sac,
            cfg.eps_smc * (abs(smc.lam) + 1.0),
            abs(ep.c_i) + peak(icc, U[:, 2], -ep.c_i) + 1.0,
            float(np.max(ep.eps_icc, initial=0.0)) * (abs(icc.lam) + 1.0)]
    return max(rows)


def reaction_stiffness(ep: Electrophysiology, U: np.ndarray, comm) -> tuple[float, int]:
    """(rho, non-finite count) over all ranks: rho bounds the infinity norm of dR/dU at the
    owned states U (n, 4) (:func:`jacobian_norm_bound`), hence the reaction's spectral
    radius (Gershgorin), so that an explicit step h is stable where h * rho stays within its
    real-axis limit; and the number of NaN/Inf values of U. One Allreduce."""
    bad = np.count_nonzero(~np.isfinite(U))
    rho = jacobian_norm_bound(ep, U) if not bad else 0.0
    local = np.array([rho, float(bad)])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.MAX)
    return float(total[0]), int(total[1])


def first_nonfinite_field(comm, U: np.ndarray, default: str = FIELDS[0]) -> str:
    """The first EP field with a NaN/Inf on any rank (``default`` if none); collective."""
    local = np.array([np.count_nonzero(~np.isfinite(U[:, i])) for i in range(U.shape[1])])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.SUM)
    bad = np.flatnonzero(total)
    return FIELDS[bad[0]] if len(bad) else default


def state_note(ep: Electrophysiology, x, comm) -> str:
    """'max |u_s| = ..., N non-finite values' of a state (collective)."""
    U = ep.owned(x)
    finite = np.isfinite(U)
    local = np.array([np.max(np.abs(np.where(finite, U, 0.0)), initial=0.0),
                      float(np.count_nonzero(~finite))])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.MAX)
    return f"max |U| = {total[0]:.3g}, non-finite values on some rank: {int(total[1])}"
