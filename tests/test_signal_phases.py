"""A stop signal in every phase of a run (parallel_gut/io/signals.py; the checks in
simulation.build and run; cli.py), on 1 and 2 ranks.

Runs of ep-tube (the gmsh U-tube, EP only) get SIGTERM, SIGINT or SIGUSR1 when the progress
lines (or the compiler's note) say that the phase has begun: to the single rank, to one
rank of two (the other goes on: the ranks must agree), or to ``mpirun``, which forwards
SIGUSR1. Each phase is made to last:

=============  =====================================  ===========================================
phase          made long by                            left on disk
=============  =====================================  ===========================================
meshing        a mesh folder of its own: gmsh meshes   no DIR.partial, the earlier DIR untouched;
                                                       the mesh cached (the stop comes after it)
setting up     a JIT cache of its own: the forms       the same; no half-compiled form in the JIT
(compiling)    compile (signal at "compiling forms")   cache (it would stall the next run)
setting up     (caches warm)                           the same
warm-up        30 s of warm-up, not reused             DIR with a checkpoint that restarts (2 -> 1
                                                       ranks here; 1 rank: test_signals.py)
window         --                                      DIR with a checkpoint (restarts from window
                                                       checkpoints: test_signals.py)
=============  =====================================  ===========================================

Every run exits 75 and prints one line of its own on stderr naming the signal and the phase
(besides the compiler's note on a cold cache), no traceback; the phase it names is the last
one the progress lines announced. All start their own processes (``serial``).
"""
from __future__ import annotations

import json
import re
import signal
from pathlib import Path

import pytest

from conftest import SAME_PARTITION, read_summary, run_and_signal, run_cli

pytestmark = pytest.mark.serial

EXIT_INTERRUPTED = 75
EP_TUBE = ["ep-tube", "--set", "time.end_time_s=4", "--set", "time.output_interval_s=1",
           "--set", "output.fields=false"]
#: the coupled scene: its set-up (EP, contact, mechanics) lasts long enough to be signalled
#: in with warm caches (ep-tube's takes about 0.1 s)
MESENTERY = ["mesentery", "--set", "warmup.duration_s=0", "--set", "time.end_time_s=0.2",
             "--set", "time.output_interval_s=0.1", "--set", "output.fields=false"]
COMPILING = "compiling forms (first run on this machine only)..."
#: an earlier complete run in the output directory, which a stopped run must leave alone
EARLIER = '{"scene": "an earlier complete run"}'


def _announced(stdout: str) -> list[str]:
    """The phases the progress lines announced, in order ("meshing", "setting up", ...)."""
    return [re.match(r"\S+(?: up)?", ln).group(0) for ln in stdout.splitlines()
            if ln.endswith(" ...")]


def _began(phase: str):
    """``when`` for run_and_signal: the progress lines announced ``phase``."""
    return lambda out, err: phase in _announced(out)


def _compiling(out: str, err: str) -> bool:
    return COMPILING in err


def _own_lines(stderr: str) -> list[str]:
    """stderr without mpirun's notices: "mpirun: Forwarding signal 10 to job", and the
    blocks between its lines of dashes about ranks that exited with a non-zero status."""
    lines, inside = [], False
    for line in stderr.splitlines():
        if set(line) == {"-"}:
            inside = not inside
        elif not inside and line.strip() and not line.startswith("mpirun: Forwarding signal"):
            lines.append(line)
    return lines


#: (scene, ranks, signal, to: None = the started process, else that rank; when; the cache
#: made cold; the phase)
BEFORE_THE_WARM_UP = {
    "meshing-1": (EP_TUBE, 1, signal.SIGINT, None, _began("meshing"), "mesh", "meshing"),
    "meshing-2-rank1": (EP_TUBE, 2, signal.SIGTERM, 1, _began("meshing"), "mesh", "meshing"),
    "compiling-1": (EP_TUBE, 1, signal.SIGTERM, None, _compiling, "jit", "setting up"),
    "compiling-2-mpirun": (EP_TUBE, 2, signal.SIGUSR1, None, _compiling, "jit", "setting up"),
    "setting-up-1": (MESENTERY, 1, signal.SIGUSR1, None, _began("setting up"), None,
                     "setting up"),
    "setting-up-2-rank0": (MESENTERY, 2, signal.SIGTERM, 0, _began("setting up"), None,
                           "setting up"),
}


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("case", list(BEFORE_THE_WARM_UP))
def test_a_signal_before_the_warm_up_stops_with_nothing_written(tmp_path, case):
    scene, ranks, sig, to, when, cold, phase = BEFORE_THE_WARM_UP[case]
    env = dict(SAME_PARTITION)
    if cold == "mesh":
        env["PARALLEL_GUT_MESH_DIR"] = str(tmp_path / "meshes")
    if cold == "jit":                   # dolfinx's JIT cache: $XDG_CACHE_HOME/fenics
        env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(EARLIER)
    status, stdout, stderr, _ = run_and_signal([*scene, "--out", str(out)], tmp_path, sig,
                                               when=when, ranks=ranks, to=to, **env)

    assert status == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr
    line = f"stopped: signal {sig.name} during {phase}; nothing to keep, rerun the same command"
    # (the compiler's note: a cold cache, or a first run of the scene on this machine)
    expected = [[COMPILING, line]] if cold == "jit" else [[line], [COMPILING, line]]
    assert _own_lines(stderr) in expected, stderr
    assert _announced(stdout)[-1] == phase, stdout
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("run")] == ["run"]
    assert [p.name for p in out.iterdir()] == ["summary.json"]
    assert (out / "summary.json").read_text() == EARLIER
    if cold == "mesh":      # meshed, distributed and cached before the check that stopped
        folders = list((tmp_path / "meshes").iterdir())
        assert [(f / "mesh.xdmf").is_file() for f in folders] == [True], folders
    if cold == "jit":       # every form begun was compiled to the end, none failed
        cache = tmp_path / "xdg" / "fenics"
        sources = list(cache.glob("libffcx_*.c"))
        assert sources and all(s.with_suffix(".c.cached").is_file() for s in sources)
        assert not list(cache.glob("*.c.failed"))


def _interrupted_line(sig, phase: str, summary: dict, out: Path) -> str:
    return (f"interrupted: signal {sig.name} during {phase} at t = "
            f"{summary['time_reached_s']:g} s; continue with: --restart {out / 'checkpoint'} "
            "--out DIR")


def _assert_checkpointed(status, stderr, out: Path, sig, phase: str) -> dict:
    assert status == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr
    assert not Path(f"{out}.partial").exists()
    summary = read_summary(out)
    assert summary["interrupted"] is True and summary["signal"] == sig.name
    assert json.loads((out / "checkpoint" / "meta.json").read_text())["t"] == \
        pytest.approx(summary["time_reached_s"], abs=1e-12)
    assert _own_lines(stderr) == [_interrupted_line(sig, phase, summary, out)], stderr
    return summary


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_sigint_to_one_rank_of_two_in_the_warm_up_checkpoints_and_restarts(tmp_path):
    """SIGINT to rank 1 only, as the warm-up begins: both ranks stop at the same chunk end
    of the warm-up; its checkpoint continues the warm-up on one rank, then the window."""
    args = ["ep-tube", "--set", "warmup.duration_s=30", "--set", "warmup.reuse=false",
            "--set", "time.end_time_s=31", "--set", "time.output_interval_s=0.5",
            "--set", "output.fields=false"]
    out = tmp_path / "stopped"
    status, _, stderr, _ = run_and_signal([*args, "--out", str(out)], tmp_path, signal.SIGINT,
                                          when=_began("warm-up"), ranks=2, to=1,
                                          **SAME_PARTITION)
    summary = _assert_checkpointed(status, stderr, out, signal.SIGINT, "warm-up")
    t_stop = summary["time_reached_s"]
    assert 0 < t_stop < 30 and summary["ranks"] == 2

    resumed = run_cli([*args, "--restart", str(out / "checkpoint"),
                       "--out", str(tmp_path / "resumed")], tmp_path, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    done = read_summary(tmp_path / "resumed")
    assert done["warmup"] == {"reused": False, "continued_from_s": pytest.approx(t_stop)}
    assert done["time_reached_s"] == pytest.approx(31.0)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sigint_to_the_rank_in_the_window_checkpoints(tmp_path):
    """SIGINT (the one gmsh takes over: parallel_gut/mesh/gmsh_build.py) to the single rank
    in the window, gmsh imported by then: a checkpoint, no KeyboardInterrupt."""
    out = tmp_path / "stopped"
    args = ["ep-tube", "--set", "time.end_time_s=8", "--set", "time.output_interval_s=2",
            "--set", "coupling.mechanics_every=1", "--set", "output.fields=false"]
    status, stdout, stderr, _ = run_and_signal(
        [*args, "--out", str(out)], tmp_path, signal.SIGINT,
        when=lambda o, e: any(ln.startswith("window ") and " t = " in ln
                              for ln in o.splitlines()))
    summary = _assert_checkpointed(status, stderr, out, signal.SIGINT, "window")
    assert 2.0 <= summary["time_reached_s"] < 8.0
