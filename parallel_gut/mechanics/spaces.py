"""The mixed (u, p) space of the mechanics and its collapsed parts.

Built before anything that needs the displacement space: the contact model takes its points
from ``displacement_space`` (a freshly created vector space numbers its dofs differently, so
contact data must live on this one) and writes its partner tangent into the mechanics'
Jacobian at ``displacement_jacobian_numbering()``.
"""
from __future__ import annotations

import numpy as np

from parallel_gut import compat

#: displacement degree of each element pair (the pressure is P1)
DISPLACEMENT_DEGREE = {"P1-P1": 1, "P2-P1": 2}


class MixedSpaces:
    """W = V x Q on ``mesh`` for ``element`` ('P1-P1' or 'P2-P1'), with V (vector, the
    displacement) and Q (scalar, the pressure) collapsed and the maps from their local dofs
    to W's (``u_map``, ``p_map``)."""

    def __init__(self, mesh, element: str):
        self.mesh, self.element = mesh, element
        self.degree_u = DISPLACEMENT_DEGREE.get(element, 1)
        self.W = compat.mixed_space(mesh, [("Lagrange", self.degree_u, (3,)), ("Lagrange", 1)])
        self.V, u_map = self.W.sub(0).collapse()
        self.Q, p_map = self.W.sub(1).collapse()
        self.u_map, self.p_map = np.asarray(u_map), np.asarray(p_map)

    @property
    def displacement_space(self):
        return self.V

    @property
    def pressure_space(self):
        return self.Q

    @property
    def n_owned(self) -> int:
        """Owned dofs of W on this rank."""
        return self.W.dofmap.index_map.size_local * self.W.dofmap.index_map_bs

    @property
    def first(self) -> int:
        """Global index of this rank's first owned dof of W."""
        return self.W.dofmap.index_map.local_range[0] * self.W.dofmap.index_map_bs

    def dofs(self) -> int:
        """Global number of dofs of W."""
        return self.W.dofmap.index_map.size_global * self.W.dofmap.index_map_bs

    def global_indices(self, local: np.ndarray) -> np.ndarray:
        """Global indices in the mixed matrix of local dofs of W (owned and ghost)."""
        return self.W.dofmap.index_map.local_to_global(np.asarray(local).astype(np.int32))

    def displacement_jacobian_numbering(self) -> np.ndarray:
        """The global index in the mixed matrix of every local unrolled dof of V (owned and
        ghost), e.g. for the contact's partner tangent."""
        return self.global_indices(self.u_map)

    def split(self, state, displacement, pressure) -> None:
        """Copy the mixed ``state``'s parts into the collapsed Functions (ghosts included)."""
        arr = state.x.array
        displacement.x.array[:] = arr[self.u_map]
        pressure.x.array[:] = arr[self.p_map]
