"""Simulated I2C, SPI, GPIO, ADC and serial buses: the sim side of every hal interface."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Protocol

from hal.errors import BusTimeoutError, DeviceNotFoundError, NackError
from hal.gpio import EdgeEvent
from hal.i2c import I2cMsg


class I2cTarget(Protocol):
    def i2c_transfer(self, msgs: list[I2cMsg]) -> list[bytes]: ...


class SpiTarget(Protocol):
    def spi_transfer(self, tx: bytes) -> bytes: ...


class SimI2cBus:
    """Routes each combined transfer to the model at its address; nobody there NACKs."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.targets: dict[int, I2cTarget] = {}
        self.disconnected = False
        self.transfers = 0

    def attach(self, addr: int, target: I2cTarget) -> None:
        if addr in self.targets:
            raise ValueError(f"{self.name}: address 0x{addr:02X} taken")
        self.targets[addr] = target

    def transfer(self, msgs: list[I2cMsg]) -> list[bytes]:
        self.transfers += 1
        if not msgs:
            return []
        addr = msgs[0].addr
        n = len(msgs)
        if n > 1 and (msgs[1].addr != addr if n == 2 else any(m.addr != addr for m in msgs)):
            # one combined transfer could address several chips; none of ours does
            out: list[bytes] = []
            for m in msgs:
                out += self.transfer([m])
            return out
        target = self.targets.get(addr)
        if target is None or self.disconnected:
            raise NackError(f"{self.name}: no ACK at 0x{addr:02X}")
        return target.i2c_transfer(msgs)


class SimSpiDevice:
    """One chip select of a simulated SPI controller."""

    def __init__(self, name: str, target: SpiTarget | None, mode: int = 0,
                 speed_hz: int = 1_000_000) -> None:
        self.name = name
        self.target = target
        self.mode = mode
        self.speed_hz = speed_hz
        self.transfers = 0

    def transfer(self, tx: bytes) -> bytes:
        self.transfers += 1
        if self.target is None:
            raise DeviceNotFoundError(f"{self.name}: no device on this chip select")
        rx = self.target.spi_transfer(bytes(tx))
        if len(rx) != len(tx):
            raise AssertionError(f"{self.name}: model returned {len(rx)} bytes for {len(tx)}")
        return rx


class SimGpioLine:
    """A GPIO input fed by a model (edges pushed with their true times) or an output."""

    def __init__(self, name: str, initial: bool = False) -> None:
        self.name = name
        self.value = initial
        self._events: deque[EdgeEvent] = deque()
        self.on_set: Callable[[bool], None] | None = None
        self.now_ns: Callable[[], int] = lambda: 0

    # model side
    def drive(self, t_ns: int, value: bool) -> None:
        if value != self.value:
            self.value = value
            self._events.append(EdgeEvent(t_ns=t_ns, rising=value))

    # hal side
    def get(self) -> bool:
        return self.value

    def set(self, value: bool) -> None:
        self.value = bool(value)
        if self.on_set is not None:
            self.on_set(self.value)

    def read_edge_events(self) -> list[EdgeEvent]:
        # only edges that have already happened by the clock's time are visible
        now = self.now_ns()
        out = []
        while self._events and self._events[0].t_ns <= now:
            out.append(self._events.popleft())
        return out


class SimAdcChannel:
    """An ADC input whose voltage comes from a model callback, quantised like the chip."""

    def __init__(self, name: str, bits: int, full_scale_v: float,
                 source: Callable[[], float]) -> None:
        self.name = name
        self.bits = bits
        self.full_scale_v = full_scale_v
        self.volts_per_count = full_scale_v / (2**bits - 1)
        self.source = source
        self.disconnected = False

    def read_raw(self) -> int:
        if self.disconnected:
            return 0
        v = self.source()
        counts = round(v / self.volts_per_count)
        return max(0, min(2**self.bits - 1, counts))


class SimSerialPort:
    """A UART whose far end is a model: bytes the model emits, bytes the driver writes."""

    def __init__(self, name: str, baudrate: int) -> None:
        self.name = name
        self.baudrate = baudrate
        self._rx = bytearray()
        self.on_write: Callable[[bytes], None] | None = None
        self.pump: Callable[[], None] | None = None

    # model side
    def emit(self, data: bytes) -> None:
        self._rx += data

    # hal side
    def read_available(self) -> bytes:
        if self.pump is not None:
            self.pump()
        out = bytes(self._rx)
        self._rx.clear()
        return out

    def write(self, data: bytes) -> None:
        if self.on_write is not None:
            self.on_write(bytes(data))

    def request(self, data: bytes, reply_len_hint: int, timeout_ns: int) -> bytes:
        """Write and collect the reply. The model answers within the same simulated instant
        (its UART time is far below a scheduler tick), so nothing back means a timeout."""
        self.write(data)
        reply = self.read_available()
        if not reply:
            raise BusTimeoutError(f"{self.name}: no reply within {timeout_ns / 1e6:.0f} ms")
        return reply
