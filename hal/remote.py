"""Device access forwarded to the process that owns the device (hybrid mode).

In ``hil-run --can ...`` each node runs in its own process while the simulated world and
its device models stay in the host process. A node's drivers get the proxies below: the
same hal interfaces (I2C bus ``transfer``, SPI ``transfer``, GPIO ``get``/``set``/
``read_edge_events``, ADC ``read_raw``, serial ``read_available``/``write``/``request``),
each call sent as one request over a ``multiprocessing`` connection and answered by
``serve_request`` on the host, where the real (simulated) handle runs it. Typed hal errors
cross the pipe as their class name and message and are raised again here as the same type,
so a driver counts a NACK exactly as it would in-process.

Nothing here knows the simulator: the host side only needs objects with those methods.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from hal import errors as hal_errors
from hal.gpio import EdgeEvent
from hal.i2c import I2cMsg

#: the methods a proxy may call on each kind of handle (anything else is refused on the host)
ALLOWED_METHODS: dict[str, frozenset[str]] = {
    "i2c": frozenset({"transfer"}),
    "spi": frozenset({"transfer"}),
    "gpio": frozenset({"get", "set", "read_edge_events"}),
    "adc": frozenset({"read_raw"}),
    "serial": frozenset({"read_available", "write", "request"}),
}


class RemoteCallError(RuntimeError):
    """The far side failed with something that is not a hal error (a model's strictness
    check, a bug): raised loudly so the node's crash containment sees it."""


class Connection(Protocol):
    def send(self, obj: Any) -> None: ...

    def recv(self) -> Any: ...


class RemoteLink:
    """The node process's end of the pipe: one request, one reply, in order."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn
        self.calls = 0

    def call(self, handle_id: int, method: str, args: Sequence[Any] = ()) -> Any:
        self.calls += 1
        self.conn.send(("io", handle_id, method, tuple(args)))
        reply = self.conn.recv()
        if reply[0] == "ok":
            return reply[1]
        if reply[0] == "err":
            raise rebuild_error(reply[1], reply[2])
        raise RemoteCallError(f"handle {handle_id}.{method}: unexpected reply {reply[0]!r}")


def rebuild_error(type_name: str, message: str) -> Exception:
    """The hal error named ``type_name`` with ``message`` (its own constructor may take other
    arguments, so the instance is made without calling it)."""
    cls = getattr(hal_errors, type_name, None)
    if isinstance(cls, type) and issubclass(cls, hal_errors.HalError):
        exc = cls.__new__(cls)
        Exception.__init__(exc, message)
        return exc
    return RemoteCallError(f"{type_name}: {message}")


def serve_request(handles: Sequence[tuple[str, Any]], request: tuple[Any, ...]) -> tuple[Any, ...]:
    """Run one ``("io", handle_id, method, args)`` request on the host; the reply to send."""
    _tag, handle_id, method, args = request
    if not isinstance(handle_id, int) or not 0 <= handle_id < len(handles):
        return ("err", "RemoteCallError", f"no handle {handle_id!r}")
    kind, obj = handles[handle_id]
    if method not in ALLOWED_METHODS.get(kind, ()):
        return ("err", "RemoteCallError", f"{kind} handle: method {method!r} not allowed")
    try:
        return ("ok", getattr(obj, method)(*args))
    except hal_errors.HalError as exc:
        return ("err", type(exc).__name__, str(exc))
    except Exception as exc:  # noqa: BLE001 - reported to the node, which fails loudly
        return ("err", type(exc).__name__, str(exc))


class RemoteI2cBus:
    """An I2C adapter whose combined transfers run in the host process."""

    def __init__(self, link: RemoteLink, handle_id: int, name: str) -> None:
        self.link, self.handle_id, self.name = link, handle_id, name

    def transfer(self, msgs: list[I2cMsg]) -> list[bytes]:
        return self.link.call(self.handle_id, "transfer", (list(msgs),))


class RemoteSpiDevice:
    def __init__(self, link: RemoteLink, handle_id: int, name: str, mode: int,
                 speed_hz: int) -> None:
        self.link, self.handle_id, self.name = link, handle_id, name
        self.mode, self.speed_hz = mode, speed_hz

    def transfer(self, tx: bytes) -> bytes:
        return self.link.call(self.handle_id, "transfer", (bytes(tx),))


class RemoteGpioLine:
    def __init__(self, link: RemoteLink, handle_id: int, name: str) -> None:
        self.link, self.handle_id, self.name = link, handle_id, name

    def get(self) -> bool:
        return bool(self.link.call(self.handle_id, "get"))

    def set(self, value: bool) -> None:
        self.link.call(self.handle_id, "set", (bool(value),))

    def read_edge_events(self) -> list[EdgeEvent]:
        return list(self.link.call(self.handle_id, "read_edge_events"))


class RemoteAdcChannel:
    def __init__(self, link: RemoteLink, handle_id: int, name: str, bits: int,
                 volts_per_count: float) -> None:
        self.link, self.handle_id, self.name = link, handle_id, name
        self.bits, self.volts_per_count = bits, volts_per_count

    def read_raw(self) -> int:
        return int(self.link.call(self.handle_id, "read_raw"))


class RemoteSerialPort:
    def __init__(self, link: RemoteLink, handle_id: int, name: str, baudrate: int) -> None:
        self.link, self.handle_id, self.name = link, handle_id, name
        self.baudrate = baudrate

    def read_available(self) -> bytes:
        return self.link.call(self.handle_id, "read_available")

    def write(self, data: bytes) -> None:
        self.link.call(self.handle_id, "write", (bytes(data),))

    def request(self, data: bytes, reply_len_hint: int, timeout_ns: int) -> bytes:
        return self.link.call(self.handle_id, "request", (bytes(data), reply_len_hint,
                                                          timeout_ns))
