"""BNO055 UART protocol as a register transport ([BNO-DS p94], [LNX-bno055-ser]).

Sources: the Bosch BNO055 datasheet BST-BNO055-DS000-14 rev 1.4, p94 [BNO-DS p94], and the
Linux serdev driver ``drivers/iio/imu/bno055/bno055_ser_core.c`` [LNX-bno055-ser]. The frame
bytes, status codes and limits are in ``chips/bno055.py``, shared with the device model.

Frames (115200 bit/s 8N1, at most 128 data bytes per command):

    write  TX ``AA 00 <reg> <len> <data...>``   RX ``EE <status>`` (0x01 = success)
    read   TX ``AA 01 <reg> <len>``             RX ``BB <len> <data...>`` or ``EE <status>``

``Bno055UartTransport(port)`` implements ``hal.regmap.RegisterTransport`` (``read`` /
``write``) on a ``hal.serial_port.SerialPort``, so the one ``drivers.bno055.Bno055`` class
runs over I2C or UART unchanged: the board loader hands the driver this object as its
handle and ``register_transport`` passes it through.

Each command is one ``port.request(frame, reply_len_hint, timeout_ns)``: the wait for the
reply is a bus wait inside the hal (pyserial timeout on Linux; the simulated model answers
at once), like I2C clock stretching, never a sleep in the driver. Bytes left over from an
earlier, timed-out command are drained with ``read_available`` first, so a late reply
cannot be taken for the answer to the next command. A port without ``request`` (the
current ``SimSerialPort``) is driven with ``write`` + ``read_available``.

Status codes become typed ``HalError`` subclasses, so the driver base counts them and
marks the output stale like any bus error:

    0x02 READ_FAIL            Bno055UartReadFail
    0x03 WRITE_FAIL           Bno055UartWriteFail
    0x04 INVALID_ADDRESS      Bno055UartInvalidAddress
    0x05 WRITE_DISABLED       Bno055UartWriteDisabled
    0x06 WRONG_START_BYTE     Bno055UartWrongStartByte
    0x07 BUS_OVER_RUN_ERROR   Bno055UartOverrun
    0x08 MAX_LENGTH_ERROR     Bno055UartMaxLength
    0x09 MIN_LENGTH_ERROR     Bno055UartMinLength
    0x0A RECEIVE_CHAR_TIMEOUT Bno055UartCharTimeout (also a ``BusTimeoutError``)

No reply at all is a ``BusTimeoutError`` (Linux times a reply out after 100 ms); a reply
that starts with neither 0xBB nor 0xEE, or a read reply of the wrong length, is a
``Bno055UartFrameError``.

Software reset is refused: a write that would set RST_SYS (bit 5 of SYS_TRIGGER 0x3F) gets
no reply over UART because the chip resets instead, so the Linux serdev driver disables
software reset and requires the hardware reset pin [LNX-bno055-ser]. ``write`` raises
``Bno055UartResetRefused`` (a ``RegisterAccessError``: a caller bug, not a device fault)
before anything is sent; ``supports_soft_reset`` is False so the driver can say so.

Pacing: the chip's input buffer overflows easily; Linux sends 2 bytes at a time with 2-3 ms
pauses and retries up to 5 times with a 40-50 ms resync [LNX-bno055-ser]. Pacing the bytes of one
frame belongs to the Linux ``SerialPort.request`` implementation; here a failed command is
retried ``retries`` times at once (default 0: the driver's next poll is the retry, which
also gives the chip its resync time).
"""

from __future__ import annotations

from typing import Any, ClassVar

from chips.bno055 import REG_SYS_TRIGGER as SYS_TRIGGER_ADDR
from chips.bno055 import SYS_TRIGGER_RST_SYS as RST_SYS
from chips.bno055 import UART_CMD_READ as CMD_READ
from chips.bno055 import UART_CMD_WRITE as CMD_WRITE
from chips.bno055 import UART_MAX_LEN as MAX_LEN
from chips.bno055 import UART_REPLY_READ as REPLY_READ
from chips.bno055 import UART_REPLY_STATUS as REPLY_STATUS
from chips.bno055 import UART_START as START
from chips.bno055 import UART_STATUS_NAMES as STATUS_NAMES
from chips.bno055 import UART_WRITE_SUCCESS as WRITE_SUCCESS
from hal.errors import BusTimeoutError, HalError
from hal.regmap import RegisterAccessError

# frame bytes, status codes and limits: ``chips/bno055.py``
REPLY_TIMEOUT_NS = 100_000_000  # Linux reply timeout [LNX-bno055-ser]


class Bno055UartError(HalError):
    """Base of the BNO055 UART protocol errors."""


class Bno055UartFrameError(Bno055UartError):
    """The reply is not a BNO055 frame (unknown start byte, wrong length)."""


class Bno055UartStatusError(Bno055UartError):
    """The chip answered ``EE <status>`` with a status other than WRITE_SUCCESS."""

    status: ClassVar[int] = 0

    def __init__(self, status: int, context: str) -> None:
        name = STATUS_NAMES.get(status, "unknown status")
        super().__init__(f"{context}: EE {status:02X} ({name})")
        self.status_code = status


class Bno055UartReadFail(Bno055UartStatusError):
    status = 0x02


class Bno055UartWriteFail(Bno055UartStatusError):
    status = 0x03


class Bno055UartInvalidAddress(Bno055UartStatusError):
    status = 0x04


class Bno055UartWriteDisabled(Bno055UartStatusError):
    status = 0x05


class Bno055UartWrongStartByte(Bno055UartStatusError):
    status = 0x06


class Bno055UartOverrun(Bno055UartStatusError):
    status = 0x07


class Bno055UartMaxLength(Bno055UartStatusError):
    status = 0x08


class Bno055UartMinLength(Bno055UartStatusError):
    status = 0x09


class Bno055UartCharTimeout(Bno055UartStatusError, BusTimeoutError):
    status = 0x0A


STATUS_ERRORS: dict[int, type[Bno055UartStatusError]] = {
    cls.status: cls for cls in (
        Bno055UartReadFail, Bno055UartWriteFail, Bno055UartInvalidAddress,
        Bno055UartWriteDisabled, Bno055UartWrongStartByte, Bno055UartOverrun,
        Bno055UartMaxLength, Bno055UartMinLength, Bno055UartCharTimeout,
    )
}
#: statuses worth an immediate retry (buffer overrun, desynchronised receiver)
TRANSIENT = frozenset({0x06, 0x07, 0x0A})


class Bno055UartResetRefused(RegisterAccessError):
    """A write would set RST_SYS over UART: the chip would reset without replying."""


def status_error(status: int, context: str) -> Bno055UartStatusError:
    cls = STATUS_ERRORS.get(status)
    if cls is None:
        return Bno055UartStatusError(status, context)
    return cls(status, context)


def read_frame(addr: int, length: int) -> bytes:
    return bytes([START, CMD_READ, addr & 0xFF, length])


def write_frame(addr: int, data: bytes) -> bytes:
    return bytes([START, CMD_WRITE, addr & 0xFF, len(data)]) + bytes(data)


class Bno055UartTransport:
    """``RegisterTransport`` over the BNO055 UART protocol."""

    #: a UART write of RST_SYS gets no reply: reset needs the hardware pin [LNX-bno055-ser]
    supports_soft_reset: ClassVar[bool] = False

    def __init__(self, port: Any, *, timeout_ns: int = REPLY_TIMEOUT_NS,
                 retries: int = 0) -> None:
        self.port = port
        self.timeout_ns = int(timeout_ns)
        self.retries = int(retries)
        self.dropped_bytes = 0
        self.commands = 0
        self.retried = 0

    def __repr__(self) -> str:
        return f"Bno055UartTransport({getattr(self.port, 'name', self.port)!r})"

    # RegisterTransport ----------------------------------------------------------------------
    def read(self, addr: int, length: int) -> bytes:
        if not 1 <= length <= MAX_LEN:
            raise RegisterAccessError(f"BNO055 UART read of {length} bytes (1..{MAX_LEN})")
        ctx = f"read 0x{addr:02X}+{length}"
        reply = self._command(read_frame(addr, length), 2 + length, ctx)
        if reply[0] == REPLY_READ:
            if len(reply) < 2 or reply[1] != length or len(reply) != 2 + length:
                raise Bno055UartFrameError(
                    f"{ctx}: read reply {reply.hex(' ')} is not BB {length:02X} + {length} bytes")
            return bytes(reply[2:])
        raise Bno055UartFrameError(f"{ctx}: unexpected reply {reply.hex(' ')}")

    def write(self, addr: int, data: bytes) -> None:
        data = bytes(data)
        if not 1 <= len(data) <= MAX_LEN:
            raise RegisterAccessError(f"BNO055 UART write of {len(data)} bytes (1..{MAX_LEN})")
        i = SYS_TRIGGER_ADDR - addr
        if 0 <= i < len(data) and data[i] & RST_SYS:
            raise Bno055UartResetRefused(
                "BNO055 over UART: RST_SYS gets no reply (the chip resets); "
                "use the hardware reset pin")
        ctx = f"write 0x{addr:02X}+{len(data)}"
        reply = self._command(write_frame(addr, data), 2, ctx)
        if reply[0] != REPLY_STATUS or len(reply) != 2:
            raise Bno055UartFrameError(f"{ctx}: unexpected reply {reply.hex(' ')}")
        if reply[1] != WRITE_SUCCESS:
            raise status_error(reply[1], ctx)

    # one command, with the EE-status handling shared by reads and writes ------------------
    def _command(self, frame: bytes, reply_len: int, ctx: str) -> bytes:
        attempt = 0
        while True:
            self.commands += 1
            reply = self._exchange(frame, reply_len)
            if not reply:
                raise BusTimeoutError(f"BNO055 UART {ctx}: no reply within "
                                      f"{self.timeout_ns / 1e6:.0f} ms")
            if reply[0] == REPLY_STATUS and len(reply) >= 2 and reply[1] != WRITE_SUCCESS:
                if reply[1] in TRANSIENT and attempt < self.retries:
                    attempt += 1
                    self.retried += 1
                    continue
                raise status_error(reply[1], f"BNO055 UART {ctx}")
            if reply[0] not in (REPLY_READ, REPLY_STATUS):
                raise Bno055UartFrameError(f"BNO055 UART {ctx}: reply starts "
                                           f"0x{reply[0]:02X}")
            if reply[0] == REPLY_STATUS and len(reply) != 2:
                raise Bno055UartFrameError(f"BNO055 UART {ctx}: reply {reply.hex(' ')}")
            return reply

    def _exchange(self, frame: bytes, reply_len: int) -> bytes:
        drain = getattr(self.port, "read_available", None)
        if drain is not None:
            self.dropped_bytes += len(drain())
        request = getattr(self.port, "request", None)
        if request is not None:
            try:
                return bytes(request(frame, reply_len, self.timeout_ns))
            except BusTimeoutError:
                return b""
        self.port.write(frame)
        return bytes(self.port.read_available()) if drain is not None else b""
