"""The command line a new user meets: PETSc options never swallow a scene name, unused PETSc
options are reported, `show`, `bench list`, `--version`, the provenance of every
summary.json, and `results` never replacing a page of another preset."""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import tomllib

import pytest

from conftest import ROOT, run_cli
from parallel_gut import config
from parallel_gut.cli import results_page, split_petsc_args


# --------------------------------------------------------------------------------------------
# PETSc options on the command line
def test_a_flag_option_does_not_take_the_scene_as_its_value(tmp_path, monkeypatch):
    """`-snes_monitor ep-cable`: PETSc's own rule would make ep-cable the option's value
    (and run the default scene); ours keeps every positional argument of ours."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    assert split_petsc_args(["-snes_monitor", "ep-cable"]) == (["ep-cable"], ["-snes_monitor"])
    assert split_petsc_args(["-log_view", "my.toml"]) == (["my.toml"], ["-log_view"])
    assert split_petsc_args(["-log_view", "bench", "hertz"]) == (["bench", "hertz"],
                                                                 ["-log_view"])
    assert split_petsc_args(["report", "-ksp_view", "runs"]) == (["report", "runs"],
                                                                 ["-ksp_view"])
    # a value that is not ours stays the option's, numbers (negative too) included
    assert split_petsc_args(["ep-cable", "-ep_ts_type", "bdf", "-mech_snes_max_it", "-1",
                             "-ep_ts_monitor", "--out", "d"]) == (
        ["ep-cable", "--out", "d"], ["-ep_ts_type", "bdf", "-mech_snes_max_it", "-1",
                                     "-ep_ts_monitor"])


def test_everything_after_a_bare_double_dash_goes_to_petsc_verbatim():
    ours, petsc = split_petsc_args(["ep-cable", "--set", "a.b=-1", "--", "-viewer_binary_filename",
                                    "ep-cable", "--out", "-ksp_rtol", "1e-9"])
    assert ours == ["ep-cable", "--set", "a.b=-1"]
    assert petsc == ["-viewer_binary_filename", "ep-cable", "--out", "-ksp_rtol", "1e-9"]


@pytest.fixture(scope="module")
def trap_run(tmp_path_factory):
    """ep-cable, 0.3 s on 2 ranks, with a PETSc flag before the scene name, a used option
    before `--`, a used and an unused one after it."""
    tmp = tmp_path_factory.mktemp("trap")
    result = run_cli(["-snes_monitor", "ep-cable", "--set", "time.end_time_s=0.3", "--set",
                      "output.fields=false", "--out", str(tmp / "out"), "-ep_ts_adapt_type",
                      "none", "--", "-ep_ts_type", "beuler", "-ep_ts_monitr"], tmp, ranks=2,
                     timeout=300)
    assert result.returncode == 0, result.stderr
    return result, json.loads((tmp / "out" / "summary.json").read_text())


def test_the_trap_runs_the_named_scene_with_the_options(trap_run):
    result, summary = trap_run
    assert summary["scene"] == "ep-cable"
    assert summary["results"]["ep"]["scheme"] == "beuler"     # given after `--`
    assert summary["results"]["ep"]["steps"] == 3              # fixed dt 0.1 s: adapt none


def test_unused_petsc_options_are_reported_by_name_and_used_ones_not(trap_run):
    """ep-cable's solvers read -ep_* options: -snes_monitor (no prefix) and the misspelled
    -ep_ts_monitr are never used, -ep_ts_type and -ep_ts_adapt_type are. Once each: rank 0
    reports."""
    result, _ = trap_run
    warnings = [ln for ln in result.stderr.splitlines() if ln.startswith("warning: PETSc")]
    assert [w.split()[3] for w in warnings] == ["-snes_monitor", "-ep_ts_monitr"], warnings
    assert all("was never used" in w for w in warnings)
    assert "-ep_ts_type" not in result.stderr and "-ep_ts_adapt_type" not in result.stderr


def test_every_summary_records_its_provenance(trap_run):
    _, summary = trap_run
    prov = summary["provenance"]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert prov["git"]["commit"] == head and isinstance(prov["git"]["dirty"], bool)
    import gmsh
    from parallel_gut import __version__, mesh
    assert prov["package"] == {"name": "parallel_gut", "version": __version__}
    assert prov["gmsh"] == gmsh.__version__
    assert prov["mesh_key"] == mesh.mesh_key(config.load("ep-cable").geometry)
    assert prov["host"] == socket.gethostname()
    assert "-snes_monitor ep-cable --set time.end_time_s=0.3" in prov["command_line"]
    assert prov["petsc_options"]["in_force"]["ep_ts_type"] == "beuler"
    assert prov["petsc_options"]["given"][-3:] == ["-ep_ts_type", "beuler", "-ep_ts_monitr"]


def test_provenance_outside_a_checkout_records_no_commit(tmp_path, monkeypatch):
    """An installed package (no pyproject beside it), or one lying inside another git
    repository: commit and dirty flag are null, and gathering does not fail."""
    from parallel_gut.io import provenance
    monkeypatch.setattr(provenance, "CHECKOUT", tmp_path)
    assert provenance.git_state() == {"commit": None, "dirty": None}
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    inside = tmp_path / "site-packages"
    inside.mkdir()
    (inside / "pyproject.toml").write_text("")
    monkeypatch.setattr(provenance, "CHECKOUT", inside)
    assert provenance.git_state() == {"commit": None, "dirty": None}
    assert provenance.gather({"config": config.to_dict(config.load("ep-cable"))})["git"] == \
        {"commit": None, "dirty": None}


def test_the_regression_comparison_ignores_the_provenance():
    import sys
    sys.path.insert(0, str(ROOT / "tests" / "regression"))
    try:
        import compare_runs
    finally:
        sys.path.remove(str(ROOT / "tests" / "regression"))
    ignored = lambda key: any(part in key for part in compare_runs.IGNORED)  # noqa: E731
    assert ignored("provenance") and not ignored("results")


# --------------------------------------------------------------------------------------------
# show, bench list, --version
def _flat(tree, prefix=""):
    """The leaf keys of a to_dict() tree, lists of tables item by item."""
    for key, value in tree.items():
        if isinstance(value, dict) and key != "diffusivity_factor":
            yield from _flat(value, f"{prefix}{key}.")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, item in enumerate(value):
                yield from _flat(item, f"{prefix}{key}[{i}].")
        else:
            yield f"{prefix}{key}"


def test_show_prints_every_resolved_key_with_its_unit(capsys):
    from parallel_gut import cli
    assert cli.main(["show", "hernia-moderate", "--set", "time.end_time_s=300"]) == 0
    lines = capsys.readouterr().out.splitlines()
    shown = {ln.split(" = ")[0]: ln for ln in lines}
    cfg = config.load("hernia-moderate", ["time.end_time_s=300"])
    assert set(shown) == set(_flat(config.to_dict(cfg))) and len(shown) == len(lines)
    assert shown["time.end_time_s"].split("#")[0].split() == ["time.end_time_s", "=", "300.0"]
    assert "# [s] " in shown["time.end_time_s"]                      # the --set value, in s
    assert "= 0.1" in shown["ep.dt_s"] and "# [s]" in shown["ep.dt_s"]
    assert "# [kPa/cm]" in shown["contact.penalty_kPa_per_cm"]
    assert shown["geometry.zones[1].kind"].startswith('geometry.zones[1].kind = "strangulation"')
    assert "# [-]" in shown["coupling.mechanics_every"]               # a count: no unit
    assert shown["scene.physics"].startswith('scene.physics = ["ep", "mechanics", "contact"]')


def test_show_with_a_bad_key_is_one_error_line(capsys):
    from parallel_gut import cli
    assert cli.main(["show", "ep-cable", "--set", "ep.no_such_key=1"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("error: ep.no_such_key: unknown key")


def test_bench_list_names_every_benchmark_on_one_line(capsys):
    from parallel_gut import cli
    from parallel_gut.bench import BENCHMARKS
    assert cli.main(["bench", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == sorted(BENCHMARKS)
    hertz = next(ln for ln in lines if ln.split()[0] == "hertz")
    assert "Hertz" in hertz and len(hertz.split()) > 4


def test_version_names_the_package_and_its_stack(capsys):
    import dolfinx
    from petsc4py import PETSc
    from parallel_gut import __version__, cli
    assert cli.main(["--version"]) == 0
    out = capsys.readouterr().out
    petsc = ".".join(str(v) for v in PETSc.Sys.getVersion())
    assert out.startswith(f"parallel_gut {__version__} (dolfinx {dolfinx.__version__}, "
                          f"PETSc {petsc}, ") and out.count("\n") == 1
    # pyproject takes its version from the same constant
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "parallel_gut.__version__"}


# --------------------------------------------------------------------------------------------
# results: one page per preset
def test_the_results_page_is_named_after_its_preset():
    assert str(results_page("paper")) == "docs/results.md"           # the page the docs cite
    assert str(results_page("medium")) == "docs/results-medium.md"
    assert str(results_page("coarse")) == str(results_page("")) == "docs/results-coarse.md"
    assert str(results_page("full")) == "docs/results-full.md"


@pytest.mark.parametrize("preset,args,committed", [
    ("coarse", [], "results-medium.md"),                # default page, holding a medium page
    ("medium", ["--preset", "medium"], "results-coarse.md"),
    ("coarse", ["--out", "docs/mine.md"], "results-medium.md"),
    ("coarse", ["--out", "docs/mine.md"], "../README.md"),   # not a results page at all
])
def test_results_never_replaces_a_page_of_another_preset(tmp_path, monkeypatch, capsys,
                                                         preset, args, committed):
    """A page recording another preset (or none) is one error line, exit 2, before any scene
    runs; the page stays byte for byte."""
    from parallel_gut import cli, simulation

    def must_not_run(*a, **k):
        raise AssertionError("a scene ran")
    monkeypatch.setattr(simulation, "run_scene", must_not_run)
    monkeypatch.chdir(tmp_path)
    page = tmp_path / (args[1] if "--out" in args else results_page(preset))
    page.parent.mkdir(parents=True)
    shutil.copyfile(ROOT / "docs" / committed, page)
    before = page.read_bytes()
    status = cli.main(["results", "--runs", str(tmp_path / "runs"), *args])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith("error: results: ") and err.count("\n") == 1, err
    assert str(page.relative_to(tmp_path)) in err
    assert ("not a results page" in err) if committed == "../README.md" else \
        (f"is the page of preset {'coarse' if preset == 'medium' else 'medium'!r}" in err)
    assert page.read_bytes() == before and not (tmp_path / "runs").exists()


def test_a_results_page_records_its_preset_on_its_first_line(tmp_path):
    from parallel_gut.post import results
    page = tmp_path / "page.md"
    page.write_text(results.PRESET_MARK.format(preset="medium-contact") + "\n# The five\n")
    assert results.recorded_preset(page) == "medium-contact"
    # pages written before the mark: their "Generated by" line
    assert results.recorded_preset(ROOT / "docs" / "results-medium.md") == "medium"
    assert results.recorded_preset(ROOT / "docs" / "results.md") == "paper"
    assert results.recorded_preset(ROOT / "docs" / "results-coarse.md") == "coarse"
