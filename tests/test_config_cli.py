"""Configuration and command line: bad input gives one clear line, exit 2, and no output."""
import json

import pytest

from parallel_gut import config
from parallel_gut.cli import split_petsc_args

BAD = [
    (["no-such-scene"], "unknown scene 'no-such-scene'"),
    (["missing.toml"], "missing.toml: no such file"),
    (["ep-cable", "--set", "ep.dt_s=-1"], "ep.dt_s: must be > 0"),
    (["ep-cable", "--set", "ep.dt_s=fast"], "ep.dt_s: expected a number"),
    (["ep-cable", "--set", "ep.no_such_key=1"], "ep.no_such_key: unknown key"),
    (["ep-cable", "--set", "ep.scheme=rk4"], "ep.scheme: 'rk4' is not one of"),
    (["ep-cable", "--set", "geometry.slab.cells_along=2.5"], "expected an integer"),
    (["ep-cable", "--set", "geometry.tube.wall_thickness_cm=2"], "must be < outer_radius_cm"),
]


@pytest.mark.parametrize("args,message", BAD)
def test_bad_input_one_line_exit_2(cli, tmp_path, args, message):
    result = cli(*args, "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "INFO" not in ln]
    assert lines == [lines[0]] and lines[0].startswith("error: ") and message in lines[0], lines
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_bad_toml_file(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ep\ndt_s = 1\n")
    result = cli(str(bad))
    assert result.returncode == 2 and "invalid TOML" in result.stderr


def test_bad_input_on_two_ranks_exits_2_without_hang(cli, tmp_path):
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "summary.json").write_text("{}")
    result = cli("ep-cable", "--set", "time.end_time_s=0", "--out", str(tmp_path / "keep"),
                 ranks=2, timeout=120)
    assert result.returncode == 2
    errors = [ln for ln in result.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "time.end_time_s" in errors[0]
    # an earlier run's output is untouched
    assert (tmp_path / "keep" / "summary.json").read_text() == "{}"


def test_user_toml_overrides_base_scene(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[scene]\nbase = "ep-cable"\nname = "mine"\n[ep]\ndt_s = 0.05\n')
    cfg = config.load(str(path), ["time.end_time_s=3"])
    base = config.load("ep-cable")
    assert cfg.scene.name == "mine" and cfg.ep.dt_s == 0.05 and cfg.time.end_time_s == 3.0
    assert cfg.geometry == base.geometry and cfg.output == base.output


def test_scenes_listed_with_descriptions(cli):
    result = cli("scenes")
    assert result.returncode == 0
    listing = result.stdout.split("\npresets")[0]        # the scenes, then the presets
    names = {line.split()[0] for line in listing.splitlines() if line.strip()}
    assert names == set(config.builtin_scenes())
    assert all(len(line.split()) > 2 for line in listing.splitlines() if line.strip())


def test_petsc_options_are_split_from_ours():
    ours, petsc = split_petsc_args(["ep-cable", "-ep_ts_type", "beuler", "--set", "a.b=-1",
                                    "-snes_monitor", "-ksp_rtol", "1e-9", "--out", "d"])
    assert ours == ["ep-cable", "--set", "a.b=-1", "--out", "d"]
    assert petsc == ["-ep_ts_type", "beuler", "-snes_monitor", "-ksp_rtol", "1e-9"]


def test_petsc_option_changes_the_scheme(cli, tmp_path):
    out = tmp_path / "o"
    result = cli("ep-cable", "--set", "time.end_time_s=0.5", "--out", str(out),
                 "-ep_ts_type", "beuler", "-ep_ts_adapt_type", "none")
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["results"]["ep"]["scheme"] == "beuler"
    assert summary["results"]["ep"]["steps"] == 5          # fixed dt 0.1 s over 0.5 s


def test_a_failed_run_leaves_the_previous_output_and_no_partial(tmp_path):
    """A failure inside ``with RunOutput(...)`` removes DIR.partial and keeps the DIR of the
    last complete run as it was; a finished run replaces it."""
    from mpi4py import MPI
    from parallel_gut.io.output import RunOutput

    out = tmp_path / "run"
    with RunOutput(out, MPI.COMM_SELF) as first:
        first.path("kept.txt").write_text("first run")
        first.finish({"run": 1})
    with pytest.raises(RuntimeError, match="solver blew up"):
        with RunOutput(out, MPI.COMM_SELF) as second:
            second.path("half.txt").write_text("half written")
            raise RuntimeError("solver blew up")
    assert not (tmp_path / "run.partial").exists()
    assert (out / "kept.txt").read_text() == "first run"
    assert not (out / "half.txt").exists()


@pytest.mark.slow
def test_form_compiler_log_is_quiet_unless_verbose(tmp_path):
    """A first run (empty JIT cache) prints one line of ours about compiling, none of the
    compiler's build log; -v shows the build log."""
    import os
    import subprocess
    import sys
    from conftest import ROOT
    args = ["ep-cable", "--set", "time.end_time_s=0.2", "--set", "output.fields=false"]
    outputs = {}
    for name, extra in (("quiet", []), ("verbose", ["-v"])):
        cache = tmp_path / f"cache-{name}"          # an empty JIT cache: forms are compiled
        env = dict(os.environ, PYTHONPATH=str(ROOT), HOME=str(cache), XDG_CACHE_HOME=str(cache))
        result = subprocess.run([sys.executable, "-m", "parallel_gut", *args, *extra, "--out",
                                 str(tmp_path / name)], env=env, capture_output=True, text=True,
                                timeout=600)
        assert result.returncode == 0, result.stderr
        outputs[name] = result.stdout + result.stderr
    quiet, verbose = outputs["quiet"], outputs["verbose"]
    assert quiet.count("compiling forms") == 1 and "INFO" not in quiet and "gcc" not in quiet
    assert "compiling forms" not in verbose
    from parallel_gut import compat
    if compat.versions()["dolfinx"].startswith("0.5"):
        # dolfinx 0.5's setuptools logs every gcc call; on 0.9 the build logs nothing at INFO
        assert "libffcx_" in verbose


def test_results_command_exits_3_when_a_scene_fails(tmp_path, monkeypatch, capsys):
    """A scene of `results` that fails numerically ends the command as `run` would: exit 3,
    one `failed:` line naming the failure, no page written (and no traceback)."""
    from parallel_gut import cli, simulation
    from parallel_gut.failures import EXIT_NUMERICAL, NumericalFailure

    def diverge(cfg, out, comm, restart=None):
        raise NumericalFailure("mechanics: no convergence after 8 cut-backs", step="mechanics",
                               time_s=171.0, quantity="u")
    monkeypatch.setattr(simulation, "run_scene", diverge)
    page = tmp_path / "page.md"
    status = cli.main(["results", "--runs", str(tmp_path / "runs"), "--out", str(page)])
    err = capsys.readouterr().err
    assert status == EXIT_NUMERICAL == 3
    assert "failed: results: mechanics: no convergence" in err and "t = 171 s" in err
    assert not page.exists()


@pytest.mark.parametrize("order", [0, 1])
def test_set_overrides_the_preset_in_any_order(order):
    """The chain is scene -> preset -> --set: a --set value wins over the preset's (it used
    to be merged under it, so `--set scene.preset=full --set time.end_time_s=...` silently
    ran the preset's 680 s), while the preset's other values still apply."""
    sets = ["scene.preset=full", "time.end_time_s=650.0"]
    cfg = config.load("mesentery", sets[::-1] if order else sets)
    assert cfg.time.end_time_s == 650.0
    assert cfg.warmup.duration_s == 640.0
    assert cfg.geometry.tube.mesh_size_cm == 0.12
    assert config.load("mesentery").time.end_time_s != 650.0


def test_results_runs_the_scenes_at_the_chosen_preset_and_refuses_a_mix(tmp_path, monkeypatch,
                                                                         capsys):
    """`results --preset medium` runs every scene at the medium preset's mesh; a stored run
    of another preset in the same --runs directory is one clear error (exit 2), not a page
    that mixes resolutions; an interrupted stored run is run again, complete ones are kept;
    an unknown preset fails before anything runs."""
    from parallel_gut import cli, simulation
    ran = {}

    def record(cfg, out, comm, restart=None):
        ran[cfg.scene.name] = cfg.geometry.tube.mesh_size_cm
        out.mkdir(parents=True)
        (out / "summary.json").write_text(json.dumps({"config": {"scene": {
            "preset": cfg.scene.preset}}}))
        if len(ran) == 5:       # all five ran: stop before the page is drawn
            raise SystemExit(0)
    monkeypatch.setattr(simulation, "run_scene", record)
    with pytest.raises(SystemExit):
        cli.main(["results", "--runs", str(tmp_path / "runs"), "--preset", "medium",
                  "--out", str(tmp_path / "page.md")])
    assert set(ran.values()) == {0.2} and len(ran) == 5
    status = cli.main(["results", "--runs", str(tmp_path / "runs"),
                       "--out", str(tmp_path / "page.md")])
    err = capsys.readouterr().err
    assert status == 2 and "was run at preset 'medium', not 'coarse'" in err
    # an interrupted run of the right preset is not complete: it is run again
    interrupted = tmp_path / "runs" / "adhesion" / "summary.json"
    interrupted.write_text(json.dumps({"interrupted": True,
                                       "config": {"scene": {"preset": "medium"}}}))

    def stop(cfg, out, comm, restart=None):
        raise SystemExit(cfg.scene.name)
    monkeypatch.setattr(simulation, "run_scene", stop)
    with pytest.raises(SystemExit) as rerun:
        cli.main(["results", "--runs", str(tmp_path / "runs"), "--preset", "medium",
                  "--out", str(tmp_path / "page.md")])
    assert rerun.value.code == "adhesion"       # the other four are complete: kept
    status = cli.main(["results", "--runs", str(tmp_path / "other"), "--preset", "finest",
                       "--out", str(tmp_path / "page.md")])
    assert status == 2 and "no preset 'finest'" in capsys.readouterr().err
    assert not (tmp_path / "other").exists() and not (tmp_path / "page.md").exists()


def test_every_preset_states_its_error_and_cost_and_the_note_stays_out_of_the_config(capsys):
    """`scenes` prints each coupled-scene preset's note (its measured error and cost); the
    note is text for people: loading the preset ignores it (an unknown key would be an
    error), and the scenes built on mesentery inherit the notes."""
    from parallel_gut import cli
    notes = config.preset_notes("mesentery")
    assert set(notes) == {"coarse", "medium", "medium-contact", "full", "paper"} and all("%" in n or "h" in n
                                                             for n in notes.values())
    assert config.preset_notes("adhesion") == notes
    for preset in notes:
        config.load("adhesion", [f"scene.preset={preset}"])
    assert cli.main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert all(f"{p:8s} {n}" in out for p, n in notes.items())
