"""Loading a configuration: TOML scene chain -> preset -> ``--set`` -> typed, validated Config.

A scene is a TOML file in ``parallel_gut/scenes``; a user's TOML file names its base scene
with ``scene.base = "..."`` (default: the scene of the same name, else the default scene)
and overrides any of its keys; ``--set key=value`` overrides single keys last. Tables are
merged over the schema's defaults field by field (so a partial table keeps the other
defaults of that table, e.g. of one tissue zone). Any problem raises :class:`ConfigError`
naming the key or file.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import typing
from importlib import resources
from pathlib import Path

from parallel_gut.config.schema import (DEFAULT_SCENE, PHYSICS, ZONE_KINDS, Config,
                                        ConfigError)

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
        (item_tp,) = typing.get_args(tp)
        return [_convert(v, item_tp, f"{key}[{i}]") for i, v in enumerate(value)]
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")  # pragma: no cover


def _check_range(value, meta, key: str) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(repr, choices))}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and (value < lo or (meta.get("min_open") and value == lo)):
        op = ">" if meta.get("min_open") else ">="
        raise ConfigError(f"{key}: must be {op} {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: must be <= {hi}, got {value!r}")


def from_dict(cls, data: dict, prefix: str = "", base=None):
    """Build dataclass ``cls`` from ``data``: unknown keys, wrong types, bad values raise.

    Keys absent from ``data`` keep the values of ``base`` (an instance of ``cls``; default
    ``cls()``), so a partial table is merged over the field's own default, recursively."""
    base = cls() if base is None else base
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            near = [n for n in fields if n.split("_")[0] == str(key).split("_")[0]]
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise ConfigError(f"{prefix + '.' if prefix else ''}{key}: unknown key{hint}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            value = _convert(data[name], hints[name], key, default=getattr(base, name))
            if not dataclasses.is_dataclass(value) and not isinstance(value, (list, dict)):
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


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None


def parse_set(assignment: str) -> dict:
    """``a.b.c=value`` (value in TOML syntax; bare words are strings) -> nested dict."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment}: expected key=value")
    key, raw = assignment.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {assignment}: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # bare string
    out: dict = {}
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out


def _scene_data(name: str, scenes: dict, chain: tuple = ()) -> dict:
    """The TOML data of a built-in scene or a file, merged over its ``scene.base``."""
    if name in chain:
        raise ConfigError(f"scene.base: circular chain {' -> '.join(chain + (name,))}")
    if name in scenes:
        data = _read_toml(scenes[name])
        scene = data.get("scene", {})
        base = scene.get("base", "") if isinstance(scene, dict) else ""
    elif name.endswith(".toml") or Path(name).exists():
        data = _read_toml(Path(name))
        scene = data.get("scene", {}) if isinstance(data.get("scene", {}), dict) else {}
        base = scene.get("base") or (scene.get("name") if scene.get("name") in scenes
                                     else DEFAULT_SCENE)
    else:
        raise ConfigError(f"unknown scene {name!r} and no such file "
                          f"(known scenes: {', '.join(sorted(scenes))})")
    if not base:
        return data
    if base not in scenes:
        raise ConfigError(f"{name}: scene.base: unknown scene {base!r} "
                          f"(known: {', '.join(sorted(scenes))})")
    return merge(_scene_data(base, scenes, chain + (name,)), data)


def load(scene_or_path: str | None = None, sets: typing.Sequence[str] = ()) -> Config:
    """Resolve a built-in scene name or a TOML path, apply ``--set`` overrides, validate."""
    scenes = builtin_scenes()
    name = scene_or_path or DEFAULT_SCENE
    data = _scene_data(name, scenes)
    for assignment in sets:
        data = merge(data, parse_set(assignment))
    data = _apply_preset(data, name)
    cfg = from_dict(Config, data)
    validate(cfg)
    return cfg


def _apply_preset(data: dict, name: str) -> dict:
    """Merge the scene's ``[presets.<scene.preset>]`` table (e.g. ``full`` resolution)."""
    presets = data.pop("presets", {})
    chosen = data.get("scene", {}).get("preset", "") if isinstance(data.get("scene"), dict) else ""
    if not chosen:
        return data
    if not isinstance(presets, dict) or chosen not in presets:
        known = ", ".join(sorted(presets)) if isinstance(presets, dict) and presets else "none"
        raise ConfigError(f"scene.preset: {name} has no preset {chosen!r} (known: {known})")
    return merge(data, presets[chosen])


def validate(cfg: Config) -> None:
    """Checks that involve more than one key."""
    unknown = set(cfg.scene.physics) - PHYSICS
    if unknown:
        raise ConfigError(f"scene.physics: unknown part(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(sorted(PHYSICS))})")
    tube = cfg.geometry.tube
    if tube.wall_thickness_cm >= tube.outer_radius_cm:
        raise ConfigError("geometry.tube.wall_thickness_cm: must be < outer_radius_cm "
                          f"({tube.wall_thickness_cm} >= {tube.outer_radius_cm})")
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
        if zone.s_end_cm <= zone.s_start_cm:
            raise ConfigError(f"geometry.zones[{i}]: s_end_cm must exceed s_start_cm")
    for key, value in cfg.ep.diffusivity_factor.items():
        if key not in ZONE_KINDS[1:]:
            raise ConfigError(f"ep.diffusivity_factor.{key}: unknown zone kind "
                              f"(known: {', '.join(ZONE_KINDS[1:])})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ConfigError(f"ep.diffusivity_factor.{key}: must be a number >= 0")
    if cfg.time.output_interval_s > cfg.time.end_time_s:
        raise ConfigError("time.output_interval_s: must be <= time.end_time_s")
    if cfg.warmup.duration_s >= cfg.time.end_time_s:
        raise ConfigError("warmup.duration_s: must be < time.end_time_s (the run's end time, "
                          "which includes the warm-up)")
    if len(cfg.output.delay_s_cm) != 2:
        raise ConfigError("output.delay_s_cm: expected two arc lengths")
    for i, probe in enumerate(cfg.output.probes):
        if probe.point_cm and len(probe.point_cm) != 3:
            raise ConfigError(f"output.probes[{i}].point_cm: expected 3 coordinates")
        if not probe.point_cm and probe.s_cm < 0:
            raise ConfigError(f"output.probes[{i}]: give point_cm or s_cm >= 0")
