"""Hostile input to the coupled scenes, hostile files, hostile checkpoints (issue 26, item 4).

Every case ends with exit 0 and a finite summary, or with exit 2 and exactly one
``error:`` line naming the key or file and the cause -- no traceback, no output directory
(an earlier one untouched, byte for byte) -- on one rank and on two.

* The keys of ``mesentery`` and of each pathology scene (zones, tie, hernia ring, contact,
  presets): every hostile value on every key in process (the configuration is refused, or
  valid with finite numbers, a mesh that fits and zones that lie on the tube), and a
  property-based sample of them through the command line over a short window.
* Hostile TOML files: too large, a device, not UTF-8, nested too deeply, huge arrays,
  duplicate keys, wrong types inside zone tables.
* Hostile checkpoints for ``--restart``: truncated, altered, from another format version,
  scene or physics (a warm-up), a file, a run folder, a folder that cannot be read.
* Geometry lengths below their physical lower bound (MIN_LENGTH_CM): refused at validation,
  never a mesher's abort (``geometry.slab.length_cm=1e-300`` ended in MPI_ABORT, exit 1).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import child_env, cli_command, read_summary, run_cli
from parallel_gut import config
from parallel_gut.config import ConfigError
from parallel_gut.config.schema import MIN_LENGTH_CM
from test_bad_input import (HOSTILE, check_outcome, config_keys, error_lines, numbers,
                            strict_json)

SCENES = ("mesentery", "hernia-moderate", "hernia-severe", "adhesion")
#: tables of the pathologies: the CLI sample draws the pathology scenes' keys from these
PATHOLOGY_TABLES = ("geometry.zones", "contact.", "mechanics.constriction.", "mechanics.robin.",
                    "mechanics.material.", "ep.diffusivity_factor", "ep.zone_diffusivity",
                    "presets", "scene.preset")
#: a short window of a coupled scene: the EP from rest (no warm-up computed and stored for
#: each changed EP or mesh), the pathologies' preparation (the hernia ring closes), one
#: coupling time (t = 1 s), outputs; a step that cannot be solved gives up after 2 cut-backs
WINDOW = ["warmup.duration_s=0", "time.end_time_s=1.0", "time.output_interval_s=0.5",
          "output.fields=false", "output.traces=false", "mechanics.increments.max_cutbacks=2"]


def _sets(items):
    return [a for s in items for a in ("--set", s)]


def scene_keys(scene: str) -> list[str]:
    """Every key of the scene's resolved configuration, and of its presets' tables."""
    keys = set(config_keys(config.to_dict(config.load(scene))))
    for name, table in config.presets(scene).items():
        keys |= {f"presets.{name}"} | {f"presets.{name}.{k}" for k in config_keys(table)}
    return sorted(keys | {"presets"})


def _flat(scene: str) -> dict:
    out, stack = {}, [("", config.to_dict(config.load(scene)))]
    while stack:
        prefix, node = stack.pop()
        for name, value in node.items():
            out[prefix + name] = value
            if isinstance(value, dict):
                stack.append((f"{prefix}{name}.", value))
    return out


def own_keys(scene: str) -> list[str]:
    """The keys of a pathology scene that its base does not test already: those of the
    pathology tables, and those whose value differs from mesentery's."""
    healthy, here = _flat("mesentery"), _flat(scene)
    return [k for k in scene_keys(scene)
            if k.startswith(PATHOLOGY_TABLES) or here.get(k) != healthy.get(k)]


#: the keys fuzzed: every key of mesentery, the pathology scenes' own keys
KEYS = {scene: scene_keys(scene) if scene == "mesentery" else own_keys(scene)
        for scene in SCENES}
CLI_KEYS = [(scene, key) for scene in SCENES for key in KEYS[scene]]


def _zones_on_the_tube(cfg) -> None:
    """Zones are mapped onto the tube's centreline at build time (GeometryError naming the
    zone, exit 2): the same mapping, without meshing."""
    from parallel_gut.mesh.domain import GeometryError, zone_intervals
    from parallel_gut.mesh.u_tube import tube_centreline
    if cfg.geometry.kind != "u-tube" or not cfg.geometry.zones:
        return
    try:
        zone_intervals(cfg.geometry.zones, tube_centreline(cfg.geometry))
    except GeometryError as err:
        assert str(err).startswith("geometry.zones["), err


def _refused_naming(sets, key: str, scene: str) -> str | None:
    """None if ``sets`` on ``scene`` is refused naming ``key`` or loads to a runnable
    configuration (finite, a mesh that fits, zones on the tube); else what went wrong."""
    from parallel_gut.mesh.estimate import check_memory
    try:
        cfg = config.load(scene, sets)
        if not all(math.isfinite(x) for x in numbers(config.to_dict(cfg))):
            return "accepted with a non-finite number"
        check_memory(cfg)
        _zones_on_the_tube(cfg)
    except ConfigError as err:
        return None if key in str(err) and "\n" not in str(err) else str(err)
    return None


@pytest.mark.parametrize("scene", [SCENES[0], *(pytest.param(s, marks=pytest.mark.slow)
                                                 for s in SCENES[1:])])
def test_every_hostile_value_on_every_key_of_a_coupled_scene(scene):
    """In process, exhaustively: every key of the scene (its presets' included; of a
    pathology scene, its own keys) x every hostile value is refused with one line naming
    the key, or gives a runnable config."""
    wrong = [(key, value, why) for key in KEYS[scene] for value in HOSTILE
             if (why := _refused_naming([f"{key}={value}"], key, scene))]
    assert not wrong, wrong[:20]


# --------------------------------------------------------------------------------------------
# Zone tables, property-based, in process
_ZONE_VALUES = {
    "kind": st.sampled_from(["'adhesion'", "'strangulation'", "'pre_strangulation'",
                             "'healthy'", "3", "''"]),
    "limb": st.sampled_from(["''", "'A'", "'B'", "'C'", "1"]),
    "facing": st.sampled_from(["true", "false", "'yes'"]),
    **{k: st.sampled_from(["0.0", "3.0", "5.0", "12.5", "30.0", "1e300", "nan", "-1", "'a'",
                           "[]", "9999"])
       for k in ("s_start_cm", "s_end_cm", "y_start_cm", "y_end_cm")},
}
_ZONE = st.fixed_dictionaries({}, optional=_ZONE_VALUES).map(
    lambda z: "{" + ", ".join(f"{k} = {v}" for k, v in z.items()) + "}")


@settings(max_examples=300, deadline=None, database=None)
@given(scene=st.sampled_from(SCENES), zones=st.lists(_ZONE, max_size=4))
def test_hostile_zone_tables_are_refused_naming_the_zone_or_lie_on_the_tube(scene, zones):
    why = _refused_naming([f"geometry.zones=[{', '.join(zones)}]"], "geometry.zones", scene)
    assert why is None, (zones, why)


# --------------------------------------------------------------------------------------------
# The command line, a property-based sample, on the short window
def _hostile_run(scene: str, key: str, value: str, ranks: int, tmp: Path) -> None:
    """Exit 0 (finite summary) or 2 (one error line naming the key, nothing written), as for
    ep-cable (test_bad_input.check_outcome); or 3, a valid value the model cannot solve
    (``mechanics.lumen_pressure_kPa=-1``: a suction of 1 kPa collapses the lumen from rest,
    and Newton fails through the cut-backs): one ``failed:`` line, no ``error:``, and the
    run's folder with a finite summary saying so and the last good state."""
    out = tmp / "out"
    args = [scene, *_sets(WINDOW), "--set", f"{key}={value}", "--out", str(out)]
    result = run_cli(args, tmp, ranks=ranks, timeout=900)
    if result.returncode != 3:
        check_outcome(result, key, out)
        return
    assert "Traceback" not in result.stderr and not error_lines(result.stderr)
    assert len([ln for ln in result.stderr.splitlines() if ln.startswith("failed: ")]) == 1
    summary = strict_json(out / "summary.json")
    assert summary["failed"]["message"] and (out / "checkpoint" / "meta.json").is_file()
    assert not Path(f"{out}.partial").exists()


@functools.cache
def accepted_on_the_window() -> list[tuple[str, str, str]]:
    """(scene, key, hostile value) that the configuration accepts and that change it: the
    few that the command line runs rather than refuses (2-3 % of them; a minute to find)."""
    found = []
    for scene in SCENES:
        plain = config.to_dict(config.load(scene, WINDOW))
        for key in KEYS[scene]:
            for value in HOSTILE:
                try:
                    cfg = config.load(scene, [*WINDOW, f"{key}={value}"])
                except ConfigError:
                    continue
                if config.to_dict(cfg) != plain:
                    found.append((scene, key, value))
    return found


def _draw(data) -> tuple[str, str, str]:
    """Half the time a value the configuration accepts (it runs), else any hostile one."""
    if data.draw(st.booleans(), label="accepted"):
        return data.draw(st.sampled_from(accepted_on_the_window()), label="scene, key, value")
    scene, key = data.draw(st.sampled_from(CLI_KEYS), label="scene, key")
    return scene, key, data.draw(st.sampled_from(HOSTILE), label="value")


@pytest.mark.slow
@pytest.mark.timeout(3600)
@settings(max_examples=8, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_hostile_value_on_a_coupled_scene_through_the_command_line(tmp_path_factory, data):
    _hostile_run(*_draw(data), ranks=1, tmp=tmp_path_factory.mktemp("run"))


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.timeout(3600)
@settings(max_examples=3, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_hostile_value_on_a_coupled_scene_on_two_ranks(tmp_path_factory, data):
    _hostile_run(*_draw(data), ranks=2, tmp=tmp_path_factory.mktemp("run"))


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("scene", SCENES[1:])
def test_each_pathology_scene_runs_its_short_window(tmp_path, scene):
    """The short window itself (what an accepted hostile value runs): exit 0, finite."""
    out = tmp_path / "out"
    result = run_cli([scene, *_sets(WINDOW), "--out", str(out)], tmp_path, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    check_outcome(result, "", out)


# --------------------------------------------------------------------------------------------
# Hostile TOML files
def _file(tmp_path: Path, text: str | bytes, name: str = "hostile.toml") -> Path:
    path = tmp_path / name
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


_HEAD = '[scene]\nbase = "adhesion"\n'
HOSTILE_FILES = {
    # name: (file content, what the error says)
    "huge file": (_HEAD + "# " + "x" * (1 << 20) + "\n", "larger than 1048576 bytes"),
    "huge array": (_HEAD + "[time]\nend_time_s = [" + "0, " * 200_000 + "0]\n",
                   "time.end_time_s: expected a number, got [0, 0"),
    "huge list of tables": (_HEAD + '[[output.probes]]\nname = "p"\ns_cm = 1.0\n' * 2000,
                            "output.probes: a list of 2000 items, more than 1000"),
    "deep tables": (_HEAD + "[" + ".".join(["a"] * 40) + "]\nx = 1\n", "nested more than 16"),
    "deep arrays": (_HEAD + "x = " + "[" * 5000 + "]" * 5000 + "\n", "nested more than 16"),
    "deep inline tables": (_HEAD + "x = " + "{a = " * 30 + "1" + "}" * 30 + "\n",
                           "nested more than 16"),
    "duplicate key": (_HEAD + "[contact]\npenalty_scale = 1.0\npenalty_scale = 2.0\n",
                      "invalid TOML: Cannot overwrite a value"),
    "duplicate table": (_HEAD + "[contact]\nd_tol_cm = 0.02\n[contact]\nd_tol_cm = 0.03\n",
                        "invalid TOML"),
    "not UTF-8": (_HEAD.encode() + b"# \xff\xfe\x00\n", "not UTF-8 text"),
    "zone kind a number": (_HEAD + "[[geometry.zones]]\nkind = 3\n",
                           "geometry.zones[0].kind: expected a string, got 3"),
    "zone start a string": (_HEAD + '[[geometry.zones]]\nkind = "adhesion"\nlimb = "A"\n'
                            'y_start_cm = "three"\n',
                            "geometry.zones[0].y_start_cm: expected a number, got 'three'"),
    "zone limb unknown": (_HEAD + '[[geometry.zones]]\nkind = "adhesion"\nlimb = "C"\n',
                          "geometry.zones[0].limb: 'C' is not one of"),
    "zone facing a string": (_HEAD + '[[geometry.zones]]\nkind = "adhesion"\nlimb = "A"\n'
                             'facing = "yes"\n',
                             "geometry.zones[0].facing: expected true or false, got 'yes'"),
    "zone NaN": (_HEAD + '[[geometry.zones]]\nkind = "adhesion"\ns_end_cm = nan\n',
                 "geometry.zones[0].s_end_cm: must be finite, got nan"),
    "zone unknown key": (_HEAD + '[[geometry.zones]]\nkind = "adhesion"\nwidth_cm = 1.0\n',
                         "geometry.zones[0].width_cm: unknown key"),
    "zones a table": (_HEAD + '[geometry.zones]\nkind = "adhesion"\n',
                      "geometry.zones: expected a list, got dict"),
    "zones of numbers": (_HEAD + "[geometry]\nzones = [1, 2]\n",
                         "geometry.zones[0]: expected a table, got int"),
    "zone off the tie": (_HEAD + '[[geometry.zones]]\nkind = "strangulation"\n',
                         "contact.tie_zone: 'adhesion' names no zone of geometry.zones"),
    "preset not a table": (_HEAD + "[presets]\nfull = 3\n",
                           "presets.full: expected a table, got 3"),
    "preset with a bad value": (_HEAD + "[presets.full.time]\nend_time_s = -5.0\n",
                                "presets.full.time.end_time_s: must be > 0.0, got -5.0"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_FILES))
def test_a_hostile_toml_file_is_refused_naming_the_cause(tmp_path, case):
    text, message = HOSTILE_FILES[case]
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        config.load(str(path))
    line = str(err.value)
    assert message in line and "\n" not in line and len(line) < 400, line[:600]


def test_a_device_or_a_directory_is_not_read_as_a_scene(tmp_path):
    for path, message in ((Path("/dev/zero"), "not a regular file"),
                          (tmp_path, "is a directory")):
        with pytest.raises(ConfigError, match=message):
            config.load(str(path))


def test_hostile_set_values_are_refused_in_one_line():
    for assignment, message in (
            ("x=" + "[" * 5000 + "]" * 5000, "nested more than 16"),
            (".".join(["a"] * 40) + "=1", "nested more than 16"),
            ("time.end_time_s=[" + "1, " * 20_000 + "1]", "time.end_time_s: expected a number"),
            ("presets.full=3", "presets.full: expected a table"),
            ("presets=[]", "presets: expected a table of presets")):
        with pytest.raises(ConfigError) as err:
            config.load("hernia-severe", [assignment])
        assert message in str(err.value) and len(str(err.value)) < 400, str(err.value)[:600]


@pytest.mark.slow
@pytest.mark.parametrize("case,ranks", [("deep arrays", 1), ("zone kind a number", 1),
                                        ("huge array", 2), ("duplicate key", 2)])
def test_a_hostile_toml_file_through_the_command_line(tmp_path, case, ranks):
    text, message = HOSTILE_FILES[case]
    out = tmp_path / "out"
    result = run_cli([str(_file(tmp_path, text)), "--out", str(out)], tmp_path, ranks=ranks,
                     timeout=300)
    _refused(result, message, out)


def _refused(result, message: str, out: Path) -> None:
    """Exit 2, one ``error:`` line saying ``message``, no traceback, nothing written."""
    assert result.returncode == 2, result.stderr[-3000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and message in errors[0], result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert not out.exists() and not Path(f"{out}.partial").exists()


# --------------------------------------------------------------------------------------------
# Geometry lengths have a physical lower bound
GEOMETRY_LENGTHS = [f"geometry.{table}.{f.name}"
                    for table, cls in (("tube", config.TubeGeometry), ("slab", config.SlabGeometry))
                    for f in dataclasses.fields(cls) if f.name.endswith("_cm")]


def test_every_geometry_length_has_a_physical_lower_bound():
    """Below MIN_LENGTH_CM (and at 0 and 1e-300) each length is refused naming it; the
    lumen's radius (outer radius - wall thickness) too."""
    assert len(GEOMETRY_LENGTHS) == 9
    for key in GEOMETRY_LENGTHS:
        scene = "ep-cable" if ".slab." in key else "mesentery"
        for value in ("1e-300", "0.0", str(MIN_LENGTH_CM / 2)):
            with pytest.raises(ConfigError, match=rf"^{key}: must be >= {MIN_LENGTH_CM}"):
                config.load(scene, [f"{key}={value}"])
    with pytest.raises(ConfigError, match="lumen's radius"):
        config.load("mesentery", ["geometry.tube.wall_thickness_cm=0.9995"])


def _tree_bytes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def cable_run(tmp_path_factory):
    """A complete ep-cable run with a checkpoint at 1 and 2 s (the earlier results of the
    tests below, and the checkpoint they damage)."""
    base = tmp_path_factory.mktemp("cable")
    out = base / "run"
    result = run_cli(["ep-cable", "--set", "time.end_time_s=2", "--set",
                      "checkpoint.interval_s=1", "--set", "output.fields=false",
                      "--out", str(out)], base, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=[pytest.mark.serial,
                                                              pytest.mark.slow])])
def test_a_degenerate_slab_is_refused_and_earlier_results_stay_byte_for_byte(tmp_path,
                                                                           cable_run, ranks):
    before = _tree_bytes(cable_run)
    result = run_cli(["ep-cable", "--set", "geometry.slab.length_cm=1e-300", "--out",
                      str(cable_run)], tmp_path, ranks=ranks, timeout=300)
    assert result.returncode == 2, result.stderr[-3000:]
    errors = error_lines(result.stderr)
    assert errors == [f"error: geometry.slab.length_cm: must be >= {MIN_LENGTH_CM}, got 1e-300"]
    assert "Traceback" not in result.stderr and "MPI_ABORT" not in result.stderr
    assert _tree_bytes(cable_run) == before
    assert not Path(f"{cable_run}.partial").exists()


# --------------------------------------------------------------------------------------------
# Hostile checkpoints for --restart
def _altered(cable_run: Path, tmp_path: Path, change) -> Path:
    """A copy of the run's checkpoint with ``change(folder, meta)`` applied (it returns the
    meta to write, or None to leave meta.json as ``change`` left it)."""
    folder = tmp_path / "checkpoint"
    shutil.copytree(cable_run / "checkpoint", folder)
    meta = json.loads((folder / "meta.json").read_text())
    meta = change(folder, meta)
    if meta is not None:
        (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def _truncate_meta(folder, meta):
    text = (folder / "meta.json").read_text()
    (folder / "meta.json").write_text(text[: len(text) // 2])


def _one_more_column(folder, meta):
    name = next(n for n, e in meta["entries"].items() if e["group"] is not None)
    meta["entries"][name]["cols"] += 1
    return meta


HOSTILE_CHECKPOINTS = {
    "truncated meta.json": (_truncate_meta, "no complete checkpoint there (incomplete"),
    "an array altered": (_one_more_column, "a damaged or altered file"),
    "a later format": (lambda f, m: {**m, "format": 3},
                       "checkpoint format 3, which this version does not read"),
    "a billion ranks": (lambda f, m: {**m, "ranks": 10**12}, "is not a rank count"),
    "not a table": (lambda f, m: [m], "meta.json holds list"),
    "a time that is not one": (lambda f, m: {**m, "t": "soon"}, "t = 'soon' is not a time"),
    "no mesh fingerprint": (lambda f, m: {k: v for k, v in m.items() if k != "mesh"},
                            "is not a mesh's fingerprint"),
    "another scene": (lambda f, m: {**m, "scene": "adhesion"},
                      "written by scene 'adhesion', not 'ep-cable'"),
    "other physics": (lambda f, m: {k: v for k, v in m.items() if k != "ep"},
                      "not a checkpoint of this run: its meta.json has no 'ep'"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(HOSTILE_CHECKPOINTS))
def test_a_hostile_checkpoint_is_refused_naming_the_cause(tmp_path, cable_run, case):
    change, message = HOSTILE_CHECKPOINTS[case]
    folder = _altered(cable_run, tmp_path, change)
    out = tmp_path / "out"
    result = run_cli(["ep-cable", "--set", "time.end_time_s=3", "--set", "output.fields=false",
                      "--restart", str(folder), "--out", str(out)], tmp_path, timeout=300)
    _refused(result, message, out)


@pytest.mark.slow
@pytest.mark.serial
def test_a_hostile_checkpoint_on_two_ranks_leaves_earlier_results_byte_for_byte(tmp_path,
                                                                              cable_run):
    folder = _altered(cable_run, tmp_path, HOSTILE_CHECKPOINTS["a later format"][0])
    earlier = tmp_path / "earlier"
    shutil.copytree(cable_run, earlier)
    before = _tree_bytes(earlier)
    result = run_cli(["ep-cable", "--set", "time.end_time_s=3", "--restart", str(folder),
                      "--out", str(earlier)], tmp_path, ranks=2, timeout=300)
    assert result.returncode == 2, result.stderr[-3000:]
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and "checkpoint format 3" in errors[0], result.stderr[-3000:]
    assert _tree_bytes(earlier) == before and not Path(f"{earlier}.partial").exists()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_warm_up_given_as_checkpoint_is_refused_naming_what_it_lacks(tmp_path):
    """The stored EP warm-up of a coupled scene is a checkpoint of the same mesh, without a
    scene name and with the EP alone: refused (it ended in a KeyError before)."""
    sets = ["warmup.duration_s=1", "time.end_time_s=1.5", "output.fields=false"]
    first = run_cli(["mesentery", *_sets(sets), "--out", str(tmp_path / "first")], tmp_path,
                    timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    warm_up = Path(read_summary(tmp_path / "first")["warmup"]["folder"])
    assert (warm_up / "meta.json").is_file()
    out = tmp_path / "out"
    result = run_cli(["mesentery", *_sets(sets), "--restart", str(warm_up), "--out", str(out)],
                     tmp_path, timeout=600)
    _refused(result, "not a checkpoint of this run: its meta.json has no 'ep'", out)


@pytest.mark.slow
def test_a_file_or_a_run_folder_given_as_checkpoint_is_refused_saying_what_it_is(tmp_path,
                                                                                 cable_run):
    for given_as, message in ((cable_run / "summary.json", "not a checkpoint folder (a file"),
                              (cable_run, f"{cable_run / 'checkpoint'} is one")):
        out = tmp_path / "out"
        result = run_cli(["ep-cable", "--restart", str(given_as), "--out", str(out)],
                         tmp_path, timeout=300)
        _refused(result, message, out)


def _as_nobody() -> list[str] | None:
    """A command prefix that runs a child as an unprivileged user (root reads every file
    whatever its mode), or None where there is none."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    return ([setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"] if setpriv
            else None)


@pytest.mark.slow
def test_a_checkpoint_folder_that_cannot_be_read_is_refused_saying_so(cable_run):
    """Mode 000 on the checkpoint folder. As root the mode bits do not apply, so the child
    runs as user 65534 (setpriv), in a folder of its own under /tmp (pytest's are private
    to root); skipped where neither is possible."""
    prefix = _as_nobody()
    if prefix is None:
        pytest.skip("root, and no setpriv to run the child as an unprivileged user")
    work = Path(tempfile.mkdtemp(prefix="hostile-"))
    try:
        os.chmod(work, 0o777)
        folder = work / "checkpoint"
        shutil.copytree(cable_run / "checkpoint", folder)
        os.chmod(folder, 0)
        out = work / "out"
        result = subprocess.run(
            prefix + cli_command(["ep-cable", "--restart", str(folder), "--out", str(out)]),
            cwd=work, env=child_env(HOME=str(work)), capture_output=True, text=True,
            timeout=300)
        _refused(result, f"{folder}: cannot be read (Permission denied", out)
    finally:
        os.chmod(work / "checkpoint", 0o755)
        shutil.rmtree(work)
