"""The contact surfaces as the dofs of a displacement space (P1 or P2 on simplices).

The contact points are the degrees of freedom of the displacement space V on the facets of
each tagged surface (vertices for P1, vertices and edge midpoints for P2). Each surface is
also the piecewise-linear surface through all its dofs: a P2 facet is split into P1
sub-facets through its vertex and midpoint dofs (2 segments in 2-D, 4 triangles in 3-D), so
a partner is a convex combination of sub-facet nodes. Sub-facets are oriented outward (their
area vectors point away from their cell), and the nodal normals are the normalised sums of
the adjacent sub-facets' area vectors, completed across ranks.
"""
from __future__ import annotations

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.contact.closest_point import simplex_area_vectors

# (topological dimension, dofs per cell) -> displacement degree
_DEGREE = {(2, 3): 1, (2, 6): 2, (3, 4): 1, (3, 10): 2}


def ghost_sum(function: fem.Function) -> None:
    """Sum the ghosts' contributions into the owners, then send the sums back to the ghosts."""
    vec = compat.petsc_vec(function)
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


class ContactSurface:
    """Two tagged facet sets of ``mesh`` discretised on the dofs of ``V`` (the collapsed,
    blocked vector displacement space whose numbering the solver uses).

    Per surface s = 0, 1: ``points[s]`` the owned contact dofs (local block indices),
    ``surface_nodes[s]`` all local ones (owned and ghost), ``sub_facets[s]`` the owned
    P1 sub-facets (rows of block dofs, outward vertex order). ``X`` the reference dof
    coordinates, ``global_dofs`` the global block index of every local dof (and
    ``own_numbering`` of every unrolled one, (n_local, gdim)); ``h_mean`` and
    ``h_max`` the mean and largest contact facet size over all ranks."""

    def __init__(self, mesh, facet_tags, surface_tags, V):
        self.mesh, self.comm, self.V, self.facet_tags = mesh, mesh.comm, V, facet_tags
        self.surface_tags = tuple(int(t) for t in surface_tags)
        self.gdim = gdim = mesh.geometry.dim
        tdim = mesh.topology.dim
        self.fdim = tdim - 1
        if V.dofmap.index_map_bs != gdim:
            raise ValueError("V_positions must be a blocked vector space of the mesh's dimension")
        imap = V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_local = imap.size_local + imap.num_ghosts
        self.X = V.tabulate_dof_coordinates()[:, :gdim].copy()
        self.global_dofs = np.asarray(imap.local_to_global(
            np.arange(self.n_local, dtype=np.int32)), dtype=np.int64)
        #: V's own global index of every local unrolled dof, (n_local, gdim)
        self.own_numbering = self.global_dofs[:, None] * gdim + np.arange(gdim)
        self.cell_dofs = compat.as_array2d(V.dofmap.list)
        self.degree = _DEGREE.get((tdim, self.cell_dofs.shape[1]))
        if self.degree is None:
            raise ValueError("contact supports P1/P2 on triangles and tetrahedra")
        self._checked_spaces: set = set()
        # nodal_normals' accumulator, made once: a Function made per call would leave its
        # PETSc vector unfreed (parallel_gut.solvers.objects)
        self._normal_sum = fem.Function(V)

        self.points, self.sub_facets, self.surface_nodes = [], [], []
        sizes = np.concatenate([self._add_surface(tag) for tag in self.surface_tags])
        totals = np.array([sizes.sum(), len(sizes), sizes.max(initial=0.0)])
        glob = np.array([self.comm.allreduce(totals[0]), self.comm.allreduce(totals[1]),
                         self.comm.allreduce(totals[2], op=MPI.MAX)])
        if glob[1] == 0:
            raise ValueError(f"no facets with tags {self.surface_tags}")
        self.h_mean = float(glob[0] / glob[1])
        self.h_max = float(glob[2])

    def _add_surface(self, tag) -> np.ndarray:
        """Points, surface nodes and oriented sub-facets of one tag; returns the sizes of its
        owned facets."""
        mesh, V, gdim, fdim = self.mesh, self.V, self.gdim, self.fdim
        facets, cells, dofs = self.facet_closure(tag)
        # A contact dof may be owned by a rank that holds none of its contact facets
        # (shared-facet ghosting): mark locally, complete the marks across ranks.
        mark = fem.Function(V)
        mark.x.array.reshape(-1, gdim)[np.unique(dofs), 0] = 1.0
        ghost_sum(mark)
        nodes = np.nonzero(mark.x.array.reshape(-1, gdim)[:, 0] > 0.5)[0].astype(np.int32)
        self.surface_nodes.append(nodes)
        self.points.append(nodes[nodes < self.n_owned])
        owned = facets < mesh.topology.index_map(fdim).size_local
        dofs, cells = dofs[owned], cells[owned]
        verts = self.X[dofs[:, :gdim]]
        if gdim == 2:
            size = np.linalg.norm(verts[:, 1] - verts[:, 0], axis=1)
        else:
            size = np.max([np.linalg.norm(verts[:, i] - verts[:, j], axis=1)
                           for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
        sub = self._split(dofs)
        centre = self.X[self.cell_dofs[cells]].mean(axis=1)
        nsub = sub.shape[0] // max(len(dofs), 1)
        centre = np.repeat(centre, nsub, axis=0)
        area = simplex_area_vectors(self.X[sub])
        inward = np.einsum("ij,ij->i", area, self.X[sub].mean(axis=1) - centre) < 0
        sub[inward] = sub[inward][:, ::-1] if gdim == 2 else sub[inward][:, [0, 2, 1]]
        self.sub_facets.append(sub)
        return size

    def facet_closure(self, tag):
        """The local facets of ``tag`` (owned and ghost), their cells and their closure dofs
        (nf, dofs per facet: vertices first) as local block indices of V."""
        mesh, fdim = self.mesh, self.fdim
        tdim = fdim + 1
        mesh.topology.create_connectivity(fdim, tdim)
        mesh.topology.create_connectivity(tdim, fdim)
        f_to_c = mesh.topology.connectivity(fdim, tdim)
        c_to_f = compat.as_array2d(mesh.topology.connectivity(tdim, fdim))
        layout = self.V.dofmap.dof_layout
        closure = np.array([layout.entity_closure_dofs(fdim, i) for i in range(c_to_f.shape[1])])
        facets = np.asarray(self.facet_tags.find(tag), dtype=np.int32)
        cells = f_to_c.array[f_to_c.offsets[facets]]
        local = np.argmax(c_to_f[cells] == facets[:, None], axis=1)
        return facets, cells, self.cell_dofs[cells[:, None], closure[local]]

    def _split(self, dofs):
        """Facet closure dofs (nf, n) -> P1 sub-simplices (nf * nsub, nv) of block dofs."""
        if self.degree == 1:
            return dofs.copy()
        if self.gdim == 2:  # closure = (v0, v1, midpoint)
            return np.concatenate([dofs[:, [0, 2]], dofs[:, [2, 1]]], axis=1).reshape(-1, 2)
        # 3-D: which midpoint lies between which two vertices (reference coordinates)
        verts, mids = dofs[:, :3], dofs[:, 3:]
        pairs = ((0, 1), (1, 2), (0, 2))
        pair_mid = np.stack([0.5 * (self.X[verts[:, i]] + self.X[verts[:, j]])
                             for i, j in pairs], axis=1)  # (nf, 3 pairs, 3)
        d = np.linalg.norm(self.X[mids][:, :, None, :] - pair_mid[:, None, :, :], axis=-1)
        which = np.argmin(d, axis=1)  # (nf, 3 pairs) -> midpoint slot
        m01, m12, m02 = (np.take_along_axis(mids, which[:, k:k + 1], axis=1)[:, 0]
                         for k in range(3))
        v0, v1, v2 = verts[:, 0], verts[:, 1], verts[:, 2]
        sub = np.stack([np.stack([v0, m01, m02], 1), np.stack([m01, v1, m12], 1),
                        np.stack([m02, m12, v2], 1), np.stack([m01, m12, m02], 1)], axis=1)
        return sub.reshape(-1, 3)

    def check_space(self, function) -> None:
        """A displacement must use V's dof numbering (a freshly created or differently
        collapsed space numbers its dofs differently); collective on first use of a space."""
        space = function.function_space
        if space is self.V or id(space) in self._checked_spaces:
            return
        same = np.array_equal(compat.as_array2d(space.dofmap.list), self.cell_dofs) and \
            space.dofmap.index_map_bs == self.V.dofmap.index_map_bs
        if not self.comm.allreduce(same, op=MPI.LAND):
            raise ValueError("the displacement's dof numbering differs from V_positions': "
                             "build SelfContact on the solver's (collapsed) displacement space")
        self._checked_spaces.add(id(space))

    def nodal_normals(self, x):
        """Unit outward normals at every local dof of both surfaces at positions ``x``
        (n_local, gdim): sums of adjacent sub-facet area vectors over all ranks."""
        acc = self._normal_sum
        acc.x.array[:] = 0.0
        arr = acc.x.array.reshape(-1, self.gdim)
        for sub in self.sub_facets:
            if len(sub):
                area = simplex_area_vectors(x[sub])
                for j in range(sub.shape[1]):
                    np.add.at(arr, sub[:, j], area)
        ghost_sum(acc)
        arr = acc.x.array.reshape(-1, self.gdim)[: self.n_local].copy()
        norm = np.linalg.norm(arr, axis=1)
        return arr / np.where(norm > 0, norm, 1.0)[:, None]
