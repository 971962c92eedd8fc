"""The cost levers of the mechanics (bench mechanics-levers): each changes the cost, not the
answer beyond its stated tolerance."""
from __future__ import annotations

import functools

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat, config
from parallel_gut.mechanics import Mechanics, prescribed_smc_potential
from parallel_gut.mesh import build as build_domain
from parallel_gut.solvers.options import temporary


@functools.cache
def _slab():
    """One mesh for the runs a test compares: on 2 ranks two builds of the same slab may be
    partitioned differently (SCOTCH's threads), and arrays of dofs are then not comparable."""
    geometry = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=4.0, width_cm=1.0, cells_along=16, cells_across=4))
    return build_domain(geometry, MPI.COMM_WORLD)


def _slab_mechanics(predictor: str) -> Mechanics:
    cfg = config.MechanicsConfig()
    cfg.predictor = predictor
    return Mechanics(_slab(), cfg)


def _contract(mech: Mechanics, amplitude: float) -> None:
    band = config.PrescribedActivation(amplitude=amplitude, ramp_time_s=1.0, s_start_cm=1.5,
                                       s_end_cm=2.5, edge_cm=1.0)
    prescribed_smc_potential(mech.activation.smc_potential, mech.activation.s_nodes, band, 1.0)
    mech.set_activation(mech.activation.smc_potential.copy())


def _history(predictor: str, amplitudes=(0.3, 0.5, 0.7, 0.9)):
    mech = _slab_mechanics(predictor)
    fields, newton = [], []
    for t, amplitude in enumerate(amplitudes, start=1):   # the contraction grows in time
        _contract(mech, amplitude)
        mech.predict(float(t))
        newton.append(mech.solve().newton_its)
        fields.append(mech.displacement.x.array.copy())
    return mech, fields, newton


@pytest.mark.mpi
def test_linear_predictor_saves_newton_iterations_with_the_same_equilibria():
    """Extrapolating the last two equilibria starts Newton closer on a contraction that
    grows steadily: the solves after the first two take fewer iterations, and every
    equilibrium is the one Newton reaches from the last state, to the Newton tolerance."""
    _, plain, its_plain = _history("none")
    mech, predicted, its_predicted = _history("linear")
    umax = max(np.max(np.abs(u)) for u in plain)
    assert umax > 0.02
    for a, b in zip(plain, predicted):
        assert np.max(np.abs(a - b)) < 1e-6 * umax
    assert its_predicted[:2] == its_plain[:2]              # no history yet: no prediction
    assert sum(its_predicted[2:]) < sum(its_plain[2:]), (its_plain, its_predicted)
    # the extrapolation uses the two accepted states and their times
    (t0, w0), (t1, w1) = mech.predictor.history
    assert (t0, t1) == (3.0, 4.0)
    assert np.array_equal(w1, mech.state.x.array)


@pytest.mark.mpi
def test_predictor_history_survives_a_checkpoint():
    """A restart predicts as the continuous run does: the two accepted states and their
    times come back from the checkpoint arrays."""
    mech, _, _ = _history("linear", amplitudes=(0.3, 0.5))
    arrays, meta = mech.checkpoint()
    other = _slab_mechanics("linear")
    other.restore(arrays, meta)
    assert [t for t, _ in other.predictor.history] == [1.0, 2.0]
    for (_, a), (_, b) in zip(mech.predictor.history, other.predictor.history):
        assert np.max(np.abs(a - b)) == 0.0
    other.predict(3.0)
    mech.predict(3.0)
    assert np.max(np.abs(other.state.x.array - mech.state.x.array)) == 0.0


@pytest.mark.mpi
def test_jit_cflags_change_the_kernels_cost_not_their_values():
    """Forms compiled with -O3 -march=native (the -jit_cflags option) assemble the same
    residual as dolfinx's -O2 kernels, to round-off (FMA contraction), at a generic state."""
    mech = _slab_mechanics("none")
    _contract(mech, 0.8)
    mech.solve()
    mech.state.x.array[:] *= 0.9               # off equilibrium: a residual of size
    residual = mech.forms.residual

    def assembled(form):
        b = fem.petsc.assemble_vector(form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return b

    plain = assembled(compat.form(residual))
    with temporary({compat.JIT_CFLAGS_OPTION: "-O3 -march=native -g0"}):
        fast = assembled(compat.form(residual))
    assert plain.norm() > 1e-6
    fast.axpy(-1.0, plain)
    assert fast.norm() < 1e-10 * plain.norm()
