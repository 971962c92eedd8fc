"""Numerical robustness (issue 12): non-finite states stop a run cleanly (exit 3, a message
naming field, step and time, a finite checkpoint of the last good state, no NaN in the
outputs); the explicit EP reaction sub-steps where one RK4 step would be unstable; model
violations (interpenetration, volume loss) are flagged, not silent."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import ROOT
from parallel_gut.guards import nonfinite_arrays

FIELDS = ("smc_potential", "smc_recovery", "icc_potential", "icc_recovery")
CABLE = ["ep-cable", "--set", "output.fields=false"]
# the window these tests were written for: the first coupled second after a 100 s warm-up
SHORT_MESENTERY = ["mesentery", "--set", "output.fields=false", "--set", "warmup.duration_s=100",
                   "--set", "time.end_time_s=101", "--set", "mechanics.newton_rtol=1e-9"]


def _run_script(script: str, args, cwd, ranks: int = 1, timeout: int = 600):
    """``python SCRIPT ARGS`` (a CLI run with a monkeypatch in front), as conftest.run_cli."""
    path = cwd / "driver.py"
    path.write_text(textwrap.dedent(script))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT))
    for key in list(env):
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")):
            env.pop(key)
    cmd = [sys.executable, str(path), *args]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


# A reaction that turns non-finite after t = 1 s (on one rank only, if RANK is set)
NAN_REACTION = """
    import sys
    import numpy as np
    from mpi4py import MPI
    from parallel_gut.ep.model import Electrophysiology
    RANK = {rank}
    original = Electrophysiology.reaction
    def reaction(self, t, U):
        R = original(self, t, U)
        if t > 1.0 + 1e-9 and len(R) and RANK in (None, MPI.COMM_WORLD.rank):
            R[0, 2] = np.nan
        return R
    Electrophysiology.reaction = reaction
    from parallel_gut.cli import main
    sys.exit(main(sys.argv[1:]))
"""

# A step that leaves an Inf in the SMC recovery at t >= 1 s, past the reaction's own check
INF_AFTER_STEP = """
    import sys
    import numpy as np
    from parallel_gut.ep.integrators import StrangIntegrator
    original = StrangIntegrator.step
    def step(self, dt):
        original(self, dt)
        if self.t >= 1.0 - 1e-9:
            self.x.array[1] = np.inf
    StrangIntegrator.step = step
    from parallel_gut.cli import main
    sys.exit(main(sys.argv[1:]))
"""


def _checkpoint_arrays(folder):
    from mpi4py import MPI
    from parallel_gut.io import checkpoint
    return checkpoint.load(folder, MPI.COMM_SELF)


def _assert_failed_cleanly(result, out, step, quantity, time_s, good_s):
    """Exit 3, one 'failed:' line naming the quantity, step and time; summary.json with
    "failed"; a checkpoint of the last good state that loads with finite arrays; no NaN in
    probes.csv, whose last row is the last good time."""
    assert result.returncode == 3, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("failed:")]
    assert len(lines) == 1, result.stderr
    assert quantity in lines[0] and f"step {step}" in lines[0]
    assert f"t = {time_s:g} s" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    failed = summary["failed"]
    assert failed["step"] == step and failed["quantity"] == quantity
    assert failed["time_s"] == pytest.approx(time_s)
    assert failed["last_good_time_s"] == pytest.approx(good_s)
    assert summary["time_reached_s"] == pytest.approx(good_s)
    arrays, meta = _checkpoint_arrays(out / "checkpoint")
    assert meta["t"] == pytest.approx(good_s)
    assert arrays and nonfinite_arrays(arrays) == []     # NaN only where it means "none"
    assert np.all(np.isfinite(arrays["ep_state"]))
    rows = np.loadtxt(out / "probes.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.all(np.isfinite(rows))
    assert rows[-1, 0] == pytest.approx(good_s)
    assert not out.with_name(out.name + ".partial").exists()
    return summary


@pytest.mark.slow
def test_nan_in_the_reaction_stops_cleanly_and_the_checkpoint_restarts(tmp_path, cli):
    """A reaction that returns NaN from t = 1 s: the reaction's own check refuses the step
    (sub-stepping cannot help), the run ends at the last good output (1.0 s), and the
    checkpoint continues to the same answer as a run that never failed."""
    out = tmp_path / "failed"
    result = _run_script(NAN_REACTION.format(rank=None), [*CABLE, "--out", str(out)], tmp_path)
    summary = _assert_failed_cleanly(result, out, "ep", "smc_potential", 1.05, 1.0)
    assert "cannot be made stable" in summary["failed"]["message"]

    plain = cli(*CABLE, "--out", str(tmp_path / "plain"))
    cont = cli(*CABLE, "--restart", str(out / "checkpoint"), "--out", str(tmp_path / "cont"))
    assert plain.returncode == 0 and cont.returncode == 0, cont.stderr
    a = np.loadtxt(tmp_path / "plain" / "probes.csv", delimiter=",", skiprows=1, ndmin=2)
    b = np.loadtxt(tmp_path / "cont" / "probes.csv", delimiter=",", skiprows=1, ndmin=2)
    a = a[a[:, 0] >= b[0, 0] - 1e-9]
    assert b[0, 0] <= 1.1 + 1e-9 and a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-10)


def test_inf_after_an_ep_step_is_caught_by_the_guard(tmp_path):
    """An Inf that appears after a step (past the integrator's checks) is caught by the
    guard after the EP advance and named (smc_recovery), at the step's time."""
    out = tmp_path / "failed"
    result = _run_script(INF_AFTER_STEP, [*CABLE, "--out", str(out)], tmp_path)
    _assert_failed_cleanly(result, out, "ep", "smc_recovery", 1.0, 0.9)


@pytest.mark.slow
@pytest.mark.serial
def test_nan_on_one_rank_stops_every_rank_cleanly(tmp_path):
    """The NaN appears on rank 1 only: the collective check stops both ranks alike."""
    out = tmp_path / "failed"
    result = _run_script(NAN_REACTION.format(rank=1), [*CABLE, "--out", str(out)], tmp_path,
                         ranks=2, timeout=300)
    assert result.returncode == 3, result.stderr
    assert "MPI_ABORT" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("failed:")]
    assert len(lines) == 1 and "t = 1.05 s" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"]["last_good_time_s"] == pytest.approx(1.0)
    assert (out / "checkpoint" / "meta.json").exists()


@pytest.mark.slow
def test_mechanics_divergence_is_a_clean_numerical_failure(tmp_path, cli):
    """Newton limited to 2 iterations and 2 cut-backs cannot reach the first coupled step:
    MechanicsDivergence (a NumericalFailure) ends the run with exit 3 at t = 101 s, and the
    checkpoint holds the last good state (t = 100 s, the warm-up's end)."""
    out = tmp_path / "failed"
    result = cli(*SHORT_MESENTERY, "--set", "mechanics.increments.max_cutbacks=2",
                 "--out", str(out), "-mech_snes_max_it", "2")
    summary = _assert_failed_cleanly(result, out, "mechanics",
                                     "Newton convergence (DIVERGED_MAX_IT)", 101.0, 100.0)
    assert "no convergence after 2 cut-backs" in summary["failed"]["message"]
    assert summary["results"]["mechanics"]["steps"] == 0      # the failed step is not one


def test_arkimex_fixed_step_beyond_its_explicit_limit_is_refused(tmp_path, cli):
    """ARKIMEX treats the reaction explicitly: a fixed step of 1 s is refused up front with
    the limit named, not run into an overflow."""
    out = tmp_path / "refused"
    result = cli(*CABLE, "--set", "ep.scheme=ts", "--set", "ep.adaptive=false",
                 "--set", "ep.dt_s=1.0", "--out", str(out))
    assert result.returncode == 3, result.stderr
    line = next(l for l in result.stderr.splitlines() if l.startswith("failed:"))
    assert "cannot be stable at the fixed step dt = 1 s" in line and "limit" in line
    assert json.loads((out / "summary.json").read_text())["failed"]["time_s"] == 0.0


# --------------------------------------------------------------------------------------------
# The explicit reaction: sub-stepping
def _first_activation(folder):
    summary = json.loads((folder / "summary.json").read_text())
    return (np.array([p["first_activation_s"] for p in summary["results"]["probes"]]),
            summary["results"]["ep"]["reaction"])


@pytest.mark.slow
def test_reaction_substeps_at_dt_1_and_stays_close_to_dt_0p1(tmp_path, cli):
    """At dt = 1 s one RK4 half-step (0.5 s) is beyond the stability limit (the unguarded
    code overflowed): the reaction is sub-stepped, the run stays finite, and the wave
    arrives where the dt = 0.1 s run has it; at dt = 0.1 nothing is sub-stepped."""
    ref, coarse = tmp_path / "dt0.1", tmp_path / "dt1"
    assert cli(*CABLE, "--out", str(ref)).returncode == 0
    r = cli(*CABLE, "--set", "ep.dt_s=1.0", "--set", "time.output_interval_s=1.0",
            "--out", str(coarse))
    assert r.returncode == 0, r.stderr
    rows = np.loadtxt(coarse / "probes.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.all(np.isfinite(rows)) and np.max(np.abs(rows[:, 1:])) < 1.5
    t_ref, stats_ref = _first_activation(ref)
    t1, stats1 = _first_activation(coarse)
    assert stats_ref["shortened_steps"] == 0 and stats_ref["max_substeps"] == 1
    assert stats1["shortened_steps"] > 0 and stats1["max_substeps"] > 1
    assert 0.1 < stats1["rk4_dt_limit_s"] < 1.0       # one step of 0.5 s is beyond it
    # s >= 3 cm: past the stimulated region, the arrival agrees to a fraction of the step
    np.testing.assert_allclose(t1[1:], t_ref[1:], atol=0.15)
    assert abs(t1[0] - t_ref[0]) < 1.0


def test_jacobian_norm_bound_bounds_the_reaction_jacobian():
    """The closed-form bound used for the stability limit is >= the largest row sum of
    |dR/dU| at every node, and tight (attained) where the extremes are nodal values."""
    from mpi4py import MPI
    from parallel_gut import config, mesh
    from parallel_gut.ep import Electrophysiology
    from parallel_gut.ep.integrators import jacobian_norm_bound
    cfg = config.load("ep-cable")
    ep = Electrophysiology(mesh.build(cfg.geometry, MPI.COMM_SELF), cfg.ep)
    rng = np.random.default_rng(1)
    for scale in (0.1, 1.0, 3.0):
        U = scale * rng.standard_normal((ep.n_owned, 4))
        exact = np.abs(ep.reaction_jacobian(U)).sum(axis=2).max()
        bound = jacobian_norm_bound(ep, U)
        assert exact <= bound * (1 + 1e-12)
        assert bound <= 1.1 * exact


# --------------------------------------------------------------------------------------------
# Model violations
@pytest.mark.slow
def test_interpenetration_is_flagged_and_the_default_is_not(tmp_path, cli):
    """penalty_scale = 0.01 lets the facing walls cross (about 6 % of h at 101 s): exit 0,
    one warning line, results.violations names it; the default scene has no violation."""
    soft, default = tmp_path / "soft", tmp_path / "default"
    r = cli(*SHORT_MESENTERY, "--set", "contact.penalty_scale=0.01", "--out", str(soft))
    assert r.returncode == 0, r.stderr
    warnings = [l for l in r.stdout.splitlines() if l.startswith("warning: model violation")]
    assert len(warnings) == 1 and "interpenetrate" in warnings[0]
    results = json.loads((soft / "summary.json").read_text())["results"]
    kinds = [v["kind"] for v in results["violations"]]
    assert kinds == ["interpenetration"]
    assert results["max_penetration_over_h"] > 0.01
    assert results["smallest_gap_cm"] < 0
    r = cli(*SHORT_MESENTERY, "--out", str(default))
    assert r.returncode == 0 and "warning: model violation" not in r.stdout
    results = json.loads((default / "summary.json").read_text())["results"]
    assert results["violations"] == [] and results["max_penetration_over_h"] <= 0.01


def test_the_stability_sweep_is_centred_on_the_default_scene():
    """``bench stability``'s centre run is the default scene but for its window: the
    configuration it runs differs from ``mesentery``'s only in the warm-up, the end time and
    the field output (a pinned law, solver or element, as the map of issue 12 had, fails
    this), and every swept default is the scene's value."""
    from parallel_gut import config
    from parallel_gut.bench import stability

    def flat(table, prefix=""):
        for key, value in table.items():
            if isinstance(value, dict):
                yield from flat(value, f"{prefix}{key}.")
            else:
                yield f"{prefix}{key}", value

    default_case = next(c for c in stability.plan() if c["sweep"] == "default")
    settings = stability._settings(default_case)
    assert settings == stability.BASE
    scene = dict(flat(config.to_dict(config.load(stability.SCENE, []))))
    swept = dict(flat(config.to_dict(config.load(stability.SCENE, settings))))
    differ = {k for k in scene if scene[k] != swept[k]}
    assert differ <= {"warmup.duration_s", "time.end_time_s", "output.fields"}, differ
    for name, key in stability.KEYS.items():
        assert stability.DEFAULTS[name] == scene[key], name
