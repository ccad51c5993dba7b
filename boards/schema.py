"""Board files: TOML, validated with pydantic. A board names its buses and its devices;
the loader turns that into hal objects for the chosen backend.

A deployable board file holds what the hardware is (buses, devices, their driver ``params``
and ``poll_hz``, node params). Each device's ``params`` are checked against its driver's
``Params`` model (``drivers/<chip>.py``) and each ``[node.<n>.params]`` against the node's
``Config`` model, when the file loads, the way dt-schema checks a device tree against the
bindings: a bad value is refused before any hardware is opened, on every backend.

Simulation-only settings (the device models' ``model`` tables) live in an overlay,
``sim/<board>.toml`` next to the board files, merged only by the sim and hybrid builders
(``SimOverlay``); a deployable board file with a ``model`` key is refused.

Validation errors name the file, the field and the value, and never print a traceback.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from drivers.base import validation_error_text


class BoardFileError(Exception):
    """A board file that cannot be used; the message names file, field and value."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CanPort(Strict):
    name: str = "can0"
    interface: Literal["socketcan", "sim"] = "socketcan"
    channel: str = "can0"
    bitrate: int = Field(500_000, ge=10_000, le=1_000_000)
    fd: bool = False
    controller: Literal["dcan", "mcan"] = "dcan"


class I2cPort(Strict):
    name: str
    device: str  # /dev/i2c-N
    speed_hz: int = 400_000


class SpiPort(Strict):
    name: str
    device_prefix: str  # /dev/spidevB. ; the device's cs completes it
    max_speed_hz: int = 1_000_000


class SerialPortCfg(Strict):
    name: str
    device: str
    baudrate: int = 115200


class AdcCfg(Strict):
    iio_device: str = "/sys/bus/iio/devices/iio:device0"
    bits: int = Field(12, ge=8, le=24)
    full_scale_v: float = Field(1.8, gt=0)


class GpioCfg(Strict):
    chip: str = "/dev/gpiochip0"


class DeviceCfg(Strict):
    name: str
    compatible: str
    node: str
    bus: str | None = None
    address: int | None = Field(None, ge=0x03, le=0x77)
    cs: int | None = Field(None, ge=0, le=7)
    spi_mode: int = Field(0, ge=0, le=3)
    spi_speed_hz: int | None = None
    adc_channel: int | None = Field(None, ge=0, le=15)
    lines: list[int] | None = None
    line_names: list[str] | None = None
    transport: Literal["i2c", "spi", "serial", "adc", "gpio", "bno055_uart"] | None = None
    #: how often the node polls the driver (each poll is one measure or collect step)
    poll_hz: float = Field(..., gt=0, le=10_000, allow_inf_nan=False)
    #: the driver's params, checked against ``driver_classes()[compatible].Params``
    params: dict[str, Any] = Field(default_factory=dict)


def device_rates(board: BoardFile, node: str) -> dict[str, float]:
    """Device name -> poll rate (Hz) of one node's devices, as the board file states them."""
    return {d.name: d.poll_hz for d in board.devices if d.node == node}


class NodeCfg(Strict):
    #: the node's params, checked against ``NODE_CLASSES[node].Config`` when it has one
    params: dict[str, Any] = Field(default_factory=dict)


class BoardFile(Strict):
    board: str
    description: str = ""
    soc: str = ""
    nodes: list[Literal["nav", "front", "rear", "vehicle", "power"]]
    can: list[CanPort] = Field(default_factory=lambda: [CanPort()])
    i2c: list[I2cPort] = Field(default_factory=list)
    spi: list[SpiPort] = Field(default_factory=list)
    serial: list[SerialPortCfg] = Field(default_factory=list)
    adc: AdcCfg | None = None
    gpio: GpioCfg | None = None
    devices: list[DeviceCfg] = Field(default_factory=list)
    node: dict[str, NodeCfg] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _check(self) -> BoardFile:
        ports = {p.name: "i2c" for p in self.i2c}
        ports.update({p.name: "spi" for p in self.spi})
        ports.update({p.name: "serial" for p in self.serial})
        seen_names: set[str] = set()
        seen_addr: dict[tuple[str, int], str] = {}
        for i, d in enumerate(self.devices):
            where = f"devices[{i}]"
            if d.node not in self.nodes:
                raise ValueError(f"{where}.node: {d.node!r} is not one of this board's nodes "
                                 f"{self.nodes}")
            if d.name in seen_names:
                raise ValueError(f"{where}.name: duplicate device name {d.name!r}")
            seen_names.add(d.name)
            kind = d.transport
            if d.bus is not None:
                if d.bus not in ports:
                    raise ValueError(f"{where}.bus: unknown bus {d.bus!r}")
                bus_kind = ports[d.bus]
                if kind is None:
                    kind = bus_kind
                elif not (kind == bus_kind or (kind == "bno055_uart" and bus_kind == "serial")):
                    raise ValueError(f"{where}.transport: {kind!r} on a {bus_kind} bus")
            elif d.adc_channel is not None:
                kind = kind or "adc"
            elif d.lines is not None:
                kind = kind or "gpio"
            if kind is None:
                raise ValueError(f"{where}: no bus, adc_channel or lines given")
            d.transport = kind
            if kind == "i2c":
                if d.address is None:
                    raise ValueError(f"{where}.address: an I2C device needs an address")
                key = (d.bus or "", d.address)
                if key in seen_addr:
                    raise ValueError(f"{where}.address: 0x{d.address:02X} on {d.bus} already "
                                     f"used by {seen_addr[key]!r}")
                seen_addr[key] = d.name
            if kind == "spi" and d.cs is None:
                raise ValueError(f"{where}.cs: an SPI device needs a chip select")
            if kind == "adc" and self.adc is None:
                raise ValueError(f"{where}.adc_channel: board has no [adc] section")
        if len({c.name for c in self.can}) != len(self.can):
            raise ValueError("can: duplicate CAN port names")
        for n in self.node:
            if n not in self.nodes:
                raise ValueError(f"node.{n}: not one of this board's nodes {self.nodes}")
        return self


class SimDeviceOverlay(Strict):
    #: the device model's parameters (``sim_backend/models/<chip>.py``)
    model: dict[str, Any] = Field(default_factory=dict)


class SimOverlay(Strict):
    """Simulation-only settings of one board (``sim/<board>.toml``), in the style of a
    Zephyr test overlay: ``[devices.<name>] model = {...}`` per simulated device."""

    devices: dict[str, SimDeviceOverlay] = Field(default_factory=dict)

    def model_params(self, device: str) -> dict[str, Any]:
        """The model table of one device ({} when the overlay has none)."""
        entry = self.devices.get(device)
        return dict(entry.model) if entry is not None else {}


def _loc(parts: tuple[int | str, ...] | list[int | str]) -> str:
    """A pydantic error location as the board file spells it: ``devices[3].params``."""
    out = ""
    for x in parts:
        out += f"[{x}]" if isinstance(x, int) else (f".{x}" if out else str(x))
    return out


def _format_error(path: Path, err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = _loc(e["loc"]) or "(file)"
        value = e.get("input")
        shown = repr(value) if not isinstance(value, dict | list) else "(table)"
        msg = e["msg"].removeprefix("Value error, ")
        parts.append(f"{loc}: {msg} (value {shown})" if loc != "(file)" else msg)
    return f"{path}: " + "; ".join(parts)


#: a board file larger than this is refused unread
MAX_BOARD_FILE_BYTES = 256 * 1024


def _read_toml(p: Path, what: str = "board file") -> dict[str, Any]:
    try:
        if p.is_file() and p.stat().st_size > MAX_BOARD_FILE_BYTES:
            raise BoardFileError(f"{p}: {p.stat().st_size} bytes; a {what} is at most "
                                 f"{MAX_BOARD_FILE_BYTES} bytes")
        return tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise BoardFileError(f"{p}: no such {what}") from None
    except IsADirectoryError:
        raise BoardFileError(f"{p}: is a directory, not a {what}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BoardFileError(f"{p}: not valid TOML: {str(exc)[:200]}") from None
    except RecursionError:
        raise BoardFileError(f"{p}: not valid TOML: nested too deeply") from None
    except OSError as exc:
        raise BoardFileError(f"{p}: cannot read: {exc.strerror or exc}") from None


def _refuse_sim_settings(p: Path, raw: dict[str, Any]) -> None:
    """A ``model`` table in a deployable board file: say where it belongs."""
    devices = raw.get("devices")
    for i, d in enumerate(devices if isinstance(devices, list) else []):
        if isinstance(d, dict) and "model" in d:
            name = d.get("name", "<name>")
            raise BoardFileError(
                f"{p}: devices[{i}].model: simulation settings do not belong in a deployable "
                f"board file; move them to the overlay {p.parent / 'sim' / p.name} as "
                f"[devices.{name}] model = {{...}}")


def check_params(p: Path, board: BoardFile) -> None:
    """Each device's ``params`` against its driver's ``Params``, each ``[node.<n>.params]``
    against the node's ``Config`` (when the node class declares a pydantic one); the first
    bad one is a BoardFileError naming the field and the value."""
    from drivers.registry import driver_classes
    from firmware.nodes import NODE_CLASSES

    drivers = driver_classes()
    for i, d in enumerate(board.devices):
        cls = drivers.get(d.compatible)
        if cls is None:
            continue  # unknown chips are the caller's to refuse (known_compatibles)
        try:
            cls.validate_params(d.params)
        except ValidationError as exc:
            text = validation_error_text(exc, f"devices[{i}].params")
            raise BoardFileError(f"{p}: {text} [device {d.name!r}]"[:800]) from None
    for n, cfg in board.node.items():
        config = getattr(NODE_CLASSES.get(n), "Config", None)
        if not (isinstance(config, type) and issubclass(config, BaseModel)):
            continue
        try:
            config.model_validate(cfg.params)
        except ValidationError as exc:
            raise BoardFileError(
                f"{p}: {validation_error_text(exc, f'node.{n}.params')}"[:800]) from None


def load_board_file(path: str | Path, known_compatibles: set[str] | None = None,
                    model_compatibles: set[str] | None = None) -> BoardFile:
    """Parse and validate, params included (``check_params``). ``known_compatibles``
    rejects unknown chips; with ``model_compatibles`` (sim backend) a device whose chip has
    no model is rejected too."""
    p = Path(path)
    raw = _read_toml(p)
    _refuse_sim_settings(p, raw)
    try:
        board = BoardFile.model_validate(raw)
    except ValidationError as exc:
        raise BoardFileError(_format_error(p, exc)[:800]) from None
    for i, d in enumerate(board.devices):
        if known_compatibles is not None and d.compatible not in known_compatibles:
            raise BoardFileError(f"{p}: devices[{i}].compatible: unknown chip {d.compatible!r}")
        if model_compatibles is not None and d.compatible not in model_compatibles:
            raise BoardFileError(
                f"{p}: devices[{i}].compatible: no simulation model for {d.compatible!r}")
    check_params(p, board)
    return board


def load_sim_overlay(path: str | Path | None, board: BoardFile) -> SimOverlay:
    """The simulation overlay of ``board`` (an empty one when ``path`` is None); a device
    the board lacks is refused."""
    if path is None:
        return SimOverlay()
    p = Path(path)
    raw = _read_toml(p, "simulation overlay")
    try:
        overlay = SimOverlay.model_validate(raw)
    except ValidationError as exc:
        raise BoardFileError(_format_error(p, exc)[:800]) from None
    names = {d.name for d in board.devices}
    for name in overlay.devices:
        if name not in names:
            raise BoardFileError(f"{p}: devices.{name}: board {board.board!r} has no device "
                                 f"{name!r} (it has {sorted(names)})"[:800])
    return overlay
