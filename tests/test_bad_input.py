"""Bad input, everywhere (issue 12, point 6 and 7).

* Hostile values (NaN, +-inf, negative, huge, wrong type, empty) on random keys of a cheap
  scene (ep-cable, 0.3 s, no fields): the command line ends with exit 0 and a finite summary,
  or with exit 2, exactly one ``error:`` line naming the key, and no output directory -- on
  one rank and on two. The keys are found by walking the scene's configuration
  (``config.to_dict``), so a new key is covered without touching this file.
* Every numeric key has a range (min and max) in the schema.
* A mesh that cannot fit in memory is refused before meshing, naming the keys to change.
* An unwritable or full output directory: exit 2, one ``error:`` line, earlier results kept.
* One rank fails, all exit: an exception injected on rank 1 only ends both ranks, with the
  message, within a timeout (never a hang).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import ROOT, run_cli
from parallel_gut import config
from parallel_gut.config import ConfigError

SCENE = "ep-cable"
BASE = ["time.end_time_s=0.3", "output.fields=false"]

# TOML literals for --set: not finite, negative, huge, wrong type, empty
HOSTILE = ["nan", "inf", "-inf", "-1", "-1e9", "1e12", "1e300", "9223372036854775807",
           "123456789012345678901234567890", "'abc'", "true", "[]", "''", "{}", "[1, 'x']"]


def config_keys(node, prefix=""):
    """Every table and value of a configuration dictionary, as dotted keys."""
    for name, value in node.items():
        key = f"{prefix}{name}"
        yield key
        if isinstance(value, dict):
            yield from config_keys(value, key + ".")


KEYS = sorted(config_keys(config.to_dict(config.load(SCENE, BASE))))


def error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error")]


def strict_json(path: Path):
    """summary.json parsed with NaN/Infinity refused (a finite summary)."""
    def refuse(constant):
        raise ValueError(f"non-finite {constant} in {path}")
    return json.loads(path.read_text(), parse_constant=refuse)


def numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def check_outcome(result, key: str, out: Path) -> None:
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    if result.returncode == 0:
        summary = strict_json(out / "summary.json")
        assert all(math.isfinite(x) for x in numbers(summary))
        assert summary["time_window_s"][1] > 0
    else:
        assert result.returncode == 2, (key, result.returncode, result.stderr[-3000:])
        errors = error_lines(result.stderr)
        assert len(errors) == 1 and errors[0].startswith("error: "), (key, result.stderr)
        assert key in errors[0], (key, errors[0])
        assert not out.exists()
    assert not out.with_name(out.name + ".partial").exists()


def _hostile_run(key: str, value: str, ranks: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        args = [SCENE, *sum((["--set", s] for s in BASE), []), "--set", f"{key}={value}",
                "--out", str(out)]
        result = run_cli(args, tmp, ranks=ranks, timeout=180)
        check_outcome(result, key, out)


@pytest.mark.slow
@settings(max_examples=20, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS), value=st.sampled_from(HOSTILE))
def test_hostile_value_on_a_random_key(key, value):
    _hostile_run(key, value, ranks=1)


@pytest.mark.slow
@pytest.mark.serial
@settings(max_examples=4, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS), value=st.sampled_from(HOSTILE))
def test_hostile_value_on_two_ranks(key, value):
    _hostile_run(key, value, ranks=2)


def test_every_hostile_value_on_every_key_is_refused_naming_it_or_valid():
    """In process, exhaustively (every key x every hostile value, a few seconds):
    config.load either raises a ConfigError whose message names the key, or gives a config
    whose numbers are all finite (what the command line then runs)."""
    wrong = []
    for key in KEYS:
        for value in HOSTILE:
            try:
                cfg = config.load(SCENE, [*BASE, f"{key}={value}"])
            except ConfigError as err:
                if key not in str(err):
                    wrong.append((key, value, str(err)))
                continue
            if not all(math.isfinite(x) for x in numbers(config.to_dict(cfg))):
                wrong.append((key, value, "accepted with a non-finite number"))
    assert not wrong, wrong


# --------------------------------------------------------------------------------------------
# The schema: every key has a type and a range
FREE_STRINGS = {"SceneInfo.name", "SceneInfo.description", "SceneInfo.base",
                "SceneInfo.preset", "Probe.name"}   # checked in validate() or free text


def _schema_fields(cls, seen=None):
    seen = set() if seen is None else seen
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = typing.get_args(tp)
        if dataclasses.is_dataclass(tp):
            if tp not in seen:
                seen.add(tp)
                yield from _schema_fields(tp, seen)
        elif typing.get_origin(tp) is list and dataclasses.is_dataclass(args[0]):
            yield from _schema_fields(args[0], seen)
        else:
            yield cls, f, tp


def test_every_numeric_key_has_a_range_and_every_string_a_choice():
    missing = []
    for cls, f, tp in _schema_fields(config.Config):
        meta = f.metadata
        item = typing.get_args(tp)[0] if typing.get_origin(tp) is list else tp
        name = f"{cls.__name__}.{f.name}"
        if item in (int, float) and (meta.get("min") is None or meta.get("max") is None):
            missing.append(name)
        if item is str and meta.get("choices") is None and name not in FREE_STRINGS \
                and f.name != "physics":
            missing.append(name)
    assert not missing, f"keys without a range or choices: {missing}"


def test_all_scenes_and_presets_still_load():
    for name in config.builtin_scenes():
        config.load(name)
    config.load("mesentery", ["scene.preset=full"])


def test_the_removed_pairing_tolerance_is_refused_naming_its_replacement(cli, tmp_path):
    """contact.pairing_tolerance_cm (unused since issue 8: the residual test alone judges the
    pairing rounds) is refused, by --set and in a TOML file alike: one error line naming
    the key that bounds the rounds now, exit 2, nothing written."""
    assert "pairing_tolerance_cm" not in {f.name for f in dataclasses.fields(config.ContactConfig)}
    with pytest.raises(ConfigError, match="contact.max_pairing_iterations"):
        config.load("mesentery", ["contact.pairing_tolerance_cm=0.001"])
    scene = tmp_path / "old.toml"
    scene.write_text('[scene]\nbase = "mesentery"\n[contact]\npairing_tolerance_cm = 0.0\n')
    for args in (["mesentery", "--set", "contact.pairing_tolerance_cm=0.001"], [str(scene)]):
        out = tmp_path / "out"
        result = cli(*args, "--out", str(out), timeout=120)
        assert result.returncode == 2, result.stderr[-2000:]
        errors = error_lines(result.stderr)
        assert len(errors) == 1, errors
        assert errors[0].startswith("error: contact.pairing_tolerance_cm: removed"), errors
        assert "contact.max_pairing_iterations" in errors[0], errors
        assert "Traceback" not in result.stderr and not out.exists()


def test_a_tie_needs_its_zone_and_a_stiffness():
    """contact.tie_zone names a zone the geometry has, with a positive K_tie: a tie on a
    tube without that zone, or without stiffness, would silently hold nothing."""
    with pytest.raises(ConfigError, match="contact.tie_zone"):
        config.load("mesentery", ["contact.tie_zone=adhesion",
                                  "contact.tie_stiffness_kPa_per_cm=50"])
    with pytest.raises(ConfigError, match="contact.tie_stiffness_kPa_per_cm"):
        config.load("adhesion", ["contact.tie_stiffness_kPa_per_cm=0"])


# --------------------------------------------------------------------------------------------
# The mesh's size, before meshing
@pytest.mark.parametrize("scene,sets,keys", [
    ("ep-cable", ["geometry.slab.cells_along=1000000", "geometry.slab.cells_across=1000"],
     ["geometry.slab.cells_along", "geometry.slab.cells_across"]),
    ("mesentery", ["geometry.tube.mesh_size_cm=0.002", "geometry.tube.contact_mesh_size_cm=0.002"],
     ["geometry.tube.mesh_size_cm", "geometry.tube.contact_mesh_size_cm"]),
    ("hertz", ["hertz.mesh_size_contact_cm=1e-6"], ["hertz.mesh_size_contact_cm"]),
])
def test_a_mesh_that_cannot_fit_is_refused_before_meshing(cli, tmp_path, scene, sets, keys):
    out = tmp_path / "out"
    result = cli(scene, *sum((["--set", s] for s in sets), []), "--out", str(out), timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and all(k in errors[0] for k in keys), errors
    assert "cells" in errors[0] and "GiB" in errors[0]
    assert not out.exists() and not (tmp_path / "out.partial").exists()


def test_cell_estimate_is_a_calibrated_low_estimate():
    """gmsh meshes of two U-tubes (rank 0 only, no dolfinx): the estimate is at most the
    actual count, and within a factor 1.5 of it; the slab's is exact."""
    import gmsh
    from parallel_gut.mesh import estimate, u_tube
    for sets in (["geometry.tube.mesh_size_cm=0.6", "geometry.tube.contact_mesh_size_cm=0.4"],
                 ["geometry.tube.mesh_size_cm=0.4", "geometry.tube.limb_length_cm=4",
                  "geometry.tube.outer_radius_cm=0.8", "geometry.tube.wall_thickness_cm=0.4",
                  "geometry.tube.limb_spacing_cm=1.8", "geometry.tube.bend_radius_cm=0.9"]):
        cfg = config.load("ep-tube", sets)
        tube = cfg.geometry.tube
        gmsh.initialize()
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.model.add("estimate")
            u_tube._gmsh_model(cfg.geometry, u_tube.tube_centreline(cfg.geometry),
                               tube.outer_radius_cm, tube.outer_radius_cm - tube.wall_thickness_cm)
            actual = sum(len(t) for t in gmsh.model.mesh.getElements(3)[1])
        finally:
            gmsh.finalize()
        cells = estimate.estimate_cells(cfg)
        assert cells <= actual <= 1.5 * cells, (sets, cells, actual)
    assert estimate.estimate_cells(config.load("ep-cable")) == 6 * 100 * 2 * 2


# --------------------------------------------------------------------------------------------
# The output directory
def test_output_under_a_file_is_refused_up_front(cli, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    out = blocker / "run"
    result = cli(SCENE, *sum((["--set", s] for s in BASE), []), "--out", str(out))
    assert result.returncode == 2, result.stderr[-2000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and str(out) in errors[0], errors
    assert "Traceback" not in result.stderr
    assert blocker.read_text() == "not a directory"


def _earlier_run(out: Path) -> None:
    out.mkdir(parents=True)
    (out / "summary.json").write_text('{"earlier": true}')


def _run_with_file_size_limit(args, cwd, limit: int, ranks: int = 1):
    """The CLI with RLIMIT_FSIZE = ``limit``: a write past it fails with EFBIG ("File too
    large"), as on a full disk (Python ignores SIGXFSZ). MPI's own shared-memory files
    would hit the limit too: PMIx keeps its store in memory (gds hash), ranks talk TCP."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT))
    for key in list(env):
        if key.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte", "PMI_")):
            env.pop(key)
    # TCP over loopback only: OpenMPI 5 (Debian 13) excludes 127.0.0.1 from TCP by default,
    # and a chroot may have no other interface.
    env.update(PMIX_MCA_gds="hash", OMPI_MCA_btl="self,tcp", OMPI_MCA_btl_tcp_if_include="lo")
    cmd = [sys.executable, "-m", "parallel_gut", *args]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE,
                                                                (limit, limit)))


@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=[pytest.mark.serial, pytest.mark.slow])])
def test_a_full_disk_during_the_run_keeps_the_earlier_results(tmp_path, ranks):
    """The probe tables outgrow the limit mid-run (1000 lumen probes, 20 KB per line; the
    traces, a line per EP step, fill first): exit 2, one error line naming the file and the
    file system's complaint, no partial directory, and the earlier complete run in DIR
    untouched."""
    out = tmp_path / "run"
    _earlier_run(out)
    args = [SCENE, "--set", "time.end_time_s=2", "--set", "output.fields=false",
            "--set", "output.lumen_probes=1000", "--out", str(out)]
    result = _run_with_file_size_limit(args, tmp_path, limit=200_000, ranks=ranks)
    assert result.returncode == 2, result.stderr[-3000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and "File too large" in errors[0] and str(out) in errors[0], errors
    assert "traces.csv" in errors[0] or "probes.csv" in errors[0]
    assert "Traceback" not in result.stderr
    assert (out / "summary.json").read_text() == '{"earlier": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_full_disk_up_front_is_refused_before_building(tmp_path):
    out = tmp_path / "run"
    _earlier_run(out)
    args = [SCENE, *sum((["--set", s] for s in BASE), []), "--out", str(out)]
    result = _run_with_file_size_limit(args, tmp_path, limit=4096)
    assert result.returncode == 2, result.stderr[-3000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and "cannot be written" in errors[0], errors
    assert (out / "summary.json").read_text() == '{"earlier": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_failed_finish_puts_the_earlier_run_back(tmp_path, monkeypatch):
    """The last step (moving DIR.partial onto DIR) failing leaves the earlier DIR."""
    from mpi4py import MPI
    from parallel_gut.io import output as output_mod
    out = tmp_path / "run"
    _earlier_run(out)
    real_replace = os.replace

    def failing_replace(src, dst):
        if str(src).endswith(".partial"):
            raise OSError(28, "No space left on device", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(output_mod.os, "replace", failing_replace)
    with pytest.raises(output_mod.OutputError, match="No space left on device"):
        with output_mod.RunOutput(out, MPI.COMM_SELF) as run:
            run.path("new.txt").write_text("new")
            run.finish({"new": True})
    assert (out / "summary.json").read_text() == '{"earlier": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


# --------------------------------------------------------------------------------------------
# One rank fails, all exit
INJECT = textwrap.dedent("""
    # Test-only: make one function raise on rank 1 only, then run the command line.
    import sys
    from mpi4py import MPI
    import parallel_gut.cli as cli
    import parallel_gut.simulation as simulation
    from parallel_gut.config import ConfigError
    where, kind = sys.argv[1], sys.argv[2]
    cli.EXIT_WAIT_S = 5.0
    errors = {"bug": RuntimeError, "input": ConfigError,
              "disk": lambda text: OSError(28, "No space left on device", text)}

    def wrap(function):
        def raising(*args, **kwargs):
            if MPI.COMM_WORLD.rank == 1:
                raise errors[kind]("injected failure on rank 1")
            return function(*args, **kwargs)
        return raising

    if where == "build":
        simulation.build = wrap(simulation.build)
    else:                               # the first output after the start, inside the run
        real = simulation.Recorder.record
        calls = []
        def record(self, *args, **kwargs):
            calls.append(1)
            if len(calls) == 2 and MPI.COMM_WORLD.rank == 1:
                raise errors[kind]("injected failure on rank 1")
            return real(self, *args, **kwargs)
        simulation.Recorder.record = record
    sys.exit(cli.main(sys.argv[3:]))
""")


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize("where,kind", [("build", "bug"), ("loop", "bug"), ("loop", "input"),
                                        ("loop", "disk")])
def test_one_rank_fails_all_exit(tmp_path, where, kind):
    """An exception on rank 1 only -- a bug (MPI_Abort(1) from cli._run), an input error or
    a failed write (OSError) that rank 1 alone reports (exit 2 there; the exit barrier then
    aborts rank 0, which waits in a collective) -- ends both ranks with the message, well
    within the timeout. The loop cases write fields: the failing rank must not enter the
    collective XDMF close (that hung the run before: more than 90 s, no message)."""
    script = tmp_path / "inject.py"
    script.write_text(INJECT)
    out = tmp_path / "out"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT))
    cmd = ["mpirun", "-n", "2", sys.executable, str(script), where, kind, SCENE,
           "--set", "time.end_time_s=0.5", "--set", "output.fields=true", "--out", str(out)]
    result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == (1 if kind == "bug" else 2), result.stderr[-3000:]
    assert "injected failure on rank 1" in result.stderr, result.stderr[-3000:]
    assert not out.exists() and not (tmp_path / "out.partial").exists()
