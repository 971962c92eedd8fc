"""The configuration schema: one dataclass per TOML table, units in the key names.

Units: lengths in cm, time in s, stresses in kPa, spring stiffness in kPa/cm. Every key is a
:func:`~.settings.setting`: its documentation, default, and its range or choices. No dolfinx
here: the schema is read by the command line before any model is built. The tables are
grouped by the model that reads them:

* :mod:`.settings` -- the key itself, ConfigError, shared bounds, removed keys;
* :mod:`.geometry` -- the U-tube, the slab, the tissue zones;
* :mod:`.ep` -- electrophysiology (paper Sec. 2.2, Table A.1);
* :mod:`.mechanics` -- material, springs, active strain, increments, the hernia ring;
* :mod:`.contact` -- self-contact, and the Hertz contact benchmark;
* :mod:`.run` -- scene, time, coupling, warm-up, checkpoints, output, and :class:`Config`.
"""
from parallel_gut.config.schema.contact import ContactConfig, HertzConfig
from parallel_gut.config.schema.ep import (IMPLICIT_TS_TYPES, EPConfig, LayerParameters,
                                           MEFConfig, StimulusConfig)
from parallel_gut.config.schema.geometry import GeometryConfig, SlabGeometry, TubeGeometry, Zone
from parallel_gut.config.schema.mechanics import (ActivationConfig, ConstrictionConfig,
                                                  IncrementConfig, MaterialTable,
                                                  MechanicsConfig, PrescribedActivation,
                                                  RobinConfig, ZoneMaterial)
from parallel_gut.config.schema.run import (DEFAULT_SCENE, PHYSICS, CheckpointConfig, Config,
                                            CouplingConfig, OutputConfig, Probe, SceneInfo,
                                            TimeConfig, WarmupConfig)
from parallel_gut.config.schema.settings import (MAX_ARC_CM, MAX_TIME_S, MIN_LENGTH_CM,
                                                 REMOVED_KEYS, ZONE_KINDS, ConfigError, setting)

__all__ = [
    "DEFAULT_SCENE", "IMPLICIT_TS_TYPES", "MAX_ARC_CM", "MAX_TIME_S", "MIN_LENGTH_CM", "PHYSICS",
    "REMOVED_KEYS", "ZONE_KINDS", "ActivationConfig", "CheckpointConfig", "Config", "ConfigError",
    "ConstrictionConfig", "ContactConfig", "CouplingConfig", "EPConfig", "GeometryConfig",
    "HertzConfig", "IncrementConfig", "LayerParameters", "MaterialTable", "MechanicsConfig",
    "MEFConfig", "OutputConfig", "PrescribedActivation", "Probe", "RobinConfig", "SceneInfo",
    "SlabGeometry", "StimulusConfig", "TimeConfig", "TubeGeometry", "WarmupConfig", "Zone",
    "ZoneMaterial", "setting"]
