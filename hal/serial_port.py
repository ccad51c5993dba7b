"""Byte-stream serial ports (RS422 adapters, BNO055 UART)."""

from typing import Protocol


class SerialPort(Protocol):
    name: str
    baudrate: int

    def read_available(self) -> bytes:
        """Everything received since the last call. Never blocks."""
        ...

    def write(self, data: bytes) -> None: ...

    def request(self, data: bytes, reply_len_hint: int, timeout_ns: int) -> bytes:
        """Write ``data`` and return the reply bytes that arrive within ``timeout_ns``.

        For request/response protocols (BNO055 UART). On Linux this blocks in the kernel
        (pyserial timeout), which is where bus waits belong; in simulation the model answers
        at once. Raises ``BusTimeoutError`` when nothing comes back.
        """
        ...


def read_exact(port: SerialPort, length: int, pump_limit: int = 1) -> bytes:
    """Read what is available, up to ``length`` bytes (helper for request/response drivers).

    Request/response protocols over a serial port go through ``SerialPort.request``
    implementations where the backend can block with a timeout; this helper only joins
    what is already there.
    """
    data = b""
    for _ in range(pump_limit):
        data += port.read_available()
        if len(data) >= length:
            break
    return data
