"""CAN on Linux: SocketCAN through python-can, with bus-off detection and a restart policy.

The CAN interface of the whole project is python-can's ``can.BusABC`` / ``can.Message``
(``hal/__init__.py``). ``LinuxCanBus`` is a ``BusABC`` that wraps another python-can bus
(``can.Bus(interface="socketcan", channel=..., fd=...)`` on a board, ``interface="virtual"``
in tests) and adds what a firmware loop needs from it:

* **Receive filters**: ``set_filters`` goes to the wrapped bus; on SocketCAN they become
  kernel ``CAN_RAW_FILTER`` entries, so unsubscribed frames never wake the loop.
* **Error frames**: SocketCAN error frames (``CAN_ERR_FLAG``; python-can asks for all error
  classes) are decoded: bus-off (``CAN_ERR_BUSOFF``), controller restarted
  (``CAN_ERR_RESTARTED``) and the controller state in ``data[1]`` (warning / passive /
  back to active). They are counted and still handed up (the message dictionary drops and
  counts them as ``error_or_remote``).
* **Bus-off**: an error frame with ``CAN_ERR_BUSOFF``, or a ``CanOperationError`` with
  ``ENETDOWN``/``ENODEV``/``ENXIO`` (interface down or gone), or a transmit queue that stays
  full (``ENOBUFS``, python-can's "Transmit buffer full") for ``enobufs_bus_off_after``
  consecutive sends, puts the bus in the bus-off state. A send that failed that way (every
  ENOBUFS send, too: the frame was not queued) and a receive on a downed link raise
  ``CanBusOffError``: both a hal ``BusOffError`` and a ``can.CanOperationError``, so node
  code that catches either keeps running.
* **Restart policy**: ``CanRestartPolicy`` waits ``grace_ns`` (the kernel's own
  ``restart-ms`` usually wins), then runs ``ip link set <if> type can restart``, or, if that
  fails (auto-restart configured, or a vcan), ``ip link set <if> down`` + ``up``. Attempts
  are rate-limited, bounded per bus-off episode and counted. Commands go through an
  injectable runner, so tests fake them; on a board the runner needs ``CAP_NET_ADMIN``
  (the systemd unit grants it). The episode ends with ``CAN_ERR_RESTARTED``, a received
  data frame, or a successful send (after a link / queue problem, or after a restart
  command succeeded: a bus-off controller's queue still accepts a few frames, so a send
  alone does not prove a controller bus-off is over).
* **Timestamps**: SocketCAN stamps frames with ``SO_TIMESTAMPNS`` (CLOCK_REALTIME) and the
  virtual bus with ``time.time()``; nodes compare receive times with the loop's
  CLOCK_MONOTONIC ``t_ns``. With ``timestamps="monotonic"`` (default) each received frame's
  timestamp is moved to the monotonic timebase (its age is kept).

Hybrid mode building block: ``open_can_bus("socketcan:vcan0")`` opens a real interface from a
``--can`` style spec, so the sim backend can put a node's CAN on SocketCAN.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from hal.errors import BusOffError, DeviceNotFoundError

log = logging.getLogger("hal.linux.can")

# error class bits of an error frame's can_id (include/uapi/linux/can/error.h)
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
# controller status, data[1]
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

SYS_CLASS_NET = "/sys/class/net"
#: errnos that mean "the interface is down or gone": treated as bus-off
LINK_DOWN_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV, errno.ENXIO})


class CanBusOffError(BusOffError, can.CanOperationError):
    """Bus-off or interface down. A hal ``BusOffError`` *and* a python-can error."""


Runner = Callable[[Sequence[str]], tuple[int, str]]


def subprocess_runner(argv: Sequence[str]) -> tuple[int, str]:
    """Run a command, return (exit status, combined output). Never raises."""
    try:
        p = subprocess.run(list(argv), capture_output=True, text=True, timeout=5.0,
                           check=False)
    except FileNotFoundError:
        return 127, f"{argv[0]}: not found"
    except (OSError, subprocess.SubprocessError) as exc:
        return 126, str(exc)
    return p.returncode, (p.stdout + p.stderr).strip()


@dataclass
class CanRestartPolicy:
    """What to do after bus-off: bounded, rate-limited, counted interface restarts."""

    channel: str
    runner: Runner = subprocess_runner
    #: attempts per bus-off episode; after that the policy gives up until recovery
    max_attempts: int = 5
    #: wait after bus-off before the first attempt (the kernel's restart-ms goes first)
    grace_ns: int = 500_000_000
    #: minimum time between two attempts
    min_interval_ns: int = 1_000_000_000
    now_ns: Callable[[], int] = time.monotonic_ns
    ip: str = "ip"
    episodes: int = 0
    attempts_total: int = 0
    restarts_ok: int = 0
    restarts_failed: int = 0
    gave_up: int = 0
    last_output: str = ""
    _episode_attempts: int = field(default=0, repr=False)
    _bus_off_since: int | None = field(default=None, repr=False)
    _last_attempt_ns: int | None = field(default=None, repr=False)

    @property
    def in_episode(self) -> bool:
        return self._bus_off_since is not None

    @property
    def exhausted(self) -> bool:
        return self._episode_attempts >= self.max_attempts

    def commands(self) -> tuple[list[list[str]], list[list[str]]]:
        """(first try, fallback) command lists."""
        ch = self.channel
        return ([[self.ip, "link", "set", ch, "type", "can", "restart"]],
                [[self.ip, "link", "set", ch, "down"], [self.ip, "link", "set", ch, "up"]])

    def on_bus_off(self) -> None:
        if self._bus_off_since is None:
            self._bus_off_since = self.now_ns()
            self._episode_attempts = 0
            self.episodes += 1

    def on_recovered(self) -> None:
        self._bus_off_since = None
        self._episode_attempts = 0

    def maybe_restart(self) -> bool:
        """Try one restart if one is due. True when a restart command succeeded."""
        if self._bus_off_since is None:
            return False
        now = self.now_ns()
        if now - self._bus_off_since < self.grace_ns:
            return False
        if self._last_attempt_ns is not None and now - self._last_attempt_ns < self.min_interval_ns:
            return False
        if self._episode_attempts >= self.max_attempts:
            if self._episode_attempts == self.max_attempts:
                self._episode_attempts += 1  # count giving up once per episode
                self.gave_up += 1
                log.error("%s: bus-off: gave up after %d restart attempts", self.channel,
                          self.max_attempts)
            return False
        self._episode_attempts += 1
        self.attempts_total += 1
        self._last_attempt_ns = now
        first, fallback = self.commands()
        if self._run_all(first) or self._run_all(fallback):
            self.restarts_ok += 1
            log.warning("%s: bus-off: interface restarted (attempt %d)", self.channel,
                        self._episode_attempts)
            return True
        self.restarts_failed += 1
        log.error("%s: bus-off: restart attempt %d failed: %s", self.channel,
                  self._episode_attempts, self.last_output)
        return False

    def _run_all(self, cmds: list[list[str]]) -> bool:
        for argv in cmds:
            rc, out = self.runner(argv)
            self.last_output = out
            if rc != 0:
                return False
        return True

    def as_summary(self) -> dict[str, int]:
        return {"episodes": self.episodes, "attempts": self.attempts_total,
                "restarts_ok": self.restarts_ok, "restarts_failed": self.restarts_failed,
                "gave_up": self.gave_up}


@dataclass
class CanCounters:
    tx_frames: int = 0
    rx_frames: int = 0
    error_frames: int = 0
    bus_off_events: int = 0
    restarted_events: int = 0
    tx_errors: int = 0
    rx_errors: int = 0
    tx_buffer_full: int = 0
    controller_warning: int = 0
    controller_passive: int = 0

    def as_summary(self) -> dict[str, int]:
        return dict(vars(self))


class LinuxCanBus(can.BusABC):
    """A python-can bus with bus-off handling, a restart policy and monotonic timestamps."""

    def __init__(self, inner: can.BusABC, *, channel: str | None = None,
                 fd: bool = False, restart_policy: CanRestartPolicy | None = None,
                 timestamps: str = "monotonic", enobufs_bus_off_after: int = 100,
                 can_filters: Any = None,
                 mono_ns: Callable[[], int] = time.monotonic_ns,
                 real_ns: Callable[[], int] = time.time_ns) -> None:
        if timestamps not in ("monotonic", "raw"):
            raise ValueError("timestamps must be 'monotonic' or 'raw'")
        self._inner = inner
        self.fd = bool(fd)
        self.restart_policy = restart_policy
        self.timestamps = timestamps
        self.enobufs_bus_off_after = int(enobufs_bus_off_after)
        self.counters = CanCounters()
        self.bus_off = False
        self.controller_state = "active"  # active | warning | passive | bus_off
        #: why the bus is off: "link" (interface down), "queue" (ENOBUFS run), "controller"
        #: (bus-off error frame), "restarted" (a restart command succeeded since)
        self.bus_off_cause: str | None = None
        self._enobufs_run = 0
        self._mono_ns = mono_ns
        self._real_ns = real_ns
        ch = channel if channel is not None else str(getattr(inner, "channel_info", ""))
        self.channel = ch
        self.channel_info = f"LinuxCanBus({ch})"
        self._can_protocol = getattr(inner, "protocol", can.CanProtocol.CAN_20)
        super().__init__(channel=ch, can_filters=can_filters)

    # opening -------------------------------------------------------------------------------
    @classmethod
    def open(cls, channel: str, *, interface: str = "socketcan", fd: bool = False,
             restart: bool = True, runner: Runner | None = None,
             receive_own_messages: bool = False, **kwargs: Any) -> LinuxCanBus:
        """Open ``channel`` on ``interface`` (python-can name) and wrap it.

        A missing interface or a kernel without SocketCAN is a ``DeviceNotFoundError``
        naming the channel. For SocketCAN the interface is looked up in
        ``/sys/class/net`` first, so python-can has nothing to log about it.
        """
        if interface == "socketcan" and not os.path.exists(f"{SYS_CLASS_NET}/{channel}"):
            raise DeviceNotFoundError(
                f"CAN {channel}: no such interface (device-tree overlay loaded? "
                "'ip link show' lists it?)")
        extra: dict[str, Any] = {}
        bus_channel = channel
        if interface == "udp_multicast" and "@" in channel:
            # GROUP@PORT: the port isolates runs sharing a host (every socket bound to the
            # port sees every group joined on it)
            bus_channel, _, port = channel.partition("@")
            if not port.isdigit() or not 0 < int(port) < 65536:
                raise DeviceNotFoundError(f"CAN {channel}: port must be 1..65535")
            extra["port"] = int(port)
        try:
            inner = can.Bus(interface=interface, channel=bus_channel, fd=fd,
                            receive_own_messages=receive_own_messages, **extra)
        except OSError as exc:
            code = exc.errno
            if code in (errno.ENODEV, errno.ENXIO, errno.ENOENT):
                raise DeviceNotFoundError(
                    f"CAN {channel}: no such interface (device-tree overlay loaded? "
                    "'ip link show' lists it?)") from None
            if code in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
                raise DeviceNotFoundError(
                    f"CAN {channel}: this kernel has no SocketCAN (modprobe can can_raw)"
                ) from None
            raise DeviceNotFoundError(f"CAN {channel}: cannot open: {exc}") from None
        except can.CanError as exc:
            raise DeviceNotFoundError(f"CAN {channel}: cannot open: {exc}") from None
        policy = None
        if restart and interface == "socketcan":
            policy = CanRestartPolicy(channel, runner=runner or subprocess_runner)
        return cls(inner, channel=channel, fd=fd, restart_policy=policy, **kwargs)

    # BusABC --------------------------------------------------------------------------------
    @property
    def state(self) -> can.BusState:
        if self.bus_off:
            return can.BusState.ERROR
        if self.controller_state == "passive":
            return can.BusState.PASSIVE
        return can.BusState.ACTIVE

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        raise NotImplementedError("the controller state is set with 'ip link'")

    @property
    def inner(self) -> can.BusABC:
        return self._inner

    def fileno(self) -> int:
        return self._inner.fileno()

    def _apply_filters(self, filters: Any) -> None:
        self._inner.set_filters(filters)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd and not self.fd:
            self.counters.tx_errors += 1
            raise can.CanOperationError(f"{self.channel}: CAN FD frame on a classic CAN bus")
        if self.bus_off:
            self._try_restart()
        try:
            self._inner.send(msg, timeout)
        except can.CanOperationError as exc:
            self.counters.tx_errors += 1
            raise self._on_tx_error(exc) from exc
        except OSError as exc:  # a wrapped bus that lets the raw error through
            self.counters.tx_errors += 1
            wrapped = can.CanOperationError(str(exc), exc.errno)
            raise self._on_tx_error(wrapped) from exc
        self.counters.tx_frames += 1
        self._enobufs_run = 0
        # a bus-off controller's queue still takes a few frames, so only a link or queue
        # problem (or a restart since) ends with a successful send; a controller bus-off
        # ends with CAN_ERR_RESTARTED or a received frame
        if self.bus_off and self.bus_off_cause != "controller":
            self._recovered("transmit succeeded")

    def _on_tx_error(self, exc: can.CanOperationError) -> Exception:
        code = exc.error_code
        if code in LINK_DOWN_ERRNOS:
            self._enter_bus_off(f"interface down ({errno.errorcode.get(code or 0, code)})",
                                "link")
            return CanBusOffError(f"{self.channel}: bus-off: {exc}", code)
        if code == errno.ENOBUFS or (code is None and "buffer full" in str(exc).lower()):
            self.counters.tx_buffer_full += 1
            self._enobufs_run += 1
            if self._enobufs_run >= self.enobufs_bus_off_after:
                self._enter_bus_off(f"transmit queue full for {self._enobufs_run} sends",
                                    "queue")
            return CanBusOffError(f"{self.channel}: transmit queue full (ENOBUFS): {exc}",
                                  errno.ENOBUFS)
        return exc

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters, or None once ``timeout`` is over.

        Unlike ``BusABC.recv``, a frame the filters reject never ends the call early: with
        ``timeout=0`` it drains rejected frames until one passes or nothing is queued (a
        node's non-blocking drain must not stop at the first unsubscribed frame when the
        wrapped bus filters in software, as the virtual bus does).
        """
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg, already_filtered = self._recv_internal(left)
            if msg is not None:
                if already_filtered or self._matches_filters(msg):
                    return msg
                continue
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.bus_off:
            self._try_restart()
        try:
            # the wrapped bus's own receive step: it reports whether it filtered already
            # (SocketCAN kernel filters) and leaves software filtering to ``recv`` above
            msg, already_filtered = self._inner._recv_internal(timeout)
        except can.CanOperationError as exc:
            self.counters.rx_errors += 1
            if exc.error_code in LINK_DOWN_ERRNOS:
                self._enter_bus_off(
                    f"interface down ({errno.errorcode.get(exc.error_code or 0, '?')})", "link")
                raise CanBusOffError(f"{self.channel}: bus-off: {exc}", exc.error_code) from exc
            raise
        except OSError as exc:
            self.counters.rx_errors += 1
            if exc.errno in LINK_DOWN_ERRNOS:
                self._enter_bus_off("interface down", "link")
                raise CanBusOffError(f"{self.channel}: bus-off: {exc}", exc.errno) from exc
            raise can.CanOperationError(str(exc), exc.errno) from exc
        if msg is None:
            return None, True
        if self.timestamps == "monotonic" and msg.timestamp:
            age_ns = max(0, self._real_ns() - int(round(msg.timestamp * 1e9)))
            msg.timestamp = (self._mono_ns() - age_ns) / 1e9
        if msg.is_error_frame:
            self._on_error_frame(msg)
            return msg, True  # error frames are not subject to the ID filters
        if not already_filtered and self._filters and not self._matches_filters(msg):
            return msg, False  # rejected by ``recv``; not counted as received
        self.counters.rx_frames += 1
        if self.bus_off:
            self._recovered("frame received")
        return msg, True

    def _on_error_frame(self, msg: can.Message) -> None:
        self.counters.error_frames += 1
        cls = msg.arbitration_id
        data = bytes(msg.data)
        if cls & CAN_ERR_CRTL and len(data) > 1:
            st = data[1]
            if st & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                self.controller_state = "passive"
                self.counters.controller_passive += 1
            elif st & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                self.controller_state = "warning"
                self.counters.controller_warning += 1
            elif st & CAN_ERR_CRTL_ACTIVE:
                self.controller_state = "active"
        if cls & CAN_ERR_BUSOFF:
            self._enter_bus_off("bus-off error frame", "controller")
        if cls & CAN_ERR_RESTARTED:
            self.counters.restarted_events += 1
            self._recovered("controller restarted")

    def _enter_bus_off(self, why: str, cause: str) -> None:
        if not self.bus_off or cause == "controller":
            self.bus_off_cause = cause
        if not self.bus_off:
            self.bus_off = True
            self.controller_state = "bus_off"
            self.counters.bus_off_events += 1
            log.error("%s: bus-off (%s)", self.channel, why)
        if self.restart_policy is not None:
            self.restart_policy.on_bus_off()

    def _recovered(self, why: str) -> None:
        if self.bus_off:
            log.warning("%s: bus recovered (%s)", self.channel, why)
        self.bus_off = False
        self.bus_off_cause = None
        self.controller_state = "active"
        self._enobufs_run = 0
        if self.restart_policy is not None:
            self.restart_policy.on_recovered()

    def _try_restart(self) -> None:
        if self.restart_policy is not None and self.restart_policy.maybe_restart():
            self.bus_off_cause = "restarted"  # the next successful send confirms it

    def shutdown(self) -> None:
        super().shutdown()
        self._inner.shutdown()

    def as_summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"channel": self.channel, "state": self.controller_state,
                               **self.counters.as_summary()}
        if self.restart_policy is not None:
            out["restart"] = self.restart_policy.as_summary()
        return out


# ------------------------------------------------------------------------------ helpers


@dataclass(frozen=True)
class CanSpec:
    """A ``--can`` style spec: ``socketcan:vcan0``, ``virtual:test``, or
    ``udp_multicast:239.74.163.2@43200`` (python-can's multicast bus, group and optional
    port: several processes on a host with no SocketCAN, as in the hybrid-mode tests of
    ``make test``)."""

    interface: str
    channel: str

    @staticmethod
    def parse(spec: str) -> CanSpec:
        iface, sep, channel = spec.partition(":")
        if not sep or not iface or not channel:
            raise ValueError(f"CAN spec {spec!r}: expected INTERFACE:CHANNEL, e.g. "
                             "socketcan:vcan0")
        if iface not in ("socketcan", "virtual", "udp_multicast"):
            raise ValueError(f"CAN spec {spec!r}: interface must be socketcan, virtual or "
                             "udp_multicast")
        return CanSpec(iface, channel)


def open_can_bus(spec: str | CanSpec, *, fd: bool = False, **kwargs: Any) -> LinuxCanBus:
    """Open a bus from a spec (hybrid mode: a sim node's CAN on a real interface)."""
    s = CanSpec.parse(spec) if isinstance(spec, str) else spec
    return LinuxCanBus.open(s.channel, interface=s.interface, fd=fd, **kwargs)


def link_info(channel: str, runner: Runner = subprocess_runner) -> dict[str, Any] | None:
    """What ``ip -details -json link show`` says about ``channel`` (None if unknown):
    ``up``, ``kind`` (can / vcan), ``state`` (ERROR-ACTIVE ...), ``bitrate``,
    ``restart_ms``."""
    rc, out = runner(["ip", "-details", "-json", "link", "show", "dev", channel])
    if rc != 0:
        return None
    try:
        entries = json.loads(out)
        e = entries[0]
    except (ValueError, IndexError, KeyError, TypeError):
        return None
    info = e.get("linkinfo", {}) or {}
    data = info.get("info_data", {}) or {}
    timing = data.get("bittiming", {}) or {}
    return {"up": "UP" in (e.get("flags") or []), "kind": info.get("info_kind"),
            "state": data.get("state"), "bitrate": timing.get("bitrate"),
            "restart_ms": data.get("restart_ms")}
