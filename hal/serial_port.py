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

