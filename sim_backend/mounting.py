"""Put a device model on a simulated bus and return the hal handle its driver takes.

Used by the board loader (shared buses) and by tests (one model, its own bus), so both
wire devices the same way.
"""

from __future__ import annotations

from typing import Any

from hal.i2c import I2cBus, I2cDevice
from sim_backend.buses import SimAdcChannel, SimGpioLine, SimI2cBus, SimSerialPort, SimSpiDevice
from sim_backend.device_model import DeviceModel


class I2cDeviceWithAlert(I2cDevice):
    """An I2C device whose interrupt (ALERT) pin the board wires to a host GPIO: the handle
    also carries that line (``alert_line``, timestamped edges), which a driver that knows the
    pin reads. Only the sim builds it so far: the board files cannot name the line yet."""

    def __init__(self, bus: I2cBus, addr: int, alert_line: SimGpioLine) -> None:
        super().__init__(bus, addr)
        self.alert_line = alert_line


def mount(model: DeviceModel, interface: str, *, clock_now: Any = None,
          i2c_bus: SimI2cBus | None = None, address: int | None = None,
          spi_name: str | None = None, spi_mode: int = 0, spi_speed_hz: int = 1_000_000,
          serial_name: str | None = None, baudrate: int = 115200,
          adc_bits: int = 12, adc_full_scale_v: float = 1.8,
          gpio_names: list[str] | None = None) -> Any:
    """Attach ``model`` and return what the driver constructor takes as its handle.

    i2c: an ``I2cDevice``, or an ``I2cDeviceWithAlert`` when the model says the board wires
    its ALERT pin (``model.alert_wired``): a ``SimGpioLine`` the model drives
    (``model.connect_alert``), on ``clock_now`` (default the model's world time); spi: a
    ``SimSpiDevice``; serial: a ``SimSerialPort`` the model emits into
    (``model.connect_serial``); adc: a ``SimAdcChannel`` sampling ``model.adc_voltage()``;
    gpio: a list of ``SimGpioLine`` the model drives (``model.connect_gpio``).
    """
    if interface == "i2c":
        bus = i2c_bus if i2c_bus is not None else SimI2cBus(f"i2c-{model.name}")
        if address is None:
            raise ValueError(f"{model.name}: i2c mount needs an address")
        bus.attach(address, model)  # type: ignore[arg-type]
        if getattr(model, "alert_wired", False):
            line = SimGpioLine(f"{model.name}.alert")
            world = model.world
            line.now_ns = clock_now if clock_now is not None else (lambda: world.t_ns)
            model.connect_alert(line)  # type: ignore[attr-defined]
            return I2cDeviceWithAlert(bus, address, line)
        return I2cDevice(bus, address)
    if interface == "spi":
        return SimSpiDevice(spi_name or f"spi-{model.name}", model,  # type: ignore[arg-type]
                            mode=spi_mode, speed_hz=spi_speed_hz)
    if interface == "serial":
        port = SimSerialPort(serial_name or f"tty-{model.name}", baudrate)
        model.connect_serial(port)  # type: ignore[attr-defined]
        return port
    if interface == "adc":
        return SimAdcChannel(f"adc-{model.name}", adc_bits, adc_full_scale_v,
                             model.adc_voltage)  # type: ignore[attr-defined]
    if interface == "gpio":
        names = gpio_names or list(getattr(model, "GPIO_LINES", ("line0",)))
        lines = [SimGpioLine(n) for n in names]
        if clock_now is not None:
            for line in lines:
                line.now_ns = clock_now
        model.connect_gpio(lines)  # type: ignore[attr-defined]
        return lines
    raise ValueError(f"unknown interface {interface!r}")
