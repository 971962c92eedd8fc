"""Stopping a run by signal (parallel_gut/io/signals.py, simulation.run) and continuing it.

Runs are subprocesses (a signal has to reach real ranks): the cheap ep-tube scene, a few
seconds of simulated time. A stopped run exits 75 with ``DIR`` in place (no ``DIR.partial``),
``summary.json`` saying ``"interrupted": true`` and the time reached, and one line naming
``--restart``; ``--restart DIR/checkpoint`` continues it to the end, and the two pieces
together equal the uninterrupted run to 1e-10 on the same output times. The SLURM template
is run with stand-ins for ``srun`` and ``scontrol`` on PATH.

The 2-rank test starts its own ``mpirun`` and is marked ``serial`` (conftest.py: skipped
inside an MPI session of more than one rank, where it would run once per rank).
"""
from __future__ import annotations

import functools
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, SAME_PARTITION, child_env, read_probes, run_and_signal, run_cli

EXIT_INTERRUPTED = 75
#: ep-tube with 2 s between outputs and a coupled step of one EP step (0.1 s): a stop
#: lands between output times
EP_TUBE = ["ep-tube", "--set", "time.end_time_s=8", "--set", "time.output_interval_s=2",
           "--set", "coupling.mechanics_every=1", "--set", "output.fields=false"]


#: a CLI run of these tests: pieces and whole compared to 1e-10 need the same partition
_run = functools.partial(run_cli, timeout=300, **SAME_PARTITION)


def _window_line(stdout: str, stderr: str) -> bool:
    """The window's first progress line with a time has been printed."""
    return any(ln.startswith("window ") and " t = " in ln for ln in stdout.splitlines())


def _run_and_signal(args, cwd, sig, *, ranks=1, when=_window_line, second_after=None):
    """:func:`conftest.run_and_signal` with one partition, the signal to the started
    process (mpirun, or the single rank); ``when`` a Path: once that directory exists."""
    if isinstance(when, Path):
        folder = when
        when = lambda out, err: folder.is_dir()  # noqa: E731
    return run_and_signal(args, cwd, sig, when=when, ranks=ranks, second_after=second_after,
                          **SAME_PARTITION)


def _probes(folder) -> dict:
    """probes.csv as {t: [values]}."""
    return {row[0]: row[1:] for row in read_probes(folder).tolist()}


def _assert_pieces_equal_whole(pieces, whole, tol=1e-10):
    """Every output of the pieces is at an output time of the whole run and equal to it to
    ``tol``; together the pieces cover all of the whole run's output times."""
    whole = _probes(whole)
    seen = set()
    for folder in pieces:
        for t, values in _probes(folder).items():
            assert t in whole, f"{folder}: output at t = {t} is off the output-time grid"
            assert max(abs(a - b) for a, b in zip(values, whole[t])) <= tol, (folder, t)
            seen.add(t)
    assert seen == set(whole)


def _assert_stopped(status, stderr, folder, end_time):
    assert status == EXIT_INTERRUPTED, stderr
    assert folder.is_dir() and not Path(f"{folder}.partial").exists()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert 0 <= summary["time_reached_s"] < end_time
    assert (folder / "checkpoint" / "meta.json").is_file()
    lines = [ln for ln in stderr.splitlines() if "--restart" in ln]
    assert len(lines) == 1 and str(folder / "checkpoint") in lines[0], stderr
    return summary


@pytest.mark.slow
@pytest.mark.serial
def test_sigusr1_to_mpirun_stops_two_ranks_and_the_restart_continues_exactly(tmp_path):
    stopped = tmp_path / "stopped"
    status, _, err, _ = _run_and_signal([*EP_TUBE, "--out", str(stopped)], tmp_path,
                                        signal.SIGUSR1, ranks=2)
    summary = _assert_stopped(status, err, stopped, 8.0)
    assert summary["signal"] == "SIGUSR1" and summary["ranks"] == 2

    resumed = _run([*EP_TUBE, "--restart", str(stopped / "checkpoint"),
                    "--out", str(tmp_path / "resumed")], tmp_path, ranks=2)
    assert resumed.returncode == 0, resumed.stderr
    done = json.loads((tmp_path / "resumed" / "summary.json").read_text())
    assert done["interrupted"] is False and abs(done["time_reached_s"] - 8.0) < 1e-9
    whole = _run([*EP_TUBE, "--out", str(tmp_path / "whole")], tmp_path, ranks=2)
    assert whole.returncode == 0, whole.stderr
    _assert_pieces_equal_whole([stopped, tmp_path / "resumed"], tmp_path / "whole")


@pytest.mark.slow
def test_sigterm_to_the_rank_inside_the_warm_up(tmp_path):
    """SIGTERM straight to the (single) rank while the EP warm-up runs: the stop comes at the
    end of a chunk of EP steps, and the restart finishes the warm-up, then the window."""
    args = ["ep-tube", "--set", "warmup.duration_s=30", "--set", "warmup.reuse=false",
            "--set", "time.end_time_s=31", "--set", "time.output_interval_s=0.5",
            "--set", "output.fields=false"]
    stopped = tmp_path / "stopped"
    status, _, err, _ = _run_and_signal([*args, "--out", str(stopped)], tmp_path,
                                        signal.SIGTERM, when=Path(f"{stopped}.partial"))
    summary = _assert_stopped(status, err, stopped, 30.0)   # before the warm-up's end
    assert summary["signal"] == "SIGTERM" and summary["results"] == {}
    assert not (stopped / "probes.csv").exists()      # no output time reached yet

    resumed = _run([*args, "--restart", str(stopped / "checkpoint"),
                    "--out", str(tmp_path / "resumed")], tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    whole = _run([*args, "--out", str(tmp_path / "whole")], tmp_path)
    assert whole.returncode == 0, whole.stderr
    _assert_pieces_equal_whole([tmp_path / "resumed"], tmp_path / "whole")


@pytest.mark.slow
def test_a_second_signal_aborts_at_once_and_the_last_checkpoint_restarts(tmp_path):
    """Coupled steps of 160 EP steps of 0.05 s: the second SIGTERM comes while the run is
    still finishing its step after the first, and ends the process; the checkpoint of
    t = 8 s stays readable and a restart from it runs to the end. (With 80 steps of 0.1 s
    the EP, 1.5x faster since its diffusion carries the potentials alone, finished the step
    and wrote the t = 16 s checkpoint inside the signals' 0.3 s.)"""
    args = ["ep-tube", "--set", "time.end_time_s=24", "--set", "time.output_interval_s=8",
            "--set", "ep.dt_s=0.05", "--set", "coupling.mechanics_every=160",
            "--set", "checkpoint.interval_s=8", "--set", "output.fields=false"]
    out = tmp_path / "run"
    status, _, err, _ = _run_and_signal([*args, "--out", str(out)], tmp_path,
                                        signal.SIGTERM, second_after=0.3)
    assert status == -signal.SIGTERM, err      # killed by the signal's default action
    partial = Path(f"{out}.partial")
    assert not out.exists() and partial.is_dir()
    resumed = _run([*args, "--restart", str(partial / "checkpoint"),
                    "--out", str(tmp_path / "resumed")], tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert sorted(_probes(tmp_path / "resumed")) == [8.0, 16.0, 24.0]


def _deliver(sig) -> None:
    """Send ``sig`` to this process inside signals.handled() and wait until its handler has
    run (it arrives through the receiving thread, and Python then runs the handler in the
    main thread; the handler arms the abort: the default action)."""
    os.kill(os.getpid(), sig)
    for _ in range(500):
        if signal.getsignal(sig) == signal.SIG_DFL:
            return
        time.sleep(0.01)
    raise AssertionError(f"{sig.name} was not handled within 5 s")


def test_handlers_only_flag_and_are_restored():
    from mpi4py import MPI
    from parallel_gut.io import signals
    before = {s: signal.getsignal(s) for s in signals.SIGNALS}
    with signals.handled():
        assert not signals.stop_requested(MPI.COMM_SELF)
        _deliver(signal.SIGUSR1)                 # would end the process unhandled
        assert signals.stop_requested(MPI.COMM_SELF)
        assert signals.stop_signal() == "SIGUSR1"
        # the next one would abort at once
        assert all(signal.getsignal(s) == signal.SIG_DFL for s in signals.SIGNALS)
    assert {s: signal.getsignal(s) for s in signals.SIGNALS} == before
    assert signals.stop_signal() is None


def test_inner_blocks_keep_the_flag_and_a_check_before_the_warm_up_stops():
    """simulation.run's block inside the command line's keeps a signal noted before it; a
    check before there is a state stops with the phase and the signal."""
    from mpi4py import MPI
    from parallel_gut.failures import Stopped
    from parallel_gut.io import signals
    with signals.handled():
        _deliver(signal.SIGTERM)                   # would end the process unhandled
        with signals.handled():
            pass
        with pytest.raises(Stopped) as stop:
            signals.check("meshing", MPI.COMM_SELF)
    assert (stop.value.phase, stop.value.signal) == ("meshing", "SIGTERM")
    assert signals.stop_signal() is None


def test_the_processes_a_run_starts_do_not_get_the_stop_signals():
    """A child started inside the block (as the forms' C compiler is) has the stop signals
    blocked: a signal to the whole process group (Ctrl-C, mpirun's forwarding, SLURM) does
    not kill it. Outside the block they are as before."""
    from parallel_gut.io import signals
    ask = [sys.executable, "-c", "import signal; print(sorted(s.name for s in "
           "signal.pthread_sigmask(signal.SIG_BLOCK, [])))"]
    with signals.handled():
        inside = subprocess.run(ask, capture_output=True, text=True, check=True).stdout
    outside = subprocess.run(ask, capture_output=True, text=True, check=True).stdout
    assert {"SIGINT", "SIGTERM", "SIGUSR1"} <= set(json.loads(inside.replace("'", '"')))
    assert not {"SIGINT", "SIGTERM", "SIGUSR1"} & set(json.loads(outside.replace("'", '"')))


def test_gmsh_leaves_the_stop_handlers_in_place():
    """gmsh takes SIGINT (4.8: when imported, and its finalize puts back the handler of that
    time; 4.11+: in initialize): through mesh/gmsh_build.py the run's handler stays, in a
    gmsh session and after it."""
    from parallel_gut.io import signals
    from parallel_gut.mesh.gmsh_build import session
    with signals.handled():
        ours = signal.getsignal(signal.SIGTERM)
        with session():
            assert signal.getsignal(signal.SIGINT) is ours
        assert signal.getsignal(signal.SIGINT) is ours


# --------------------------------------------------------------------------------------------
# jobs/run-scene.sbatch with stand-ins for srun and scontrol
def _stand_ins(tmp_path, srun_body: str) -> dict:
    """srun and scontrol scripts on PATH; scontrol logs its arguments to scontrol.log."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    scripts = {"srun": srun_body,
               "scontrol": f'#!/bin/bash\necho "$*" >> {tmp_path}/scontrol.log\n'}
    for name, body in scripts.items():
        path = bin_dir / name
        path.write_text(body)
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
    env = child_env(**SAME_PARTITION)
    env.update(PATH=f"{bin_dir}:{env['PATH']}", SLURM_JOB_ID="4242", SLURM_JOB_NAME="pg",
               SLURM_SUBMIT_DIR=str(tmp_path))
    for key in ("OUT", "VENV", "PY", "SETUP", "MAX_REQUEUES"):
        env.pop(key, None)
    return env


def _job_until_done(env, tmp_path, args, max_jobs=10):
    """Run the template as SLURM would: again (same job id) each time it requeued itself."""
    log = tmp_path / "scontrol.log"
    requeues = lambda: log.read_text().count("requeue") if log.exists() else 0  # noqa: E731
    results = []
    for _ in range(max_jobs):
        before = requeues()
        results.append(subprocess.run(["bash", str(ROOT / "jobs" / "run-scene.sbatch"), *args],
                                      cwd=tmp_path, env=env, capture_output=True, text=True,
                                      timeout=300))
        if requeues() == before:
            return results
    raise AssertionError("the job requeued itself without end")


def test_sbatch_template_signals_the_tasks():
    lines = (ROOT / "jobs" / "run-scene.sbatch").read_text().splitlines()
    directives = [ln.split(None, 1)[1] for ln in lines if ln.startswith("#SBATCH")]
    signal_opts = [d for d in directives if d.startswith("--signal=")]
    assert len(signal_opts) == 1
    assert signal_opts[0].startswith("--signal=USR1@")   # no B: -- the tasks get it
    assert "--requeue" in directives


def test_sbatch_template_does_not_requeue_a_run_stopped_before_its_warm_up(tmp_path):
    """srun stand-in: the line and exit status 75 of a run stopped while it was meshing --
    without a checkpoint. The job must not requeue itself to a --restart of a checkpoint
    that does not exist: it says so and exits 75."""
    srun = """#!/bin/bash
echo 'stopped: signal SIGUSR1 during meshing; nothing to keep, rerun the same command' >&2
exit 75
"""
    results = _job_until_done(_stand_ins(tmp_path, srun), tmp_path, ["ep-tube"])
    assert [r.returncode for r in results] == [EXIT_INTERRUPTED]
    assert not (tmp_path / "scontrol.log").exists()
    assert not (tmp_path / "results" / "pg-4242.requeues").exists()
    assert "no results/pg-4242/checkpoint); not requeued" in results[0].stderr


def test_sbatch_template_requeues_with_restart_up_to_the_cap(tmp_path):
    """srun stand-in: logs its arguments and the threads it is given, writes OUT/checkpoint
    and exits 75 (always). SETUP runs in every stretch; the run's options go before a bare
    '--' (what follows it is PETSc's)."""
    srun = f"""#!/bin/bash
echo "$*" >> {tmp_path}/srun.log
echo "$OMP_NUM_THREADS $SCOTCH_PTHREAD_NUMBER $SRUN_CPUS_PER_TASK" >> {tmp_path}/threads.log
while [ $# -gt 0 ]; do [ "$1" = --out ] && out=$2; shift; done
mkdir -p "$out/checkpoint" && echo '{{}}' > "$out/checkpoint/meta.json"
exit 75
"""
    env = _stand_ins(tmp_path, srun)
    env.update(MAX_REQUEUES="2", OMP_NUM_THREADS="8", SLURM_CPUS_PER_TASK="1",
               SETUP=f"echo setup >> {tmp_path}/setup.log")
    results = _job_until_done(env, tmp_path, ["ep-tube", "--set", "time.end_time_s=9", "--",
                                              "-ep_ts_type", "bdf"])
    calls = (tmp_path / "srun.log").read_text().splitlines()
    out = "results/pg-4242"
    assert calls == [
        f".venv/bin/python -m parallel_gut run ep-tube --set time.end_time_s=9 --out {out} "
        "-- -ep_ts_type bdf",
        f".venv/bin/python -m parallel_gut run ep-tube --set time.end_time_s=9 "
        f"--restart {out}/checkpoint --out {out}.cont1 -- -ep_ts_type bdf",
        f".venv/bin/python -m parallel_gut run ep-tube --set time.end_time_s=9 "
        f"--restart {out}.cont1/checkpoint --out {out}.cont2 -- -ep_ts_type bdf"]
    assert (tmp_path / "scontrol.log").read_text().splitlines() == ["requeue 4242"] * 2
    assert [r.returncode for r in results] == [0, 0, EXIT_INTERRUPTED]
    assert "--restart results/pg-4242.cont2/checkpoint" in results[-1].stderr
    assert (tmp_path / "setup.log").read_text().splitlines() == ["setup"] * 3
    assert (tmp_path / "threads.log").read_text().splitlines() == ["1 1 1"] * 3


@pytest.mark.slow
def test_sbatch_template_continues_a_real_run_after_the_signal(tmp_path):
    """srun stand-in that runs the command (one rank) and, the first time, sends it SIGUSR1
    at the window's first progress line as SLURM does before the time limit: the job
    requeues once and the continuation reaches the end time, on the output times of an
    unbroken run."""
    srun = f"""#!/bin/bash
log={tmp_path}/srun-$(ls {tmp_path} | grep -c '^srun-').txt
"$@" > "$log" 2>&1 &
pid=$!
if [ ! -e {tmp_path}/signalled ]; then
  touch {tmp_path}/signalled
  until grep -q '^window .* t = ' "$log" || ! kill -0 $pid 2>/dev/null; do sleep 0.05; done
  kill -USR1 $pid
fi
wait $pid
"""
    env = _stand_ins(tmp_path, srun)
    env["VENV"] = str(Path(sys.executable).parent.parent)
    results = _job_until_done(env, tmp_path, EP_TUBE)
    assert [r.returncode for r in results] == [0, 0], [r.stderr for r in results]
    first, second = tmp_path / "results" / "pg-4242", tmp_path / "results" / "pg-4242.cont1"
    assert json.loads((first / "summary.json").read_text())["interrupted"] is True
    assert abs(json.loads((second / "summary.json").read_text())["time_reached_s"] - 8) < 1e-9
    whole = _run([*EP_TUBE, "--out", str(tmp_path / "whole")], tmp_path)
    assert whole.returncode == 0, whole.stderr
    _assert_pieces_equal_whole([first, second], tmp_path / "whole")
