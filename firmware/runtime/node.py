"""Node base class: a rate table of tasks, a topic blackboard, CAN in and out.

Each tick runs in a fixed order: drain CAN receive, poll due drivers, run node logic, send
queued CAN frames. A node declares its devices in poll order (``DEVICES``; each polled at the
``poll_hz`` its board file states) and its own tasks in a class-level table (``TASKS``: name,
rate, budget, phase, method); the scheduler decides which are due. Its configuration is a
typed ``Config`` (pydantic), validated once from ``[node.<n>.params]`` plus the run plan.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import can
from pydantic import BaseModel, ConfigDict

from bus.dictionary import MessageDictionary, RxCounters, SignalValueError
from firmware.runtime.health_watch import HealthWatch
from firmware.runtime.stats import NodeStats
from firmware.runtime.topics import Topics
from hal.clock import Clock

PHASES = ("poll", "logic", "tx")


@dataclass(frozen=True)
class Task:
    name: str
    rate_hz: float
    budget_us: float
    fn: Callable[[int], None]
    phase: str = "logic"


#: one row of a node's ``TASKS`` table: (name, rate Hz, budget us, phase, method name)
TaskSpec = tuple[str, float, float, str, str]


def watch_task(watch: HealthWatch, rate_hz: float = 100.0) -> Task:
    """The node task that samples ``watch`` (logic phase: after this tick's polls)."""
    return Task("health_watch", rate_hz, 50, watch.update, "logic")


class NodeConfig(BaseModel):
    """A node's configuration: ``[node.<n>.params]`` of its board file with the run plan over
    it. Strict: an unknown key, a value of the wrong type or out of its range is a pydantic
    ``ValidationError`` (the board loader reports it in one line). A node without settings
    keeps this empty model."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


@dataclass
class NodeContext:
    """What the board loader hands a node: nothing here names a backend."""

    name: str
    clock: Clock
    can_bus: can.BusABC | None
    dictionary: MessageDictionary
    devices: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    log: logging.Logger | None = None
    #: device name -> poll rate in Hz, from the board file's ``poll_hz`` of each device
    device_rates: dict[str, float] = field(default_factory=dict)


class Node:
    """Base of the five node applications."""

    name = "node"
    tick_hz = 100
    heartbeat_message = ""
    #: the node's typed configuration (subclasses declare their own ``Config``)
    Config: ClassVar[type[NodeConfig]] = NodeConfig
    #: devices the node polls, in poll order (part of the deterministic tick order); one the
    #: board does not fit is left out
    DEVICES: ClassVar[tuple[str, ...]] = ()
    #: the node's own tasks (see ``TaskSpec``)
    TASKS: ClassVar[tuple[TaskSpec, ...]] = ()

    def __init__(self, ctx: NodeContext) -> None:
        self.ctx = ctx
        self.name = ctx.name
        self.clock = ctx.clock
        self.bus = ctx.can_bus
        self.dict = ctx.dictionary
        self.devices = ctx.devices
        self.config = ctx.config
        self.cfg: NodeConfig = self.Config.model_validate(self.config)
        self.log = ctx.log or logging.getLogger(f"pod.{ctx.name}")
        self.topics = Topics()
        self.rx = RxCounters()
        self.stats = NodeStats()
        self.tx_errors = 0
        self.tx_frames = 0
        #: values ``send`` had to saturate to a signal's DBC range, per "MESSAGE.signal"
        self.tx_saturations: Counter[str] = Counter()
        #: frames ``send`` dropped for a value no frame can carry (NaN, not a number), per
        #: "MESSAGE.signal"; each is counted in ``tx_errors`` too
        self.tx_invalid: Counter[str] = Counter()
        self.state = 0
        self._outbox: list[can.Message] = []
        self._handlers: dict[str, Callable[[dict[str, Any], int], None]] = {}
        self._wanted: frozenset[int] = frozenset()
        self._hb_counter = 0
        self.hung = False
        #: a fault scenario can silence the heartbeat alone (the node keeps working)
        self.heartbeat_enabled = True
        self.crashed: str | None = None
        self.tasks: list[Task] = []
        #: every fault this node declared: (t_ns, reason, detail)
        self.fault_events: list[tuple[int, str, int]] = []
        self._active_emergencies: dict[str, int] = {}
        self._emcy_counter = 0
        self._frame_counters: dict[str, int] = {}

    # setup --------------------------------------------------------------------------------
    def setup(self) -> None:
        """Probe the devices, start the health watch and build the rate table (a subclass
        sets up its own state, then calls this)."""
        self.probe_devices()
        self.health_watch = HealthWatch(self.devices)
        tasks = [*self.rate_table(), watch_task(self.health_watch)]
        self.tasks = sorted(tasks, key=lambda t: PHASES.index(t.phase))
        if self.heartbeat_message:
            self.tasks.append(Task("heartbeat", 10, 200, self._send_heartbeat, "tx"))
        if self.emergency_message in self.dict.by_name:
            self.tasks.append(Task("emergency_repeat", 10, 200, self._repeat_emergencies, "tx"))
        self.apply_receive_filters()

    def apply_receive_filters(self) -> None:
        """Receive filters from the subscriptions (python-can filters: kernel filters on
        SocketCAN, acceptance filters on the simulated controller)."""
        if self.bus is not None and self._wanted:
            self.bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False}
                                  for i in sorted(self._wanted)])

    def device_order(self) -> tuple[str, ...]:
        """The devices to poll, in order (``DEVICES`` unless the list depends on the config)."""
        return self.DEVICES

    def rate_table(self) -> list[Task]:
        """A poll task per fitted device, then the ``TASKS`` table."""
        tasks = [self.device_task(n) for n in self.device_order() if n in self.devices]
        tasks += [Task(name, rate_hz, budget_us, getattr(self, method), phase)
                  for name, rate_hz, budget_us, phase, method in self.TASKS]
        return tasks

    # faults -------------------------------------------------------------------------------
    @property
    def emergency_message(self) -> str:
        return f"EMCY_{self.name.upper()}"

    def raise_emergency(self, reason: str, detail: int, t_ns: int) -> None:
        """Declare a fault: an emergency frame goes out this tick and every 100 ms while
        the fault stays active. Each reason is recorded once per activation."""
        if reason in self._active_emergencies:
            return
        self.fault_events.append((t_ns, reason, int(detail)))
        self._active_emergencies[reason] = int(detail)
        self.log.warning("%s: emergency %s (detail %d) at %.3f s", self.name, reason, detail,
                         t_ns * 1e-9)
        self._send_emergency(reason, int(detail))

    def clear_emergency(self, reason: str) -> None:
        self._active_emergencies.pop(reason, None)

    def _send_emergency(self, reason: str, detail: int) -> None:
        self._emcy_counter = (self._emcy_counter + 1) & 0xFF
        self.send(self.emergency_message, {
            "reason": self.dict.code(self.emergency_message, "reason", reason),
            "detail": detail, "counter": self._emcy_counter})  # detail saturates in encode

    def _repeat_emergencies(self, t_ns: int) -> None:
        for reason, detail in self._active_emergencies.items():
            self._send_emergency(reason, detail)

    def probe_devices(self, t_ns: int | None = None) -> dict[str, bool]:
        """Identify every device whose start-up time has passed; a missing one is reported,
        never fatal. Devices still booting are probed by their poll task later."""
        t = self.clock.now_ns() if t_ns is None else t_ns
        found = {}
        for dev_name, drv in self.devices.items():
            if drv.probed or t < drv.startup_ns:
                continue
            found[dev_name] = self._probe_one(dev_name, drv, t)
        return found

    def _probe_one(self, dev_name: str, drv: Any, t_ns: int) -> bool:
        ok = drv.try_probe(t_ns)
        if not ok:
            self.log.warning("%s: device %s missing: %s", self.name, dev_name,
                             drv.health.last_error)
        return ok

    def device_task(self, dev_name: str, rate_hz: float | None = None,
                    budget_us: float = 500) -> Task:
        """Poll one driver at its board-file rate (``poll_hz``; ``rate_hz`` only where no board
        file states one, as in unit tests); publish each new sample as topic ``dev_name``; run
        the driver's periodic config re-check when it is due."""
        drv = self.devices[dev_name]
        rate_hz = self.ctx.device_rates.get(dev_name, rate_hz)
        if rate_hz is None:
            raise KeyError(f"{self.name}: device {dev_name} has no poll rate (poll_hz)")
        topics = self.topics

        def run(t_ns: int) -> None:
            if not drv.probed:
                if t_ns < drv.startup_ns:
                    return  # still booting: nothing is expected of it yet
                self._probe_one(dev_name, drv, t_ns)
                return
            if drv.recheck_due(t_ns):
                drv.check_config(t_ns)
            sample = drv.poll(t_ns)
            if sample is not None:
                topics.publish(dev_name, sample, t_ns)

        return Task(f"poll_{dev_name}", rate_hz, budget_us, run, "poll")

    def _count(self, name: str, mod: int = 256) -> int:
        """Rolling frame counter per message (or per stream), 1, 2, ... mod-1, 0, ..."""
        c = (self._frame_counters.get(name, 0) + 1) % mod
        self._frame_counters[name] = c
        return c

    def _fresh(self, topic: str, t_ns: int, max_age_ns: int = 50_000_000) -> Any:
        """The topic's value if it was published within ``max_age_ns``, else None."""
        age = self.topics.age_ns(topic, t_ns)
        return self.topics.get(topic) if age is not None and age <= max_age_ns else None

    def device_health(self, dev_name: str) -> int:
        """The driver's own 2-bit health code of a device (3 = missing or not fitted), without
        regard to its samples: what the heartbeat's health bits and the health watch use."""
        drv = self.devices.get(dev_name)
        return 3 if drv is None else drv.health.code

    def sensor_code(self, dev_name: str, sample: Any) -> int:
        """The 2-bit health field of a device in a CAN frame, one rule for every frame:

        * 0 ok: a fresh sample, and the driver reports nothing wrong;
        * 1 stale: no fresh sample (``sample`` is None: none within the frame's freshness
          window, or it carries no measurement), or the driver's last reads failed;
        * 2 suspect: the driver found the device stuck, or the sample says ``suspect``;
        * 3 missing: not fitted on this board, or lost and not found again.

        The worst that applies is sent. ``sample`` is the one the frame reports, or None."""
        drv = self.devices.get(dev_name)
        if drv is None:
            return 3
        code: int = drv.health.code
        if sample is None:
            return code if code > 1 else 1
        if code < 2 and getattr(sample, "suspect", False):
            return 2
        return code

    def subscribe(self, message: str, fn: Callable[[dict[str, Any], int], None]) -> None:
        if message not in self.dict.by_name:
            raise KeyError(f"{self.name}: no message {message} in the dictionary")
        self._handlers[message] = fn
        self._wanted = frozenset(self.dict.by_name[m].frame_id for m in self._handlers)

    @property
    def subscriptions(self) -> frozenset[str]:
        """The names of the messages this node subscribed to."""
        return frozenset(self._handlers)

    # CAN ----------------------------------------------------------------------------------
    def send(self, message: str, signals: dict[str, Any]) -> None:
        """Queue a frame for the end of this tick. A value outside its DBC range goes out
        as the limit (counted in ``tx_saturations``); a frame with NaN or a non-number is
        dropped, counted in ``tx_invalid`` and ``tx_errors`` and logged once per signal. A
        missing or unknown signal still raises: that is a bug in the node."""
        try:
            self._outbox.append(self.dict.encode(message, signals, self.tx_saturations))
        except SignalValueError as exc:
            key = f"{exc.message}.{exc.signal}"
            self.tx_invalid[key] += 1
            self.tx_errors += 1
            if self.tx_invalid[key] == 1:
                self.log.warning("%s: frame dropped: %s", self.name, exc)

    def drain_rx(self, t_ns: int) -> None:
        if self.bus is None:
            return
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError) as exc:
                self.rx.dropped["bus_error"] += 1
                self.log.debug("%s: receive error %s", self.name, exc)
                return
            if msg is None:
                return
            # the acceptance filter a CAN controller (or a kernel filter) applies: frames nobody
            # here subscribed to are counted and never decoded
            decoded = self.dict.decode(msg, self.rx, self._wanted)
            if decoded is None:
                continue
            name, values = decoded
            fn = self._handlers.get(name)
            if fn is not None:
                t_rx = int(round(msg.timestamp * 1e9)) if msg.timestamp else t_ns
                fn(values, t_rx)

    def flush_tx(self) -> None:
        if self.bus is None:
            self._outbox.clear()
            return
        for msg in self._outbox:
            try:
                self.bus.send(msg)
                self.tx_frames += 1
            except (can.CanError, OSError, Exception) as exc:  # noqa: BLE001 - bus-off etc.
                self.tx_errors += 1
                self.log.debug("%s: send failed: %s", self.name, exc)
        self._outbox.clear()

    def _send_heartbeat(self, t_ns: int) -> None:
        if not self.heartbeat_enabled:
            return
        self._hb_counter = (self._hb_counter + 1) & 0xFF
        self.send(self.heartbeat_message, {"counter": self._hb_counter, "state": self.state,
                                            "health": self.health_bits()})

    def health_bits(self) -> int:
        return 0

    # summary ------------------------------------------------------------------------------
    def sensor_health(self) -> dict[str, dict[str, int]]:
        out = {}
        for dev_name, drv in self.devices.items():
            h = getattr(drv, "health", None)
            if h is not None:
                out[f"{self.name}.{dev_name}"] = h.as_summary()
        return out

    def summary(self) -> dict[str, Any]:
        return {}
