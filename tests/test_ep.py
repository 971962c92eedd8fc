"""Electrophysiology: spatial and temporal convergence, rank independence, slow waves."""
import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import config
from parallel_gut import mesh
from parallel_gut.verification import ep as verification
from parallel_gut.ep import Electrophysiology, make_integrator
from parallel_gut.io.probes import PointProbes


def test_spatial_rate_p1_manufactured_solution():
    """Backward Euler is exact in time for the linear-in-time manufactured solution, so the
    error is spatial: P1 gives L2 rate 2 (>= 1.9 between the two finest meshes)."""
    results = [verification.ep_manufactured_error(n, MPI.COMM_SELF) for n in (4, 8, 16)]
    h = [r["h"] for r in results]
    for field in range(4):
        rates = verification.rates(h, [r["errors"][field] for r in results])
        assert rates[-1] >= 1.9, (field, rates)


ORDERS = {"beuler": 1, "cn": 2, "arkimex": 2, "strang": 2}


def test_temporal_rates_match_scheme_orders():
    dts = [0.04, 0.02, 0.01]
    errors = verification.ep_temporal_errors(list(ORDERS), dts, MPI.COMM_SELF)
    for scheme, order in ORDERS.items():
        rate = verification.rates(dts, errors[scheme])[-1]
        assert abs(rate - order) <= 0.15, (scheme, rate, errors[scheme])


def _cable_run(comm, scheme, end=6.0):
    cfg = config.load("ep-cable", [f"ep.scheme={'strang' if scheme == 'strang' else 'ts'}",
                                   "ep.adaptive=false", "ep.dt_s=0.05",
                                   "geometry.slab.cells_along=40"])
    domain = mesh.build(cfg.geometry, comm)
    ep = Electrophysiology(domain, cfg.ep)
    integrator = make_integrator(ep)
    integrator.advance(end)
    integrator.sync()
    ep.update_outputs()
    points = np.array([[s, 0.2, 0.2] for s in (0.5, 2.5, 5.0, 7.5, 9.5)])
    values = PointProbes(domain.mesh, points, list("abcde")).evaluate(ep.smc_potential)[:, 0]
    act = integrator.activation.times
    local = np.array([np.nanmin(act), np.nanmax(act), ep.l2_norm_nodal(ep.owned(integrator.x)[:, 0])])
    glob = np.array([comm.allreduce(local[0], op=MPI.MIN), comm.allreduce(local[1], op=MPI.MAX),
                     local[2]])
    return values, glob


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("scheme", ["arkimex", "strang"])
def test_one_and_two_ranks_agree(scheme):
    serial_values, serial_glob = _cable_run(MPI.COMM_SELF, scheme)
    values, glob = _cable_run(MPI.COMM_WORLD, scheme)
    assert np.all(np.isfinite(values))
    assert np.allclose(values, serial_values, rtol=0, atol=1e-8)
    assert np.allclose(glob, serial_glob, rtol=1e-8, atol=1e-8)


@pytest.mark.slow
def test_slow_wave_frequency_falls_along_the_tube(tmp_path):
    """epsilon_i falls with s, so the ICC oscillates more slowly distally; the slow waves
    on a healthy tube have a period that grows along s, within the 4-7 cycles/min of gut
    slow waves."""
    from parallel_gut import simulation
    cfg = config.load("ep-tube", ["geometry.tube.mesh_size_cm=0.5",
                                  "geometry.tube.contact_mesh_size_cm=0.5",
                                  "time.end_time_s=70", "output.lumen_probes=6",
                                  "output.fields=false"])
    summary = simulation.run_scene(cfg, tmp_path / "tube", MPI.COMM_SELF)
    probes = summary["results"]["probes"]
    s = np.array([p["s_cm"] for p in probes])
    period = np.array([p["period_s"] for p in probes])
    assert np.all(np.diff(s) > 0) and np.all(np.isfinite(period))
    assert np.all(np.diff(period) >= -1e-3), period        # non-decreasing along s
    assert period[-1] > 1.1 * period[0], period             # and clearly slower distally
    assert np.all((60 / period > 3.5) & (60 / period < 7.5)), 60 / period
    first = np.array([p["first_activation_s"] for p in probes])
    assert np.all(np.diff(first) > 0), first                # waves travel distally


def test_low_diffusivity_zone_delays_activation():
    """A strangulation zone (D x 0.1) slows conduction: activation beyond it is later
    than on the healthy cable, and unchanged before the zone's influence."""
    def activation(zones, factor):
        cfg = config.load("ep-cable", ["geometry.slab.cells_along=50", "ep.dt_s=0.05",
                                       "ep.adaptive=false", "ep.scheme=strang"])
        cfg.geometry.zones = zones
        cfg.ep.diffusivity_factor["strangulation"] = factor
        domain = mesh.build(cfg.geometry, MPI.COMM_SELF)
        ep = Electrophysiology(domain, cfg.ep)
        integ = make_integrator(ep)
        integ.advance(12.0)
        x = ep.V.tabulate_dof_coordinates()[: ep.n_owned, 0]
        return x, integ.activation.times
    zone = [config.Zone("strangulation", 4.0, 6.0)]
    x, healthy = activation([], 1.0)
    _, strangulated = activation(zone, 0.1)
    beyond = x > 6.5
    assert np.all(np.isfinite(strangulated))
    assert np.mean(strangulated[beyond] - healthy[beyond]) > 0.05


SHORT_CABLE = ["geometry.slab.length_cm=4", "geometry.slab.cells_across=1"]
SHORT_PROBES = [1.4, 2.4, 3.4]   # on the node planes of h = 0.2, 0.1, 0.05


def test_activation_times_second_order_against_independent_reference():
    """h and dt halved together (dt = h s/cm), the default scheme and stimulus: the largest
    activation-time error at the probes of a 4 cm cable against the independent 1D
    finite-volume reference (scipy BDF, verification.ep_reference) falls at order >= 1.8.
    The hard nodal switch of the stimulus ('nodal') was first order here (1.07)."""
    result = verification.cable_activation_errors(
        MPI.COMM_SELF, [0.2, 0.1, 0.05], 6.0, SHORT_PROBES, overrides=SHORT_CABLE,
        reference_cells=800)
    errors = [level["max_rel_error"] for level in result["levels"]]
    assert result["reference_error_estimate_s"] < 0.05 * np.max(np.abs(
        result["levels"][-1]["error_s"])), result
    assert result["orders"][-1] >= 1.8, (errors, result["orders"])
    assert errors[1] < 0.01, errors        # h = 0.1 cm, dt = 0.1 s: within 1 %


def test_reference_cable_converges_at_second_order():
    """The 1D reference itself: activation times change by a quarter when its cells halve."""
    from parallel_gut.verification.ep_reference import cable_activation_reference
    cfg = config.load("ep-cable", SHORT_CABLE)
    t = [cable_activation_reference(cfg.ep, 4.0, SHORT_PROBES, 6.0, cells=n)
         for n in (100, 200, 400)]
    ratio = np.max(np.abs(t[1] - t[0])) / np.max(np.abs(t[2] - t[1]))
    assert 3.2 < ratio < 4.8, (ratio, t)


def test_integrated_stimulus_has_the_exact_region_volume():
    """Sum_i w_i int phi_i = |{s < s_extent}| on a mesh whose cells the level s_extent cuts
    (s_extent = 1.03 cm, h = 0.1 cm); the nodal switch misses it by a fraction of a cell."""
    import ufl
    from dolfinx import fem
    import dolfinx.fem.petsc  # noqa: F401
    from parallel_gut import compat
    def volume(discretisation):
        cfg = config.load("ep-cable", ["ep.stimulus.s_extent_cm=1.03",
                                       f"ep.stimulus.discretisation={discretisation}"])
        domain = mesh.build(cfg.geometry, MPI.COMM_SELF)
        ep = Electrophysiology(domain, cfg.ep)
        scalar = compat.function_space(domain.mesh, "Lagrange", 1)
        hat = fem.petsc.assemble_vector(fem.form(ufl.TestFunction(scalar) * ufl.dx))
        return float(np.sum(ep.stimulus_weight * hat.array[: ep.n_owned]))
    exact = 1.03 * 0.4 * 0.4
    assert abs(volume("integrated") - exact) < 1e-12 * exact
    assert abs(volume("nodal") - exact) > 0.01 * exact


@pytest.mark.mpi(min_size=2)
def test_integrated_stimulus_one_and_two_ranks_agree():
    """The cut-cell stimulus weights (s_extent inside cells) and the activation times they
    give agree between one rank and all ranks to 1e-8."""
    overrides = ["ep.stimulus.s_extent_cm=1.13", "ep.scheme=strang"]
    serial = verification.cable_activation_run(MPI.COMM_SELF, 0.1, 0.1, 6.0, [1.0, 2.0, 4.0],
                                               overrides)
    parallel = verification.cable_activation_run(MPI.COMM_WORLD, 0.1, 0.1, 6.0,
                                                 [1.0, 2.0, 4.0], overrides)
    assert np.all(np.isfinite(serial))
    assert np.allclose(parallel, serial, rtol=0, atol=1e-8), (parallel - serial)


def test_the_splitting_diffuses_the_potentials_and_leaves_the_recovery_variables():
    """The Strang step's diffusion carries only the two potentials. With the reaction
    switched off, one step must be a Crank-Nicolson step of M x' + K x = 0 for u_s and u_i
    (solved here independently with scipy on the scalar P1 matrices, D_s and D_i apart)
    and leave v_s, v_i exactly as they were."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    cfg = config.load("ep-cable", ["geometry.slab.cells_along=20", "ep.dt_s=0.05"])
    ep = Electrophysiology(mesh.build(cfg.geometry, MPI.COMM_SELF), cfg.ep)
    ep.reaction = lambda t, U: np.zeros_like(U)
    rng = np.random.default_rng(1)
    U0 = rng.uniform(-0.2, 1.0, (ep.n_owned, 4))
    ep.set_state(U0)
    integrator = make_integrator(ep)
    integrator.advance(cfg.ep.dt_s)
    U1 = ep.owned(integrator.x)
    assert np.array_equal(U1[:, [1, 3]], U0[:, [1, 3]])

    def scipy_matrix(A):
        indptr, indices, values = A.getValuesCSR()
        return sp.csr_matrix((values, indices, indptr), shape=A.getSize())
    M = scipy_matrix(ep.M0)
    stiffness = scipy_matrix(ep.K)[0::4, 0::4] / cfg.ep.smc.diffusivity_cm2_s  # zone factor
    half = 0.5 * cfg.ep.dt_s
    for field, D in ((0, cfg.ep.smc.diffusivity_cm2_s), (2, cfg.ep.icc.diffusivity_cm2_s)):
        K = D * stiffness
        expected = spla.spsolve((M + half * K).tocsc(), (M - half * K) @ U0[:, field])
        assert np.max(np.abs(expected - U0[:, field])) > 1e-4   # it diffused
        assert np.allclose(U1[:, field], expected, rtol=0, atol=1e-9), field
