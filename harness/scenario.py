"""Scenario files: YAML, validated with pydantic.

A scenario names the run (duration, seed, track), what goes wrong and when (``faults``),
and what must be true at the end (``expect``). Built-in scenarios live in
``harness/scenarios`` and are found by name; anything else is a path.
"""

from __future__ import annotations

import math
import reprlib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from sim_backend.imperfections import OFF, TERMS, unknown_term

FAULT_KINDS = (
    "cell_internal_short", "bq_crc_storm", "sensor_nack", "sensor_stuck", "sensor_dead",
    "strip_missed", "encoder_frame_errors", "over_temperature", "pressure_loss",
    "heartbeat_loss", "node_hang", "can_babbler", "can_bus_off", "can_frame_loss",
    "motor_controller_silent", "cell_aged", "tab_loosening",
)
NODE_NAMES = ("nav", "front", "rear", "vehicle", "power")
SCENARIO_DIR = Path(str(resources.files("harness") / "scenarios"))
#: a scenario file larger than this is refused unread (no scenario needs more)
MAX_FILE_BYTES = 256 * 1024
#: an error line never grows past this, whatever the file holds (a YAML alias bomb)
MAX_ERROR_CHARS = 600
#: the largest scale a scenario may give an imperfection term
MAX_IMPERFECTION_SCALE = 1000.0


class ScenarioError(Exception):
    """A scenario that cannot be run; the message names file, field and value."""


class Strict(BaseModel):
    """Unknown keys, NaN and infinities are refused everywhere in a scenario."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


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

    #: when the base station commands the launch; null: the pod stays on the pad
    launch_at_s: float | None = Field(2.0, ge=0)
    accel_mps2: float = Field(4.0, gt=0, le=30)
    top_speed_mps: float = Field(25.0, gt=0, le=200)
    brake_decel_mps2: float = Field(8.0, gt=0, le=30)
    #: the planned stop point is this far before the track end
    stop_margin_m: float = Field(100.0, ge=0)


# --- fault params: one schema per fault kind (defaults as sim_backend.faults applies them)

class NoParams(Strict):
    """This fault kind takes no params."""


class WindowParams(Strict):
    #: the fault lasts this long, then goes away; absent: until the end of the run
    duration_s: float | None = Field(None, gt=0, le=7200)


class CellShortParams(Strict):
    #: resistance of the internal short across the cell
    resistance_ohm: float = Field(1.0, gt=0, le=1000)


class CellAgedParams(Strict):
    #: the cell's capacity becomes this fraction of what it was (0.8: end of life)
    capacity_fraction: float = Field(0.8, gt=0, le=1)
    #: its R0, R1 and R2 are multiplied by this
    resistance_factor: float = Field(1.6, ge=1, le=100)


class TabLooseningParams(Strict):
    #: the tab's series resistance grows at this rate from the fault's time ...
    rate_ohm_per_s: float = Field(1.0e-4, gt=0, le=1.0)
    #: ... up to this
    max_ohm: float = Field(2.0e-3, gt=0, le=10.0)


class CrcStormParams(WindowParams):
    #: share of the monitor's reads whose CRC is corrupted
    probability: float = Field(0.5, ge=0, le=1)


class EncoderErrorParams(WindowParams):
    #: without duration_s: the next ``count`` frames fail their parity check
    count: int = Field(50, ge=1, le=1_000_000)


class OverTemperatureParams(Strict):
    #: hv:<cell> targets: heat released in the cell
    heat_w: float | None = Field(None, gt=0, le=1_000_000)
    #: env:<field> targets: the temperature rises at this rate up to max_c
    rate_c_per_s: float | None = Field(None, gt=0, le=1000)
    max_c: float | None = Field(None, gt=-40, le=1000)


class PressureLossParams(Strict):
    #: the pressure falls at this rate (a leak: positive) down to floor_pa
    rate_pa_per_s: float = Field(20_000.0, gt=0, le=10_000_000)
    floor_pa: float = Field(1000.0, ge=0, le=200_000)


class CountParams(Strict):
    #: this many strips in a row, from the next one on
    count: int = Field(1, ge=1, le=100_000)


class FrameLossParams(WindowParams):
    #: probability that a frame is lost on the wire
    probability: float = Field(0.05, ge=0, le=1)


class BabblerParams(Strict):
    #: the babbler's frame identifier (11-bit) and length
    id: int = Field(0x001, ge=0, le=0x7FF)
    dlc: int = Field(8, ge=0, le=8)


#: params schema of each fault kind
FAULT_PARAMS: dict[str, type[Strict]] = {
    "cell_internal_short": CellShortParams, "bq_crc_storm": CrcStormParams,
    "sensor_nack": WindowParams, "sensor_stuck": NoParams, "sensor_dead": NoParams,
    "strip_missed": CountParams, "encoder_frame_errors": EncoderErrorParams,
    "over_temperature": OverTemperatureParams, "pressure_loss": PressureLossParams,
    "heartbeat_loss": NoParams, "node_hang": NoParams, "can_babbler": BabblerParams,
    "can_bus_off": NoParams, "can_frame_loss": FrameLossParams,
    "motor_controller_silent": NoParams, "cell_aged": CellAgedParams,
    "tab_loosening": TabLooseningParams,
}
assert set(FAULT_PARAMS) == set(FAULT_KINDS)


class _FaultBase(Strict):
    at_s: float = Field(ge=0)
    target: str = Field(min_length=1, max_length=64)

    @property
    def params_dict(self) -> dict[str, Any]:
        """The params for the injector: every value given or defaulted, none unset."""
        return self.params.model_dump(exclude_none=True)  # type: ignore[attr-defined]


def _fault_model(kind: str, params: type[Strict]) -> type[_FaultBase]:
    name = f"Fault_{kind}"
    ns = {"__annotations__": {"kind": Literal[kind], "params": params},  # type: ignore[valid-type]
          "params": Field(default_factory=params), "__module__": __name__, "__qualname__": name}
    cls = type(name, (_FaultBase,), ns)
    globals()[name] = cls  # a module-level name: scenarios pickle (sweep workers)
    return cls


_FAULT_MODELS = tuple(_fault_model(k, FAULT_PARAMS[k]) for k in FAULT_KINDS)
FaultCfg = Annotated[_FAULT_MODELS[0] if len(_FAULT_MODELS) == 1  # noqa: N816
                     else __import__("typing").Union[_FAULT_MODELS],
                     Field(discriminator="kind")]


def _over_temperature_fits(kind: str, target: str, params: Any) -> str | None:
    if kind != "over_temperature":
        return None
    if target.startswith("hv:") and (params.rate_c_per_s is not None
                                     or params.max_c is not None):
        return "rate_c_per_s and max_c are for env:<field> targets; hv:<cell> takes heat_w"
    if not target.startswith("hv:") and params.heat_w is not None:
        return "heat_w is for hv:<cell> targets; env:<field> takes rate_c_per_s and max_c"
    return None


class ExpectCfg(Strict):
    final_state: str | None = None
    emergency: bool | None = None
    reason: str | None = None
    max_detection_latency_s: float | None = Field(None, gt=0)
    max_brake_latency_s: float | None = Field(None, gt=0)
    no_stale_samples: bool | None = None
    no_node_crash: bool | None = True
    min_can_frames: int | None = Field(None, ge=0)
    frames_seen: list[str] | None = Field(None, max_length=256)
    max_bus_load_pct: float | None = Field(None, gt=0, le=100)
    #: the pod must stop at least this far before the track end
    min_track_end_margin_m: float | None = None
    #: the HV contactors must be open (True) or closed (False) at the end
    contactors_open: bool | None = None
    #: the pod (truth, not the firmware's belief) must stand still at the end (True)
    standstill: bool | None = None
    #: the power node's HV SOC against the plant's truth (%, sampled every second): no
    #: cell's estimate off by more than this, per-cell RMSE at most this, and the pack SOC
    #: it reports (the weakest cell's lower bound) never more than this above the true
    #: weakest cell (negative: always below it by at least that much)
    soc_max_error_pct: float | None = Field(None, gt=0, le=100)
    soc_max_rmse_pct: float | None = Field(None, gt=0, le=100)
    soc_max_overestimate_pct: float | None = Field(None, ge=-100, le=100)
    #: the power node's SOH report at the end flags exactly these cells, each as
    #: "<cell>:<kind>" (kind: connection, resistance_high, capacity_low); [] : none
    soh_flags: list[str] | None = Field(None, max_length=255)

    @field_validator("soh_flags")
    @classmethod
    def _soh_flags(cls, v: list[str] | None) -> list[str] | None:
        kinds = ("connection", "resistance_high", "capacity_low")
        for item in v or []:
            cell, _, kind = item.partition(":")
            if not cell.isdigit() or kind not in kinds:
                raise ValueError(f"{_short.repr(item)}: use <cell>:<kind>, kind one of "
                                 + ", ".join(kinds))
        return v


class Scenario(Strict):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = Field("", max_length=4000)
    duration_s: float = Field(60.0, gt=0, le=7200)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    track: TrackCfg = Field(default_factory=TrackCfg)
    pod: PodCfg = Field(default_factory=PodCfg)
    profile: ProfileCfg = Field(default_factory=ProfileCfg)
    faults: list[FaultCfg] = Field(default_factory=list, max_length=100)  # type: ignore[valid-type]
    expect: ExpectCfg = Field(default_factory=ExpectCfg)
    #: the simulated world's imperfections (docs/imperfections.md): absent or null, every
    #: term at its datasheet magnitude; ``off``, the ideal world; or a table term -> scale
    #: (0 removes a term, 2 doubles it)
    imperfections: Literal["off"] | dict[str, float] | None = None

    @field_validator("imperfections", mode="before")
    @classmethod
    def _imperfections(cls, v: Any) -> Any:
        """``off`` (a bare ``off`` / ``on`` is a boolean to YAML), null, or a table of known
        terms each with a finite scale >= 0; every complaint names the term and the value."""
        if v is None or isinstance(v, bool):
            return OFF if v is False else None
        if isinstance(v, str):
            word = v.strip().lower()
            if word in (OFF, "on"):
                return OFF if word == OFF else None
            raise ValueError(f"{_short.repr(v)}: use off, or a table of term: scale")
        if not isinstance(v, dict):
            raise ValueError(f"{_short.repr(v)}: use off, or a table of term: scale")
        out: dict[str, float] = {}
        for name, scale in v.items():
            if name not in TERMS:
                raise ValueError(unknown_term(name))
            if isinstance(scale, bool) or not isinstance(scale, int | float) \
                    or not math.isfinite(scale) or not 0 <= scale <= MAX_IMPERFECTION_SCALE:
                raise ValueError(f"{name}: scale {_short.repr(scale)} must be a number in "
                                 f"0..{MAX_IMPERFECTION_SCALE:g} (0 removes the term)")
            out[name] = float(scale)
        return out

    @model_validator(mode="after")
    def _fits_together(self, info: ValidationInfo) -> Scenario:
        """Checks across fields: everything that is planned happens inside the run and
        the track. Each message names the field and its value.

        A launch time the file sets must fall inside the file's run (null: no launch); a
        ``--duration`` that cuts a run short may end it before the launch (the way to look
        at the first seconds on the pad), and the default launch time is no claim either.
        A fault, though, must fall inside the run that is actually made: its record would
        otherwise report a fault that never happened."""
        problems = []
        launch = self.profile.launch_at_s
        overridden = bool(info.context and info.context.get("overrides"))
        if (launch is not None and launch >= self.duration_s and not overridden
                and "launch_at_s" in self.profile.model_fields_set):
            problems.append(f"profile.launch_at_s: the launch at {launch} s is at or past "
                            f"the end of the run (duration_s {self.duration_s}; null: no "
                            "launch)")
        if self.profile.stop_margin_m >= self.track.length_m:
            problems.append(f"profile.stop_margin_m: {self.profile.stop_margin_m} m is not "
                            f"within the track (track.length_m {self.track.length_m})")
        for i, f in enumerate(self.faults):
            if f.at_s >= self.duration_s:
                problems.append(f"faults.{i}.at_s: {f.kind} at {f.at_s} s is at or past the "
                                f"end of the run (duration_s {self.duration_s})")
            why = _over_temperature_fits(f.kind, f.target, f.params)
            if why:
                problems.append(f"faults.{i}.params: {why} (target {f.target!r})")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def with_overrides(self, *, seed: int | None = None,
                       duration_s: float | None = None) -> Scenario:
        """This scenario with the command line's overrides, validated again (a
        ``--duration`` shorter than a fault's time is refused like the same file)."""
        data = self.model_dump()
        if seed is not None:
            data["seed"] = seed
        if duration_s is not None:
            data["duration_s"] = duration_s
        if duration_s is not None and (data["profile"]["launch_at_s"] or 0.0) >= duration_s:
            # cut short before the launch: this run stays on the pad, and its resolved
            # scenario says so (it loads back and runs the same)
            data["profile"]["launch_at_s"] = None
        try:
            return Scenario.model_validate(data, context={"overrides": True})
        except ValidationError as exc:
            raise ScenarioError(_format(f"scenario {self.name}", exc)) from None

    def to_yaml(self) -> str:
        """The resolved scenario (every default filled in) as YAML that loads back to it."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False,
                              allow_unicode=True, width=100)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


_short = reprlib.Repr()
_short.maxstring = 60
_short.maxother = 60
_short.maxlist = _short.maxdict = _short.maxtuple = 4
_short.maxlevel = 2


def bounded(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how much was cut."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text) - limit} more characters)"


def _format(path: str, err: ValidationError) -> str:
    parts = []
    for e in err.errors(include_url=False)[:5]:
        loc = ".".join(str(x) for x in e["loc"]) or "(file)"
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc += ".kind"  # the discriminator is the field at fault
        if e["type"] == "value_error" and not e["loc"]:  # a cross-field check: it says all
            parts.append(str(e["msg"]).removeprefix("Value error, "))
            continue
        value = e.get("input")
        shown = _short.repr(value) if not isinstance(value, dict | list) else "(table)"
        parts.append(f"{loc}: {e['msg']} (value {shown})")
    if err.error_count() > 5:
        parts.append(f"and {err.error_count() - 5} more")
    return bounded(f"{path}: " + "; ".join(parts))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name (``nominal``) or a path to a YAML file. Every failure is a
    :class:`ScenarioError` with one bounded line naming the file, the field and the value."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists() or "/" in name_or_path:
        path = p
    elif name_or_path in builtin_names():
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    else:
        raise ScenarioError(bounded(f"unknown scenario {name_or_path!r}; built-in: "
                                    + ", ".join(builtin_names())))
    try:
        if path.is_dir():
            raise ScenarioError(f"{path}: is a directory, not a scenario file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {size} bytes; a scenario file is at most "
                                f"{MAX_FILE_BYTES} bytes")
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ScenarioError(bounded(f"{path}: not valid YAML: {str(exc).splitlines()[0]}")) \
            from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid YAML: nested too deeply") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: a scenario is a mapping of fields, got {type(raw).__name__}")
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(_format(str(path), exc)) from None
    except RecursionError:
        raise ScenarioError(f"{path}: nested too deeply") from None
