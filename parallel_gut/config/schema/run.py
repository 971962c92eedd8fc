"""The tables of a run: the scene, time, coupling, warm-up, checkpoints, probes and output,
and :class:`Config`, the whole configuration (one field per TOML table).
"""
from __future__ import annotations

from dataclasses import dataclass

from parallel_gut.config.schema.contact import ContactConfig, HertzConfig
from parallel_gut.config.schema.ep import EPConfig
from parallel_gut.config.schema.geometry import GeometryConfig
from parallel_gut.config.schema.mechanics import MechanicsConfig
from parallel_gut.config.schema.settings import MAX_ARC_CM, MAX_TIME_S, setting

DEFAULT_SCENE = "mesentery"  # what `python -m parallel_gut` runs
PHYSICS = {"ep", "mechanics", "contact", "hertz"}


@dataclass
class Probe:
    name: str = setting("p", "probe name, used in the probes.csv column names")
    point_cm: list[float] = setting([], "probe position (x, y, z) [cm]; if empty, s_cm is used",
                                    min=-MAX_ARC_CM, max=MAX_ARC_CM)
    s_cm: float = setting(-1.0, "arc length of a probe on the wall's outer surface [cm] (when "
                          "point_cm is empty)", min=-MAX_ARC_CM, max=MAX_ARC_CM)


@dataclass
class CouplingConfig:
    mechanics_every: int = setting(5, "EP steps per mechanics update (multirate staggering)",
                                   min=1, max=10**6)
    activation_tolerance: float = setting(1e-4, "skip the mechanics update while max |<u_s - "
                                          "u_th>_+| changed by less than this since the last "
                                          "solve [-]", min=0.0, max=1e3)


@dataclass
class WarmupConfig:
    duration_s: float = setting(0.0, "EP-only warm-up before the coupled run starts [s]; the "
                                "coupled run starts at t = duration_s", min=0.0, max=MAX_TIME_S)
    reuse: bool = setting(True, "reuse a stored warm-up of the same mesh, EP parameters and "
                          "duration (in checkpoints/, on any number of ranks) instead of "
                          "recomputing it")


@dataclass
class CheckpointConfig:
    interval_s: float = setting(0.0, "simulated time between checkpoints [s]; 0: only at the end",
                                min=0.0, max=MAX_TIME_S)


@dataclass
class TimeConfig:
    end_time_s: float = setting(60.0, "simulated end time [s]", min=0.0, min_open=True,
                                max=MAX_TIME_S)
    output_interval_s: float = setting(1.0, "interval between outputs and progress lines [s]",
                                       min=0.0, min_open=True, max=MAX_TIME_S)


@dataclass
class OutputConfig:
    fields: bool = setting(True, "write the field file (docs/paraview.md: which field is "
                           "which)")
    format: str = setting("auto", "field file format: 'xdmf' (fields.xdmf/.h5, every field "
                          "at P1, any dolfinx), 'vtx' (ADIOS2 fields.bp, the displacement at "
                          "its own degree; needs a dolfinx with VTXWriter, e.g. 0.9), 'auto' "
                          "(vtx where dolfinx has it, else xdmf)", choices=("auto", "xdmf", "vtx"))
    probes: list[Probe] = setting([], "point probes")
    lumen_probes: int = setting(0, "extra probes equally spaced along s on the wall (named s<arc "
                                "length>; they make the spatiotemporal maps)", min=0, max=1000)
    delay_s_cm: list[float] = setting([4.0, 10.5], "two arc lengths [cm]: summary.json reports "
                                      "the time the first slow wave of the run needs from one to "
                                      "the other (activation delay across the zones)", min=0.0,
                                      max=MAX_ARC_CM)
    traces: bool = setting(True, "also write traces.csv: the probes' SMC potential after every "
                           "EP step, and u and pressure at every coupling time (every "
                           "coupling.mechanics_every EP steps; empty between them), so that probe "
                           "curves and manometry maps resolve a slow wave's shape")


@dataclass
class SceneInfo:
    name: str = setting("ep-tube", "scene name")
    description: str = setting("", "one-line description")
    base: str = setting("", "built-in scene this file overrides (user files)")
    preset: str = setting("", "apply the scene's [presets.<name>] overrides, e.g. 'full' for the "
                          "full-resolution version (--set scene.preset=full)")
    physics: list[str] = setting(["ep"], "parts of the model the scene builds")


@dataclass
class Config:
    scene: SceneInfo = setting(SceneInfo(), "scene identity")
    geometry: GeometryConfig = setting(GeometryConfig(), "geometry and mesh")
    ep: EPConfig = setting(EPConfig(), "electrophysiology")
    mechanics: MechanicsConfig = setting(MechanicsConfig(), "active-strain mechanics")
    contact: ContactConfig = setting(ContactConfig(), "self-contact")
    hertz: HertzConfig = setting(HertzConfig(), "Hertz contact benchmark (scene hertz)")
    time: TimeConfig = setting(TimeConfig(), "time span and output interval")
    coupling: CouplingConfig = setting(CouplingConfig(), "staggered EP-mechanics coupling")
    warmup: WarmupConfig = setting(WarmupConfig(), "EP-only warm-up, checkpointed and reused")
    checkpoint: CheckpointConfig = setting(CheckpointConfig(), "checkpoints of the run state")
    output: OutputConfig = setting(OutputConfig(), "what is written")
