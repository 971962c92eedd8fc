"""The SLURM templates (jobs/*.sbatch) on a real scheduler.

A one-node cluster on this machine (tests/slurm/start-cluster.sh: munged, slurmctld and
slurmd as root, MpiDefault=pmix so that ``srun`` starts the OpenMPI ranks) is started for
this module, in its own folder and on free ports, and stopped after it. Where it cannot be
started (not root, no slurm-wlm/munge, a daemon does not come up) the tests skip with the
script's reason. All studies are submitted at once and share the node's CPUs; every job
runs this checkout (cwd = the worktree, ``PY`` = this python) and its environment comes from
the ``SETUP`` hook.

* ``jobs/run-scene.sbatch``: ep-cable on 2 ranks with a 3-minute limit and
  ``--signal=USR1@60``. SLURM signals the tasks 60-90 s before the limit, the run stops
  after its step with a checkpoint and exit status 75, the job requeues itself, and after
  SLURM's requeue delay (120 s, the credential lifetime) its continuation runs from the
  checkpoint into OUT.cont1 to the end. The pieces together equal an uninterrupted 2-rank
  run (mpirun) to 1e-9 relative: every probe row, the probes' first activation times. The
  first stretch is paced by the checkpoint test hook (a sleep in every checkpoint write,
  io/checkpoint.py; a checkpoint every simulated second), which SETUP switches on only
  while no requeue is counted: so the signal comes inside it whatever the machine's load,
  and the continuation, at full speed, ends long before its own signal.
* ``jobs/strong-scaling.sbatch``: ep-tube (with a 4 s warm-up) on 1 and 2 ranks. The prepare
  job makes the mesh (into the mesh folder that SETUP sets) and the warm-up before either
  run starts; both runs read them; the collect job (own time limit, not TIME) writes the
  study of both runs.
* ``jobs/sweep.sbatch``: three lines, the third a configuration error. The tasks reuse the
  prepare job's warm-up; the report job runs although a task failed (afterany), its page
  has the two tasks that finished, it names the missing one and the job fails.
* A strong study whose prepare job fails: its runs are cancelled, not left pending, and the
  collect job runs, names both runs missing and fails.
"""
from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, read_probes, read_summary

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1500)]

SCRIPTS = ROOT / "tests" / "slurm"
#: the requeued scene: 200 EP steps; outputs every 0.5 s, a checkpoint every second
SCENE_ARGS = ["ep-cable", "--set", "time.end_time_s=20", "--set", "time.output_interval_s=0.5",
              "--set", "checkpoint.interval_s=1", "--set", "output.fields=false"]
#: the checkpoint hook's sleep per write stage (4 stages per checkpoint): the first stretch
#: would take over 200 s, so SLURM's signal (90-120 s after the start) always comes in it
PACE_S = "2.5"
STRONG_ARGS = ["ep-tube", "--set", "warmup.duration_s=4", "--set", "time.end_time_s=6",
               "--set", "time.output_interval_s=1", "--set", "output.fields=false"]
SWEEP_ARGS = ["ep-cable", "--set", "warmup.duration_s=2", "--set", "time.end_time_s=5",
              "--set", "output.fields=false"]
SWEEP_LINES = "# output grids\n--set time.output_interval_s=0.5\n\n" \
              "--set time.output_interval_s=1 --set time.end_time_s=4\n" \
              "--set time.end_time_s=-1\n"
WAIT_S = 1200       # for the whole queue to drain


def _free_port_pair() -> int:
    """A port P with P and P + 1 free (slurmctld, slurmd)."""
    for _ in range(100):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", port))
                b.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue
    raise RuntimeError("no two free consecutive ports")


def _clean_env(**extra) -> dict:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               **extra)
    for key in list(env):   # this session's MPI and SLURM context must not reach the jobs
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_", "SLURM_",
                           "SBATCH_", "SRUN_", "PARALLEL_GUT_")):
            env.pop(key)
    env.update(extra)
    return env


def _job(env, job_id) -> list[dict]:
    """scontrol's records of a job (one per array task) as {key: value}."""
    out = subprocess.run(["scontrol", "show", "job", "-o", str(job_id)], env=env,
                         capture_output=True, text=True, timeout=30, check=True).stdout
    return [dict(re.findall(r"(\S+?)=(\S*)", line)) for line in out.splitlines() if line]


def _first_activations(folder) -> np.ndarray:
    return np.array([p["first_activation_s"] for p in read_summary(folder)["results"]["probes"]],
                    dtype=float)


# --------------------------------------------------------------------------------------------
# The cluster and the studies on it
@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    from mpi4py import MPI
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("starts its own cluster and mpirun: run from the serial session")
    base = tmp_path_factory.mktemp("slurm")
    state = base / "cluster"
    control = _clean_env(PARALLEL_GUT_SLURM_DIR=str(state),
                         PARALLEL_GUT_SLURM_PORT=str(_free_port_pair()))
    start = subprocess.run(["bash", str(SCRIPTS / "start-cluster.sh")], env=control,
                           capture_output=True, text=True, timeout=180)
    try:
        if start.returncode == 3:
            pytest.skip((start.stderr.strip() or "start-cluster.sh: exit 3").splitlines()[-1])
        assert start.returncode == 0, start.stdout + start.stderr
        yield base, dict(control, SLURM_CONF=str(state / "slurm.conf"))
    finally:
        subprocess.run(["bash", str(SCRIPTS / "stop-cluster.sh")], env=control,
                       capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def studies(cluster):
    """Submit the four studies at once, run the uninterrupted reference meanwhile, and wait
    for the queue to drain. Returns {name: info}."""
    base, env = cluster
    env = dict(env, PY=sys.executable)
    site = base / "site-env.sh"       # what a site's SETUP file would do: the mesh cache
    site.write_text(f"export PARALLEL_GUT_MESH_DIR={base / 'meshes'}\n")
    logs = base / "logs"
    logs.mkdir()
    output = f"--output={logs}/slurm-%x-%j.out"
    started = time.monotonic()

    def submit(cmd, **knobs):
        proc = subprocess.run(cmd, cwd=ROOT, env=dict(env, **knobs), capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout

    scene_out = base / "scene" / "run"
    scene_out.parent.mkdir()
    # The first stretch runs through tests/fault_launcher.py, which slows every checkpoint
    # write (PACE_S at each stage) so that the time limit's signal lands inside it.
    paced = base / "paced-python"
    paced.write_text(f'#!/bin/sh\n[ "$1" = -m ] && shift 2\nexec {sys.executable} '
                     f'{ROOT / "tests" / "fault_launcher.py"} --delay {PACE_S} -- "$@"\n')
    paced.chmod(0o755)
    setup = (f'echo "stretch ${{SLURM_RESTART_COUNT:-0}}" >> "$OUT.setup"; '
             f'[ -e "$OUT.requeues" ] || export PY={paced}')
    scene_job = submit(["sbatch", "--parsable", "--ntasks=2", "--time=3", "--signal=USR1@60",
                        output, "jobs/run-scene.sbatch", *SCENE_ARGS],
                       OUT=str(scene_out), SETUP=setup).strip()
    strong = base / "strong"
    submit(["bash", "jobs/strong-scaling.sbatch", *STRONG_ARGS], OUT=str(strong), RANKS="1 2",
           TIME="00:05:00", SETUP=f". {site}", SBATCH_ARGS=output)
    sweep = base / "sweep"
    params = base / "params.txt"
    params.write_text(SWEEP_LINES)
    submit(["bash", "jobs/sweep.sbatch", *SWEEP_ARGS], OUT=str(sweep), PARAMS=str(params),
           NTASKS="1", SETUP=f". {site}", SBATCH_ARGS=output)
    failed = base / "failed"
    submit(["bash", "jobs/strong-scaling.sbatch", "ep-cable", "--set", "time.end_time_s=-1"],
           OUT=str(failed), RANKS="1 2", SETUP=f". {site}", SBATCH_ARGS=output)

    whole = base / "whole"            # the uninterrupted run, meanwhile, outside SLURM
    reference = subprocess.run(["mpirun", "-n", "2", sys.executable, "-m", "parallel_gut",
                                *SCENE_ARGS, "--out", str(whole)], cwd=ROOT,
                               env=dict(env, SCOTCH_PTHREAD_NUMBER="1"),   # as the template
                               capture_output=True, text=True, timeout=900)
    assert reference.returncode == 0, reference.stderr[-3000:]

    deadline = time.monotonic() + WAIT_S
    while subprocess.run(["squeue", "-h", "-o", "%i"], env=env, capture_output=True,
                         text=True, timeout=30).stdout.strip():
        assert time.monotonic() < deadline, "the queue did not drain in time"
        time.sleep(5)
    print(f"\nSLURM studies: {time.monotonic() - started:.0f} s from the first submission"
          " to the empty queue")
    return {"env": env, "logs": logs, "scene": (scene_job, scene_out), "whole": whole,
            "strong": strong, "sweep": sweep, "params": params, "failed": failed,
            "meshes": base / "meshes"}


def _record(folder: Path, name: str) -> dict:
    """The submission's record of a study: {role: job id}."""
    lines = (folder / name).read_text().splitlines()
    return dict(line.split() for line in lines if not line.startswith("#"))


def _log(studies, name, job_id) -> str:
    return (studies["logs"] / f"slurm-{name}-{job_id}.out").read_text()


# --------------------------------------------------------------------------------------------
def test_run_scene_requeues_and_its_continuation_equals_the_uninterrupted_run(studies):
    env = studies["env"]
    job_id, out = studies["scene"]
    record, = _job(env, job_id)
    assert record["JobState"] == "COMPLETED" and record["ExitCode"] == "0:0", record
    n = int(Path(f"{out}.requeues").read_text())
    assert 1 <= n == int(record["Restarts"]), (n, record["Restarts"])
    # SETUP ran in every stretch (SLURM counts the restarts)
    assert Path(f"{out}.setup").read_text().split("\n")[:-1] == [
        f"stretch {k}" for k in range(n + 1)]
    pieces = [out] + [Path(f"{out}.cont{k}") for k in range(1, n + 1)]
    for piece in pieces[:-1]:
        summary = read_summary(piece)
        assert summary["interrupted"] is True and summary["signal"] == "SIGUSR1"
        assert summary["ranks"] == 2
    last = read_summary(pieces[-1])
    assert last["interrupted"] is False and last["time_reached_s"] == pytest.approx(20)
    assert last["restart"] == str(pieces[-2] / "checkpoint")
    log = _log(studies, "parallel_gut", job_id)
    assert "run-scene: interrupted; requeueing job" in log

    whole = read_probes(studies["whole"])
    scale = float(np.max(np.abs(whole[:, 1:])))
    seen, worst = set(), 0.0
    for piece in pieces:
        rows = read_probes(piece)
        for row in rows:
            match = np.flatnonzero(np.isclose(whole[:, 0], row[0], rtol=0, atol=1e-9))
            assert len(match) == 1, f"{piece}: output at t = {row[0]} off the grid"
            worst = max(worst, float(np.max(np.abs(row[1:] - whole[match[0], 1:]))) / scale)
            seen.add(int(match[0]))
    assert seen == set(range(len(whole)))
    assert worst <= 1e-9
    a, b = _first_activations(studies["whole"]), _first_activations(pieces[-1])
    assert np.all(np.isfinite(a))
    activation = float(np.max(np.abs(a - b) / np.abs(a)))
    assert activation <= 1e-9
    print(f"\nrun-scene: {n} requeue(s); stopped at t = "
          f"{[read_summary(p)['time_reached_s'] for p in pieces[:-1]]} s; largest probe difference "
          f"{worst:.2e} of the largest value, first activation times {activation:.2e} relative")


def test_strong_scaling_prepares_once_then_runs_and_collects(studies):
    env, strong = studies["env"], studies["strong"]
    jobs = _record(strong, "strong-scaling.jobs")
    info = {role: _job(env, job)[0] for role, job in jobs.items()}
    for role, record in info.items():
        assert record["JobState"] == "COMPLETED" and record["ExitCode"] == "0:0", (role, record)
    # TIME is the runs' and the prepare job's limit; the collect job keeps its own
    assert [info[r]["TimeLimit"] for r in ("prepare", "n1", "n2", "collect")] == [
        "00:05:00", "00:05:00", "00:05:00", "00:10:00"]
    assert info["n1"]["Dependency"] == info["n2"]["Dependency"] == "(null)"   # met
    prepared = read_summary(strong / "prepare")
    assert prepared["warmup"]["reused"] is False and prepared["ranks"] == 2
    meshes = list(studies["meshes"].glob("u-tube-*"))        # where SETUP put the cache
    assert len(meshes) == 1 and (meshes[0] / "mesh.xdmf").is_file()
    end_of_prepare = info["prepare"]["EndTime"]
    for n in (1, 2):
        summary = read_summary(strong / f"n{n}")
        assert summary["ranks"] == n
        assert summary["warmup"] == {"reused": True, "folder": prepared["warmup"]["folder"]}
        assert summary["provenance"]["mesh_key"] == meshes[0].name
        assert info[f"n{n}"]["StartTime"] >= end_of_prepare
    study = json.loads((strong / "strong-scaling.json").read_text())
    assert [r["ranks"] for r in study["runs"]] == [1, 2]
    assert study["runs"][1]["agreement"]["max_probe_difference_rel"] < 1e-5
    assert (strong / "strong-scaling.png").stat().st_size > 0


def test_sweep_runs_every_line_and_reports_the_missing_task(studies):
    env, sweep = studies["env"], studies["sweep"]
    jobs = _record(sweep, "sweep.jobs")
    tasks = {int(r["ArrayTaskId"]): r for r in _job(env, jobs["array"])}
    assert sorted(tasks) == [0, 1, 2]
    assert [tasks[k]["JobState"] for k in range(3)] == ["COMPLETED", "COMPLETED", "FAILED"]
    prepared = read_summary(sweep / "prepare")
    s0, s1 = read_summary(sweep / "task-0"), read_summary(sweep / "task-1")
    assert s0["config"]["time"]["output_interval_s"] == 0.5
    assert s1["config"]["time"]["output_interval_s"] == 1
    assert s1["config"]["time"]["end_time_s"] == 4
    for s in (s0, s1):
        assert s["warmup"] == {"reused": True, "folder": prepared["warmup"]["folder"]}
    assert not (sweep / "task-2" / "summary.json").exists()
    report, = _job(env, jobs["report"])
    assert report["JobState"] == "FAILED" and report["ExitCode"] == "1:0", report
    page = (sweep / "report.md").read_text()
    assert len([ln for ln in page.splitlines() if ln.startswith(f"| {sweep}/task-")]) == 2
    log = _log(studies, "pg-sweep-report", jobs["report"])
    missing = [ln for ln in log.splitlines() if ln.startswith("sweep: task")]
    assert len(missing) == 1 and missing[0].startswith("sweep: task 2 missing")
    assert "--set time.end_time_s=-1" in missing[0]


def test_a_failed_prepare_cancels_the_runs_and_collect_lists_them(studies):
    env, failed = studies["env"], studies["failed"]
    jobs = _record(failed, "strong-scaling.jobs")
    info = {role: _job(env, job)[0] for role, job in jobs.items()}
    assert info["prepare"]["JobState"] == "FAILED"
    for n in (1, 2):        # cancelled at once (--kill-on-invalid-dep), not pending forever
        assert info[f"n{n}"]["JobState"] == "CANCELLED"
        assert info[f"n{n}"]["Reason"] == "DependencyNeverSatisfied"
    assert info["collect"]["JobState"] == "FAILED" and info["collect"]["ExitCode"] == "1:0"
    log = _log(studies, "pg-strong-collect", jobs["collect"])
    missing = [ln for ln in log.splitlines() if ln.startswith("strong-scaling: run")]
    assert [m.split()[2] for m in missing] == ["n1", "n2"]
    assert all("missing" in m for m in missing)
    assert f"the prepare job {jobs['prepare']} did not finish" in log
    assert not (failed / "strong-scaling.json").exists()
