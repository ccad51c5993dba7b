"""Build one board's node(s) on the Linux backends (``hil-run --backend linux``).

For each device of the board file: the hal handle from the Linux backends
(``hal.linux.build.LinuxHandles``), then the driver from the registry by ``compatible``;
for each node: a ``LinuxCanBus`` on the board's first ``[[can]]`` port and a
``NodeContext`` on the ``MonotonicClock``.

Handles per transport (``boards/schema.py``):

* ``i2c``: one ``LinuxI2cBus`` per ``[[i2c]]`` adapter, an ``I2cDevice(bus, address)``, the
  chip's SMBus layout (``I2C_SMBUS_LAYOUTS``) declared on the bus;
* ``spi``: ``LinuxSpiDevice(device_prefix + cs)`` with the device's mode and clock;
* ``serial``: one ``LinuxSerialPort`` per ``[[serial]]`` tty; ``bno055_uart`` wraps it in
  ``drivers.bno055_uart.Bno055UartTransport``;
* ``adc``: ``IioAdcChannel(<[adc].iio_device>, adc_channel)``;
* ``gpio``: one line request per device on ``[gpio].chip``, lines by offset; each line's
  direction from the driver (``GPIO_DIRECTIONS`` class attribute, if a driver declares it)
  or from ``GPIO_DIRECTIONS`` below, else an input with edge events.

Every device is tried before failing, so a board with missing hardware gets one
``DeviceNotFoundError`` that lists every missing node (path, and the devices behind it),
and nothing stays open.
"""

from __future__ import annotations

import logging
from typing import Any

from boards.loader import POD, Assembly
from boards.schema import BoardFile, BoardFileError, DeviceCfg, GpioCfg, device_rates
from bus.dictionary import MessageDictionary
from drivers.base import DriverError
from drivers.registry import driver_classes
from firmware.nodes import NODE_CLASSES
from firmware.runtime.node import Node, NodeContext
from hal.errors import DeviceNotFoundError, HalError
from hal.linux.build import LinuxHandles, Openers
from hal.linux.can import link_info
from hal.linux.clock import MonotonicClock

log = logging.getLogger("boards.linux")

#: line directions of the GPIO drivers, in the order of the board file's ``lines``
#: (``drivers/brake_valve.py``: two valve outputs, the pressure switch, the optional
#: regulator output; ``drivers/contactor.py``: coil output, auxiliary contact input).
GPIO_DIRECTIONS: dict[str, tuple[str, ...]] = {
    "generic,brake-valve": ("out", "out", "in_edges", "out"),
    "generic,contactor": ("out", "in"),
    "pepperl,ml100": ("in_edges", "in_edges"),
    "generic,tachometer": ("in_edges",),
}
#: register layout of the I2C chips whose registers are not auto-incrementing bytes, for
#: SMBus-only adapters (``hal/linux/i2c.py``): one pointer per 16-bit register, MSB first
#: (LM75A [NXP LM75A datasheet rev 04 p6], TMP007 [Linux drivers/iio/temperature/tmp007.c]);
#: a driver's ``SMBUS_LAYOUT`` attribute wins
I2C_SMBUS_LAYOUTS: dict[str, str] = {"nxp,lm75a": "word", "ti,tmp007": "word"}


def default_openers() -> Openers:
    """The real Linux openers (a test replaces this function to build against fakes)."""
    return Openers()


def gpio_directions(dev: DeviceCfg, driver_cls: type) -> list[str]:
    lines = dev.lines or []
    table = getattr(driver_cls, "GPIO_DIRECTIONS", None) or GPIO_DIRECTIONS.get(dev.compatible)
    if table is None:
        return ["in_edges"] * len(lines)
    if len(lines) > len(table):
        raise BoardFileError(f"{dev.name}: {len(lines)} GPIO lines, but {dev.compatible} "
                             f"uses at most {len(table)}")
    return list(table[:len(lines)])


def _handle(h: LinuxHandles, board: BoardFile, dev: DeviceCfg, driver_cls: type) -> Any:
    kind = dev.transport
    if kind == "i2c":
        port = next(p for p in board.i2c if p.name == dev.bus)
        assert dev.address is not None
        layout = (getattr(driver_cls, "SMBUS_LAYOUT", None)
                  or I2C_SMBUS_LAYOUTS.get(dev.compatible, "byte"))
        return h.i2c_device(port.name, port.device, dev.address, smbus_layout=layout)
    if kind == "spi":
        sp = next(p for p in board.spi if p.name == dev.bus)
        assert dev.cs is not None
        return h.spi(f"{sp.name}.{dev.cs}", f"{sp.device_prefix}{dev.cs}", dev.spi_mode,
                     dev.spi_speed_hz or sp.max_speed_hz)
    if kind in ("serial", "bno055_uart"):
        se = next(p for p in board.serial if p.name == dev.bus)
        port = h.serial(se.name, se.device, se.baudrate)
        if kind == "bno055_uart":
            from drivers.bno055_uart import Bno055UartTransport

            return Bno055UartTransport(port)
        return port
    if kind == "adc":
        assert board.adc is not None and dev.adc_channel is not None
        return h.adc(dev.name, board.adc.iio_device, dev.adc_channel, board.adc.bits,
                     board.adc.full_scale_v)
    if kind == "gpio":
        chip = (board.gpio or GpioCfg()).chip
        return h.gpio(chip, list(dev.lines or []), gpio_directions(dev, driver_cls),
                      dev.line_names)
    raise BoardFileError(f"{board.board}: device {dev.name}: unsupported transport {kind}")


def _check_can_link(board: BoardFile, bitrate: int) -> dict[str, Any] | None:
    port = board.can[0]
    if port.bitrate != bitrate:
        log.warning("%s: board CAN bitrate %d differs from the DBC's %d", board.board,
                    port.bitrate, bitrate)
    info = link_info(port.channel)
    if info is None:
        return None
    if not info["up"]:
        log.warning("%s: %s is down (deploy/can-up.sh brings it up)", board.board, port.channel)
    if info["kind"] == "can" and info["bitrate"] not in (None, port.bitrate):
        log.warning("%s: %s runs at %s bit/s, the board file says %d", board.board,
                    port.channel, info["bitrate"], port.bitrate)
    return info


def build_board(board: BoardFile, *, handles: LinuxHandles | None = None,
                clock: Any = None) -> Assembly:
    """The board's node(s) with Linux hal handles, drivers, a CAN bus each, one clock."""
    h = handles if handles is not None else LinuxHandles(openers=default_openers(),
                                                           consumer=f"pod-{board.board}")
    clock = clock if clock is not None else MonotonicClock()
    drivers = driver_classes()
    dictionary = MessageDictionary()
    missing: dict[str, list[str]] = {}
    devices: dict[str, dict[str, Any]] = {n: {} for n in board.nodes}
    try:
        for dev in board.devices:
            cls = drivers[dev.compatible]
            try:
                handle = _handle(h, board, dev, cls)
            except HalError as exc:
                missing.setdefault(str(exc), []).append(dev.name)
                continue
            try:
                devices[dev.node][dev.name] = cls(dev.name, handle, dict(dev.params))
            except (DriverError, ValueError, TypeError) as exc:
                raise BoardFileError(f"{board.board}: device {dev.name}: {exc}") from None
        buses: dict[str, Any] = {}
        link = None
        if board.can:
            port = board.can[0]
            if port.interface != "socketcan":
                raise BoardFileError(f"{board.board}: can[0] ({port.name}): interface "
                                     f"{port.interface!r} is for the sim backend")
            for node_name in board.nodes:
                try:
                    buses[node_name] = h.can(port.channel, interface="socketcan", fd=port.fd)
                except HalError as exc:
                    missing.setdefault(str(exc), []).append(f"node {node_name}")
                    break
            if not missing:
                link = _check_can_link(board, dictionary.bitrate)
        if missing:
            parts = [f"{msg} [{', '.join(names)}]" for msg, names in missing.items()]
            raise DeviceNotFoundError(f"{board.board}: missing hardware: " + "; ".join(parts))
    except BaseException:
        h.close_all()
        raise
    nodes: list[Node] = []
    for node_name in board.nodes:
        params = dict(board.node[node_name].params) if node_name in board.node else {}
        ctx = NodeContext(name=node_name, clock=clock, can_bus=buses.get(node_name),
                          dictionary=dictionary, devices=devices[node_name], config=params,
                          log=logging.getLogger(f"pod.{node_name}"),
                          device_rates=device_rates(board, node_name))
        nodes.append(NODE_CLASSES[node_name](ctx))
    nodes.sort(key=lambda n: POD.rank(n.name))
    return Assembly(clock=clock, nodes=nodes, boards=[board],
                    extras={"handles": h, "can_buses": buses, "can_link": link})
