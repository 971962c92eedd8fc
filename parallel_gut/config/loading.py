"""Loading a configuration: TOML scene chain -> preset -> ``--set`` -> typed, validated Config.

A scene is a TOML file in ``parallel_gut/scenes``; a user's TOML file names its base scene
with ``scene.base = "..."`` (default: the scene of the same name, else the default scene)
and overrides any of its keys; ``--set key=value`` overrides single keys last. Tables are
merged over the schema's defaults field by field (so a partial table keeps the other
defaults of that table, e.g. of one tissue zone). Any problem raises :class:`ConfigError`
naming the key or file: a wrong type, a non-finite number, a value outside its range (every
numeric key has a min and a max in the schema), or a cross-key limit (:func:`validate`:
steps, outputs, physics). :func:`check_memory` estimates the mesh's cells from the geometry
keys (:func:`estimate_cells`, calibrated on gmsh meshes) and refuses, before meshing, a mesh
whose memory (measured bytes per cell) exceeds the hosts', naming the keys to change.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import os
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
        try:
            number = float(value)
        except OverflowError:       # an integer beyond the range of a float
            raise ConfigError(f"{key}: must be finite, got an integer of {len(str(value))} "
                              "digits") from None
        if not math.isfinite(number):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return number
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
        name_ = scene.get("name")
        base = scene.get("base") or (name_ if isinstance(name_, str) and name_ in scenes
                                     else DEFAULT_SCENE)
    else:
        raise ConfigError(f"unknown scene {name!r} and no such file "
                          f"(known scenes: {', '.join(sorted(scenes))})")
    if not base:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{name}: scene.base: expected a string, got {base!r}")
    if base not in scenes:
        raise ConfigError(f"{name}: scene.base: unknown scene {base!r} "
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
    # --set over both: `--set scene.preset=full --set time.end_time_s=650` shortens it
    data = merge(_apply_preset(merge(data, overrides), name), overrides)
    cfg = from_dict(Config, data)
    validate(cfg)
    return cfg


def _apply_preset(data: dict, name: str) -> dict:
    """Merge the scene's ``[presets.<scene.preset>]`` table (e.g. ``full`` resolution)."""
    presets = data.pop("presets", {})
    chosen = data.get("scene", {}).get("preset", "") if isinstance(data.get("scene"), dict) else ""
    if not chosen or not isinstance(chosen, str):   # not a string: from_dict says so
        return data
    if not isinstance(presets, dict) or chosen not in presets:
        known = ", ".join(sorted(presets)) if isinstance(presets, dict) and presets else "none"
        raise ConfigError(f"scene.preset: {name} has no preset {chosen!r} (known: {known})")
    return merge(data, {k: v for k, v in presets[chosen].items() if k != "note"})


def preset_notes(name: str) -> dict[str, str]:
    """{preset: its ``note``} of a scene (the presets' measured error and cost, stated in the
    scene file next to their settings; "" where a preset has none)."""
    presets = _scene_data(name, builtin_scenes()).get("presets", {})
    if not isinstance(presets, dict):
        return {}
    return {k: str(v.get("note", "")) if isinstance(v, dict) else "" for k, v in presets.items()}


#: Limits of a run that keep it within a machine (far beyond what any scene needs).
MAX_EP_STEPS = 10**7        # time.end_time_s / ep.dt_s
MAX_OUTPUTS = 10**6         # time.end_time_s / time.output_interval_s
MAX_DIFFUSIVITY_FACTOR = 1e3


def validate(cfg: Config) -> None:
    """Checks that involve more than one key (each key's type and range are checked by
    :func:`from_dict`). The mesh's memory is checked by :func:`check_memory`, which needs
    the communicator."""
    _validate_scene(cfg)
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
        if zone.limb and zone.y_end_cm <= zone.y_start_cm:
            raise ConfigError(f"geometry.zones[{i}]: y_end_cm must exceed y_start_cm")
        if not zone.limb and zone.s_end_cm <= zone.s_start_cm:
            raise ConfigError(f"geometry.zones[{i}]: s_end_cm must exceed s_start_cm")
        if zone.facing and not zone.limb:
            raise ConfigError(f"geometry.zones[{i}]: facing = true needs limb = 'A' or 'B'")
    for key, value in cfg.ep.diffusivity_factor.items():
        if key not in ZONE_KINDS[1:]:
            raise ConfigError(f"ep.diffusivity_factor.{key}: unknown zone kind "
                              f"(known: {', '.join(ZONE_KINDS[1:])})")
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not 0 <= value <= MAX_DIFFUSIVITY_FACTOR):   # NaN fails this too
            raise ConfigError(f"ep.diffusivity_factor.{key}: must be a number in "
                              f"[0, {MAX_DIFFUSIVITY_FACTOR:g}], got {value!r}")
    tie = cfg.contact.tie_zone
    if tie and "contact" in cfg.scene.physics and cfg.contact.enabled:
        if not any(zone.kind == tie for zone in cfg.geometry.zones):
            raise ConfigError(f"contact.tie_zone: {tie!r} names no zone of geometry.zones "
                              "(the tie would hold nothing)")
        if cfg.contact.tie_stiffness_kPa_per_cm <= 0:
            raise ConfigError("contact.tie_stiffness_kPa_per_cm: must be > 0 with "
                              f"contact.tie_zone = {tie!r}")
    _validate_time(cfg)
    if len(cfg.output.delay_s_cm) != 2:
        raise ConfigError("output.delay_s_cm: expected two arc lengths")
    for i, probe in enumerate(cfg.output.probes):
        if probe.point_cm and len(probe.point_cm) != 3:
            raise ConfigError(f"output.probes[{i}].point_cm: expected 3 coordinates")
        if not probe.point_cm and probe.s_cm < 0:
            raise ConfigError(f"output.probes[{i}]: give point_cm or s_cm >= 0")


def _validate_scene(cfg: Config) -> None:
    name = cfg.scene.name
    if (not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0")
            or name != name.strip()):
        raise ConfigError(f"scene.name: {name!r} must be a plain name (it names the default "
                          "output directory results/<name>): not empty, no '/', no "
                          "surrounding blanks")
    physics = cfg.scene.physics
    unknown = set(physics) - PHYSICS
    if unknown:
        raise ConfigError(f"scene.physics: unknown part(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(sorted(PHYSICS))})")
    if not {"ep", "mechanics", "hertz"} & set(physics):
        raise ConfigError(f"scene.physics: {physics!r} builds nothing; name 'ep', "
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


# --------------------------------------------------------------------------------------------
# The size of the mesh, estimated before meshing, against the memory of the machine
#: Cells per unit of the size integral of :func:`estimate_cells` (U-tube). Calibrated on 22
#: gmsh meshes (the 10 cached ones in meshes/ and 12 more; mesh sizes 0.1-1 cm, contact
#: sizes 0.08-0.8 cm, radii 0.5-2 cm, walls 0.1-1.2 cm, limbs 2-16 cm, U and neck): actual
#: counts are 1.0-1.4 times the estimate (4.5 is the smallest ratio, so the estimate is low).
TUBE_CELLS_PER_UNIT = 4.5
#: Triangles per unit of the Hertz size integral (equilateral: 2.31; gmsh measured 2.4).
HERTZ_CELLS_PER_UNIT = 2.3
#: Peak resident memory per cell, from the peak RSS in summary.json of 1-rank runs of two
#: mesh sizes each (dolfinx 0.5.2, PETSc 3.18; tube meshes 0.25 and 0.15 cm, 15662 and 64913
#: cells): EP (ep-tube, 180 -> 283 MiB) 2.1 KiB per cell; mechanics P1-P1 with the
#: fieldsplit solver (mechanics-activation, 274 -> 571 MiB) 6.2 KiB; with the direct solver
#: 8.3 KiB at 64913 cells (MUMPS fill-in grows faster than the mesh: x1.3 there, more on
#: finer meshes); P2-P1 with fieldsplit 54 KiB at 15662 cells (1012 MiB: x8.8); the 2-D Hertz
#: scene (2705 -> 38991 triangles: 217 -> 327 MiB, /usr/bin/time) 3.1 KiB. A run's
#: baseline (ep-cable, 2400 cells: 118 MiB) is ~110 MiB per rank. All rounded down: a mesh
#: is refused only when even this low estimate cannot fit.
BYTES_PER_CELL = {"ep": 2048, "mechanics": 6144, "hertz": 3072}
MECHANICS_FACTOR = {"P2-P1": 8.0, "direct": 1.3}
BASE_BYTES_PER_RANK = 110 * 2**20


def centreline_length(tube) -> float:
    """Length of the U-tube's centreline [cm] (mesh/centreline.py: u_tube, omega_tube)."""
    L, S, Rb = tube.limb_length_cm, tube.limb_spacing_cm, tube.bend_radius_cm
    a = math.radians(tube.neck_angle_deg)
    if a > 0:
        loop = (0.5 * S + Rb * (1 - math.cos(a))) / math.cos(a)
        return 2 * L + 2 * Rb * a + loop * (math.pi + 2 * a)
    return 2 * L + math.pi * Rb + (S - 2 * Rb)


def _tube_size_integral(tube, n_s: int = 1200, n_r: int = 8, n_theta: int = 96) -> float:
    """int dV / (h^2 min(h, 0.6 w)) over the wall, h(x) the gmsh size field of
    mesh/u_tube.py (_generate): the contact size within half a wall thickness of the contact
    strips, growing linearly to the mesh size at 2 outer radii. min(h, 0.6 w): a wall
    thinner than the cells is still a layer of cells (tets ~ area / h^2)."""
    import numpy as np
    r_out, w = tube.outer_radius_cm, tube.wall_thickness_cm
    h, hc = tube.mesh_size_cm, min(tube.contact_mesh_size_cm, tube.mesh_size_cm)
    alpha = math.radians(min(tube.contact_half_angle_deg, 85.0))
    d_min, d_max = 0.5 * w, 2.0 * r_out
    total, limb = centreline_length(tube), tube.limb_length_cm
    s = (np.arange(n_s) + 0.5) / n_s * total
    r = r_out - w + (np.arange(n_r) + 0.5) / n_r * w
    theta = (np.arange(n_theta) + 0.5) / n_theta * 2 * math.pi
    # distance along s from the straight limb (limb A: s < L, limb B: s > total - L) ...
    ds = np.where(s < 0.5 * total, np.maximum(0.0, s - limb), np.maximum(0.0, total - limb - s))
    # ... and within the cross-section from the strip r = r_out, |theta - pi/2| <= alpha
    R, dth = np.meshgrid(r, np.abs(np.angle(np.exp(1j * (theta - 0.5 * math.pi)))),
                         indexing="ij")
    chord = np.sqrt(np.maximum(R**2 + r_out**2 - 2 * R * r_out * np.cos(dth - alpha), 0.0))
    d_perp = np.where(dth <= alpha, r_out - R, chord)
    d = np.sqrt(ds[:, None, None] ** 2 + d_perp[None] ** 2)
    size = hc + (h - hc) * np.clip((d - d_min) / (d_max - d_min), 0.0, 1.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        dV = (w / n_r) * (2 * math.pi / n_theta) * (total / n_s) * R[None]
        return float(np.sum(dV / (size**2 * np.minimum(size, 0.6 * w))))


def _hertz_size_integral(hertz, n_d: int = 1500, n_phi: int = 720) -> float:
    """int dA / h^2 over the two bodies of mesh/hertz.py, in polar coordinates about the
    refinement centre (0, 1.05), h(d) = min(far, max(contact, contact + (far - contact)
    (d - r) / r))."""
    import numpy as np
    hc, hf, r = hertz.mesh_size_contact_cm, hertz.mesh_size_far_cm, hertz.refine_radius_cm
    d_end = 3.0                                      # beyond the farthest corner (2.25)
    edges = np.unique(np.concatenate([np.linspace(0, d_end, n_d),
                                      np.linspace(0, min(2 * r, d_end), 200)]))
    d = 0.5 * (edges[1:] + edges[:-1])
    dd = np.diff(edges)
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    x = d[:, None] * np.cos(phi)[None]
    y = 1.05 + d[:, None] * np.sin(phi)[None]
    inside = (((np.abs(x) <= 2) & (y >= 0) & (y <= 1))
              | ((np.abs(x) <= 1) & (y >= 1.1 + 0.3 * x**2) & (y <= 2)))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        size = np.minimum(hf, np.maximum(hc, hc + (hf - hc) * (d - r) / r))
        weight = d * dd * (2 * math.pi / n_phi) / size**2
        return float(np.sum(inside * weight[:, None]))


def estimate_cells(cfg: Config) -> float:
    """Cells of the scene's mesh, from the geometry keys alone (before meshing; a float,
    possibly inf). Slab: exact (6 tetrahedra per box). U-tube, Hertz: the calibrated size
    integrals above (low estimates)."""
    if "hertz" in cfg.scene.physics:
        return HERTZ_CELLS_PER_UNIT * _hertz_size_integral(cfg.hertz)
    refined = 8.0 ** cfg.geometry.refinements      # mesh/refine.py: x8 cells each
    if cfg.geometry.kind == "slab":
        slab = cfg.geometry.slab
        return refined * 6.0 * slab.cells_along * slab.cells_across**2
    return refined * TUBE_CELLS_PER_UNIT * _tube_size_integral(cfg.geometry.tube)


def mesh_keys(cfg: Config) -> list[str]:
    """The keys that set the size of the scene's mesh."""
    if "hertz" in cfg.scene.physics:
        return ["hertz.mesh_size_contact_cm", "hertz.mesh_size_far_cm",
                "hertz.refine_radius_cm"]
    if cfg.geometry.kind == "slab":
        return ["geometry.slab.cells_along", "geometry.slab.cells_across",
                "geometry.refinements"]
    return ["geometry.tube.mesh_size_cm", "geometry.tube.contact_mesh_size_cm",
            "geometry.tube.limb_length_cm", "geometry.refinements"]


def bytes_per_cell(cfg: Config) -> tuple[float, str]:
    """Assumed peak memory per cell of the scene's models, and what it covers."""
    physics = set(cfg.scene.physics)
    if "hertz" in physics:
        return BYTES_PER_CELL["hertz"], "hertz"
    total, parts = 0.0, []
    if "ep" in physics:
        total += BYTES_PER_CELL["ep"]
        parts.append("ep")
    if "mechanics" in physics:
        mech = cfg.mechanics
        factor = MECHANICS_FACTOR["P2-P1"] if mech.element == "P2-P1" else 1.0
        factor *= MECHANICS_FACTOR["direct"] if mech.linear_solver == "direct" else 1.0
        total += BYTES_PER_CELL["mechanics"] * factor
        parts.append(f"mechanics {mech.element} {mech.linear_solver}")
    return total, " + ".join(parts)


def _host_memory_bytes() -> float:
    """Physical memory of this host, or the cgroup's limit (a batch job's) if lower."""
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):      # pragma: no cover (not Linux)
        return math.inf
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, float(text))
    return total


def check_memory(cfg: Config, comm=None) -> dict:
    """Refuse a mesh whose estimated memory exceeds the memory of the hosts the run is on
    (collective over ``comm``: every rank gets the same answer). Returns the estimate."""
    import socket
    cells = estimate_cells(cfg)
    per_cell, covers = bytes_per_cell(cfg)
    ranks = comm.size if comm is not None else 1
    me = (socket.gethostname(), _host_memory_bytes())
    hosts = comm.allgather(me) if comm is not None else [me]
    per_rank = BASE_BYTES_PER_RANK + cells * per_cell / ranks
    need, memory = {}, {}
    for host, mem in hosts:
        need[host] = need.get(host, 0.0) + per_rank
        memory[host] = min(memory.get(host, math.inf), mem)
    worst = max(need, key=lambda h: need[h] / memory[h])
    estimate = {"cells": cells, "bytes_per_cell": per_cell, "bytes_per_rank": per_rank,
                "host_bytes": memory[worst]}
    if not need[worst] <= memory[worst]:             # inf and NaN fail too
        gib = 2.0**30
        raise ConfigError(
            f"{', '.join(mesh_keys(cfg))}: the mesh would have about {cells:.2g} cells "
            f"(estimated before meshing), about {need[worst] / gib:.3g} GiB on host "
            f"{worst} ({per_cell / 1024:.1f} KiB per cell for {covers}, "
            f"{BASE_BYTES_PER_RANK / 2**20:.0f} MiB per rank, {ranks} rank(s)), which has "
            f"{memory[worst] / gib:.3g} GiB: coarsen the mesh (or make it smaller) or spread "
            "the run over more hosts")
    return estimate
