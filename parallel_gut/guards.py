"""Numerical guards of a run: non-finite states stop it cleanly, from the last good state.

* :func:`check_ep`, :func:`check_mechanics`: after each EP advance and each mechanics solve,
  one collective count (``Allreduce``) of the non-finite values of every field of the state;
  a NaN or Inf anywhere raises :class:`parallel_gut.failures.NumericalFailure` on every rank,
  naming the field (``smc_potential``, ``smc_recovery``, ``icc_potential``,
  ``icc_recovery``, ``displacement``, ``pressure``), the step (``ep``, ``mechanics``) and the
  time. The counts are read-only: a guarded run computes the same numbers as an unguarded one.
* :func:`solve_mechanics`: a mechanics solve that gives up after its cut-backs
  (:class:`parallel_gut.mechanics.problem.MechanicsDivergence`, a NumericalFailure) gets the
  time of the step it failed in.
* The last good state: :func:`keep_last_good` keeps a copy of the components'
  ``checkpoint()`` (EP integrator, mechanics with its contact, coupling) at the start of every
  output interval, i.e. the state of the last row of ``probes.csv``; :func:`end_failed` puts
  it back into the components, writes the run's ``checkpoint/`` from it (so the checkpoint
  holds finite fields that ``--restart`` can continue from, e.g. with a smaller step) and
  the summary with ``"failed"``, and moves the output into place. Exit status 3
  (:mod:`parallel_gut.failures`).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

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


def check_ep(sim, t: float) -> None:
    """The four EP fields of the integrator's state after the EP advance to ``t``."""
    U = sim.ep.owned(sim.integrator.x)
    check_finite(sim.comm, {name: U[:, i] for i, name in enumerate(EP_FIELDS)},
                 step="ep", time_s=t)


def check_mechanics(sim, t: float) -> None:
    """Displacement and pressure after the mechanics solve at ``t``."""
    mech = sim.mechanics
    check_finite(sim.comm, {"displacement": _owned(mech.displacement),
                            "pressure": _owned(mech.pressure)}, step="mechanics", time_s=t)


def solve_mechanics(sim, t: float):
    """``sim.mechanics.solve()`` for the step ending at ``t``, guarded: a divergence after the
    cut-backs is a NumericalFailure at ``t``; a non-finite result is one too."""
    if sim.last_good is None:           # the solve at the start (prescribed activation)
        keep_last_good(sim, t)
    try:
        report = sim.mechanics.solve()
    except NumericalFailure as failure:
        if not np.isfinite(failure.time_s):
            failure.time_s = float(t)
        raise
    check_mechanics(sim, t)
    return report


# --------------------------------------------------------------------------------------------
# The last good state
@dataclass
class LastGood:
    """Copies of the components' ``checkpoint()`` at time ``t``."""
    t: float
    parts: dict


def keep_last_good(sim, t: float) -> None:
    """Remember the components' state at ``t`` (a good state: it passed the guards)."""
    parts = {"coupling": sim.coupling.checkpoint()}
    if sim.integrator is not None:
        parts["integrator"] = sim.integrator.checkpoint()
    if sim.mechanics is not None:
        parts["mechanics"] = sim.mechanics.checkpoint()
    sim.last_good = LastGood(float(t), copy.deepcopy(parts))


def restore_last_good(sim) -> float | None:
    """Put the last good state back into the components; its time (None if none was kept)."""
    good = sim.last_good
    if good is None:
        return None
    parts = copy.deepcopy(good.parts)
    if "integrator" in parts:
        sim.integrator.restore(*parts["integrator"])
    if "mechanics" in parts:
        sim.mechanics.restore(*parts["mechanics"])
    sim.coupling.restore(*parts["coupling"])
    return good.t


def end_failed(sim, output, failure: NumericalFailure, make_summary, save) -> dict:
    """The clean ending of a run stopped by ``failure`` (collective): ``make_summary(t)``
    (results up to the failure, the time reached ``t`` = the last good state's), the last
    good state put back into the components, ``save(folder, sim, t)`` of it as
    ``checkpoint/``, ``summary["failed"]``, and the output moved into place
    (``output.finish``). Returns the summary; the caller re-raises (exit status 3)."""
    good = sim.last_good
    t_good = good.t if good is not None else None
    summary = make_summary(t_good)
    if good is not None:
        restore_last_good(sim)
        save(output.path("checkpoint"), sim, t_good)
    summary["failed"] = {**failure.as_dict(), "last_good_time_s": t_good,
                         "checkpoint": "checkpoint" if good is not None else None}
    output.finish(summary)
    return summary
