"""The wall's mechanics: one concept per module.

  kinematics           F, J, the active-strain split, invariants (UFL building blocks)
  material             the zone-wise strain energy
  fibres               the fibre families from the centreline frame
  boundary_conditions  clamped ends, mesentery/adhesion springs, lumen follower pressure
  activation           the activation law, the prescribed potential, the activation state
  spaces               the mixed (u, p) space (MixedSpaces)
  forms                the residual, one function per term
  solver               option presets, fieldsplit, near-nullspace, the SNES problem
  problem              Mechanics: the composition, load continuation, outputs, checkpoint
  linear_elasticity    the small-strain elastic contact problem (Hertz benchmark)

The names below are imported on first use, so that importing a leaf module (e.g.
``parallel_gut.mechanics.kinematics``) does not load the rest. ``MechanicsDivergence`` is
:mod:`parallel_gut.failures`' (problem raises it). What a scene imposes on the wall from
outside (the hernia ring, the adhesion's tie) is not here: :mod:`parallel_gut.pathology`.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "Mechanics": "problem", "MechanicsDivergence": "problem", "StepReport": "problem",
    "MixedSpaces": "spaces", "SOLVER_OPTIONS": "solver",
    "activation_strains": "activation", "prescribed_smc_potential": "activation",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        module = importlib.import_module(f"parallel_gut.mechanics.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'parallel_gut.mechanics' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
