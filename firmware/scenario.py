"""Scenario files: YAML, validated with pydantic.

A scenario names the run (duration, seed, track), what goes wrong and when (``faults``),
and what must be true at the end (``expect``). Built-in scenarios live in
``firmware/scenarios`` and are found by name; anything else is a path.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

FAULT_KINDS = (
    "cell_internal_short", "bq_crc_storm", "sensor_nack", "sensor_stuck", "sensor_dead",
    "strip_missed", "encoder_frame_errors", "over_temperature", "pressure_loss",
    "heartbeat_loss", "node_hang", "can_babbler", "can_bus_off", "can_frame_loss",
    "motor_controller_silent",
)
NODE_NAMES = ("nav", "front", "rear", "vehicle", "power")
SCENARIO_DIR = Path(str(resources.files("firmware") / "scenarios"))


class ScenarioError(Exception):
    """A scenario that cannot be run; the message names file, field and value."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TrackCfg(Strict):
    length_m: float = Field(1250.0, gt=50, le=100_000)
    strip_spacing_m: float = Field(30.48, gt=1, le=1000)


class PodCfg(Strict):
    mass_kg: float = Field(250.0, gt=1, le=100_000)
    wheel_radius_m: float = Field(0.1, gt=0.01, le=2)


class ProfileCfg(Strict):
    """Planned run: accelerate to the top speed, coast, brake to a stop at the planned stop
    point (track length minus ``stop_margin_m``); the braking point follows from the speed
    and ``brake_decel_mps2``."""

    launch_at_s: float = Field(2.0, ge=0)
    accel_mps2: float = Field(4.0, gt=0, le=30)
    top_speed_mps: float = Field(25.0, gt=0, le=200)
    brake_decel_mps2: float = Field(8.0, gt=0, le=30)
    #: the planned stop point is this far before the track end
    stop_margin_m: float = Field(100.0, ge=0)


class FaultCfg(Strict):
    at_s: float = Field(ge=0)
    kind: Literal[FAULT_KINDS]  # type: ignore[valid-type]
    target: str
    params: dict[str, Any] = Field(default_factory=dict)


class ExpectCfg(Strict):
    final_state: str | None = None
    emergency: bool | None = None
    reason: str | None = None
    max_detection_latency_s: float | None = Field(None, gt=0)
    max_brake_latency_s: float | None = Field(None, gt=0)
    no_stale_samples: bool | None = None
    no_node_crash: bool | None = True
    min_can_frames: int | None = Field(None, ge=0)
    frames_seen: list[str] | None = None
    max_bus_load_pct: float | None = Field(None, gt=0, le=100)
    #: the pod must stop at least this far before the track end
    min_track_end_margin_m: float | None = None
    #: the HV contactors must be open (True) or closed (False) at the end
    contactors_open: bool | None = None
    #: the pod (truth, not the firmware's belief) must stand still at the end (True)
    standstill: bool | None = None


class Scenario(Strict):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    duration_s: float = Field(60.0, gt=0, le=7200)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    track: TrackCfg = Field(default_factory=TrackCfg)
    pod: PodCfg = Field(default_factory=PodCfg)
    profile: ProfileCfg = Field(default_factory=ProfileCfg)
    faults: list[FaultCfg] = Field(default_factory=list)
    expect: ExpectCfg = Field(default_factory=ExpectCfg)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _format(path: str, err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(file)"
        value = e.get("input")
        shown = repr(value) if not isinstance(value, dict | list) else "(table)"
        parts.append(f"{loc}: {e['msg']} (value {shown})")
    return f"{path}: " + "; ".join(parts)


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name (``nominal``) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists() or "/" in name_or_path:
        path = p
    elif name_or_path in builtin_names():
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    else:
        raise ScenarioError(f"unknown scenario {name_or_path!r}; built-in: "
                            + ", ".join(builtin_names()))
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: a scenario is a mapping of fields, got {type(raw).__name__}")
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(_format(str(path), exc)) from None
