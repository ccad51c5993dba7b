"""Hardware abstraction layer: the only interfaces drivers and firmware see.

Implemented twice: by ``hal.linux`` (smbus2, spidev, SocketCAN, gpiod, IIO, pyserial,
monotonic clock) and by ``sim_backend`` (lockstep simulation). CAN has no wrapper here:
python-can's ``can.BusABC`` and ``can.Message`` are the CAN interface.
"""

from hal.adc import AdcChannel
from hal.clock import Clock
from hal.errors import (
    BusOffError,
    BusTimeoutError,
    CrcError,
    DeviceNotFoundError,
    HalError,
    NackError,
    WrongDeviceError,
)
from hal.gpio import EdgeEvent, GpioLine
from hal.i2c import I2cBus, I2cDevice, I2cMsg
from hal.serial_port import SerialPort
from hal.spi import SpiDevice

__all__ = [
    "AdcChannel",
    "BusOffError",
    "BusTimeoutError",
    "Clock",
    "CrcError",
    "DeviceNotFoundError",
    "EdgeEvent",
    "GpioLine",
    "HalError",
    "I2cBus",
    "I2cDevice",
    "I2cMsg",
    "NackError",
    "SerialPort",
    "SpiDevice",
    "WrongDeviceError",
]
