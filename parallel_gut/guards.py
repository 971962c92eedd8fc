"""Numerical guards of a run: a non-finite state or a solver that gives up stops it cleanly.

* :func:`check_ep`, :func:`check_mechanics`: after each EP advance and each mechanics solve,
  one collective count (``Allreduce``) of the non-finite values of every field of the state;
  a NaN or Inf anywhere raises :class:`parallel_gut.failures.NumericalFailure` on every rank,
  naming the field (``smc_potential``, ``smc_recovery``, ``icc_potential``,
  ``icc_recovery``, ``displacement``, ``pressure``), the step (``ep``, ``mechanics``) and the
  time. The counts are read-only: a guarded run computes the same numbers as an unguarded one.
* :func:`solve_mechanics`: a mechanics solve that gives up after its cut-backs
  (:class:`parallel_gut.failures.MechanicsDivergence`, a NumericalFailure) gets the time of
  the step it failed in.

The checks take the components they check and raise; what a run does then -- the checkpoint
of the last good state, the summary with ``"failed"``, exit status 3 -- is the run's
(:func:`parallel_gut.simulation.run`, beside its interrupted ending).
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut.failures import NumericalFailure

EP_FIELDS = ("smc_potential", "smc_recovery", "icc_potential", "icc_recovery")
#: checkpoint arrays in which NaN is a value, not a failure ("no crossing yet")
NAN_MEANS_NONE = ("activation_crossings",)


def nonfinite_arrays(arrays: dict) -> list[str]:
    """Names of the checkpoint ``arrays`` with a NaN or Inf (those of NAN_MEANS_NONE may
    hold NaN, but not Inf)."""
    bad = []
    for name, value in arrays.items():
        v = np.asarray(value, float)
        if (np.any(np.isinf(v)) if name in NAN_MEANS_NONE else not np.all(np.isfinite(v))):
            bad.append(name)
    return bad


def nonfinite_counts(comm, fields: dict) -> dict:
    """{name: number of NaN/Inf values over all ranks} of owned arrays; collective."""
    local = np.array([np.count_nonzero(~np.isfinite(np.asarray(a))) for a in fields.values()],
                     dtype=np.int64)
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.SUM)
    return dict(zip(fields, total.tolist()))


def check_finite(comm, fields: dict, *, step: str, time_s: float, context: str = "") -> None:
    """Raise a NumericalFailure naming the first field of ``fields`` (owned arrays) that holds
    a NaN or Inf on any rank; collective (all ranks raise alike)."""
    bad = {k: n for k, n in nonfinite_counts(comm, fields).items() if n}
    if not bad:
        return
    name, count = next(iter(bad.items()))
    others = [k for k in bad if k != name]
    raise NumericalFailure(
        f"non-finite {name} ({count} NaN/Inf values"
        + (f"; also {', '.join(others)}" if others else "")
        + f") after the {step} step to t = {time_s:g} s" + (f" ({context})" if context else ""),
        step=step, time_s=time_s, quantity=name)


def _owned(function) -> np.ndarray:
    imap, bs = function.function_space.dofmap.index_map, function.function_space.dofmap.index_map_bs
    return function.x.array[:imap.size_local * bs]


def check_ep(ep, integrator, t: float, comm) -> None:
    """The four EP fields of the ``integrator``'s state after the EP advance to ``t``."""
    U = ep.owned(integrator.x)
    check_finite(comm, {name: U[:, i] for i, name in enumerate(EP_FIELDS)},
                 step="ep", time_s=t)


def check_mechanics(mechanics, t: float) -> None:
    """Displacement and pressure after the mechanics solve at ``t``."""
    check_finite(mechanics.comm, {"displacement": _owned(mechanics.displacement),
                                  "pressure": _owned(mechanics.pressure)},
                 step="mechanics", time_s=t)


def solve_mechanics(mechanics, t: float):
    """``mechanics.solve()`` for the step ending at ``t``, guarded: a divergence after the
    cut-backs is a NumericalFailure at ``t``; a non-finite result is one too."""
    try:
        report = mechanics.solve()
    except NumericalFailure as failure:
        if not np.isfinite(failure.time_s):
            failure.time_s = float(t)
        raise
    check_mechanics(mechanics, t)
    return report
