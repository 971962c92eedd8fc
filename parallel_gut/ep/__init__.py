"""Electrophysiology: the two-layer slow-wave model and its time integrators.

* :mod:`~parallel_gut.ep.model` -- :class:`Electrophysiology`: state, nodal parameters, M, K,
  the nodal reaction and its Jacobian;
* :mod:`~parallel_gut.ep.stimulus` -- the nodal weights of the proximal stimulus (the
  stimulated region integrated exactly cell by cell, or the hard nodal switch);
* :mod:`~parallel_gut.ep.integrators` -- :func:`make_integrator`: Strang splitting
  (:mod:`~parallel_gut.ep.strang`) or a PETSc TS (:mod:`~parallel_gut.ep.ts_integrator`) on
  the same semi-discrete system, both on :mod:`~parallel_gut.ep.integrator_base`, with the
  explicit reaction's stability limits in :mod:`~parallel_gut.ep.stiffness`;
* :mod:`~parallel_gut.ep.activation_times` -- :class:`ActivationRecorder`: threshold crossings.
"""
from parallel_gut.ep.activation_times import ActivationRecorder
from parallel_gut.ep.integrators import make_integrator
from parallel_gut.ep.model import FIELDS, Electrophysiology

__all__ = ["ActivationRecorder", "Electrophysiology", "FIELDS", "make_integrator"]
