"""Typed errors of the hardware layer.

Every bus failure a driver can meet is one of these, so that a node can count it, mark the
sample stale and carry on, instead of dying on an ``OSError`` with an errno.
"""


class HalError(Exception):
    """Base of every hardware-layer error."""


class NackError(HalError):
    """The addressed device did not acknowledge (I2C NACK, or no device at that address)."""


class BusTimeoutError(HalError):
    """A transfer or reply did not complete in time (clock stretching, UART reply timeout)."""


class CrcError(HalError):
    """A checksum on the wire did not match (BQ769x0 CRC-8, encoder parity, frame check)."""


class BusOffError(HalError):
    """The CAN controller is bus-off or the interface is down."""


class DeviceNotFoundError(HalError):
    """The device node or bus does not exist (``/dev/i2c-N`` missing, no such chip select)."""


class WrongDeviceError(HalError):
    """A device answered, but its identity registers name another part."""

    def __init__(self, device: str, register: str, expected: int, got: int) -> None:
        super().__init__(
            f"{device}: {register} reads 0x{got:02X}, expected 0x{expected:02X}"
        )
        self.device = device
        self.register = register
        self.expected = expected
        self.got = got
