"""Mechano-electric feedback (issue 28, ``ep.mef``): the stretch-activated current against an
independent 1-D reference, its Jacobian, the feedback switched off being today's code, the
transfer's checkpoint, and rank independence.

The cable comparison reuses the EP's own verification machinery (verification/ep.py:
cable_activation_run with a ``prepare`` that holds the slab in a prescribed deformation,
plane_activation_times; verification/ep_reference.py with the same current and stretch) at
the resolution whose accuracy the EP states: h = 0.1 cm, dt = 0.1 s, within 1 % of the
reference (tests/test_ep.py, docs/accuracy.md: 0.28 % on ep-cable).
"""
import copy

import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import config, mesh, simulation
from parallel_gut.ep import Electrophysiology
from parallel_gut.ep.stiffness import jacobian_norm_bound
from parallel_gut.verification import ep as verification
from parallel_gut.verification.ep_reference import cable_activation_reference

SHORT_CABLE = ["geometry.slab.length_cm=4", "geometry.slab.cells_across=1"]
PROBES = [1.4, 2.4, 3.4]
STRETCH = 1.1
G_SAC, E_SAC = 0.5, 0.6
#: the EP's stated activation-time accuracy at h = 0.1 cm, dt = 0.1 s (relative)
EP_ERROR = 0.01


def _mef(**keys):
    values = {"enabled": True, "g_sac_1_s": G_SAC, "e_sac": E_SAC, **keys}
    return [f"ep.mef.{k}={str(v).lower() if isinstance(v, bool) else v}"
            for k, v in values.items()]


def _cable(comm, overrides, prepare=None):
    return verification.cable_activation_run(comm, 0.1, 0.1, 6.0, PROBES,
                                             SHORT_CABLE + overrides, prepare=prepare)


@pytest.mark.parametrize("deformed", [False, True])
def test_a_stretched_cable_activates_earlier_by_what_the_1d_reference_says(deformed):
    """A slab held at lambda_l = 1.1 (isochoric) with I_sac = 0.5 <lambda - 1>_+ (u_s - 0.6):
    the current depolarises the SMC, so it activates earlier than at rest; the activation
    times, and so the shift, agree with the 1-D method-of-lines reference of the same
    equations and stretch to the EP's stated 1 %. With the deformed wall's conduction the
    reference's D along the cable is J / lambda^2 D (reference coordinates)."""
    cfg = config.load("ep-cable", SHORT_CABLE)
    rest = _cable(MPI.COMM_SELF, [])
    stretched = _cable(MPI.COMM_SELF, _mef(deformed_conduction=deformed),
                       verification.prescribed_stretch(verification.uniform_stretch(STRETCH)))
    g_eff = G_SAC * (STRETCH - 1.0)
    scale = 1.0 / STRETCH**2 if deformed else 1.0
    ref_rest = cable_activation_reference(cfg.ep, 4.0, PROBES, 6.0, cells=800)
    ref_stretched = cable_activation_reference(cfg.ep, 4.0, PROBES, 6.0, cells=800,
                                               sac=(g_eff, E_SAC), diffusion_scale=scale)
    shift, ref_shift = rest - stretched, ref_rest - ref_stretched
    assert np.all(np.isfinite(stretched)), stretched
    assert ref_shift[0] > 5 * EP_ERROR * ref_rest[0], ref_shift   # well above the error
    assert np.all(np.abs(stretched - ref_stretched) < EP_ERROR * ref_stretched), (
        stretched, ref_stretched)
    assert np.all(np.abs(shift - ref_shift) < EP_ERROR * ref_rest), (shift, ref_shift)
    if not deformed:   # earlier everywhere, by more than the error
        assert np.all(shift > 5 * EP_ERROR * ref_rest), shift


def test_the_reaction_jacobian_carries_the_stretch_activated_current():
    """dR/dU of the model with I_sac against central finite differences of R, at random
    states and stretches of both families (fibre 'both'); and the explicit step's stiffness
    bound still bounds its row sums."""
    cfg = config.load("ep-cable", SHORT_CABLE + _mef(fibre="both", g_sac_1_s=3.0))
    ep = Electrophysiology(mesh.build(cfg.geometry, MPI.COMM_SELF), cfg.ep)
    rng = np.random.default_rng(28)
    n = ep.n_owned
    ep.sac.set_stretch(np.column_stack([rng.uniform(0.8, 1.3, n), rng.uniform(0.8, 1.3, n),
                                        np.ones(n)]))
    assert np.count_nonzero(ep.sac.conductance) > n // 3
    U = rng.uniform(-0.2, 1.1, (n, 4))
    J = ep.reaction_jacobian(U)
    h = 1e-6
    for j in range(4):
        dU = np.zeros_like(U)
        dU[:, j] = h
        fd = (ep.reaction(0.0, U + dU) - ep.reaction(0.0, U - dU)) / (2 * h)
        assert np.allclose(J[:, :, j], fd, rtol=0, atol=1e-7), (j, np.max(np.abs(J[:, :, j] - fd)))
    without = copy.copy(ep)
    without.sac = None
    assert np.allclose(J[:, 0, 0] - without.reaction_jacobian(U)[:, 0, 0], -ep.sac.conductance)
    assert jacobian_norm_bound(ep, U) >= np.max(np.sum(np.abs(J), axis=2))


def test_the_time_integrators_keep_their_order_with_the_current():
    """With I_sac (and the deformed conduction) on a stretched slab, every scheme converges
    at its order in time against a fine CN reference, as without (tests/test_ep.py): the
    current is in R and in the Newton Jacobian of the implicit types."""
    cfg = config.load("ep-cable", _mef(g_sac_1_s=3.0, deformed_conduction=True)).ep
    dts = [0.04, 0.02, 0.01]
    orders = {"beuler": 1, "cn": 2, "arkimex": 2, "strang": 2}
    errors = verification.ep_temporal_errors(
        list(orders), dts, MPI.COMM_SELF, cfg=cfg,
        prepare=verification.prescribed_stretch(verification.uniform_stretch(STRETCH)))
    for scheme, order in orders.items():
        rate = verification.rates(dts, errors[scheme])[-1]
        assert abs(rate - order) <= 0.15, (scheme, rate, errors[scheme])


# --------------------------------------------------------------------------------------------
# The coupled slab (EP + mechanics): off is today's code; the transfer's checkpoint
COUPLED = ["scene.physics=['ep','mechanics']", "geometry.slab.cells_along=20",
           "geometry.slab.length_cm=4", "geometry.slab.cells_across=1", "warmup.duration_s=0",
           "coupling.mechanics_every=5", "output.traces=false"]


def _coupled(overrides, t_end=2.0, comm=MPI.COMM_SELF, start=None):
    """A coupled slab built and advanced to ``t_end`` (from ``start`` = (t, state) if
    given): the simulation."""
    sim = simulation.build(config.load("ep-cable", COUPLED + overrides), comm)
    t = 0.0
    if start is not None:
        t = sim.set_state(*start)
    while t < t_end - 1e-12:
        t, _ = simulation.advance(sim, t, min(t + 1.0, t_end))
    return sim


def _state(sim) -> np.ndarray:
    return np.concatenate([sim.integrator.x.array, sim.mechanics.state.x.array])


def test_with_the_feedback_off_nothing_is_built_compiled_or_assembled(monkeypatch):
    """ep.mef off (the default): no transfer object, no current, no stiffness re-assembly,
    and exactly the forms compiled of a run without the feature (counted: the run with it
    on compiles the transfer's two forms more, three with the deformed conduction)."""
    from dolfinx import fem

    from parallel_gut import mechano_electric
    from parallel_gut.ep import model
    compiled = []
    real_form = fem.form
    monkeypatch.setattr(fem, "form", lambda *a, **k: compiled.append(1) or real_form(*a, **k))

    def refused(*args, **kwargs):
        raise AssertionError("MEF code ran with ep.mef off")
    with monkeypatch.context() as off:
        for owner, name in ((mechano_electric, "StretchFeedback"),
                            (model, "StretchActivatedCurrent"),
                            (model.Electrophysiology, "set_stiffness")):
            off.setattr(owner, name, refused)
        sim = _coupled([], t_end=1.0)
    assert sim.coupling.feedback is None and sim.ep.sac is None
    forms_off = len(compiled)
    compiled.clear()
    on = _coupled(_mef(), t_end=1.0)
    assert on.coupling.feedback.transfers > 0
    assert len(compiled) == forms_off + 2
    compiled.clear()
    _coupled(_mef(deformed_conduction=True), t_end=1.0)
    assert len(compiled) == forms_off + 3


def test_with_the_feedback_off_the_answers_are_those_of_an_inert_feedback():
    """enabled = false against enabled = true with g_sac = 0 (the transfer runs, the current
    is zero): EP and mechanics states equal to 1e-12 after 2 s of the coupled slab."""
    off = _state(_coupled([]))
    inert = _coupled(_mef(g_sac_1_s=0.0))
    assert inert.coupling.feedback.transfers > 0
    assert np.max(np.abs(_state(inert) - off)) <= 1e-12
    on = _state(_coupled(_mef(g_sac_1_s=5.0)))
    assert np.max(np.abs(on - off)) > 1e-3     # the same comparison sees a live feedback


def test_a_restart_from_the_checkpoint_continues_the_feedback_exactly(tmp_path):
    """MEF on with the deformed conduction: stopped at 1.5 s (the wall already deformed),
    written as a checkpoint (the coupling's ``coupling_mef_stretch``), read into a new build
    and continued to 2.5 s: the same states as the uninterrupted run, the stretches and the
    stiffness too, to 1e-10: the mechanics stops at Newton's rtol 1e-9 from an inexact
    (Eisenstat-Walker) Krylov path that a preconditioner built afresh at the restart changes
    by a few 1e-12. (A stale diffusion operator after a stiffness change, the integrators'
    ``stiffness_changed`` left out, differs here by 1.4e-3.)"""
    keys = _mef(g_sac_1_s=5.0, deformed_conduction=True)
    whole = _coupled(keys, t_end=2.5)
    part = _coupled(keys, t_end=1.5)
    assert np.max(np.abs(part.coupling.feedback.stretch - 1.0)) > 0.01   # deformed by then
    simulation.save(tmp_path / "checkpoint", part, 1.5)
    fresh = simulation.build(config.load("ep-cable", COUPLED + keys), MPI.COMM_SELF)
    t = simulation.restore(tmp_path / "checkpoint", fresh)
    assert t == 1.5
    assert np.array_equal(fresh.coupling.feedback.stretch, part.coupling.feedback.stretch)
    difference = fresh.ep.K.copy()
    difference.axpy(-1.0, part.ep.K)
    assert difference.norm() == 0.0 and part.ep.K.norm() > 0.0   # the deformed stiffness back
    simulation.advance(fresh, t, 2.5)
    assert np.max(np.abs(_state(fresh) - _state(whole))) <= 1e-10
    assert np.max(np.abs(fresh.coupling.feedback.stretch - whole.coupling.feedback.stretch)) \
        <= 1e-10


# --------------------------------------------------------------------------------------------
# Rank independence
def _bulge(x):
    """A non-uniform deformation: the slab stretched most in its middle, and widened."""
    return np.vstack([0.08 * x[0] ** 2 / 4.0 * (1.0 - x[0] / 6.0), 0.05 * x[1] * x[0] / 4.0,
                      0.0 * x[2]])


@pytest.mark.mpi(min_size=2)
def test_one_and_two_ranks_agree():
    """Activation times at the probes' node planes (rank independent) with I_sac and the
    deformed conduction of a non-uniform prescribed deformation, and the coupled slab's
    nodal stretches' extremes, on one rank and on all ranks, to 1e-8."""
    keys = _mef(g_sac_1_s=2.0, fibre="both", deformed_conduction=True)
    prepare = verification.prescribed_stretch(_bulge)
    serial = _cable(MPI.COMM_SELF, keys, prepare)
    parallel = _cable(MPI.COMM_WORLD, keys, prepare)
    assert np.all(np.isfinite(serial))
    assert np.allclose(parallel, serial, rtol=0, atol=1e-8), parallel - serial

    def extremes(comm):
        stretch = _coupled(_mef(g_sac_1_s=5.0), comm=comm).coupling.feedback.stretch
        local = np.concatenate([np.max(stretch, axis=0), -np.min(stretch, axis=0)])
        out = np.empty_like(local)
        comm.Allreduce(local, out, op=MPI.MAX)
        return out
    assert np.allclose(extremes(MPI.COMM_WORLD), extremes(MPI.COMM_SELF), rtol=0, atol=1e-8)


def test_the_warm_up_is_shared_with_and_without_the_feedback():
    """The warm-up (EP alone, reference configuration: the feedback exactly inert) is stored
    under one key whatever ep.mef says, the key it had before MEF existed."""
    from parallel_gut import warmup
    off = config.load("mesentery", [])
    on = config.load("mesentery", _mef(deformed_conduction=True))
    assert warmup._warmup_key(on) == warmup._warmup_key(off)
    assert "mef" not in warmup._warmup_key(off)["ep"]
    assert warmup._warmup_key(off)["ep"] == {k: v for k, v in config.to_dict(off.ep).items()
                                             if k != "mef"}
