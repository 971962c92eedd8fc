"""Memory under repeated contact (issue 26, item 6): a contact onset may grow the Jacobian's
pattern and the contact's caches once, to the largest pattern's size; onsets after that,
with the same pattern, add nothing. The run's summary reports the largest rank's resident
memory at the first contact and its growth after it (``memory`` in summary.json)."""
import gc

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut.config import ContactConfig
from parallel_gut.mechanics.linear_elasticity import ElasticContactProblem
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, SIDES, TOP, UPPER, two_blocks_mesh
from parallel_gut.recorder import memory_after_first_contact, resident_mib

GAP, DELTA = 0.05, 0.1
#: the default envelope (measured on the paper window, docs/stability.md)
ENVELOPE_NODES = ContactConfig().pattern_envelope_nodes


def _live_petsc_objects() -> int:
    gc.collect()
    return sum(isinstance(o, (PETSc.Mat, PETSc.Vec, PETSc.IS)) for o in gc.get_objects())


@pytest.mark.mpi
def test_repeated_contact_onsets_do_not_grow_memory():
    """Two blocks pressed together and released ten times: after the second onset, the
    live PETSc objects (matrices, vectors, index sets) are as many at every onset, and the
    largest rank's resident memory grows by less than 1 MiB over the remaining eight (a
    partner tangent that kept its products instead of destroying them fails the first
    assertion: two more objects an onset)."""
    comm = MPI.COMM_WORLD
    mesh, ct, ft = two_blocks_mesh(comm, 3, (8, 8, 4), (9, 7, 4), gap=GAP, height=1.0)
    top = fem.Constant(mesh, PETSc.ScalarType(0.0))
    bcs = [(BOTTOM, 2, 0.0), (TOP, 2, top), (SIDES, 0, 0.0), (SIDES, 1, 0.0),
           (TOP, 0, 0.0), (TOP, 1, 0.0)]
    problem = ElasticContactProblem(mesh, ct, ft, {UPPER: (1000.0, 0.3),
                                                   FOUNDATION: (3000.0, 0.25)},
                                    bcs, ContactConfig(), stiffness_kPa=1000.0, degree=1)
    rss, objects, active = [], [], []
    for _ in range(10):
        top.value = -DELTA                       # pressed: the walls come into contact
        info = problem.solve_step()
        assert info["converged"]
        active.append(problem.contact.stats()["active_points"])
        objects.append(_live_petsc_objects())
        rss.append(comm.allreduce(resident_mib(), op=MPI.MAX))
        top.value = 0.0                          # released: no contact
        assert problem.solve_step()["converged"]
        assert problem.contact.stats()["active_points"] == 0
    assert min(active) > 50 and len(set(active)) == 1    # the same pattern at every onset
    assert objects[2:] == [objects[2]] * 8, objects
    assert max(rss[2:]) - rss[2] < 1.0, rss


def test_memory_after_first_contact_reads_the_history():
    """The summary's growth figure: from the first output with active contact points to the
    largest resident memory after it (earlier outputs, before contact, do not count)."""
    history = [{"t_s": 1.0, "rss_MiB": 400.0, "active_contact_points": 0},
               {"t_s": 2.0, "rss_MiB": 300.0, "active_contact_points": 12},
               {"t_s": 3.0, "rss_MiB": 309.0, "active_contact_points": 0},
               {"t_s": 4.0, "rss_MiB": 306.0, "active_contact_points": 30}]
    memory = memory_after_first_contact(history)
    assert memory["first_contact_s"] == 2.0 and memory["rss_at_first_contact_MiB"] == 300.0
    assert memory["rss_growth_after_first_contact"] == pytest.approx(0.03)
    assert memory_after_first_contact(history[:1]) == {}


@pytest.mark.mpi
def test_the_pattern_envelope_spares_the_merges_of_a_sliding_contact():
    """Two pressed blocks whose upper top is moved sideways in five steps of 0.04 (about a
    third of a facet): the pairings move to partner nodes outside the Jacobian's pattern.
    Without the envelope (pattern_envelope_nodes = 0) the tangent merges a new pattern at
    more than one step; with an envelope of 24 nodes the pattern is grown once, before the
    first tangent, and no step merges. The displacements agree to the Newton tolerance:
    the envelope adds explicit zeros only."""
    comm = MPI.COMM_WORLD
    mesh, ct, ft = two_blocks_mesh(comm, 3, (8, 8, 2), (9, 7, 2), gap=GAP, height=1.0)
    runs = {}
    for nodes in (0, ENVELOPE_NODES):
        shift = fem.Constant(mesh, PETSc.ScalarType(0.0))
        bcs = [(BOTTOM, 0, 0.0), (BOTTOM, 1, 0.0), (BOTTOM, 2, 0.0), (TOP, 0, shift),
               (TOP, 1, 0.0), (TOP, 2, -DELTA)]
        problem = ElasticContactProblem(mesh, ct, ft, {UPPER: (1000.0, 0.3),
                                                       FOUNDATION: (3000.0, 0.25)},
                                        bcs, ContactConfig(pattern_envelope_nodes=nodes),
                                        stiffness_kPa=1000.0, degree=1)
        merges, states = [], []
        for step in range(6):
            shift.value = 0.04 * step
            assert problem.solve_step()["converged"]
            merges.append(problem.contact.stats()["merges"])
            states.append(problem.u.x.array.copy())
        runs[nodes] = merges, states
    (plain, plain_u), (enveloped, enveloped_u) = runs.values()
    assert plain[-1] - plain[0] >= 2, plain             # the slide met new patterns
    assert enveloped == [enveloped[0]] * 6, enveloped   # and the envelope held them all
    scale = max(np.abs(u).max() for u in plain_u)
    for a, b in zip(plain_u, enveloped_u):
        assert np.abs(a - b).max() < 1e-7 * scale
