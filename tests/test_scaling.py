"""Profiled phases (parallel_gut/timing.py) and the scaling studies (jobs/, scaling/,
parallel_gut/post/scaling.py).

* The phases of summary.json are the events of ``-log_view``: the same names, the same call
  counts in every log stage; nested phases are inclusive (a child's time <= its parent's,
  PETSc's solver events inside the mechanics stage); the mechanics' KSPSolve count is its
  Newton count; every contact record a rank sends is received by some rank.
* The SLURM templates run here with stand-ins on PATH: ``sbatch`` runs the job at once
  (array tasks one after the other, SLURM_* set, --dependency honoured by order and by the
  recorded exit statuses) and ``srun`` maps $SLURM_NTASKS to ``mpirun -n``. Each study's
  JSON is checked against the runs' own summaries (speed-up t_1/t_N, efficiency), 1 and 2
  ranks agree on the same mesh, and the sweep writes one task per parameter line and one
  report over all of them.

Runs are subprocesses of a tiny mesentery case (coarse mesh, 20 s warm-up stored in
checkpoints/, 1 s of coupled window). Tests that start mpirun or a job template themselves
are marked ``serial`` (conftest.py: skipped inside an MPI session of more than one rank).
"""
from __future__ import annotations

import json
import os
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, SAME_PARTITION, child_env, read_summary

TINY = ["geometry.tube.mesh_size_cm=0.5", "geometry.tube.contact_mesh_size_cm=0.35",
        "output.fields=false", "output.lumen_probes=8", "coupling.mechanics_every=10",
        "warmup.duration_s=20", "time.end_time_s=21", "time.output_interval_s=0.5",
        # the 1- and 2-rank runs are compared to 1e-5: Newton well below it (the scene's
        # 1e-4 makes them agree to about 1e-5 only)
        "mechanics.newton_rtol=1e-7"]
SETS = [a for s in TINY for a in ("--set", s)]
WINDOW_SETS = SETS[4:]          # without the mesh sizes (the weak study chooses them)


def _job_env(**extra):
    """conftest.child_env without the SLURM_* of an enclosing job (the stand-ins set their
    own) and with one SCOTCH thread (the 1- and 2-rank runs compared on steady partitions)."""
    return child_env(drop=("SLURM_",), **SAME_PARTITION, **extra)


def _check(proc):
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


# --------------------------------------------------------------------------------------------
# Phases = -log_view events
def _log_view_counts(text: str) -> dict:
    """{stage: {event: count}} from a -log_view report (the count column is the max over
    ranks)."""
    stages, stage = {}, None
    for line in text.splitlines():
        m = re.match(r"--- Event Stage \d+: (.+)$", line)
        if m:
            stage = m.group(1).strip()
            if stage in stages:      # the object tables repeat the stage headers: stop
                break
            stages[stage] = {}
            continue
        parts = line.split()
        if stage and len(parts) > 3 and re.match(r"^\d+$", parts[1]) and \
                re.match(r"^\d+\.\d+$", parts[2]):
            stages[stage][parts[0]] = int(parts[1])
    return stages


@pytest.fixture(scope="module")
def strong_study(tmp_path_factory):
    """jobs/strong-scaling.sbatch on 1 and 2 ranks of the tiny case (with -log_view)."""
    folder = tmp_path_factory.mktemp("strong")
    env, state = _slurm(folder)
    _submit("strong-scaling.sbatch", env, ["mesentery", *SETS], RANKS="1 2",
            OUT=str(folder / "study"))
    _jobs_ok(state, 4)                                   # prepare, 2 runs, collect
    return folder


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize("ranks", [1, 2])
def test_phases_are_the_log_view_events_with_the_same_counts_and_nested(strong_study, ranks):
    log = strong_study / f"log-n{ranks}.txt"
    summary = json.loads((strong_study / "study" / f"n{ranks}" / "summary.json").read_text())
    phases = summary["phases"]
    logged = _log_view_counts(log.read_text())
    for stage in ("setup", "warmup", "coupled.ep", "coupled.mechanics", "coupled.output"):
        assert stage in logged and stage in phases["total"]["stages"], stage
    own = [n for n, v in phases.items() if n != "total" and v.get("source") != "petsc"]
    assert {"geometry", "setup", "warmup", "ep", "mechanics", "mechanics.solve", "output",
            "checkpoint", "contact.update", "contact.search", "contact.exchange"} <= set(own)
    for name, entry in phases.items():
        if name == "total":
            continue
        for stage, info in entry["stages"].items():      # the same name and count
            assert logged[stage][name] == info["calls"], (name, stage)
        assert sum(i["calls"] for i in entry["stages"].values()) == entry["calls"], name
    for name in ("SNESSolve", "KSPSolve", "PCSetUp", "PCApply"):
        assert phases[name]["source"] == "petsc"

    def wall(name, stage=None):
        entry = phases[name]
        return entry["wall_s"] if stage is None else entry["stages"][stage]["wall_s"]
    # inclusive nesting (this package's clock for its phases; PETSc's within a stage)
    for child, parent in (("contact.search", "contact.update"), ("contact.update",
                          "mechanics.solve"), ("mechanics.solve", "mechanics")):
        assert wall(child) <= wall(parent), (child, parent)
    if "warmup" in phases["ep.advance"]["stages"]:        # a warm-up computed, not read
        assert wall("ep.advance", "warmup") <= wall("warmup", "warmup")
    assert wall("ep.advance", "coupled.ep") <= wall("ep", "coupled.ep")
    for stage, names in phases["total"]["stages"].items():
        for top in [n for n in own if phases[n]["stages"].keys() == {stage}
                    and "." not in n]:
            assert wall(top) <= names["wall_s"], (top, stage)
    mech = "coupled.mechanics"
    for child, parent in (("PCApply", "KSPSolve"), ("KSPSolve", "SNESSolve"),
                          ("SNESSolve", "mechanics.solve"), ("PCSetUp", "SNESSolve")):
        assert wall(child, mech) <= wall(parent, mech), (child, parent)
    # known numbers of calls: one linear solve per Newton iteration, an output at least per
    # output time, one mechanics solve per mechanics step
    stats = summary["results"]["mechanics"]
    assert phases["KSPSolve"]["stages"][mech]["calls"] == stats["newton_its"] > 0
    assert phases["PCApply"]["stages"][mech]["calls"] >= stats["krylov_its"] > 0
    rows = (strong_study / "study" / f"n{ranks}" / "probes.csv").read_text().splitlines()
    assert phases["output"]["calls"] >= len(rows) - 1 == 3      # t = 20, 20.5, 21 (+ traces)
    assert phases["mechanics.solve"]["calls"] == stats["steps"]
    # every record sent is received; no rank receives more than both surfaces per search
    contact = summary["results"]["contact"]
    searches = contact["updates"] - contact["skipped"]
    assert len(contact["records_sent_per_rank"]) == ranks and searches > 0
    assert sum(contact["records_sent_per_rank"]) == sum(contact["records_received_per_rank"])
    assert max(contact["records_received_per_rank"]) <= searches * contact["surface_sub_facets"]


# --------------------------------------------------------------------------------------------
# SLURM templates with stand-ins
SBATCH = r'''#!{python}
"""sbatch stand-in: runs the job script now (array tasks in turn) with SLURM_* set."""
import os, re, subprocess, sys
from pathlib import Path
state = Path({state!r}); state.mkdir(exist_ok=True)
opts, args = {{}}, sys.argv[1:]
while args and args[0].startswith("-"):
    a = args.pop(0)
    if a in ("--parsable", "--exclusive"):
        opts[a[2:]] = True
    elif a.startswith("--") and "=" in a:
        k, v = a[2:].split("=", 1); opts[k] = v
    elif a in ("-n", "--ntasks"):
        opts["ntasks"] = args.pop(0)
    else:
        sys.exit(f"sbatch stand-in: unknown option {{a}}")
script, script_args = args[0], args[1:]
for line in Path(script).read_text().splitlines():   # #SBATCH defaults
    m = re.match(r"#SBATCH --([a-z-]+)=(.*)", line)
    if m and m.group(1) not in opts:
        opts[m.group(1)] = m.group(2)
job = len(list(state.glob("job-*"))) + 1
(state / f"job-{{job}}").write_text(" ".join(sys.argv[1:]))
kind, _, deps = opts.get("dependency", "afterany:").partition(":")
assert kind in ("afterok", "afterany"), kind
if kind == "afterok" and any((state / f"status-{{d}}").read_text() != "0"
                             for d in deps.split(":") if d):
    assert opts.get("kill-on-invalid-dep") == "yes", "a job left pending forever"
    print(job if opts.get("parsable") else f"Submitted batch job {{job}}")
    (state / f"status-{{job}}").write_text("cancelled")
    sys.exit(0)
env = dict(os.environ)
export = opts.get("export", "ALL").split(",")
assert export[0] == "ALL", export
env.update(kv.split("=", 1) for kv in export[1:])
env.update(SLURM_JOB_ID=str(job), SLURM_NTASKS=opts.get("ntasks", "1"),
           SLURM_CPUS_PER_TASK=opts.get("cpus-per-task", "1"),
           SLURM_SUBMIT_DIR=os.getcwd(), SLURM_JOB_NAME=opts.get("job-name", "job"))
tasks = [None]
if "array" in opts:
    lo, hi = opts["array"].split("%")[0].split("-")
    tasks = range(int(lo), int(hi) + 1)
status = 0
for task in tasks:
    if task is not None:
        env.update(SLURM_ARRAY_JOB_ID=str(job), SLURM_ARRAY_TASK_ID=str(task))
    with open(state / f"out-{{job}}-{{task}}.txt", "w") as out:
        rc = subprocess.run(["bash", script, *script_args], env=env, stdout=out,
                            stderr=subprocess.STDOUT).returncode
    status = status or rc
(state / f"status-{{job}}").write_text(str(status))
print(job if opts.get("parsable") else f"Submitted batch job {{job}}")
'''
SRUN = '''#!/bin/bash
# srun stand-in: $SLURM_NTASKS ranks through mpirun (and the PETSc log of the run)
exec mpirun -n "${{SLURM_NTASKS:?}}" --oversubscribe "$@" -log_view ":{logs}/log-n$SLURM_NTASKS.txt"
'''


def _slurm(folder: Path):
    """PATH with the sbatch and srun stand-ins in ``folder``; returns (env, the stand-in's
    state folder). The srun stand-in also asks every run for ``-log_view`` into
    folder/log-nN.txt (N = $SLURM_NTASKS)."""
    bin_dir = folder / "bin"
    bin_dir.mkdir()
    state = folder / "sbatch-state"
    for name, text in (("sbatch", SBATCH.format(python=sys.executable, state=str(state))),
                       ("srun", SRUN.format(logs=str(folder)))):
        path = bin_dir / name
        path.write_text(text)
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    venv = Path(sys.executable).parent.parent
    env = _job_env(PATH=f"{bin_dir}:{os.environ['PATH']}", VENV=str(venv))
    return env, state


@pytest.fixture
def slurm(tmp_path):
    return _slurm(tmp_path)


def _submit(template, env, args, **knobs):
    proc = subprocess.run(["bash", str(ROOT / "jobs" / template), *args], cwd=ROOT,
                          env=dict(env, **knobs), capture_output=True, text=True, timeout=600)
    return _check(proc)


def _jobs_ok(state: Path, n: int):
    statuses = sorted(state.glob("status-*"))
    outs = "\n".join(p.read_text()[-2000:] for p in sorted(state.glob("out-*")))
    assert len(statuses) == n and all(s.read_text() == "0" for s in statuses), outs


def _coupled(summary):
    stages = summary["phases"]["total"]["stages"]
    return sum(v["wall_s"] for k, v in stages.items() if k.startswith("coupled."))


@pytest.mark.slow
@pytest.mark.serial
def test_strong_template_and_collect(strong_study):
    out = strong_study / "study"
    study = json.loads((out / "strong-scaling.json").read_text())
    assert (out / "strong-scaling.png").stat().st_size > 0
    assert study["kind"] == "strong" and [r["ranks"] for r in study["runs"]] == [1, 2]
    s1, s2 = read_summary(out / "n1"), read_summary(out / "n2")
    one, two = study["runs"]
    for key, t1, t2 in (("total", s1["phases"]["total"]["wall_s"],
                         s2["phases"]["total"]["wall_s"]),
                        ("coupled", _coupled(s1), _coupled(s2)),
                        ("mechanics", s1["phases"]["mechanics"]["wall_s"],
                         s2["phases"]["mechanics"]["wall_s"])):
        assert two["speedup"][key] == pytest.approx(t1 / t2, rel=1e-12)
        assert two["efficiency"][key] == pytest.approx(t1 / t2 / 2, rel=1e-12)
        assert one["speedup"][key] == pytest.approx(1.0)
    for r, s in ((one, s1), (two, s2)):
        assert set(r["stages_wall_s"]) == set(s["phases"]["total"]["stages"]) >= {
            "setup", "warmup", "coupled.ep", "coupled.mechanics", "coupled.output"}
        assert {"KSPSolve", "PCSetUp", "PCApply", "SNESJacobianEval"} <= set(
            r["mechanics_events"])
        assert r["mechanics_events"]["KSPSolve"]["calls"] == r["newton_its"] == \
            s["results"]["mechanics"]["newton_its"]
        assert r["krylov_its_per_newton"] == pytest.approx(
            s["results"]["mechanics"]["krylov_its"] / s["results"]["mechanics"]["newton_its"])
        assert len(r["contact"]["records_sent_per_rank_per_search"]) == r["ranks"]
    # the same mesh on 1 and 2 ranks: the same answers (solver tolerances)
    assert two["agreement"]["reference_ranks"] == 1
    assert two["agreement"]["max_probe_difference_rel"] < 1e-5
    assert two["agreement"]["peak_displacement_rel"] < 1e-5


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.serial
def test_weak_template_meshes_and_efficiency(tmp_path, slurm):
    env, state = slurm
    out = tmp_path / "weak"
    _submit("weak-scaling.sbatch", env, ["mesentery", *WINDOW_SETS], RANKS="1 2", OUT=str(out))
    _jobs_ok(state, 3)
    study = json.loads((out / "weak-scaling.json").read_text())
    assert study["kind"] == "weak"
    one, two = study["runs"]
    # the mesh the template chose for each rank count: h = 0.5 N^(-1/2)
    assert one["mesh_size_cm"] == pytest.approx(0.5)
    assert two["mesh_size_cm"] == pytest.approx(0.5 / 2 ** 0.5, rel=1e-5)
    assert 0.8 < two["dofs_per_rank"] / one["dofs_per_rank"] < 1.25
    s1, s2 = read_summary(out / "n1"), read_summary(out / "n2")
    assert two["efficiency"]["coupled"] == pytest.approx(_coupled(s1) / _coupled(s2), rel=1e-12)
    k1 = s1["results"]["mechanics"]["krylov_its"] / s1["results"]["mechanics"]["newton_its"]
    k2 = s2["results"]["mechanics"]["krylov_its"] / s2["results"]["mechanics"]["newton_its"]
    doublings = __import__("math").log2(two["mechanics_dofs"] / one["mechanics_dofs"])
    assert study["krylov_growth_per_dof_doubling"] == [pytest.approx((k2 / k1) ** (1 / doublings))]


@pytest.mark.slow
@pytest.mark.serial
def test_sweep_template_one_task_per_line_and_one_report(tmp_path, slurm):
    env, state = slurm
    params = tmp_path / "params.txt"
    params.write_text("# penalty sweep\n--set contact.penalty_scale=1\n\n"
                      "--set contact.penalty_scale=4 --set time.output_interval_s=1\n")
    out = tmp_path / "sweep"
    _submit("sweep.sbatch", env, ["mesentery", *SETS], PARAMS=str(params), OUT=str(out),
            NTASKS="1")
    _jobs_ok(state, 3)                          # prepare, the array (2 tasks), the report
    s0, s1 = read_summary(out / "task-0"), read_summary(out / "task-1")
    assert s0["config"]["contact"]["penalty_scale"] == 1
    assert s1["config"]["contact"]["penalty_scale"] == 4
    assert s0["config"]["time"]["output_interval_s"] == 0.5       # the common --set
    assert s1["config"]["time"]["output_interval_s"] == 1         # the task's own wins
    assert (out / "task-1.args").read_text().split() == [
        "--set", "contact.penalty_scale=4", "--set", "time.output_interval_s=1"]
    page = (out / "report.md").read_text()
    rows = [ln for ln in page.splitlines() if ln.startswith(f"| {out}/task-")]
    assert len(rows) == 2


@pytest.mark.serial
def test_a_failed_prepare_cancels_the_runs_and_collect_lists_the_missing(tmp_path, slurm):
    """The prepare job fails (a configuration error): the runs are cancelled, not left
    pending; the collect job runs anyway (afterany), names every run missing -- also one
    whose summary.json is older than the study -- and fails."""
    env, state = slurm
    out = tmp_path / "study"
    (out / "n1").mkdir(parents=True)
    (out / "n1" / "summary.json").write_text("{}")          # an earlier study's run
    os.utime(out / "n1" / "summary.json", (time.time() - 60, time.time() - 60))
    proc = _submit("strong-scaling.sbatch", env, ["ep-cable", "--set", "time.end_time_s=-1"],
                   RANKS="1 2", OUT=str(out))
    statuses = [(state / f"status-{k}").read_text() for k in range(1, 5)]
    assert statuses[0] not in ("0", "cancelled")                 # the prepare job failed
    assert statuses[1:] == ["cancelled", "cancelled", "1"]
    collect = (state / "out-4-None.txt").read_text().splitlines()
    assert [ln.split()[2] for ln in collect if ln.startswith("strong-scaling: run")] == [
        "n1", "n2"], collect
    assert any(ln.startswith("strong-scaling: the prepare job 1 did not finish")
               for ln in collect), collect
    assert not (out / "strong-scaling.json").exists()
    assert "prepare 1, runs 2 3 (ranks 1 2), collect 4" in proc.stdout


@pytest.mark.serial
def test_sweep_without_a_parameter_file_fails_clearly(tmp_path, slurm):
    env, _ = slurm
    proc = subprocess.run(["bash", str(ROOT / "jobs" / "sweep.sbatch"), "mesentery"], cwd=ROOT,
                          env=dict(env, PARAMS=str(tmp_path / "missing.txt")),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "cannot read the parameter file" in proc.stderr


# --------------------------------------------------------------------------------------------
# The weak study's mesh family and collect's input checks
def test_weak_mesh_sizes_follow_the_rank_count():
    from parallel_gut.config import ConfigError
    from parallel_gut.post.scaling import weak_mesh_sets

    def sizes(sets):
        return [float(s.split("=")[1]) for s in sets[1::2]]
    h1, c1 = sizes(weak_mesh_sets(1))
    for n in (2, 4, 8, 64):
        h, c = sizes(weak_mesh_sets(n))
        assert h == pytest.approx(h1 / n ** 0.5, rel=1e-5)
        assert c == pytest.approx(c1 / n ** 0.5, rel=1e-5)
        h3, _ = sizes(weak_mesh_sets(n, exponent=1 / 3))
        assert (h1 / h3) ** 3 == pytest.approx(n, rel=1e-4)
    assert weak_mesh_sets(64, mode="refine")[-1] == "geometry.refinements=2"
    with pytest.raises(ConfigError, match="8\\^k"):
        weak_mesh_sets(4, mode="refine")


@pytest.mark.serial
def test_collect_of_a_folder_without_a_run_is_one_clear_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "parallel_gut", "scaling", "collect",
                           str(tmp_path), "--out", str(tmp_path / "s.json")], cwd=tmp_path,
                          env=_job_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {tmp_path}: not a run directory (no summary.json)"]
