"""The board's black box (``hil-run --backend linux --blackbox DIR``): the CAN frames its
node(s) saw and the runtime's own fault events, on disk, size-bounded, at most a second
behind.

DIR (default ``/var/lib/pod/blackbox/<board>``) holds

* ``can.log``, ``can-000001.log``, ``can-000002.log``, ...: every frame a node received or
  sent, in python-can's canutils format (``candump -L`` with a direction:
  ``(12.345678) can0 123#0011AA R`` received, ``... T`` sent), written by python-can's
  ``can.SizedRotatingLogger``. ``can.log`` is the file being written; numbered files are
  older, a higher number is newer (a restart moves the last run's ``can.log`` aside first).
  Each reads back with ``can.LogReader``; ``read_frames`` reads them all in order.
* ``events.jsonl`` (older: ``events.jsonl.1`` .. ``.3``): one JSON object per line,
  ``{"t": 12.345678, "event": KIND, ...}``, through ``logging.handlers.RotatingFileHandler``;
  ``read_events`` reads them in order. Kinds: ``start`` / ``stop`` (reason, exit status;
  ``start.previous_stop`` says how the last run ended, ``null`` when it never wrote its
  ``stop``: killed, watchdog or power cut), ``node_crash``, ``emergency_raised`` (a node's
  own fault record), ``emergency_frame`` (an ``EMCY_*`` frame sent or received: the first of
  a reason, then one a second with the repeats counted), ``device_health`` (a node's
  health-watch record: 0 ok, 1 stale, 2 suspect, 3 missing), ``sensor_error`` (a driver's
  error count grew: at most one a second per device), ``heartbeat_lost`` /
  ``heartbeat_back`` (a node's heartbeat monitor), ``can_bus_off`` / ``can_recovered`` /
  ``can_controller`` / ``can_restart`` / ``can_restart_gave_up`` (``LinuxCanBus`` and its
  restart policy), ``watchdog_notify_error`` and ``loop_stall`` (a tick gap longer than the
  watchdog ping interval, or 0.5 s), ``log`` (a WARNING or worse from the ``pod.*`` and
  ``hal.*`` loggers, e.g. a crash traceback; 20 a second at most), ``blackbox_error`` /
  ``blackbox_recovered``.

Both files use one timebase, the runtime clock in seconds (CLOCK_MONOTONIC on a board: a
received frame carries its kernel receive time, moved to that clock by ``LinuxCanBus``; a
sent frame the clock's time after the send), so frames and events compare; the ``start``
event's ``realtime`` (given by the caller) places a run in the calendar.

Bound: ``max_bytes`` in all, 7/8 for CAN (files of an eighth of that, the oldest deleted
first), 1/8 for the events (four files).

Flush: every 0.5 s of the runtime clock (the scheduler's tick time, in the ``on_tick`` hook)
both files go to the kernel and each is ``fsync``ed by the injected syncer: on a board
``hal.linux.fsync.BackgroundFsync``, a helper thread of the Linux backend, so a power cut
loses at most the last second and the control loop never waits for the SD card (a sync
still running when the next one is due is skipped and counted).

Never fatal: a directory that cannot be created, a full disk, a failing write or a bug here
drops the file concerned, is counted and logged once, and the node runs on; the black box
tries to reopen every 30 s.
"""

from __future__ import annotations

import io
import json
import logging
import logging.handlers
import os
import re
import sys
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import can

from firmware.nodes.health_watch import HealthWatch
from firmware.runtime.heartbeat import HeartbeatMonitor

log = logging.getLogger("hil-run.blackbox")

FLUSH_INTERVAL_NS = 500_000_000
RETRY_INTERVAL_NS = 30_000_000_000
#: sensor error counters and the fallback health poll: ten times a second is plenty
SLOW_POLL_NS = 100_000_000
#: repeated emergency frames, sensor errors, notify errors: one event a second at most
REPEAT_NS = 1_000_000_000
LOG_EVENTS_PER_S = 20
#: a tick gap longer than this is a ``loop_stall`` when there is no watchdog interval
STALL_NS = 500_000_000
CAN_BASE = "can.log"
EVENTS_BASE = "events.jsonl"
EVENT_BACKUPS = 3
HEALTH_NAMES = ("ok", "stale", "suspect", "missing")
#: the loggers whose warnings go into the event log (nodes are ``pod.<name>``)
CAPTURED_LOGGERS = ("pod", "hal")
#: longest canutils line (a 64-byte CAN FD frame): the slack of the size check below
_MAX_LINE = 180
_CAN_FILE = re.compile(r"^can-(\d+)\.log$")


class _CanLog(can.SizedRotatingLogger):
    """python-can's ``SizedRotatingLogger``, asking the file for its size every
    ``check_every`` frames instead of every frame: ``TextIOWrapper.tell()`` flushes, which
    would cost one write(2) per frame."""

    def __init__(self, base: Path, max_bytes: int, check_every: int, **kwargs: Any) -> None:
        self.check_every = check_every
        self._unchecked = 0
        super().__init__(base, max_bytes=max_bytes, **kwargs)

    def should_rollover(self, msg: can.Message) -> bool:
        self._unchecked += 1
        if self._unchecked < self.check_every:
            return False
        self._unchecked = 0
        return super().should_rollover(msg)


class _EventFile(logging.handlers.RotatingFileHandler):
    """The JSON-lines file; a failed write is reported to the black box, never printed
    (logging's default prints a traceback per record)."""

    def __init__(self, path: Path, max_bytes: int, on_error: Callable[[BaseException], None]
                 ) -> None:
        self._on_error = on_error
        super().__init__(path, maxBytes=max_bytes, backupCount=EVENT_BACKUPS, encoding="utf-8")

    def handleError(self, record: logging.LogRecord) -> None:
        exc = sys.exc_info()[1]
        self._on_error(exc if exc is not None else OSError("write failed"))


class _LogTap(logging.Handler):
    def __init__(self, bb: BlackBox) -> None:
        super().__init__(logging.WARNING)
        self.bb = bb

    def emit(self, record: logging.LogRecord) -> None:
        self.bb._log_record(record)

    def handleError(self, record: logging.LogRecord) -> None:
        pass  # the black box counts its own failures


class TapBus:
    """A node's CAN bus with the black box listening: every frame ``recv`` returns and
    every frame ``send`` put on the wire is recorded (a failed send was not on the wire and
    is left to the bus's counters); everything else goes to the wrapped bus."""

    def __init__(self, inner: Any, bb: BlackBox, node: str) -> None:
        self._inner = inner
        self._bb = bb
        self._node = node
        self._channel = getattr(inner, "channel", None)

    @property
    def inner(self) -> Any:
        return self._inner

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        if msg.channel is None:
            msg.channel = self._channel  # the frame was sent: its object is ours to stamp
        self._bb.frame(msg, False, self._node)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self._inner.recv(timeout)
        if msg is not None:
            self._bb.frame(msg, True, self._node)
        return msg

    def set_filters(self, filters: Any = None) -> None:
        self._inner.set_filters(filters)

    def shutdown(self) -> None:
        self._inner.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _NodeWatch:
    """What the black box remembers of one node between polls."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.crashed = False
        self.faults = len(getattr(node, "fault_events", ()))
        attrs = list(vars(node).values())
        self.health: HealthWatch | None = next(
            (v for v in attrs if isinstance(v, HealthWatch)), None)
        self.health_seen = len(self.health.events) if self.health is not None else 0
        self.health_full = False
        self.heartbeats = [v for v in attrs if isinstance(v, HeartbeatMonitor)]
        self.lost = {(i, p): s.lost for i, hb in enumerate(self.heartbeats)
                     for p, s in hb.state.items()}
        devices = getattr(node, "devices", {}) or {}
        self.devices = {name: drv for name, drv in devices.items()
                        if getattr(drv, "health", None) is not None}
        #: last health code seen per device (0 until told otherwise, as ``HealthWatch``)
        self.codes = {name: 0 for name in self.devices}
        #: per device: [errors reported, time reported]
        self.errors = {name: [drv.health.errors, None] for name, drv in self.devices.items()}


class BlackBox:
    """CAN frames and fault events of one board, in ``directory``, within ``max_bytes``."""

    def __init__(self, directory: str | os.PathLike[str], max_bytes: int,
                 now_ns: Callable[[], int], *, channel: str = "can0",
                 flush_interval_ns: int = FLUSH_INTERVAL_NS,
                 retry_interval_ns: int = RETRY_INTERVAL_NS,
                 background_fsync: bool = True, syncer: Any = None) -> None:
        if max_bytes < 8192:
            raise ValueError("black box: max_bytes must be at least 8192")
        self.dir = Path(directory)
        self.max_bytes = int(max_bytes)
        self._now_ns = now_ns
        self.channel = channel
        self.flush_interval_ns = int(flush_interval_ns)
        self.retry_interval_ns = int(retry_interval_ns)
        self.background_fsync = background_fsync
        self.event_bytes = max(self.max_bytes // 8, 4096)
        #: longest text field of an event: a line must fit a events file several times
        self._field_cap = max(200, min(4000, self.event_bytes // (EVENT_BACKUPS + 1) // 4))
        self.can_bytes = self.max_bytes - self.event_bytes
        self.can_file_bytes = self.can_bytes // 8
        self._check_every = max(1, min(64, self.can_file_bytes // 4096))
        #: what a file may grow past ``can_file_bytes`` before the size check sees it
        self._slack = self._check_every * _MAX_LINE
        self._can: _CanLog | None = None
        self._events: _EventFile | None = None
        self._seq = 1
        #: who fsyncs (``hal.linux.fsync``): ``request(fds)`` may hand the work to a helper
        #: thread (``BackgroundFsync`` on a board) or sync at once (``InlineFsync``)
        if syncer is None:
            raise ValueError("black box: a syncer is needed (hal.linux.fsync)")
        self._syncer = syncer
        self._log_tap: _LogTap | None = None
        self._dict: Any = None
        self._emcy_ids: frozenset[int] = frozenset()
        self._emcy_last: dict[tuple[str, str, str, str], list[int]] = {}
        self._watches: list[_NodeWatch] = []
        self._buses: list[tuple[str, Any, list[Any]]] = []
        self._notifier: Any = None
        self._notify_errors = [0, None]
        self._last_tick: int | None = None
        self._next_flush = 0
        self._next_slow = 0
        self._retry_at: int | None = None
        self._log_window = [0, 0, 0]  # window start, records in it, suppressed since last
        #: the current failure episode was logged (one line, then only counted)
        self._reported = False
        self._in_event = False
        self.previous_stop: dict[str, Any] | None = None
        self.frames = 0
        self.frames_dropped = 0
        self.events = 0
        self.events_dropped = 0
        self.flushes = 0
        self.rotations = 0
        self.errors: dict[str, int] = {"can": 0, "events": 0, "internal": 0}
        self.last_error: str | None = None
        self.closed = False

    # opening ------------------------------------------------------------------------------
    def open(self) -> bool:
        """Create the directory and open both files; False (counted, logged once) when
        either could not be opened: the run goes on, reopening is retried."""
        self.previous_stop = self._last_stop()
        ok = self._open_missing()
        if self._log_tap is None:
            self._log_tap = _LogTap(self)
            for name in CAPTURED_LOGGERS:
                logging.getLogger(name).addHandler(self._log_tap)
        return ok

    def _open_missing(self) -> bool:
        failed, back = [], []
        for sink, opener in (("events", self._open_events), ("can", self._open_can)):
            if (self._can if sink == "can" else self._events) is not None:
                continue
            try:
                opener()
            except Exception as exc:  # noqa: BLE001 - whatever the disk says, the node runs on
                self._fail(sink, exc)
                failed.append(sink)
                continue
            if self.errors[sink]:
                back.append(sink)
        for sink in back:  # once both are open: the event log may be one of them
            self.event("blackbox_recovered", sink=sink)
        if not failed and self._reported:
            self._reported = False  # a new failure gets its own log line
            log.warning("black box: %s works again", self.dir)
        return not failed

    def _open_can(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        base = self.dir / CAN_BASE
        seqs = [int(m.group(1)) for p in self.dir.iterdir() if (m := _CAN_FILE.match(p.name))]
        self._seq = max(seqs, default=0) + 1
        if base.exists() and base.stat().st_size > 0:
            os.replace(base, self._rotated_name(str(base)))  # keep the last run's frames
        self._prune_can()
        lg = _CanLog(base, self.can_file_bytes, self._check_every, channel=self.channel)
        lg.namer = self._rotated_name
        lg.rotator = self._rotate
        self._can = lg

    def _open_events(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        per_file = self.event_bytes // (EVENT_BACKUPS + 1)
        for p in self.dir.glob(EVENTS_BASE + ".*"):  # backups a larger bound left behind
            suffix = p.name[len(EVENTS_BASE) + 1:]
            if suffix.isdigit() and int(suffix) > EVENT_BACKUPS:
                p.unlink()
        self._events = _EventFile(self.dir / EVENTS_BASE, per_file,
                                  lambda exc: self._fail("events", exc))

    def _rotated_name(self, _default: str) -> str:
        name = str(self.dir / f"can-{self._seq:06d}.log")
        self._seq += 1
        return name

    def _rotate(self, source: str, dest: str) -> None:
        if os.path.exists(source):
            os.replace(source, dest)
        self.rotations += 1
        self._prune_can()

    def _prune_can(self) -> None:
        """Delete the oldest rotated CAN files until they leave room for a full current
        one within the bound."""
        files = []
        for p in self.dir.iterdir():
            m = _CAN_FILE.match(p.name)
            if m:
                try:
                    files.append((int(m.group(1)), p, p.stat().st_size))
                except OSError:
                    continue
        files.sort()
        room = self.can_bytes - self.can_file_bytes - self._slack
        total = sum(size for _, _, size in files)
        for _, p, size in files:
            if total <= room:
                break
            try:
                p.unlink()
            except OSError:
                continue
            total -= size

    def _last_stop(self) -> dict[str, Any] | None:
        """The last run's ``stop`` event, or None if its last event is something else (it
        was killed, the watchdog fired, the power went)."""
        path = self.dir / EVENTS_BASE
        try:
            with path.open("rb") as f:
                f.seek(max(0, f.seek(0, os.SEEK_END) - 65536))
                tail = f.read().decode("utf-8", errors="replace")
        except OSError:
            return None
        for line in reversed(tail.splitlines()):
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            return ev if isinstance(ev, dict) and ev.get("event") == "stop" else None
        return None

    # failures -----------------------------------------------------------------------------
    def _fail(self, sink: str, exc: BaseException) -> None:
        self.errors[sink] += 1
        self.last_error = f"{sink}: {type(exc).__name__}: {exc}"
        obj: Any
        if sink == "can":
            obj, self._can = self._can, None
        else:
            obj, self._events = self._events, None
        if obj is not None:
            try:
                obj.stop() if sink == "can" else obj.close()
            except Exception:  # noqa: BLE001, S110 - closing a broken file may fail again
                pass
        self._retry_at = self._now_ns() + self.retry_interval_ns
        if not self._reported:
            self._reported = True
            log.error("black box: %s failed (%s log: %s: %s); counted, retried every %g s, "
                      "the node runs on", self.dir, sink, type(exc).__name__, exc,
                      self.retry_interval_ns / 1e9)
        if sink == "can":
            self.event("blackbox_error", sink=sink, error=f"{type(exc).__name__}: {exc}")

    def _internal(self, exc: BaseException) -> None:
        self.errors["internal"] += 1
        self.last_error = f"internal: {type(exc).__name__}: {exc}"
        if self.errors["internal"] == 1:
            log.error("black box: internal error (%s: %s); counted, the node runs on",
                      type(exc).__name__, exc)

    # recording ----------------------------------------------------------------------------
    def tap(self, nodes: Iterable[Any]) -> None:
        """Put a ``TapBus`` between each node and its CAN bus (before ``setup``, so the
        receive filters go through it too)."""
        for node in nodes:
            if self._dict is None:
                self._dict = getattr(node, "dict", None)
                if self._dict is not None:
                    self._emcy_ids = frozenset(m.frame_id for m in self._dict.db.messages
                                               if m.name.startswith("EMCY_"))
            if getattr(node, "bus", None) is not None and not isinstance(node.bus, TapBus):
                node.bus = TapBus(node.bus, self, node.name)

    def frame(self, msg: can.Message, rx: bool, node: str) -> None:
        """Record one frame (the per-frame path: kept short; never raises)."""
        try:
            if msg.arbitration_id in self._emcy_ids and not msg.is_error_frame:
                self._emergency_frame(msg, rx, node)
            lg = self._can
            if lg is None:
                self.frames_dropped += 1
                return
            msg.is_rx = rx
            if not rx:
                msg.timestamp = self._now_ns() / 1e9
            lg.on_message_received(msg)
            self.frames += 1
        except Exception as exc:  # noqa: BLE001 - a full disk must never reach the node
            self.frames_dropped += 1
            if self._can is not None:
                self._fail("can", exc)
            else:
                self._internal(exc)

    def _emergency_frame(self, msg: can.Message, rx: bool, node: str) -> None:
        decoded = self._dict.decode(msg) if self._dict is not None else None
        if decoded is None:
            return
        name, values = decoded
        code = int(values.get("reason", 0))
        reason = self._dict.choices(name, "reason").get(code, str(code))
        direction = "rx" if rx else "tx"
        key = (node, direction, name, reason)
        t = self._now_ns()
        last = self._emcy_last.get(key)
        if last is not None and t - last[0] < REPEAT_NS:
            last[1] += 1
            return
        self.event("emergency_frame", t, node=node, dir=direction, message=name, reason=reason,
                   detail=int(values.get("detail", 0)), repeats=last[1] if last else 0)
        self._emcy_last[key] = [t, 0]

    def event(self, kind: str, t_ns: int | None = None, **fields: Any) -> None:
        """Write one event line (``t_ns`` defaults to the clock's now). Never raises."""
        if self._in_event:
            return  # an event about a failing event write: already counted
        self._in_event = True
        try:
            h = self._events
            if h is None:
                self.events_dropped += 1
                return
            t = self._now_ns() if t_ns is None else t_ns
            line = json.dumps({"t": round(t / 1e9, 6), "event": kind, **fields},
                              separators=(",", ":"), default=str)
            h.handle(logging.LogRecord("blackbox", logging.INFO, __file__, 0, line, None, None))
            if self._events is h:
                self.events += 1
            else:
                self.events_dropped += 1
        except Exception as exc:  # noqa: BLE001
            self.events_dropped += 1
            self._internal(exc)
        finally:
            self._in_event = False

    def _log_record(self, record: logging.LogRecord) -> None:
        try:
            t = self._now_ns()
            w = self._log_window
            if t - w[0] >= REPEAT_NS:
                w[0], w[1] = t, 0
            if w[1] >= LOG_EVENTS_PER_S:
                w[2] += 1
                return
            w[1] += 1
            cap = self._field_cap
            fields: dict[str, Any] = {"logger": record.name, "level": record.levelname,
                                      "message": record.getMessage()[:cap]}
            if record.exc_info and record.exc_info[1] is not None:
                fields["exc"] = "".join(traceback.format_exception(*record.exc_info))[-cap:]
            if w[2]:
                fields["suppressed"], w[2] = w[2], 0
            self.event("log", t, **fields)
        except Exception as exc:  # noqa: BLE001
            self._internal(exc)

    # watching -----------------------------------------------------------------------------
    def watch(self, nodes: Iterable[Any], can_buses: dict[str, Any] | None = None,
              notifier: Any = None) -> None:
        """What ``on_tick`` polls: the nodes (after ``setup``: their health watch exists
        then), their ``LinuxCanBus`` objects, the systemd notifier."""
        self._watches = [_NodeWatch(n) for n in nodes]
        self._buses = [(name, bus, self._bus_key(bus)) for name, bus in (can_buses or {}).items()
                       if hasattr(bus, "bus_off")]
        self._notifier = notifier
        if notifier is not None:
            self._notify_errors = [notifier.send_errors, None]

    def _cap(self, text: str | None) -> str | None:
        return None if text is None else str(text)[:self._field_cap]

    @staticmethod
    def _bus_key(bus: Any) -> list[Any]:
        p = getattr(bus, "restart_policy", None)
        return [bus.bus_off, bus.controller_state,
                p.attempts_total if p is not None else 0,
                p.restarts_ok if p is not None else 0,
                p.gave_up if p is not None else 0]

    def on_tick(self, t_ns: int) -> None:
        """Scheduler hook: poll for new events, flush when due. Never raises."""
        try:
            self._poll(t_ns)
            if t_ns >= self._next_slow:
                self._next_slow = t_ns + SLOW_POLL_NS
                self._poll_slow(t_ns)
            if t_ns >= self._next_flush:
                self._next_flush = t_ns + self.flush_interval_ns
                if self._retry_at is not None and t_ns >= self._retry_at:
                    self._retry_at = None
                    self._open_missing()
                self.flush()
        except Exception as exc:  # noqa: BLE001 - the loop must keep running
            self._internal(exc)

    def _poll(self, t: int) -> None:
        for w in self._watches:
            node = w.node
            if node.crashed and not w.crashed:
                w.crashed = True
                self.event("node_crash", t, node=node.name,
                           error=str(node.crashed)[:self._field_cap])
            fe = node.fault_events
            while w.faults < len(fe):
                ts, reason, detail = fe[w.faults]
                w.faults += 1
                self.event("emergency_raised", ts, node=node.name, reason=reason, detail=detail)
            hw = w.health
            if hw is not None:
                ev = hw.events
                while w.health_seen < len(ev):
                    ts, dev, code = ev[w.health_seen]
                    w.health_seen += 1
                    w.codes[dev] = code
                    self._health_event(ts, w, dev, code)
                if hw.dropped and not w.health_full:
                    w.health_full = True  # from now on ``_poll_slow`` samples the codes
                    self.event("device_health_record_full", t, node=node.name)
            for i, hb in enumerate(w.heartbeats):
                for peer, st in hb.state.items():
                    if st.lost != w.lost.get((i, peer), False):
                        w.lost[(i, peer)] = st.lost
                        self.event("heartbeat_lost" if st.lost else "heartbeat_back", t,
                                   node=node.name, peer=peer)
        for name, bus, key in self._buses:
            if bus.bus_off != key[0] or bus.controller_state != key[1] or (
                    bus.restart_policy is not None and (
                        bus.restart_policy.attempts_total != key[2]
                        or bus.restart_policy.gave_up != key[4])):
                self._bus_changed(t, name, bus, key)
        last, self._last_tick = self._last_tick, t
        if last is not None:
            n = self._notifier
            limit = (n.ping_interval_ns if n is not None and n.ping_interval_ns else STALL_NS)
            if t - last > limit:
                self.event("loop_stall", t, gap_ms=round((t - last) / 1e6, 1),
                           limit_ms=round(limit / 1e6, 1))

    def _health_event(self, t: int, w: _NodeWatch, dev: str, code: int) -> None:
        drv = w.devices.get(dev)
        err = drv.health.last_error if drv is not None else None
        self.event("device_health", t, node=w.node.name, device=dev, code=code,
                   state=HEALTH_NAMES[code] if 0 <= code < 4 else str(code),
                   error=self._cap(err))

    def _bus_changed(self, t: int, name: str, bus: Any, key: list[Any]) -> None:
        new = self._bus_key(bus)
        ch = getattr(bus, "channel", name)
        if new[0] and not key[0]:
            self.event("can_bus_off", t, node=name, channel=ch, cause=bus.bus_off_cause,
                       bus_off_events=bus.counters.bus_off_events)
        elif key[0] and not new[0]:
            self.event("can_recovered", t, node=name, channel=ch)
        if new[1] != key[1] and not new[0] and not key[0]:
            self.event("can_controller", t, node=name, channel=ch, state=new[1])
        if new[2] != key[2]:
            p = bus.restart_policy
            self.event("can_restart", t, node=name, channel=ch, ok=new[3] > key[3],
                       attempts=p.attempts_total, output=p.last_output[-self._field_cap:])
        if new[4] != key[4]:
            self.event("can_restart_gave_up", t, node=name, channel=ch,
                       attempts=bus.restart_policy.max_attempts)
        key[:] = new

    def _poll_slow(self, t: int) -> None:
        for w in self._watches:
            for dev, drv in w.devices.items():
                h = drv.health
                rec = w.errors[dev]
                if h.errors > rec[0] and (rec[1] is None or t - rec[1] >= REPEAT_NS):
                    self.event("sensor_error", t, node=w.node.name, device=dev,
                               new_errors=h.errors - rec[0], errors=h.errors,
                               consecutive=h.consecutive_errors, error=self._cap(h.last_error))
                    rec[0], rec[1] = h.errors, t
                if (w.health is None or w.health_full) and drv.probed:
                    code = h.code
                    if w.codes.get(dev, 0) != code:
                        w.codes[dev] = code
                        self._health_event(t, w, dev, code)
        n = self._notifier
        if n is not None:
            rec = self._notify_errors
            if n.send_errors > rec[0] and (rec[1] is None or t - rec[1] >= REPEAT_NS):
                self.event("watchdog_notify_error", t, new_errors=n.send_errors - rec[0],
                           errors=n.send_errors)
                rec[0], rec[1] = n.send_errors, t

    # flushing -----------------------------------------------------------------------------
    def flush(self, wait: bool = False) -> None:
        """Both files to the kernel, then fsync (in the helper thread, or here with
        ``wait`` or without ``background_fsync``)."""
        fds: list[int] = []
        lg = self._can
        if lg is not None:
            try:
                f = lg.writer.file
                f.flush()
            except Exception as exc:  # noqa: BLE001 - e.g. ENOSPC
                self._fail("can", exc)
            else:
                self._dup(f, fds)
        h = self._events
        if h is not None:
            try:
                st = h.stream
                if st is not None:
                    st.flush()
            except Exception as exc:  # noqa: BLE001
                self._fail("events", exc)
            else:
                if st is not None:
                    self._dup(st, fds)
        self.flushes += 1
        if not fds:
            return
        if wait or not self.background_fsync:
            self._syncer.sync(fds)
        else:
            self._syncer.request(fds)

    @staticmethod
    def _dup(f: Any, fds: list[int]) -> None:
        try:
            fds.append(os.dup(f.fileno()))
        except (OSError, ValueError):
            pass  # no descriptor to spare: this round goes unsynced

    def close(self, **stop: Any) -> None:
        """The ``stop`` event (``stop`` gives its fields), a last flush and fsync, files
        closed, the log capture removed."""
        if self.closed:
            return
        self.closed = True
        try:
            if self._watches and self._last_tick is not None:
                self._poll(self._now_ns())  # what the last tick did (a crash)
            self.event("stop", **stop)
        except Exception as exc:  # noqa: BLE001
            self._internal(exc)
        if self._log_tap is not None:
            for name in CAPTURED_LOGGERS:
                logging.getLogger(name).removeHandler(self._log_tap)
            self._log_tap = None
        self._syncer.close()
        self.flush(wait=True)
        for obj in (self._can, self._events):
            if obj is None:
                continue
            try:
                obj.stop() if obj is self._can else obj.close()
            except Exception as exc:  # noqa: BLE001
                self._internal(exc)
        self._can = self._events = None

    def as_summary(self) -> dict[str, Any]:
        return {"dir": str(self.dir), "max_bytes": self.max_bytes, "frames": self.frames,
                "frames_dropped": self.frames_dropped, "events": self.events,
                "events_dropped": self.events_dropped, "errors": dict(self.errors),
                "last_error": self.last_error, "flushes": self.flushes,
                "fsyncs": self._syncer.syncs, "fsync_errors": self._syncer.errors,
                "fsync_skipped": self._syncer.skipped, "rotations": self.rotations}


# reading -----------------------------------------------------------------------------------


def can_files(directory: str | os.PathLike[str]) -> list[Path]:
    """The CAN log files of a black box, oldest first (``can.log`` last)."""
    d = Path(directory)
    numbered = sorted((int(m.group(1)), p) for p in d.iterdir()
                      if (m := _CAN_FILE.match(p.name)))
    out = [p for _, p in numbered]
    if (d / CAN_BASE).exists():
        out.append(d / CAN_BASE)
    return out


def _complete_lines(path: Path) -> str:
    text = path.read_text(encoding="utf-8", errors="replace")
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]  # a line the power cut tore in half
    return text


def read_frames(directory: str | os.PathLike[str]) -> list[can.Message]:
    """Every frame of a black box, oldest first, read with python-can's canutils reader (a
    torn last line of a file is dropped)."""
    frames: list[can.Message] = []
    for p in can_files(directory):
        frames.extend(can.CanutilsLogReader(io.StringIO(_complete_lines(p))))
    return frames


def read_events(directory: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every event of a black box, oldest first (a torn last line is dropped)."""
    d = Path(directory)
    backups = [p for p in d.glob(EVENTS_BASE + ".*") if p.suffix[1:].isdigit()]
    files = sorted(backups, key=lambda p: -int(p.suffix[1:]))  # .3 is the oldest
    if (d / EVENTS_BASE).exists():
        files.append(d / EVENTS_BASE)
    out = []
    for p in files:
        for line in _complete_lines(p).splitlines():
            if line.strip():
                out.append(json.loads(line))
    return out
