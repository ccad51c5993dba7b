"""Open Linux hal handles from plain parameters, share them, close them all.

``LinuxHandles`` is what the board builder (``boards/linux_build.py``, which also needs the
drivers and nodes and so lives above the hal) asks for each device's handle. It shares one
``LinuxI2cBus`` per adapter and one ``LinuxSerialPort`` per tty, keeps everything it opened so
a failed build closes what it had, and takes its openers as injectable callables so a
board can be built against fakes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hal.i2c import I2cDevice
from hal.linux.adc import IioAdcChannel
from hal.linux.can import LinuxCanBus
from hal.linux.gpio import GpiodLineGroup, LinuxGpioLine
from hal.linux.i2c import LinuxI2cBus
from hal.linux.serial import LinuxSerialPort
from hal.linux.spi import LinuxSpiDevice


@dataclass
class Openers:
    """The constructors ``LinuxHandles`` calls (replace any of them in tests)."""

    i2c: Callable[..., Any] = LinuxI2cBus
    spi: Callable[..., Any] = LinuxSpiDevice
    serial: Callable[..., Any] = LinuxSerialPort
    adc: Callable[..., Any] = IioAdcChannel
    gpio: Callable[..., Any] = GpiodLineGroup
    can: Callable[..., Any] = LinuxCanBus.open


@dataclass
class LinuxHandles:
    openers: Openers = field(default_factory=Openers)
    consumer: str = "pod"
    opened: list[Any] = field(default_factory=list)
    _i2c: dict[str, Any] = field(default_factory=dict)
    _serial: dict[str, Any] = field(default_factory=dict)

    def _keep(self, h: Any) -> Any:
        self.opened.append(h)
        return h

    def i2c_bus(self, name: str, path: str) -> Any:
        bus = self._i2c.get(path)
        if bus is None:
            bus = self._i2c[path] = self._keep(self.openers.i2c(name, path))
        return bus

    def i2c_device(self, bus_name: str, path: str, address: int,
                   smbus_layout: str | None = None) -> I2cDevice:
        """The chip at ``address``; ``smbus_layout`` ("byte" / "word", see
        ``hal.linux.i2c``) tells the bus how to reach it if the adapter is SMBus-only."""
        bus = self.i2c_bus(bus_name, path)
        if smbus_layout is not None:
            setter = getattr(bus, "set_layout", None)
            if setter is not None:  # fakes in tests may not care
                setter(address, smbus_layout)
        return I2cDevice(bus, address)

    def spi(self, name: str, path: str, mode: int, speed_hz: int) -> Any:
        return self._keep(self.openers.spi(name, path, mode=mode, max_speed_hz=speed_hz))

    def serial(self, name: str, path: str, baudrate: int) -> Any:
        port = self._serial.get(path)
        if port is None:
            port = self._serial[path] = self._keep(self.openers.serial(name, path, baudrate))
        return port

    def adc(self, name: str, iio_device: str, channel: int, bits: int,
            full_scale_v: float) -> Any:
        return self._keep(self.openers.adc(name, iio_device, channel, bits, full_scale_v))

    def gpio(self, chip: str, offsets: Sequence[int], directions: Sequence[str],
             names: Sequence[str] | None = None) -> list[LinuxGpioLine]:
        group = self._keep(self.openers.gpio(chip, offsets, directions, names, self.consumer))
        return list(group.lines)

    def can(self, channel: str, *, interface: str = "socketcan", fd: bool = False) -> Any:
        return self._keep(self.openers.can(channel, interface=interface, fd=fd))

    def close_all(self) -> None:
        for h in reversed(self.opened):
            closer = getattr(h, "shutdown", None) or getattr(h, "close", None)
            if closer is not None:
                try:
                    closer()
                except Exception:  # noqa: BLE001 - closing after a failure: keep going
                    pass
        self.opened.clear()
        self._i2c.clear()
        self._serial.clear()
