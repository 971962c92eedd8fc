r"""How incompressible the discrete wall is: the L2 defect of J - 1, and the volume each slice
of the wall gains or loses.

The constraint int q (J - 1) dX = 0 (for all q of the pressure space; P1-P1 adds its
stabilisation) holds weakly, so J - 1 is orthogonal to the pressure space, not zero:

* ``defect`` = ||J - 1||_L2 / |Omega|^(1/2) counts every departure from J = 1, including the
  mesh-scale oscillation of J that the weak constraint leaves free and that moves no volume
  from one part of the wall to the next;
* ``slice_change`` = max over slices of |int_slice (J - 1) dX| / |slice|, the slices being
  ``SLICE_WIDTH_CM`` of arc length s along the centreline: the volume a part of the wall
  gains or loses. The whole wall's volume is kept to the Newton tolerance (the constants
  are in the pressure space).
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat

#: the slices of :meth:`VolumeMeasures.slice_change` along the arc length s [cm]
SLICE_WIDTH_CM = 1.0


class VolumeMeasures:
    """The two measures of J = det F (a UFL expression on ``domain``) at the measure ``dx``."""

    def __init__(self, domain, J, dx):
        self.domain, self.J, self.dx = domain, J, dx
        self.comm = domain.mesh.comm
        self._defect_forms = None
        self._slices = None

    def _sum(self, value: float) -> float:
        return self.comm.allreduce(value, op=MPI.SUM)

    def defect(self) -> float:
        """|| J - 1 ||_L2 / |Omega|^(1/2); collective."""
        if self._defect_forms is None:
            self._defect_forms = (compat.form((self.J - 1.0) ** 2 * self.dx),
                                  compat.form(1.0 * self.dx))
        err, vol = (self._sum(fem.assemble_scalar(f)) for f in self._defect_forms)
        return float(np.sqrt(err / vol))

    def slice_change(self, width_cm: float = SLICE_WIDTH_CM) -> float:
        """max |int_slice (J - 1) dX| / |slice| over the slices of ``width_cm`` in s (one
        slice where the domain has no centreline); collective."""
        if self._slices is None or self._slices[0] != width_cm:
            mesh, line = self.domain.mesh, self.domain.centreline
            Q0 = compat.function_space(mesh, "DG", 0)
            n = mesh.topology.index_map(mesh.topology.dim).size_local
            s = line.locate(Q0.tabulate_dof_coordinates()[:n])["s"] if line is not None \
                else np.zeros(n)
            bins = np.floor(s / width_cm).astype(np.int64)
            n_bins = self.comm.allreduce(int(bins.max(initial=0)), op=MPI.MAX) + 1
            test = ufl.TestFunction(Q0)
            forms = [compat.form((self.J - 1.0) * test * self.dx), compat.form(test * self.dx)]
            vectors = [fem.petsc.create_vector(f) for f in forms]   # made once, refilled
            self._slices = (width_cm, bins, n_bins, forms, vectors)
        _, bins, n_bins, forms, vectors = self._slices
        sums = []
        for f, vec in zip(forms, vectors):
            with vec.localForm() as local:
                local.set(0.0)
            fem.petsc.assemble_vector(vec, f)
            sums.append(self.comm.allreduce(np.bincount(bins, vec.array[:len(bins)], n_bins),
                                            op=MPI.SUM))
        change, volume = sums
        held = volume > 0
        return float(np.max(np.abs(change[held] / volume[held]), initial=0.0))
