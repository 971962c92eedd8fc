"""The partner side of the contact linearisation, which UFL cannot express.

With P = dy/du (rows: the paired points, columns: the nodes of their partner sub-facets,
entries: the barycentric weights, one copy per component) and M_g the part of the own-side
tangent that comes through the partner position y (:meth:`Penalty.gap_stiffness` for the
penalty, :meth:`MaterialTie.stiffness` for the adhesion's tie), the partner's motion
adds -M_g P to the Jacobian. :meth:`PartnerTangent.refresh` moves the partner points with
the displacement inside a linearisation, y = P (X + u), so that the residual matches that
tangent. P is built once per pairing, by :func:`coupling_matrix`, in V's own numbering (for
the refresh) and in the solver's matrix numbering (for the tangent; the same matrix when
the two numberings agree). M_g's matrix is allocated once and refilled, the product M_g P
is formed symbolically once per pairing and numerically at each Jacobian. Timer phases
``contact.refresh`` and ``contact.tangent``.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.solvers import coo_assembly


def coupling_matrix(rows, cols, weights, sizes, row_start: int, comm) -> PETSc.Mat:
    """The CSR matrix with, for each point i and component k, row ``rows[i, k]`` holding
    ``weights[i, j]`` in column ``cols[i, j, k]`` (j over the partner nodes).

    ``rows`` (n, gdim) and ``cols`` (n, nv, gdim) are global indices, the rows owned by this
    rank (``row_start`` = its first row); ``sizes`` = ((local rows, global rows), (local
    columns, global columns)) as PETSc takes them."""
    n_rows = sizes[0][0]
    gdim = rows.shape[1]
    nv = cols.shape[1] if len(cols) else gdim
    local = (rows - row_start).ravel()  # (n * gdim,) component rows
    if len(local) and (local.min() < 0 or local.max() >= n_rows):
        raise ValueError("contact points must be owned rows of the Jacobian")
    counts = np.zeros(n_rows, dtype=np.int64)
    counts[local] = nv
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
    col = cols.transpose(0, 2, 1).reshape(-1, nv)  # (n * gdim, nv): component k of the nodes
    val = np.repeat(weights[:, None, :], gdim, axis=1).reshape(-1, nv)
    order = np.argsort(local, kind="stable")
    col, val = col[order], val[order]
    srt = np.argsort(col, axis=1)  # PETSc wants sorted column indices within a row
    col = np.take_along_axis(col, srt, 1).ravel().astype(PETSc.IntType)
    val = np.take_along_axis(val, srt, 1).ravel().astype(PETSc.ScalarType)
    P = PETSc.Mat().createAIJ(sizes, csr=(indptr, col, val), comm=comm)
    P.assemble()
    return P


#: matrix handle -> its local pattern's sorted keys (:func:`_local_pattern`)
_PATTERNS: dict[int, np.ndarray] = {}


def _local_pattern(A: PETSc.Mat) -> np.ndarray:
    """A's local nonzero pattern as sorted keys local row * N + global column, cached until
    A's count of stored entries changes: copying the whole local CSR costs about as much as
    a P2 insertion, and assembly keeps the pattern. The cache is kept here by handle, not
    composed on A: a merge replaces A's header (MatAXPY with DIFFERENT_NONZERO_PATTERN),
    which loses what was composed on it without freeing it (measured: one pattern copy
    leaked at every merge)."""
    used = A.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]
    keys = _PATTERNS.get(A.handle)
    if keys is None or len(keys) != used:
        a_indptr, a_indices, _ = A.getValuesCSR()
        a_rows = np.repeat(np.arange(len(a_indptr) - 1, dtype=np.int64), np.diff(a_indptr))
        keys = _PATTERNS[A.handle] = np.sort(a_rows * np.int64(A.getSize()[1]) + a_indices)
    return keys


def _outside_pattern(A: PETSc.Mat, indptr, indices, nonzero) -> bool:
    """Whether C's nonzero entries (local CSR ``indptr``/``indices``, mask ``nonzero``) fall
    outside A's current pattern on this rank."""
    rows = np.repeat(np.arange(len(indptr) - 1, dtype=np.int64), np.diff(indptr))[nonzero]
    if not len(rows):
        return False
    keys = _local_pattern(A)
    needed = rows * np.int64(A.getSize()[1]) + indices[nonzero]
    at = np.minimum(np.searchsorted(keys, needed), len(keys) - 1)
    return len(keys) == 0 or not np.all(keys[at] == needed)


def envelope_coupling(surface, numbering, nodes: int, sizes, row_start: int) -> PETSc.Mat:
    """P's pattern for the pairings the walls can slide into: every owned point of each
    surface coupled, component by component, to its ``nodes`` nearest nodes of the other
    surface in the reference configuration (values 0). ``numbering`` (n_local, gdim): the
    matrix's global index of every local unrolled dof of ``surface.V``; ``sizes``,
    ``row_start`` as for :func:`coupling_matrix`. Collective (each surface's points and
    numbering are gathered: the contact strips only)."""
    from scipy.spatial import cKDTree
    comm, gdim = surface.comm, surface.gdim
    rows, cols = [], []
    for s in (0, 1):
        mine, other = surface.points[s], surface.points[1 - s]
        X_other = np.concatenate(comm.allgather(surface.X[other])).reshape(-1, gdim)
        num_other = np.concatenate(comm.allgather(numbering[other])).reshape(-1, gdim)
        k = min(nodes, len(X_other))
        if len(mine) == 0 or k == 0:
            continue
        _, near = cKDTree(X_other).query(surface.X[mine], k=k)
        near = np.asarray(near).reshape(len(mine), k)
        rows.append(np.repeat(numbering[mine], k, axis=0))    # (n k, gdim)
        cols.append(num_other[near.ravel()])                  # (n k, gdim)
    n_rows = sizes[0][0]
    if rows:
        local = (np.concatenate(rows) - row_start).ravel()   # component rows
        col = np.concatenate(cols).ravel()
    else:
        local, col = np.zeros(0, np.int64), np.zeros(0, np.int64)
    keys = np.unique(local * np.int64(sizes[1][1]) + col)    # sorted by row, then column
    local, col = keys // sizes[1][1], keys % sizes[1][1]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(local, minlength=n_rows))])
    E = PETSc.Mat().createAIJ(sizes, csr=(indptr.astype(PETSc.IntType),
                                          col.astype(PETSc.IntType),
                                          np.zeros(len(col), dtype=PETSc.ScalarType)),
                              comm=comm)
    E.assemble()
    return E


def merge_pattern(A: PETSc.Mat, C: PETSc.Mat) -> None:
    """A += C with A's pattern grown to the union of both (one MatAXPY with
    DIFFERENT_NONZERO_PATTERN, which preallocates the union, instead of growing row by row:
    each row that overflows its preallocation reallocates the whole matrix storage, and a P2
    Jacobian of 1.2 M nonzeros took 11 s for 4604 such rows, tests/regression/
    contact_mallocs.py). The AXPY replaces the matrix internals: the local-to-global maps
    dolfinx assembles through and the options it set are put back. Collective."""
    maps = A.getLGMap()
    A.axpy(1.0, C, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    _PATTERNS.pop(A.handle, None)
    A.setLGMap(*maps)
    A.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)


def add_into(A: PETSc.Mat, C: PETSc.Mat) -> None:
    """A += C, C's entries possibly outside A's pattern; calls A.assemble(); collective.

    Only C's nonzero entries are inserted (M_g has the whole surface's pattern but is zero
    where no point is active). Where some fall outside A's pattern (a new pairing), A's
    pattern is first merged with C's (:func:`merge_pattern`); the solver rebuilds its
    preconditioner when the pattern changed (SNESProblem)."""
    if A.getOwnershipRange() != C.getOwnershipRange():
        raise ValueError("add_into: A and C must own the same rows")
    indptr, indices, values = C.getValuesCSR()
    nonzero = values != 0.0
    grow = A.getComm().tompi4py().allreduce(_outside_pattern(A, indptr, indices, nonzero),
                                            op=MPI.LOR)
    if grow:       # the union preallocated in one pass; the sum formed with it
        merge_pattern(A, C)
        return
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    running = np.concatenate([[0], np.cumsum(nonzero)]).astype(PETSc.IntType)
    # one call: petsc4py inserts the CSR rows from A's first owned row on, in C
    A.setValuesCSR(running[indptr], indices[nonzero], values[nonzero],
                   addv=PETSc.InsertMode.ADD_VALUES)
    A.assemble()


class PartnerTangent:
    """-M_g P and the partner refresh for a pairing (the last search's, or the tie's fixed
    one).

    ``stiffness(u, v, du)``: M_g as a UFL bilinear form; ``partner``: the Function on V
    holding the partner points y that :meth:`refresh` moves. ``numbering`` (n_local, gdim):
    the global index in the solver's matrix of every local unrolled dof of V. ``counts``:
    refreshes, tangents, merges (the pattern merges a new pairing needed).

    ``envelope_nodes`` > 0: before its first tangent, a Jacobian's pattern gets every
    contact point's couplings to its ``envelope_nodes`` nearest partner-surface nodes
    (:func:`envelope_coupling`), so that the pairings met as the walls slide are already in
    it. Why: each later merge replaces the matrix storage, and the resident memory grew by
    about one copy of the Jacobian's storage at each (docs/stability.md); the explicit
    zeros cost their memory once instead, before the first contact."""

    def __init__(self, surface, stiffness, partner, numbering, timer, envelope_nodes: int = 0):
        self.surface, self.stiffness, self.partner, self.timer = (surface, stiffness, partner,
                                                                   timer)
        self.numbering = numbering
        self.same_numbering = surface.comm.allreduce(  # the same choice on every rank
            bool(np.array_equal(numbering, surface.own_numbering)), op=MPI.LAND)
        self._work_x, self._work_y = fem.Function(surface.V), fem.Function(surface.V)
        self._forms: dict = {}
        self._gap_matrices: dict = {}    # M_g per form: pattern allocated once, refilled
        self._matrices: dict = {}
        self._products: dict = {}        # M_g P per form: symbolic product once per pairing
        self._masks: dict = {}           # the Dirichlet-row masks
        self.pairing = None
        self.envelope_nodes = envelope_nodes
        self._enveloped: set = set()     # the handles of the matrices given the envelope
        self.counts = {"refreshes": 0, "tangents": 0, "merges": 0}

    def set_pairing(self, pairing) -> None:
        """A new search: the cached P go."""
        for P in (*self._matrices.values(), *self._products.values()):
            P.destroy()
        self._matrices, self._products = {}, {}
        self.pairing = pairing

    def _matrix(self, sizes, row_start: int, target: bool) -> PETSc.Mat:
        """P with rows and columns in the matrix numbering (``target``) or V's own."""
        pr = self.pairing
        target = target and not self.same_numbering
        key = (sizes, row_start, target)
        if key not in self._matrices:
            rows, cols = (pr.rows_target, pr.cols_target) if target else (pr.rows, pr.cols)
            self._matrices[key] = coupling_matrix(rows, cols, pr.weights, sizes, row_start,
                                                  self.surface.comm)
        return self._matrices[key]

    def partner_matrix(self) -> PETSc.Mat:
        """P = dy/du over V's unrolled global dofs (cached per pairing)."""
        V, gdim = self.surface.V, self.surface.gdim
        n, N = self.surface.n_owned * gdim, V.dofmap.index_map.size_global * gdim
        return self._matrix(((n, N), (n, N)), V.dofmap.index_map.local_range[0] * gdim, False)

    def refresh(self, displacement: fem.Function) -> None:
        """Partner points y = P (X + u) with the pairing (facets, weights, normals) of the
        last search; one MatMult, collective."""
        with self.timer.phase("contact.refresh"):
            gdim, partner = self.surface.gdim, self.partner
            P = self.partner_matrix()
            position = self._work_x
            position.x.array[:] = self.surface.X.ravel() + displacement.x.array
            y = self._work_y
            P.mult(compat.petsc_vec(position), compat.petsc_vec(y))
            rows = self.pairing.points
            part = partner.x.array.reshape(-1, gdim)
            part[rows] = y.x.array.reshape(-1, gdim)[rows]
            partner.x.scatter_forward()
        self.counts["refreshes"] += 1

    def _mask(self, C: PETSc.Mat, bc_global: np.ndarray) -> PETSc.Vec:
        """1 on C's rows, 0 on the Dirichlet rows ``bc_global`` (cached per row set)."""
        key = (C.getSizes(), bc_global.tobytes())
        if key not in self._masks:
            mask = C.createVecLeft()
            mask.set(1.0)
            mask.setValues(bc_global, np.zeros(len(bc_global)))
            mask.assemble()
            self._masks[key] = mask
        return self._masks[key]

    def add(self, A: PETSc.Mat, u, test=None, trial=None, bc_dofs=None,
            bc_global=None) -> None:
        """A += -M_g P, Dirichlet rows and columns left untouched; calls A.assemble()."""
        with self.timer.phase("contact.tangent"):
            key = id(u)
            if key not in self._forms:
                v = test if test is not None else ufl.TestFunction(self.surface.V)
                du = trial if trial is not None else ufl.TrialFunction(self.surface.V)
                self._forms[key] = self._gap_form(self.stiffness(u, v, du))
            gap_assembly = self._forms[key]
            M = self._gap_matrices.get(key)
            if M is None:
                M = self._gap_matrices[key] = fem.petsc.create_matrix(gap_assembly.form)
            gap_assembly.assemble(M)
            M.assemble()
            # collective: a handle is an address, and a matrix made after another was freed
            # may reuse it on one rank only; the envelope goes in where any rank sees a new one
            if self.envelope_nodes and self.surface.comm.allreduce(
                    A.handle not in self._enveloped, op=MPI.LOR):
                self._add_envelope(A, M)
            P = self._matrix(A.getSizes(), A.getOwnershipRange()[0], True)
            C = self._products.get(key)
            if C is None:      # symbolic and numeric product; later calls numeric only
                C = self._products[key] = M.matMult(P)
            else:
                M.matMult(P, result=C)
            C.scale(-1.0)
            if bc_dofs is not None and len(bc_dofs):
                bc_dofs = np.asarray(bc_dofs)
                owned = bc_dofs[bc_dofs < self.surface.n_owned * self.surface.gdim]
                bc_global = self.numbering.ravel()[owned]
            if bc_global is not None:
                mask = self._mask(C, np.asarray(bc_global, dtype=PETSc.IntType))
                C.diagonalScale(mask, mask)
            nnz = A.getInfo()["nz_used"]
            add_into(A, C)
            self.counts["merges"] += A.getInfo()["nz_used"] != nnz
        self.counts["tangents"] += 1

    @staticmethod
    def _gap_form(ufl_form):
        """M_g's assembly: COO where it can take the form (on the mixed space: the solver's
        test and trial functions; solvers/coo_assembly.py), dolfinx's otherwise."""
        return coo_assembly.assembly(compat.form(ufl_form),
                                     ufl_form.arguments()[0].ufl_function_space())

    def _add_envelope(self, A: PETSc.Mat, M: PETSc.Mat) -> None:
        """A's pattern grown by M_g E, E the envelope's couplings (zeros); collective."""
        E = envelope_coupling(self.surface, self.numbering, self.envelope_nodes,
                              A.getSizes(), A.getOwnershipRange()[0])
        C = M.matMult(E)
        C.zeroEntries()
        merge_pattern(A, C)
        for mat in (C, E):
            mat.destroy()
        self._enveloped.add(A.handle)
