"""The coupled scenes, short and coarse: each test asserts physics, not that a run finished.

All runs share one coarse mesh and a 20 s EP warm-up (stored once and reused, which is
itself checked), then a few seconds of staggered EP -> mechanics -> contact."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mpi4py import MPI

from conftest import read_probes
from parallel_gut import config
from parallel_gut import simulation

pytestmark = pytest.mark.slow     # every test here solves a scene: not in the quick tier

COARSE = ["geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35",
          "output.fields=false", "output.lumen_probes=8", "coupling.mechanics_every=10",
          "mechanics.newton_rtol=1e-9"]   # runs compared to 1e-9: Newton below it
WINDOW = ["warmup.duration_s=20", "time.end_time_s=24", "time.output_interval_s=1.0"]


def _run_coarse(scene, out, extra=(), comm=MPI.COMM_SELF, restart=None):
    """``scene`` in-process on the shared coarse mesh and window (``extra``: more --set)."""
    cfg = config.load(scene, COARSE + WINDOW + list(extra))
    return simulation.run_scene(cfg, out, comm, restart=restart)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("scenes")
    return {name: (_run_coarse(name, base / name), base / name)
            for name in ("mesentery", "unconfined", "adhesion")}


def _facing_distance(folder):
    """Distance between the facing-wall probes facing_A, facing_B (current positions)."""
    header = open(f"{folder}/probes.csv").readline().strip().split(",")
    rows = read_probes(folder)
    summary = json.loads(open(f"{folder}/summary.json").read())
    x = {p["name"]: np.array(p["point_cm"]) for p in summary["results"]["probes"]}
    pos = {n: x[n] + rows[:, [header.index(f"{n}.u_{c}") for c in "xyz"]]
           for n in ("facing_A", "facing_B")}
    return np.linalg.norm(pos["facing_B"] - pos["facing_A"], axis=1)


def test_traces_resolve_every_ep_step_and_agree_with_the_outputs(runs):
    """traces.csv: a row after every EP step; u and pressure exactly at the coupling times
    (every mechanics_every EP steps); at the output times the same numbers as probes.csv."""
    summary, folder = runs["mesentery"]
    cfg = summary["config"]
    header = open(f"{folder}/traces.csv").readline().strip().split(",")
    assert header == open(f"{folder}/probes.csv").readline().strip().split(",")
    traces = np.loadtxt(f"{folder}/traces.csv", delimiter=",", skiprows=1, ndmin=2)
    outputs = read_probes(folder)
    dt = cfg["ep"]["dt_s"]
    assert np.allclose(np.diff(traces[:, 0]), dt, atol=1e-9)
    mech = [j for j, c in enumerate(header) if c.endswith((".u_x", ".pressure"))]
    solved = np.all(np.isfinite(traces[:, mech]), axis=1)
    steps = np.round((traces[:, 0] - outputs[0, 0]) / dt).astype(int)
    assert np.array_equal(solved, steps % cfg["coupling"]["mechanics_every"] == 0)
    for row in outputs[1:]:
        match = traces[np.abs(traces[:, 0] - row[0]) < 1e-9]
        assert len(match) == 1 and np.array_equal(match[0, 1:], row[1:])


def test_peaks_are_taken_at_every_mechanics_solve(tmp_path, monkeypatch):
    """With the mechanics solved every 0.2 s and outputs every 2 s, the reported peaks (|u|,
    contact pressure and force, smallest gap) are the extremes over every solve, not over
    the outputs: a contact event lasts a few seconds, so output-grid peaks would depend on
    where the grid falls. (Fails on the output-grid peaks of earlier versions.)"""
    from parallel_gut.mechanics import Mechanics
    solves = []
    plain = Mechanics.solve

    def logged(self, *args, **kwargs):
        report = plain(self, *args, **kwargs)
        st = self.contact.stats()
        solves.append((self.max_displacement(), st["max_pressure_kPa"],
                       0.5 * sum(st["contact_force_norm"]),   # both sides' mean
                       st["smallest_gap_cm"]))
        return report
    monkeypatch.setattr(Mechanics, "solve", logged)
    summary = _run_coarse("mesentery", tmp_path / "run", ["coupling.mechanics_every=2",
                                                           "time.output_interval_s=2.0"])
    res = summary["results"]
    u, p, force, gap = (np.array([np.nan if v is None else v for v in col])
                        for col in zip(*solves))
    assert len(solves) > 2 * len(res["mechanics"]["history"])  # most solves between outputs
    assert res["peak_displacement_cm"] == pytest.approx(u.max(), rel=1e-12)
    assert res["peak_contact_pressure_kPa"] == pytest.approx(p.max(), rel=1e-12)
    assert res["peak_contact_force_kPa_cm2"] == pytest.approx(force.max(), rel=1e-12)
    assert res["smallest_gap_cm"] == pytest.approx(np.nanmin(gap), rel=1e-12)
    # here the peak falls between outputs (this short window has no pressed contact points)
    assert u.max() > max(h["max_displacement_cm"] for h in res["mechanics"]["history"])


def test_adhesion_keeps_the_walls_closer_in_the_band(runs):
    """The adhesion springs hold the band: the facing walls there move apart less than in
    the healthy tube (paper: the surfaces stay in contact)."""
    healthy = _facing_distance(runs["mesentery"][1])
    adhesion = _facing_distance(runs["adhesion"][1])
    assert healthy[0] == pytest.approx(adhesion[0], abs=1e-12)     # same rest geometry
    assert np.max(adhesion) < np.max(healthy)
    assert np.ptp(adhesion) < 0.75 * np.ptp(healthy)     # the range, as results reports it


def test_no_interpenetration_beyond_tolerance(runs):
    for name, (summary, _) in runs.items():
        history = summary["results"]["mechanics"]["history"]
        d_tol = summary["config"]["contact"]["d_tol_cm"]
        # the penalty lets the gap fall below d_tol, but the walls never cross
        assert max(h["max_penetration_cm"] for h in history) <= 0.25 * d_tol, name
        assert summary["results"]["contact"]["paired_points"] > 0


def test_robin_springs_reduce_peak_displacement(runs):
    confined = runs["mesentery"][0]["results"]["peak_displacement_cm"]
    free = runs["unconfined"][0]["results"]["peak_displacement_cm"]
    assert 0 < confined < 0.9 * free


def test_warmup_is_stored_and_reused(runs, tmp_path):
    summary, folder = runs["mesentery"]
    again = _run_coarse("mesentery", tmp_path / "again", ["time.end_time_s=21"])
    assert again["warmup"]["reused"] and again["warmup"]["folder"] == summary["warmup"]["folder"]
    # the same state at the start of the window: identical probe rows at t = 20 s
    assert np.array_equal(read_probes(tmp_path / "again")[0], read_probes(folder)[0])


def test_hernia_severe_delays_activation_in_and_past_the_zone(tmp_path):
    """Same zones; severe also slows conduction (D x 0.1 / x 0.5). After a 60 s EP warm-up
    the slow waves are entrained and travel distally: the same wave needs longer to reach
    the strangulation zone (6-8.5 cm) and the tract past it, and no longer upstream.
    EP only, which is what differs between the two scenes."""
    from parallel_gut.post.analysis import upward_crossings, wave_delay
    extra = ["scene.physics=['ep']", "warmup.duration_s=60", "time.end_time_s=78",
             "output.lumen_probes=0", "output.fields=false", "time.output_interval_s=0.1",
             "geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35"]
    s_points = (1.0, 3.0, 7.5, 9.5, 11.0)
    delays = {}
    for scene in ("hernia-moderate", "hernia-severe"):
        cfg = config.load(scene, extra)
        cfg.output.probes = [config.Probe(name=f"p{s}", s_cm=s) for s in s_points]
        simulation.run_scene(cfg, tmp_path / scene, MPI.COMM_SELF)
        rows = read_probes(tmp_path / scene)
        crossings = [upward_crossings(rows[:, 0], rows[:, 1 + i], cfg.ep.activation_threshold)
                     for i in range(len(s_points))]
        delays[scene] = np.array([wave_delay(crossings[1], c) for c in crossings[2:]]
                                 + [wave_delay(crossings[0], crossings[1])])
    extra_delay = delays["hernia-severe"] - delays["hernia-moderate"]
    inside, past, beyond, upstream = extra_delay
    assert np.all(np.isfinite(extra_delay)), delays
    assert abs(upstream) < 0.1, delays
    assert inside > 0.5 and past > inside and beyond > 0.5, delays


def test_restart_equals_continuous(tmp_path):
    extra = ["time.end_time_s=23", "checkpoint.interval_s=1.0"]
    continuous = _run_coarse("mesentery", tmp_path / "full", extra)
    # restart from the checkpoint the continuous run wrote at t = 21 s: a shorter run
    part = _run_coarse("mesentery", tmp_path / "part", ["time.end_time_s=21"])
    assert part["time_window_s"][1] == 21.0
    resumed = _run_coarse("mesentery", tmp_path / "resumed", extra,
                          restart=str(tmp_path / "part" / "checkpoint"))
    a = np.loadtxt(tmp_path / "full" / "probes.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "resumed" / "probes.csv", delimiter=",", skiprows=1)
    assert np.allclose(b[:, 0], a[-len(b):, 0])
    # equal to the Newton tolerance: the lagged preconditioner (and the Eisenstat-Walker
    # Krylov tolerances) start afresh after a restart, so the iterates differ within it
    assert np.max(np.abs(b[:, 1:] - a[-len(b):, 1:])) <= 1e-9 * np.max(np.abs(a[:, 1:]))
    assert resumed["results"]["peak_displacement_cm"] <= continuous["results"]["peak_displacement_cm"] + 1e-10


def test_default_window_covers_two_proximal_cycles_and_reaches_limb_b(tmp_path):
    """The default scene's own mesh, warm-up and window are physiological: the window lasts
    at least two periods of the proximal pacemaker, and the slow wave reaches limb B (a
    probe at s > 15 cm activates in it). EP alone, which is the coupled run's EP (the
    mechanics does not feed back on it)."""
    cfg = config.load("mesentery", ['scene.physics=["ep"]', "output.fields=false"])
    summary = simulation.run_scene(cfg, tmp_path / "ep", MPI.COMM_SELF)
    t0, t1 = summary["time_window_s"]
    along = sorted((p for p in summary["results"]["probes"] if p["name"].startswith("s")),
                   key=lambda p: p["s_cm"])
    proximal = along[0]
    assert proximal["period_s"] is not None and 5.0 < proximal["period_s"] < 20.0
    assert t1 - t0 >= 2.0 * proximal["period_s"]
    reached = [p["s_cm"] for p in along if p["s_cm"] > 15.0
               and p["first_activation_s"] is not None and np.isfinite(p["first_activation_s"])]
    assert reached, [(p["s_cm"], p["first_activation_s"]) for p in along]


@pytest.mark.mpi(min_size=2)
def test_coupled_one_and_two_ranks_agree(mpi_tmp_path):
    comm = MPI.COMM_WORLD
    base = mpi_tmp_path
    extra = ["time.end_time_s=22", "warmup.reuse=false"]
    serial = _run_coarse("mesentery", f"{base}/serial{comm.rank}", extra, comm=MPI.COMM_SELF)
    parallel = _run_coarse("mesentery", f"{base}/parallel", extra, comm=comm)
    a = [h["max_displacement_cm"] for h in serial["results"]["mechanics"]["history"]]
    b = [h["max_displacement_cm"] for h in parallel["results"]["mechanics"]["history"]]
    assert np.allclose(a, b, rtol=1e-8, atol=1e-9)
    pa = [p["first_activation_s"] for p in serial["results"]["probes"]]
    pb = [p["first_activation_s"] for p in parallel["results"]["probes"]]
    assert np.allclose(pa, pb, rtol=1e-8, atol=1e-8, equal_nan=True)
