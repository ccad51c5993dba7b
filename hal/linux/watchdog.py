"""systemd notify: READY, WATCHDOG pings driven by the loop, STATUS lines.

The sd_notify protocol is one datagram per message on the AF_UNIX socket named by
``$NOTIFY_SOCKET``: newline-separated ``KEY=VALUE`` assignments (``READY=1``,
``WATCHDOG=1``, ``STATUS=...``, ``STOPPING=1``). A name starting with ``@`` is in the
abstract namespace (the ``@`` becomes a NUL byte). Without ``NOTIFY_SOCKET`` (not started by
systemd, or ``Type=simple``) every call is a no-op.

Watchdog: with ``WatchdogSec=`` systemd exports ``WATCHDOG_USEC`` (and ``WATCHDOG_PID``);
the service must send ``WATCHDOG=1`` more often than that or it is killed (and, with
``Restart=on-failure``, restarted). ``SystemdNotifier.on_tick`` is appended to the
scheduler's ``on_tick`` hooks and pings at half of ``WATCHDOG_USEC``: the pings come from the
control loop itself, never from a thread, so a loop that hangs or stops stops the pings.

``NotifyListener`` is the other end (what systemd does), for tests and for the VM test: it
binds a datagram socket, collects messages with their arrival time, and flags a watchdog
deadline that passed without a ping.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field


def _address(name: str) -> str | bytes:
    if name.startswith("@"):
        return b"\0" + name[1:].encode()
    return name


class SystemdNotifier:
    """sd_notify over ``$NOTIFY_SOCKET``; ``enabled`` is False when there is none."""

    def __init__(self, env: Mapping[str, str] | None = None,
                 status_fn: Callable[[], str] | None = None,
                 status_interval_ns: int = 5_000_000_000) -> None:
        env = os.environ if env is None else env
        self.socket_name = env.get("NOTIFY_SOCKET") or None
        if self.socket_name is not None and not self.socket_name.startswith(("/", "@")):
            self.socket_name = None  # vsock: and other transports are not handled here
        self.watchdog_usec: int | None = None
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_usec = int(usec) if int(usec) > 0 else None
            except ValueError:
                self.watchdog_usec = None
        self.ping_interval_ns = self.watchdog_usec * 500 if self.watchdog_usec else None
        self.status_fn = status_fn
        self.status_interval_ns = int(status_interval_ns)
        self._sock: socket.socket | None = None
        self._next_ping: int | None = None
        self._next_status: int | None = None
        self.sent = 0
        self.pings = 0
        self.send_errors = 0
        self.ready_sent = False

    @property
    def enabled(self) -> bool:
        return self.socket_name is not None

    def notify(self, message: str) -> bool:
        """Send one datagram; False when disabled or the send failed (never raises, never
        blocks: the socket is non-blocking, a full queue counts a send error)."""
        if self.socket_name is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # never block the control loop: a full receive queue drops the datagram
                self._sock.setblocking(False)
            self._sock.sendto(message.encode(), _address(self.socket_name))
        except OSError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None, t_ns: int | None = None) -> bool:
        msg = "READY=1" + (f"\nSTATUS={status}" if status else "")
        ok = self.notify(msg)
        self.ready_sent = self.ready_sent or ok
        t = time.monotonic_ns() if t_ns is None else t_ns
        if self.ping_interval_ns:
            self._next_ping = t  # first ping with the first tick
        self._next_status = t + self.status_interval_ns
        return ok

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1" + (f"\nSTATUS={status}" if status else ""))

    def ping(self) -> bool:
        ok = self.notify("WATCHDOG=1")
        self.pings += ok
        return ok

    def on_tick(self, t_ns: int) -> None:
        """Scheduler hook: a WATCHDOG ping every half ``WATCHDOG_USEC``; STATUS from
        ``status_fn`` every ``status_interval_ns``."""
        if self.socket_name is None:
            return
        if self._next_ping is not None and t_ns >= self._next_ping:
            self.ping()
            assert self.ping_interval_ns is not None
            self._next_ping = t_ns + self.ping_interval_ns
        if (self.status_fn is not None and self._next_status is not None
                and t_ns >= self._next_status):
            self.status(self.status_fn())
            self._next_status = t_ns + self.status_interval_ns

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()


@dataclass
class NotifyMessage:
    t_ns: int
    fields: dict[str, str]


@dataclass
class NotifyListener:
    """The receiving end of sd_notify (a stand-in for systemd in tests)."""

    path: str
    watchdog_usec: int | None = None
    now_ns: Callable[[], int] = time.monotonic_ns
    messages: list[NotifyMessage] = field(default_factory=list)
    _sock: socket.socket | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.bind(_address(self.path))
        self._sock.setblocking(False)

    @property
    def env(self) -> dict[str, str]:
        """What systemd would export to the service."""
        e = {"NOTIFY_SOCKET": self.path}
        if self.watchdog_usec:
            e["WATCHDOG_USEC"] = str(self.watchdog_usec)
        return e

    def poll(self) -> list[NotifyMessage]:
        """Receive every queued datagram (stamped with ``now_ns`` at receipt)."""
        assert self._sock is not None
        got = []
        while True:
            try:
                data = self._sock.recv(4096)
            except BlockingIOError:
                break
            fields = {}
            for line in data.decode(errors="replace").splitlines():
                k, _, v = line.partition("=")
                if k:
                    fields[k] = v
            got.append(NotifyMessage(self.now_ns(), fields))
        self.messages += got
        return got

    def pings(self) -> list[int]:
        return [m.t_ns for m in self.messages if m.fields.get("WATCHDOG") == "1"]

    @property
    def ready(self) -> bool:
        return any(m.fields.get("READY") == "1" for m in self.messages)

    def watchdog_expired(self, now_ns: int | None = None) -> bool:
        """True when the last ping (or READY) is older than ``WATCHDOG_USEC``: systemd
        would kill the service now."""
        if not self.watchdog_usec:
            return False
        now = self.now_ns() if now_ns is None else now_ns
        marks = self.pings() or [m.t_ns for m in self.messages if m.fields.get("READY") == "1"]
        if not marks:
            return False
        return now - marks[-1] > self.watchdog_usec * 1000

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
        if not self.path.startswith("@"):
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass
