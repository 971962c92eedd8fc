"""What a component hands over: its arrays, each with the function space it lives on.

A component's ``checkpoint()`` returns its arrays as :class:`Field` s -- :func:`on_dofs`
(one value per owned dof of a space, e.g. the EP state on the blocked P1 space, the
mechanics state on the mixed space) or :func:`on_nodes` (rows per owned node (block), e.g.
the activation crossings) -- so that the checkpoint can key them (:mod:`.keys`) without
knowing the component. A plain array is stored per rank (it can only restart on the same
partition).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Field:
    """Values on the owned dofs (``per="dof"``) or owned nodes (``per="node"``, rows) of a
    dolfinx function space, in this rank's local order."""
    values: np.ndarray
    space: object
    per: str = "dof"

    def __deepcopy__(self, memo):  # copy the values, share the space
        return Field(np.array(self.values, copy=True), self.space, self.per)

    def __array__(self, dtype=None):  # np.asarray(field) is its values
        return np.asarray(self.values, dtype=dtype)


def on_dofs(values, space) -> Field:
    """``values`` of the owned dofs of ``space`` (unrolled: size_local * block size)."""
    return Field(np.asarray(values), space, "dof")


def on_nodes(values, space) -> Field:
    """Rows of ``values`` for the owned nodes (dof blocks) of ``space``."""
    return Field(np.asarray(values), space, "node")


def owned_rows(space, per: str) -> int:
    """Rows this rank owns of ``space``: unrolled dofs (``per="dof"``) or dof blocks."""
    imap = space.dofmap.index_map
    return imap.size_local * (space.dofmap.index_map_bs if per == "dof" else 1)


def with_ghosts(space, owned: np.ndarray) -> np.ndarray:
    """The owned values extended to every local dof of ``space`` (the ghosts scattered in
    from their owners; collective)."""
    from dolfinx import fem
    f = fem.Function(space)
    f.x.array[:len(owned)] = owned
    f.x.scatter_forward()
    return f.x.array.copy()
