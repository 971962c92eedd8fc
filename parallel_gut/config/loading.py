"""Loading a configuration: TOML scene chain -> preset -> ``--set`` -> typed, validated Config.

A scene is a TOML file in ``parallel_gut/scenes``; a user's TOML file names its base scene
with ``scene.base = "..."`` (default: the scene of the same name, else the default scene)
and overrides any of its keys; ``--set key=value`` overrides single keys last. Tables are
merged over the schema's defaults field by field (so a partial table keeps the other
defaults of that table, e.g. of one tissue zone). Any problem raises :class:`ConfigError`
naming the key or file: a wrong type, a non-finite number, a value outside its range (every
numeric key has a min and a max in the schema), or a cross-key limit (:func:`validate`:
steps, outputs, physics, the imposed pathologies). A hostile file or ``--set`` value is
refused the same way (:mod:`.toml_input`: too large, not UTF-8, nested too deeply, invalid
TOML or a duplicate key), and so is a list longer than MAX_LIST_ITEMS; a value shown in an
error is cut short, so that the error stays one line. Whether the mesh fits in memory is the
mesh's knowledge (:func:`parallel_gut.mesh.estimate.check_memory`, checked by the
command line before meshing).
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import typing
from importlib import resources
from pathlib import Path

from parallel_gut.config.schema import (DEFAULT_SCENE, MIN_LENGTH_CM, PHYSICS, REMOVED_KEYS,
                                        ZONE_KINDS, Config, ConfigError)
from parallel_gut.config.toml_input import (MAX_LIST_ITEMS, check_depth, parse_value,
                                            read_toml, shown as _shown)

# --------------------------------------------------------------------------------------------
# Building dataclasses from dictionaries, with errors that name the key
def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value, tp, key: str, default=None):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, key, base=default)
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__}")
        if len(value) > MAX_LIST_ITEMS:
            raise ConfigError(f"{key}: a list of {len(value)} items, more than "
                              f"{MAX_LIST_ITEMS}")
        (item_tp,) = typing.get_args(tp)
        return [_convert(v, item_tp, f"{key}[{i}]") for i, v in enumerate(value)]
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {_shown(value)}")
        try:
            number = float(value)
        except OverflowError:       # an integer beyond the range of a float
            raise ConfigError(f"{key}: must be finite, got an integer of {len(str(value))} "
                              "digits") from None
        if not math.isfinite(number):
            raise ConfigError(f"{key}: must be finite, got {_shown(value)}")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {_shown(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {_shown(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {_shown(value)}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")  # pragma: no cover


def _check_range(value, meta, key: str) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {_shown(value)} is not one of "
                          f"{', '.join(map(repr, choices))}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and (value < lo or (meta.get("min_open") and value == lo)):
        op = ">" if meta.get("min_open") else ">="
        raise ConfigError(f"{key}: must be {op} {lo}, got {_shown(value)}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: must be <= {hi}, got {_shown(value)}")


@functools.cache
def _type_hints(cls) -> dict:
    """The field types of a schema dataclass (resolved once: typing evaluates them anew at
    every call)."""
    return typing.get_type_hints(cls)


def from_dict(cls, data: dict, prefix: str = "", base=None):
    """Build dataclass ``cls`` from ``data``: unknown keys, wrong types, bad values raise.

    Keys absent from ``data`` keep the values of ``base`` (an instance of ``cls``; default
    ``cls()``), so a partial table is merged over the field's own default, recursively."""
    base = cls() if base is None else base
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            name = f"{prefix + '.' if prefix else ''}{key}"
            if name in REMOVED_KEYS:      # a key of an earlier version: say what replaced it
                raise ConfigError(f"{name}: {REMOVED_KEYS[name]}")
            name = name if len(name) <= 80 else f"{name[:60]}... ({len(name)} characters)"
            near = [n for n in fields if n.split("_")[0] == str(key).split("_")[0]]
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise ConfigError(f"{name}: unknown key{hint}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            value = _convert(data[name], hints[name], key, default=getattr(base, name))
            if isinstance(value, list):     # a list of numbers: the range applies to each
                for i, item in enumerate(value):
                    if not dataclasses.is_dataclass(item):
                        _check_range(item, f.metadata, f"{key}[{i}]")
            elif not dataclasses.is_dataclass(value) and not isinstance(value, dict):
                _check_range(value, f.metadata, key)
        else:
            value = copy.deepcopy(getattr(base, name))
        kwargs[name] = value
    return cls(**kwargs)


def to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def merge(base: dict, override: dict) -> dict:
    """Recursive dictionary merge; tables merge, everything else (lists included) replaces."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


# --------------------------------------------------------------------------------------------
# Scenes
def builtin_scenes() -> dict[str, Path]:
    root = resources.files("parallel_gut") / "scenes"
    return {Path(p.name).stem: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def parse_set(assignment: str) -> dict:
    """``a.b.c=value`` (value in TOML syntax; bare words are strings) -> nested dict."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment[:80]}: expected key=value")
    key, raw = assignment.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {assignment[:80]}: empty key")
    value = parse_value(raw, key)
    out: dict = {}
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    check_depth(out, "--set ")
    return out


def _scene_data(name: str, scenes: dict, chain: tuple = ()) -> dict:
    """The TOML data of a built-in scene or a file, merged over its ``scene.base``."""
    if name in chain:
        raise ConfigError(f"scene.base: circular chain {' -> '.join(chain + (name,))}")
    if name in scenes:
        data = read_toml(scenes[name])
        scene = data.get("scene", {})
        base = scene.get("base", "") if isinstance(scene, dict) else ""
    elif name.endswith(".toml") or Path(name).exists():
        data = read_toml(Path(name))
        scene = data.get("scene", {}) if isinstance(data.get("scene", {}), dict) else {}
        name_ = scene.get("name")
        base = scene.get("base") or (name_ if isinstance(name_, str) and name_ in scenes
                                     else DEFAULT_SCENE)
    else:
        raise ConfigError(f"unknown scene {_shown(name)} and no such file "
                          f"(known scenes: {', '.join(sorted(scenes))})")
    if not base:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{name}: scene.base: expected a string, got {_shown(base)}")
    if base not in scenes:
        raise ConfigError(f"{name}: scene.base: unknown scene {_shown(base)} "
                          f"(known: {', '.join(sorted(scenes))})")
    return merge(_scene_data(base, scenes, chain + (name,)), data)


def load(scene_or_path: str | None = None, sets: typing.Sequence[str] = ()) -> Config:
    """Resolve a built-in scene name or a TOML path, apply ``--set`` overrides, validate."""
    scenes = builtin_scenes()
    name = scene_or_path or DEFAULT_SCENE
    data = _scene_data(name, scenes)
    overrides: dict = {}
    for assignment in sets:
        overrides = merge(overrides, parse_set(assignment))
    # the preset (chosen in the scene or by --set scene.preset) goes over the scene, and
    # --set over both: `--set scene.preset=full --set time.end_time_s=650` shortens it (a
    # --set presets.* went into the presets themselves, and is not merged in again)
    later = {k: v for k, v in overrides.items() if k != "presets"}
    data = merge(_apply_preset(merge(data, overrides), name), later)
    cfg = from_dict(Config, data)
    validate(cfg)
    return cfg


def _apply_preset(data: dict, name: str) -> dict:
    """Merge the scene's ``[presets.<scene.preset>]`` table (e.g. ``full`` resolution). Every
    preset's table is checked first, the chosen one or not (:func:`_check_preset`)."""
    presets = data.pop("presets", {})
    if not isinstance(presets, dict):
        raise ConfigError(f"presets: expected a table of presets, got {_shown(presets)}")
    for preset, table in presets.items():
        _check_preset(preset, table)
    chosen = data.get("scene", {}).get("preset", "") if isinstance(data.get("scene"), dict) else ""
    if not chosen or not isinstance(chosen, str):   # not a string: from_dict says so
        return data
    if chosen not in presets:
        known = ", ".join(sorted(presets)) if presets else "none"
        raise ConfigError(f"scene.preset: {name} has no preset {_shown(chosen)} "
                          f"(known: {known})")
    return merge(data, {k: v for k, v in presets[chosen].items() if k != "note"})


def _check_preset(preset: str, table) -> None:
    """A preset's table: a ``note`` string and keys of the schema, each of its type and in
    its range (over the schema's defaults; the cross-key checks run on the chosen preset's
    whole configuration). An error names the key under ``presets.<preset>.``, so a bad
    preset is found where it is written, chosen or not."""
    if not isinstance(table, dict):
        raise ConfigError(f"presets.{preset}: expected a table, got {_shown(table)}")
    if not isinstance(table.get("note", ""), str):
        raise ConfigError(f"presets.{preset}.note: expected a string, got "
                          f"{_shown(table['note'])}")
    text = json.dumps(table, sort_keys=True, default=repr)
    if text in _GOOD_PRESETS:        # every load checks the scene's presets: once is enough
        return
    try:
        from_dict(Config, {k: v for k, v in table.items() if k != "note"})
    except ConfigError as err:
        raise ConfigError(f"presets.{preset}.{err}") from None
    _GOOD_PRESETS.add(text)


#: preset tables that passed :func:`_check_preset` (as JSON text)
_GOOD_PRESETS: set[str] = set()


def presets(name: str) -> dict:
    """The ``[presets.*]`` tables of a scene (built-in name or TOML file), as written."""
    tables = _scene_data(name, builtin_scenes()).get("presets", {})
    return tables if isinstance(tables, dict) else {}


def preset_notes(name: str) -> dict[str, str]:
    """{preset: its ``note``} of a scene (the presets' measured error and cost, stated in the
    scene file next to their settings; "" where a preset has none)."""
    return {k: str(v.get("note", "")) if isinstance(v, dict) else ""
            for k, v in presets(name).items()}


#: Limits of a run that keep it within a machine (far beyond what any scene needs).
MAX_EP_STEPS = 10**7        # time.end_time_s / ep.dt_s
MAX_OUTPUTS = 10**6         # time.end_time_s / time.output_interval_s
MAX_DIFFUSIVITY_FACTOR = 1e3


def validate(cfg: Config) -> None:
    """Checks that involve more than one key (each key's type and range are checked by
    :func:`from_dict`). The mesh's memory is checked by
    :func:`parallel_gut.mesh.estimate.check_memory`, which needs the communicator."""
    _validate_scene(cfg)
    _validate_geometry(cfg)
    for key, value in cfg.ep.diffusivity_factor.items():
        if key not in ZONE_KINDS[1:]:
            raise ConfigError(f"ep.diffusivity_factor.{_shown(key)}: unknown zone kind "
                              f"(known: {', '.join(ZONE_KINDS[1:])})")
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not 0 <= value <= MAX_DIFFUSIVITY_FACTOR):   # NaN fails this too
            raise ConfigError(f"ep.diffusivity_factor.{key}: must be a number in "
                              f"[0, {MAX_DIFFUSIVITY_FACTOR:g}], got {_shown(value)}")
    _validate_pathologies(cfg)
    _validate_time(cfg)
    if len(cfg.output.delay_s_cm) != 2:
        raise ConfigError("output.delay_s_cm: expected two arc lengths")
    for i, probe in enumerate(cfg.output.probes):
        if probe.point_cm and len(probe.point_cm) != 3:
            raise ConfigError(f"output.probes[{i}].point_cm: expected 3 coordinates")
        if not probe.point_cm and probe.s_cm < 0:
            raise ConfigError(f"output.probes[{i}]: give point_cm or s_cm >= 0")


def _validate_geometry(cfg: Config) -> None:
    """The tube's proportions and the zones' intervals. Every length has the lower bound
    MIN_LENGTH_CM (its range in the schema), and so has the lumen's radius."""
    tube = cfg.geometry.tube
    if tube.wall_thickness_cm >= tube.outer_radius_cm:
        raise ConfigError("geometry.tube.wall_thickness_cm: must be < outer_radius_cm "
                          f"({tube.wall_thickness_cm} >= {tube.outer_radius_cm})")
    if tube.outer_radius_cm - tube.wall_thickness_cm < MIN_LENGTH_CM:
        raise ConfigError(f"geometry.tube.wall_thickness_cm: the lumen's radius, "
                          f"outer_radius_cm - wall_thickness_cm, must be >= {MIN_LENGTH_CM} "
                          f"cm ({tube.outer_radius_cm} - {tube.wall_thickness_cm})")
    if cfg.geometry.kind == "u-tube":
        if tube.bend_radius_cm <= tube.outer_radius_cm:
            raise ConfigError("geometry.tube.bend_radius_cm: must exceed outer_radius_cm "
                              "or the bend folds onto itself")
        if tube.neck_angle_deg == 0 and tube.bend_radius_cm > tube.limb_spacing_cm / 2 + 1e-12:
            raise ConfigError("geometry.tube.bend_radius_cm: must be <= limb_spacing_cm / 2 "
                              "(or use neck_angle_deg > 0)")
        if tube.limb_spacing_cm <= 2 * tube.outer_radius_cm:
            raise ConfigError("geometry.tube.limb_spacing_cm: must exceed 2 x outer_radius_cm "
                              "(the limbs would overlap)")
    for i, zone in enumerate(cfg.geometry.zones):
        if zone.limb and zone.y_end_cm <= zone.y_start_cm:
            raise ConfigError(f"geometry.zones[{i}]: y_end_cm must exceed y_start_cm")
        if not zone.limb and zone.s_end_cm <= zone.s_start_cm:
            raise ConfigError(f"geometry.zones[{i}]: s_end_cm must exceed s_start_cm")
        if zone.facing and not zone.limb:
            raise ConfigError(f"geometry.zones[{i}]: facing = true needs limb = 'A' or 'B'")


def _validate_pathologies(cfg: Config) -> None:
    """What the imposed pathologies need that the configuration alone shows: the tie's zone
    and stiffness, and the hernia ring's needs (``check_hernia_ring``)."""
    tie = cfg.contact.tie_zone
    if tie and "contact" in cfg.scene.physics and cfg.contact.enabled:
        if not any(zone.kind == tie for zone in cfg.geometry.zones):
            raise ConfigError(f"contact.tie_zone: {tie!r} names no zone of geometry.zones "
                              "(the tie would hold nothing)")
        if cfg.contact.tie_stiffness_kPa_per_cm <= 0:
            raise ConfigError("contact.tie_stiffness_kPa_per_cm: must be > 0 with "
                              f"contact.tie_zone = {tie!r}")
    ring = cfg.mechanics.constriction
    if ring.enabled and "mechanics" in cfg.scene.physics:
        check_hernia_ring(ring, cfg.geometry)


def check_hernia_ring(ring, geometry) -> None:
    """What the hernia ring ``ring`` (ConstrictionConfig) needs of ``geometry``: a
    strangulation zone to close, a tube, and an opening below the outer radius. Run at
    validation, before anything is written, and again by the ring when it is built (a
    configuration made in code may skip validation)."""
    if not any(zone.kind == "strangulation" for zone in geometry.zones):
        raise ConfigError("mechanics.constriction.enabled: the scene has no strangulation "
                          "zone (geometry.zones) for the hernia ring")
    if geometry.kind != "u-tube":
        raise ConfigError("mechanics.constriction.enabled: the hernia ring needs a tube "
                          "(geometry.kind = 'u-tube')")
    r_out = geometry.tube.outer_radius_cm
    if ring.half_width_cm >= r_out:
        raise ConfigError(f"mechanics.constriction.half_width_cm: must be below the outer "
                          f"radius {r_out} cm ({ring.half_width_cm})")


def _validate_scene(cfg: Config) -> None:
    name = cfg.scene.name
    if (not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0")
            or name != name.strip()):
        raise ConfigError(f"scene.name: {_shown(name)} must be a plain name (it names the default "
                          "output directory results/<name>): not empty, no '/', no "
                          "surrounding blanks")
    physics = cfg.scene.physics
    unknown = set(physics) - PHYSICS
    if unknown:
        raise ConfigError(f"scene.physics: unknown part(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(sorted(PHYSICS))})")
    if not {"ep", "mechanics", "hertz"} & set(physics):
        raise ConfigError(f"scene.physics: {_shown(physics)} builds nothing; name 'ep', "
                          "'mechanics' (with 'contact') or 'hertz'")
    if "contact" in physics and "mechanics" not in physics:
        raise ConfigError("scene.physics: 'contact' needs 'mechanics'")
    if ("contact" in physics and cfg.contact.enabled and "hertz" not in physics
            and cfg.geometry.kind != "u-tube"):
        raise ConfigError("scene.physics: 'contact' needs geometry.kind = 'u-tube' (a "
                          f"{cfg.geometry.kind} has no contact surfaces)")


def _validate_time(cfg: Config) -> None:
    time = cfg.time
    if time.output_interval_s > time.end_time_s:
        raise ConfigError("time.output_interval_s: must be <= time.end_time_s")
    outputs = time.end_time_s / time.output_interval_s
    if outputs > MAX_OUTPUTS:
        raise ConfigError(f"time.output_interval_s: {outputs:.3g} outputs up to "
                          f"time.end_time_s = {time.end_time_s:g} s, more than "
                          f"{MAX_OUTPUTS:.0e}; raise time.output_interval_s")
    if cfg.warmup.duration_s >= time.end_time_s:
        raise ConfigError("warmup.duration_s: must be < time.end_time_s (the run's end time, "
                          "which includes the warm-up)")
    if "ep" in cfg.scene.physics:
        steps = time.end_time_s / cfg.ep.dt_s
        if steps > MAX_EP_STEPS:
            raise ConfigError(f"ep.dt_s: {steps:.3g} EP steps up to time.end_time_s = "
                              f"{time.end_time_s:g} s, more than {MAX_EP_STEPS:.0e}; raise "
                              "ep.dt_s or lower time.end_time_s")
