"""A bilinear form assembled through PETSc's COO interface.

dolfinx inserts each cell matrix into a PETSc matrix by MatSetValuesLocal, which searches
every row for every column: on the default scene's mixed P1-P1 space that insertion takes
two thirds of the mechanics Jacobian (tests/regression/coo_insertion.py). Here the form's
own kernels fill every cell (and exterior-facet) matrix into one array, in one compiled
loop, and a single MatSetValuesCOO puts the array into the matrix: the (row, column) of
each entry is given to PETSc once (MatSetPreallocationCOO) and then only the values. The
matrix equals dolfinx's, Dirichlet rows and columns included (tests/test_coo_assembly.py).

What it covers: cell and exterior-facet integrals of a square form on a space with block
size 1 (the mixed u-p space) and no dof transformations (Lagrange), no facet permutations.
:func:`unsupported` names what a form lacks; the solver then keeps dolfinx's assembly.
Neither petsc4py 3.18 nor 3.22 wraps the COO calls, so they are called through ctypes.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import sysconfig
import tempfile
from pathlib import Path

import numpy as np
import dolfinx.fem.petsc  # noqa: F401  (fem.petsc on 0.5.2)
from dolfinx import cpp as _cpp
from dolfinx import fem
from petsc4py import PETSc

from parallel_gut import compat

CELL, EXTERIOR_FACET = 0, 1

# The loop over one integral's entities; a kernel adds into its block, which starts at 0.
_LOOP = r"""
#include <stdint.h>
#include <string.h>
typedef void (*kernel_t)(double*, const double*, const double*, const double*,
                         const int*, const uint8_t*);
void element_tensors(uintptr_t kernel, int64_t n, int64_t size, const double* w,
                     int64_t w_stride, const double* c, const double* x, int64_t x_stride,
                     const int32_t* local_facet, double* out)
{
  kernel_t tabulate = (kernel_t)kernel;
  const uint8_t perm = 0;
  memset(out, 0, sizeof(double) * n * size);
  for (int64_t e = 0; e < n; ++e)
    tabulate(out + e * size, w + e * w_stride, c, x + e * x_stride,
             local_facet ? local_facet + e : NULL, &perm);
}
"""


def _build(cache: Path) -> Path:
    """The loop's shared library in ``cache``, compiled there if it is not yet (each rank
    writes its own temporary and renames it, so concurrent ranks do not collide)."""
    key = hashlib.sha1(_LOOP.encode()).hexdigest()[:12]
    path = cache / f"element_tensors-{key}.so"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        compiler = (sysconfig.get_config_var("CC") or "cc").split()
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            source = Path(tmp) / "loop.c"
            source.write_text(_LOOP)
            built = Path(tmp) / "loop.so"
            subprocess.run([*compiler, "-O2", "-shared", "-fPIC", str(source), "-o",
                            str(built)], check=True, capture_output=True)
            os.replace(built, path)
    return path


def _loop_library() -> ctypes.CDLL:
    """The compiled loop, built once per machine into the user's cache (a read-only home,
    as on some clusters' compute nodes: into the temporary directory instead)."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "parallel_gut"
    try:
        path = _build(cache)
    except OSError:
        path = _build(Path(tempfile.gettempdir()) / f"parallel_gut-{os.getuid()}")
    lib = ctypes.CDLL(str(path))
    lib.element_tensors.restype = None
    lib.element_tensors.argtypes = [ctypes.c_size_t, ctypes.c_int64, ctypes.c_int64,
                                    ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p,
                                    ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p,
                                    ctypes.c_void_p]
    return lib


def _petsc_library() -> ctypes.CDLL:
    """libpetsc as petsc4py loaded it: symbols resolve through its extension's dependencies."""
    lib = ctypes.CDLL(PETSc.__file__)
    lib.MatSetPreallocationCOO.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p,
                                           ctypes.c_void_p]
    lib.MatSetValuesCOO.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    return lib


def unsupported(form, space) -> str | None:
    """Why ``form``, bilinear on ``space`` x ``space``, cannot be assembled here, or None."""
    if form.rank != 2:
        return "the form is not bilinear"
    if space.dofmap.bs != 1:
        return f"the space has block size {space.dofmap.bs}"
    if space.element.needs_dof_transformations:
        return "the element needs dof transformations"
    for kind, _, _, permutes in compat.form_kernels(form):
        if kind not in (CELL, EXTERIOR_FACET):
            return "the form has interior-facet integrals"
        if permutes:
            return "a kernel needs facet permutations"
    return None


def assembly(form, space, bcs=(), coo: bool = True):
    """The assembly of ``form`` (bilinear on ``space`` x ``space``): a :class:`COOAssembler`
    where ``coo`` and it can take the form, else :class:`DolfinxAssembly`. Either has
    ``assemble(A)`` and ``name`` ("coo", or "dolfinx (why)")."""
    why = unsupported(form, space) if coo else "switched off"
    return COOAssembler(form, space, bcs) if why is None else DolfinxAssembly(form, bcs, why)


class DolfinxAssembly:
    """dolfinx's own assembly, cell matrix by cell matrix (the forms COO cannot take)."""

    def __init__(self, form, bcs=(), why: str = ""):
        self.form, self.bcs, self.name = form, list(bcs), f"dolfinx ({why})"

    def assemble(self, A: PETSc.Mat) -> None:
        A.zeroEntries()
        fem.petsc.assemble_matrix(A, self.form, bcs=self.bcs)


class _Integral:
    """One integral's kernel, entities (cells, or (cell, local facet) pairs) and their
    packed reference coordinates."""

    def __init__(self, form, kind: int, subdomain: int, kernel: int, x_cells: np.ndarray):
        cpp = compat.form_cpp(form)
        self.key = (_cpp.fem.IntegralType(kind), subdomain)
        entities = np.asarray(cpp.domains(self.key[0], subdomain), dtype=np.int32)
        if kind == CELL:
            self.cells, self.local_facets = entities.reshape(-1), None
        else:
            entities = entities.reshape(-1, 2)
            self.cells = np.ascontiguousarray(entities[:, 0])
            self.local_facets = np.ascontiguousarray(entities[:, 1])
        self.kernel = kernel
        self.x = np.ascontiguousarray(x_cells[self.cells])    # (n, nodes * 3)


class COOAssembler:
    """``assemble(A)``: A = the matrix of ``form``, bilinear on ``space`` x ``space``, with
    dolfinx's Dirichlet treatment (the rows and columns of every BC dof zero, ``diagonal``
    on the owned ones). A comes fresh from ``fem.petsc.create_matrix(form)``; its pattern
    may grow later (the contact tangent's couplings): those entries are kept, as zeros."""

    def __init__(self, form, space, bcs=(), diagonal: float = 1.0):
        reason = unsupported(form, space)
        if reason is not None:
            raise ValueError(f"COO assembly: {reason}")
        self.form, self.name = form, "coo"
        mesh = space.mesh
        index_map = space.dofmap.index_map
        n_local = index_map.size_local + index_map.num_ghosts
        to_global = index_map.local_to_global(np.arange(n_local, dtype=np.int32))
        x = mesh.geometry.x
        geometry = compat.as_array2d(mesh.geometry.dofmap)
        x_cells = x[geometry].reshape(len(geometry), -1)   # 3 coordinates a node, as dolfinx
        cell_dofs = compat.as_array2d(space.dofmap.list)
        self.size = cell_dofs.shape[1] ** 2
        fixed = np.zeros(n_local, dtype=bool)
        for bc in bcs:
            fixed[bc.dof_indices()[0]] = True
        self.integrals, self._dofs = [], []
        for kind, subdomain, kernel, _ in compat.form_kernels(form):
            integral = _Integral(form, kind, subdomain, kernel, x_cells)
            self.integrals.append(integral)
            self._dofs.append(cell_dofs[integral.cells])
        self._to_global = to_global.astype(PETSc.IntType)   # PETSc's index type: half of int64
        rows, cols = self._local_entries()
        #: entries on a Dirichlet row or column: zeroed after the kernels
        self._fixed_entries = np.flatnonzero(fixed[rows] | fixed[cols])
        self._n_form = len(rows)
        del rows, cols
        self._owned_fixed = np.flatnonzero(fixed[:index_map.size_local])
        self._n_columns = index_map.size_global
        self._diagonal = diagonal
        self._values = None
        self._form_keys = self._form_nnz = None   # the form's own pattern (first allocation)
        self._loop, self._petsc = _loop_library(), _petsc_library()
        self._handle = self._nnz = None

    def _local_entries(self):
        """Every cell (facet) matrix entry's local row and column, in the kernels' order."""
        rows = [np.repeat(d, d.shape[1], axis=1).ravel() for d in self._dofs]
        cols = [np.tile(d, (1, d.shape[1])).ravel() for d in self._dofs]
        empty = np.zeros(0, dtype=np.int32)
        return (np.concatenate(rows) if rows else empty,
                np.concatenate(cols) if cols else empty)

    def _preallocate(self, A: PETSc.Mat) -> None:
        """Give PETSc the entries' (row, column), in global numbers: the form's, the
        Dirichlet diagonal's, and those of A's pattern the form does not have (as zeros:
        the contact tangent's), so that no nonzero of A is lost. Made once, and again after
        A's pattern grew; the index arrays are not kept (on P2 they are several 100 MB)."""
        rows, cols = self._local_entries()
        rows, cols = self._to_global[rows], self._to_global[cols]
        diagonal = self._to_global[self._owned_fixed]
        rows, cols = np.concatenate([rows, diagonal]), np.concatenate([cols, diagonal])
        if (self._form_keys is not None and A.assembled
                and A.getInfo()["nz_used"] != self._form_nnz):
            pattern_rows, indices = self._pattern(A)
            keys = self._keys(pattern_rows, indices)
            where = np.minimum(np.searchsorted(self._form_keys, keys), len(self._form_keys) - 1)
            extra = self._form_keys[where] != keys
            rows = np.concatenate([rows, pattern_rows[extra]])
            cols = np.concatenate([cols, indices[extra]])
        rows, cols = (np.ascontiguousarray(rows, dtype=PETSc.IntType),
                      np.ascontiguousarray(cols, dtype=PETSc.IntType))
        self._values = np.zeros(len(rows), dtype=PETSc.ScalarType)
        self._values[self._n_form:self._n_form + len(diagonal)] = self._diagonal
        maps = A.getLGMap()
        error = self._petsc.MatSetPreallocationCOO(
            ctypes.c_void_p(A.handle), len(rows), rows.ctypes.data, cols.ctypes.data)
        if error:
            raise PETSc.Error(error)
        A.setLGMap(*maps)
        self._handle, self._nnz = A.handle, A.getInfo()["nz_used"]
        if self._form_keys is None:   # the form's own pattern, sorted (CSR order)
            A.assemble()
            self._form_keys, self._form_nnz = self._keys(*self._pattern(A)), self._nnz

    def _keys(self, rows, cols) -> np.ndarray:
        return rows.astype(np.int64) * self._n_columns + cols

    @staticmethod
    def _pattern(A: PETSc.Mat):
        """A's owned nonzeros: (global row, global column) of each, in CSR order."""
        indptr, indices, _ = A.getValuesCSR()
        start = A.getOwnershipRange()[0]
        return np.repeat(np.arange(start, start + len(indptr) - 1), np.diff(indptr)), indices

    def assemble(self, A: PETSc.Mat) -> None:
        """A = the form's matrix at its coefficients' current values. Collective."""
        if A.handle != self._handle or A.getInfo()["nz_used"] != self._nnz:
            self._preallocate(A)
        cpp = compat.form_cpp(self.form)
        coefficients = _cpp.fem.pack_coefficients(cpp)
        constants = np.ascontiguousarray(_cpp.fem.pack_constants(cpp), dtype=np.float64)
        values, offset = self._values, 0
        for integral in self.integrals:
            w = np.ascontiguousarray(coefficients[integral.key], dtype=np.float64)
            n = len(integral.cells)
            facets = integral.local_facets
            self._loop.element_tensors(
                integral.kernel, n, self.size, w.ctypes.data, w.shape[1] if w.ndim == 2 else 0,
                constants.ctypes.data, integral.x.ctypes.data, integral.x.shape[1],
                None if facets is None else facets.ctypes.data,
                values[offset:].ctypes.data)
            offset += n * self.size
        values[self._fixed_entries] = 0.0
        error = self._petsc.MatSetValuesCOO(ctypes.c_void_p(A.handle), values.ctypes.data,
                                            PETSc.InsertMode.INSERT_VALUES)
        if error:
            raise PETSc.Error(error)
