r"""Time integrators of the EP system M dU/dt + K U = M R(U) (:mod:`parallel_gut.ep.model`).

All of them solve the same semi-discrete system, so they converge to the same discrete
solution and can be compared on equal terms:

* Strang splitting (``ep.scheme = "strang"``, the default): half a step of nodal RK4
  reaction, one Crank-Nicolson step of a PETSc TS for the diffusion (its linear operator set
  up once per step size), half a step of reaction. ``bench ep-work-precision`` measured it
  the cheapest at 1 % activation-time error (docs/ep.md has the figures).
* PETSc TS, ``arkimex`` (``ep.scheme = "ts"``): diffusion implicit, reaction explicit. ARKIMEX adds the
  explicit part to the state as if the mass matrix were the identity, which the nodal
  reaction R is; its Jacobian shift*M + K is a constant linear operator.
* PETSc TS, any implicit type (``beuler``, ``cn``, ``theta``, ``bdf``...): the whole system
  implicit, Newton Jacobian shift*M + K - M diag(dR/dU).

Solver settings are PETSc options under ``-ep_`` (TS) and ``-ep_split_`` (the splitting's
diffusion TS); the defaults below go through :func:`parallel_gut.solvers.options.set_defaults`,
so the command line wins. Integration time is the phase ``ep.advance`` of a
:class:`parallel_gut.timing.Timer`.

This module chooses the scheme (:func:`make_integrator`) and keeps the names the package
imports from it; the pieces are one concept each: :mod:`~parallel_gut.ep.strang` (the
splitting), :mod:`~parallel_gut.ep.ts_integrator` (the monolithic TS),
:mod:`~parallel_gut.ep.integrator_base` (what both share) and
:mod:`~parallel_gut.ep.stiffness` (the explicit reaction's stability limits).
"""
from __future__ import annotations

from parallel_gut.ep.integrator_base import PHASE
from parallel_gut.ep.model import Electrophysiology
from parallel_gut.ep.stiffness import (ERK2_REAL_LIMIT, MAX_REACTION_SUBSTEPS, REACTION_SAFETY,
                                       RK4_REAL_LIMIT, jacobian_norm_bound, reaction_stiffness)
from parallel_gut.ep.strang import StrangIntegrator
from parallel_gut.ep.ts_integrator import EXPLICIT_TS_TYPES, TSIntegrator
from parallel_gut.solvers import options
from parallel_gut.timing import Timer

__all__ = ["ERK2_REAL_LIMIT", "EXPLICIT_TS_TYPES", "MAX_REACTION_SUBSTEPS", "PHASE",
           "REACTION_SAFETY", "RK4_REAL_LIMIT", "StrangIntegrator", "TSIntegrator",
           "jacobian_norm_bound", "make_integrator", "reaction_stiffness"]


def make_integrator(ep: Electrophysiology, timer: Timer | None = None):
    """The time integrator chosen by ``ep.scheme``; an ``-ep_ts_type`` given by the user (on
    the command line, or by :func:`parallel_gut.solvers.options.temporary`) selects the
    monolithic TS scheme of that type even when the default is splitting."""
    if ep.cfg.scheme == "strang" and not options.user_gave("ep_ts_type"):
        return StrangIntegrator(ep, timer=timer)
    return TSIntegrator(ep, timer=timer)
