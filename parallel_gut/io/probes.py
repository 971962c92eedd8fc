"""Point probes: values of fields at fixed points, evaluated in parallel.

Each point is evaluated by the lowest rank whose local cells contain it; the values are then
summed to every rank, so all ranks hold the same (N, value_size) array. Points outside the
mesh give NaN. The cell search is done once, at construction.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut import compat


class PointProbes:
    def __init__(self, mesh, points: np.ndarray, names: list[str]):
        self.mesh = mesh
        self.comm = mesh.comm
        self.points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        self.names = list(names)
        tree = compat.bb_tree(mesh)
        cells = compat.colliding_cells(mesh, tree, self.points)
        rank = np.where(cells >= 0, self.comm.rank, self.comm.size).astype(np.int32)
        owner = np.empty_like(rank)
        self.comm.Allreduce(rank, owner, op=MPI.MIN)
        self.mine = np.flatnonzero(owner == self.comm.rank)
        self.cells = cells[self.mine]
        self.missing = owner == self.comm.size

    def evaluate(self, u) -> np.ndarray:
        """Values of Function ``u`` at the points: (N, value_size) on every rank."""
        size = int(np.prod(u.ufl_shape)) if u.ufl_shape else 1
        local = np.zeros((len(self.points), size))
        if len(self.mine):
            local[self.mine] = np.asarray(u.eval(self.points[self.mine], self.cells)).reshape(-1, size)
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        out[self.missing] = np.nan
        return out
