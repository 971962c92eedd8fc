"""Fingerprints: which mesh a checkpoint was written for, and on which partition.

:func:`mesh_fingerprint` is the same on every partition of the same mesh (a restart on
another rank count checks it); :func:`partition_fingerprint` identifies the partition (the
same rank count on the same partition reads only its own rank file).
"""
from __future__ import annotations

import hashlib

import numpy as np


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64 of uint64 values (vectorised, wrapping)."""
    with np.errstate(over="ignore"):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _chain(columns) -> np.ndarray:
    h = np.zeros(len(columns[0]), dtype=np.uint64)
    for c in columns:
        h = _mix(h ^ np.asarray(c).astype(np.uint64))
    return h


def mesh_fingerprint(mesh) -> dict:
    """{"fingerprint", "nodes", "cells"}: a hash of the node coordinates by input index and
    of each cell's input vertex indices, summed over the owned ones -- the same on every
    partition of the same mesh (collective)."""
    from parallel_gut import compat
    geometry = mesh.geometry
    n_nodes = geometry.index_map().size_local
    inputs = np.asarray(geometry.input_global_indices, dtype=np.int64)
    x = np.ascontiguousarray(np.round(geometry.x[:n_nodes, :3], 10) + 0.0)
    bits = x.view(np.uint64).reshape(-1, 3)
    nodes = _chain([inputs[:n_nodes], bits[:, 0], bits[:, 1], bits[:, 2]])
    tdim = mesh.topology.dim
    n_cells = mesh.topology.index_map(tdim).size_local
    dofmap = compat.as_array2d(geometry.dofmap)[:n_cells]
    cells = _chain(list(np.sort(inputs[dofmap], axis=1).T)) if n_cells else np.zeros(0, np.uint64)
    with np.errstate(over="ignore"):
        local = [int(np.sum(nodes, dtype=np.uint64)), int(np.sum(cells, dtype=np.uint64))]
    total = [sum(v) % 2 ** 64 for v in zip(*mesh.comm.allgather(local))]
    return {"fingerprint": f"{total[0]:016x}{total[1]:016x}",
            "nodes": int(geometry.index_map().size_global),
            "cells": int(mesh.topology.index_map(tdim).size_global)}


def partition_fingerprint(comm, coordinates: np.ndarray) -> str:
    """Hash of every rank's local coordinates, gathered in rank order: identifies the
    partition (format 1 used it as its only check)."""
    local = hashlib.sha1(np.round(np.ascontiguousarray(coordinates), 12).tobytes()).hexdigest()
    return hashlib.sha1("".join(comm.allgather(local)).encode()).hexdigest()[:16]


fingerprint = partition_fingerprint   # the name of format 1
