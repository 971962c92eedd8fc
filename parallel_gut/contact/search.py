"""The parallel closest-point search between the two contact surfaces (collective).

1. The current positions x of the contact dofs and the nodal normals are given (see
   :class:`~parallel_gut.contact.surface.ContactSurface`).
2. Bounding boxes of each rank's owned points of each surface are gathered (MPI
   Allgather). If the two surfaces' global boxes are farther apart than the search radius
   R, nothing can touch: the search is skipped.
3. Every rank sends each other rank only the sub-facets of the opposite surface whose box
   meets the box of that rank's contact points grown by R (MPI Alltoallv). What the pruning
   saves against sending every facet everywhere is counted (``records_sent`` /
   ``records_unpruned``).
4. On each rank :func:`~parallel_gut.contact.closest_point.nearest_facets` (a cKDTree of
   the received sub-facet centroids, point-to-facet projection) gives each owned point its
   exact closest point on the opposite surface within R.
5. False self-pairs are dropped: pairs closer than ``reference_exclusion_cm`` in the
   reference configuration, and pairs whose normals do not oppose
   (-n_x . n_y < ``normal_opposition_min``).

The result is a :class:`Pairing`: per surface the partner y, the partner normal n_y
(interpolated from the nodal normals), the signed gap g = (x - y) . n_y and which points are
paired, and the entries of P = dy/du (barycentric weights on the partner sub-facet's nodes)
in V's numbering and in the solver's matrix numbering. Timer phases: ``contact.exchange``
(the Allgather and the Alltoallv) and ``contact.search`` (the local search).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from parallel_gut.contact.closest_point import box_distance, nearest_facets


@dataclass
class SurfacePairs:
    """Search result for the owned points ``pts`` of one surface (arrays over pts)."""
    pts: np.ndarray
    x: np.ndarray          # current positions
    ok: np.ndarray         # paired
    y: np.ndarray | None   # partner positions (None: no candidate facets at all)
    n: np.ndarray | None   # partner normals
    g: np.ndarray | None   # signed gaps

    def paired(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, gdim) and gaps (n,) of the paired points; empty on a rank whose
        points had no candidate facets (``g`` None)."""
        if self.g is None:
            return self.x[:0], np.zeros(0)
        return self.x[self.ok], self.g[self.ok]


@dataclass
class Pairing:
    """One search: ``surfaces[s]`` and P's entries over the paired points of both surfaces:
    ``points`` local block dofs, ``weights`` (n, nv); ``rows``/``cols`` their component
    indices (n, gdim) / (n, nv, gdim) in V's global numbering, ``rows_target``/
    ``cols_target`` the same in the solver's matrix numbering."""
    surfaces: list
    points: np.ndarray
    weights: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    rows_target: np.ndarray
    cols_target: np.ndarray

    @classmethod
    def empty(cls, gdim: int, surfaces=()) -> "Pairing":
        nv = gdim
        return cls(list(surfaces), np.zeros(0, np.int64), np.zeros((0, nv)),
                   np.zeros((0, gdim), np.int64), np.zeros((0, nv, gdim), np.int64),
                   np.zeros((0, gdim), np.int64), np.zeros((0, nv, gdim), np.int64))


class ParallelSearch:
    """The search of :mod:`this module <parallel_gut.contact.search>` on a ContactSurface.

    ``numbering`` (n_local, gdim): the global index in the solver's matrix of every local
    unrolled dof of V. ``counts`` (this rank's): updates, skipped, records_sent,
    records_received, records_unpruned; :meth:`per_rank_counts` gathers them."""

    def __init__(self, surface, cfg, radius: float, numbering, timer):
        self.surface, self.cfg, self.radius, self.timer = surface, cfg, radius, timer
        self.numbering = numbering
        self.counts = {"updates": 0, "skipped": 0, "records_sent": 0, "records_received": 0,
                       "records_unpruned": 0}

    def __call__(self, x, normals) -> Pairing | None:
        """Search at positions ``x`` with nodal ``normals`` (both (n_local, gdim)); None if
        the surfaces are too far apart to touch."""
        sf, gdim = self.surface, self.surface.gdim
        boxes = np.empty((2, 2, gdim))
        for s in (0, 1):
            pts = x[sf.points[s]]
            boxes[s, 0] = pts.min(axis=0) if len(pts) else np.inf
            boxes[s, 1] = pts.max(axis=0) if len(pts) else -np.inf
        all_boxes = np.empty((sf.comm.size, 2, 2, gdim))
        with self.timer.phase("contact.exchange"):
            sf.comm.Allgather(boxes, all_boxes)
        glo = all_boxes[:, :, 0].min(axis=0)
        ghi = all_boxes[:, :, 1].max(axis=0)
        self.counts["updates"] += 1
        if box_distance(glo[0], ghi[0], glo[1], ghi[1]) > self.radius:
            self.counts["skipped"] += 1
            return None
        records, send_index = self._pack(x, normals, all_boxes)
        with self.timer.phase("contact.exchange"):
            received = self._exchange(records, send_index)
        with self.timer.phase("contact.search"):
            found = [self._local(s, x, normals, received[1 - s]) for s in (0, 1)]
        return self._pairing(found)

    # ----------------------------------------------------------------------------------------
    def _pack(self, x, normals, all_boxes):
        """Records of the owned sub-facets of each surface (current x, reference X, nodal
        normals, global block dofs, matrix numbering of the nodes) and, per rank, which of
        them meet that rank's points of the other surface grown by R."""
        sf, gdim = self.surface, self.surface.gdim
        width = gdim * (4 * gdim + 1)  # sub-facets have nv = gdim nodes
        records, send_index = [], []
        for s_fac in (0, 1):
            sub = sf.sub_facets[s_fac]
            rec = np.concatenate([x[sub].reshape(len(sub), -1), sf.X[sub].reshape(len(sub), -1),
                                  normals[sub].reshape(len(sub), -1),
                                  sf.global_dofs[sub].astype(float),
                                  self.numbering[sub].reshape(len(sub), -1).astype(float)],
                                 axis=1) \
                if len(sub) else np.zeros((0, width))
            records.append(rec)
            flo = x[sub].min(axis=1) if len(sub) else np.zeros((0, gdim))
            fhi = x[sub].max(axis=1) if len(sub) else np.zeros((0, gdim))
            per_rank = []
            for q in range(sf.comm.size):
                lo = all_boxes[q, 1 - s_fac, 0] - self.radius  # q's points of the other surface
                hi = all_boxes[q, 1 - s_fac, 1] + self.radius
                near = np.all((fhi >= lo) & (flo <= hi), axis=1)
                per_rank.append(np.nonzero(near)[0])
            send_index.append(per_rank)
        return records, send_index

    def _exchange(self, records, send_index):
        """Alltoallv of facet records; returns the received records per facet surface."""
        comm = self.surface.comm
        size = comm.size
        width = records[0].shape[1]
        blocks, counts = [], np.zeros(size, dtype=np.int64)
        for q in range(size):
            part = [np.concatenate([records[s][send_index[s][q]],
                                    np.full((len(send_index[s][q]), 1), float(s))], axis=1)
                    for s in (0, 1)]
            block = np.concatenate(part, axis=0)
            blocks.append(block)
            counts[q] = len(block)
        self.counts["records_sent"] += int(counts.sum())
        self.counts["records_unpruned"] += size * (len(records[0]) + len(records[1]))
        send = np.ascontiguousarray(np.concatenate(blocks, axis=0)).ravel() if blocks else \
            np.zeros(0)
        if size == 1:
            recv = send.reshape(-1, width + 1)
        else:
            rcounts = np.empty(size, dtype=np.int64)
            comm.Alltoall(counts, rcounts)
            recv = np.empty(int(rcounts.sum()) * (width + 1))
            sc, rc = counts * (width + 1), rcounts * (width + 1)
            sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
            rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
            comm.Alltoallv([send, (sc, sd), MPI.DOUBLE], [recv, (rc, rd), MPI.DOUBLE])
            recv = recv.reshape(-1, width + 1)
        self.counts["records_received"] += len(recv)
        surface = np.rint(recv[:, -1]).astype(int)
        return [recv[surface == s, :-1] for s in (0, 1)]

    def per_rank_counts(self) -> dict:
        """Records sent and received by each rank over all searches (lists over ranks,
        ``records_sent_per_rank``/``records_received_per_rank``) and the number of sub-facets
        of both surfaces (``surface_sub_facets``: what one rank would receive per search
        without pruning); collective."""
        mine = [self.counts["records_sent"], self.counts["records_received"],
                sum(len(f) for f in self.surface.sub_facets)]
        every = np.array(self.surface.comm.allgather(mine), dtype=np.int64)
        return {"records_sent_per_rank": every[:, 0].tolist(),
                "records_received_per_rank": every[:, 1].tolist(),
                "surface_sub_facets": int(every[:, 2].sum())}

    def _local(self, s, x, normals, rec):
        """Owned points of surface ``s`` against the received facets ``rec`` of the other;
        returns (SurfacePairs, partner facet dofs, partner matrix numbering)."""
        sf, gdim, cfg = self.surface, self.surface.gdim, self.cfg
        nv = gdim
        pts = sf.points[s]
        x_pts = x[pts]
        if len(rec) == 0 or len(pts) == 0:
            return SurfacePairs(pts, x_pts, np.zeros(len(pts), bool), None, None, None), None
        fx = rec[:, : nv * gdim].reshape(-1, nv, gdim)
        fX = rec[:, nv * gdim: 2 * nv * gdim].reshape(-1, nv, gdim)
        fn = rec[:, 2 * nv * gdim: 3 * nv * gdim].reshape(-1, nv, gdim)
        fdofs = np.rint(rec[:, 3 * nv * gdim: 3 * nv * gdim + nv]).astype(np.int64)
        ftarget = np.rint(rec[:, 3 * nv * gdim + nv:]).astype(np.int64).reshape(-1, nv, gdim)
        facet, w, d = nearest_facets(x_pts, fx, self.radius)
        found = facet >= 0
        fi = np.where(found, facet, 0)
        y = np.einsum("ij,ijk->ik", w, fx[fi])
        n = np.einsum("ij,ijk->ik", w, fn[fi])
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        Y = np.einsum("ij,ijk->ik", w, fX[fi])
        g = np.einsum("ij,ij->i", x_pts - y, n)
        ok = found & (-np.einsum("ij,ij->i", normals[pts], n) >= cfg.normal_opposition_min)
        if cfg.reference_exclusion_cm > 0:
            ok &= np.linalg.norm(sf.X[pts] - Y, axis=1) >= cfg.reference_exclusion_cm
        partner = (w[ok], fdofs[fi[ok]], ftarget[fi[ok]])
        return SurfacePairs(pts, x_pts, ok, y, n, g), partner

    def _pairing(self, found) -> Pairing:
        gdim = self.surface.gdim
        comp = np.arange(gdim)
        parts = [(sp.pts[sp.ok], *partner) for sp, partner in found if partner is not None]
        if not parts:
            return Pairing.empty(gdim, [sp for sp, _ in found])
        points = np.concatenate([p[0] for p in parts])
        weights = np.concatenate([p[1] for p in parts])
        dofs = np.concatenate([p[2] for p in parts])
        return Pairing([sp for sp, _ in found], points, weights,
                       self.surface.own_numbering[points], dofs[:, :, None] * gdim + comp,
                       self.numbering[points], np.concatenate([p[3] for p in parts]))
