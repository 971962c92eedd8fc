"""Typed configuration: TOML scenes -> dataclasses, validated once, with units in the names.

:mod:`.schema` defines the tables (every key, its unit, default and range); :mod:`.loading`
resolves a scene (base chain, preset, ``--set``) into a validated :class:`Config`. Any
problem gives a :class:`ConfigError` whose message names the offending key; the command line
turns that into one error line and exit status 2. (The mesh's size and memory, estimated
from these keys before meshing, are the mesh's: :mod:`parallel_gut.mesh.estimate`.)
"""
from parallel_gut.config.loading import (builtin_scenes, from_dict, load, merge, parse_set,
                                         preset_notes, presets, to_dict, validate)
from parallel_gut.config.schema import (
    DEFAULT_SCENE, PHYSICS, ZONE_KINDS, ActivationConfig, CheckpointConfig, Config,
    ConfigError, ContactConfig, CouplingConfig, EPConfig, GeometryConfig, HertzConfig,
    IncrementConfig, LayerParameters, MaterialTable, MechanicsConfig, MEFConfig,
    OutputConfig,
    PrescribedActivation, Probe, RobinConfig, SceneInfo, SlabGeometry, StimulusConfig,
    TimeConfig, TubeGeometry, WarmupConfig, Zone, ZoneMaterial)

__all__ = [
    "DEFAULT_SCENE", "PHYSICS", "ZONE_KINDS", "ActivationConfig", "CheckpointConfig", "Config",
    "ConfigError", "ContactConfig", "CouplingConfig", "EPConfig", "GeometryConfig",
    "HertzConfig", "IncrementConfig", "LayerParameters", "MaterialTable", "MechanicsConfig",
    "MEFConfig", "OutputConfig", "PrescribedActivation", "Probe", "RobinConfig", "SceneInfo",
    "SlabGeometry", "StimulusConfig", "TimeConfig", "TubeGeometry", "WarmupConfig", "Zone",
    "ZoneMaterial", "builtin_scenes", "from_dict", "load", "merge", "parse_set", "preset_notes",
    "presets", "to_dict", "validate"]
