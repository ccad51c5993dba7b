"""Simulated base station: the operator's console on the pod bus (CAN node ``base``).

It sends ``BASE_CMD`` operator commands at scheduled times and records every frame it sees
(telemetry). Stepped every world sub-step (1 ms): a command scheduled at t goes out on the
first sub-step at or after t.

Schedule: a list of ``(at_s, command)`` pairs or ``{"at_s": .., "command": ..}`` dicts, with
``command`` one of the DBC's ``BASE_CMD.command`` choices (``arm``, ``launch``, ``stop``,
``clear_fault``) or ``estop``: an operator emergency stop sent as ``EMCY_BASE`` with reason
``operator_stop``, repeated every 100 ms (the DBC cycle of emergency frames) until an
``estop_clear`` entry. Default: arm at 0.5 s, launch at ``launch_at_s`` (2 s).

Each BASE_CMD is an event frame; ``repeat`` (default 1) sends it that many times,
``repeat_interval_ms`` apart, with a new counter each time (the receiver sees duplicates).

Telemetry: ``frames`` (deque of the received ``can.Message`` objects, wire timestamps, at most
``max_frames``; drained every ``record_period_ms``),
``counts`` (frames per message name, unknown IDs as ``0x...``), ``latest(name)`` (the
decoded signals of the last frame of that message, decoded on request by the pod's
dictionary: None if it is malformed), ``sent`` (what it sent: ``(t_ns, command)``).

The base station acts on no frame (the DBC names it the receiver of none): it is a bus
monitor, like the black box, recording every frame without subscribing to any.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Any

import can

from sim_backend.can_bus import SimCanNetwork
from sim_backend.peers.port import PeerPort
from sim_backend.world import World

EMCY_PERIOD_NS = 100_000_000  # DBC GenMsgCycleTime of EMCY_* frames


def _entries(schedule: list[Any]) -> list[tuple[int, str]]:
    out = []
    for e in schedule:
        if isinstance(e, dict):
            at_s, cmd = e["at_s"], e["command"]
        else:
            at_s, cmd = e
        out.append((int(round(float(at_s) * 1e9)), str(cmd)))
    out.sort(key=lambda x: x[0])
    return out


class BaseStation:
    name = "base"

    def __init__(self, world: World, network: SimCanNetwork,
                 schedule: list[Any] | None = None, params: dict | None = None) -> None:
        p = dict(params or {})
        self.params = p
        self.world = world
        self.port = PeerPort(network, "base")
        if schedule is None:
            schedule = [(0.5, "arm"), (float(p.get("launch_at_s", 2.0)), "launch")]
        d = self.port.dict
        self.choices = {v: k for k, v in d.choices("BASE_CMD", "command").items()}
        self.emcy_reasons = {v: k for k, v in d.choices("EMCY_BASE", "reason").items()}
        self.schedule = _entries(schedule)
        for _, cmd in self.schedule:
            if cmd not in self.choices and cmd not in ("estop", "estop_clear"):
                raise ValueError(f"base station: unknown command {cmd!r}; one of "
                                 f"{sorted(self.choices) + ['estop', 'estop_clear']}")
        self.repeat = int(p.get("repeat", 1))
        self.repeat_ns = int(float(p.get("repeat_interval_ms", 20.0)) * 1e6)
        self._queue: list[tuple[int, str]] = []  # (due, command) incl. repeats
        for t, cmd in self.schedule:
            for k in range(self.repeat if cmd not in ("estop", "estop_clear") else 1):
                self._queue.append((t + k * self.repeat_ns, cmd))
        self._queue.sort(key=lambda x: x[0])
        self._qi = 0
        self._cnt_cmd = 0
        self._cnt_emcy = 0
        self.estop_active = False
        self._next_emcy_ns = 0
        self.sent: list[tuple[int, str]] = []
        self.frames: deque[can.Message] = deque(maxlen=int(p.get("max_frames", 500_000)))
        self._id_counts: dict[int, int] = {}
        self._last: dict[int, can.Message] = {}
        self._names = {m.frame_id: m.name for m in d.db.messages}
        #: telemetry is drained in batches (frames keep their wire timestamps)
        self.record_period_ns = int(float(p.get("record_period_ms", 10.0)) * 1e6)
        self._next_record_ns = 0

    # ------------------------------------------------------------------ physics step
    def step(self, t_ns: int, dt_s: float) -> None:
        port = self.port
        port.sync(t_ns)
        q = self._queue
        while self._qi < len(q) and q[self._qi][0] <= t_ns:
            cmd = q[self._qi][1]
            self._qi += 1
            self._send(t_ns, cmd)
        if self.estop_active and t_ns >= self._next_emcy_ns:
            self._send_emcy(t_ns)
        if t_ns < self._next_record_ns:
            return
        self._next_record_ns = t_ns + self.record_period_ns
        frames, ids, last = self.frames, self._id_counts, self._last
        for msg in port.frames():
            aid = msg.arbitration_id
            frames.append(msg)  # delivered frames are fresh objects, never changed after
            ids[aid] = ids.get(aid, 0) + 1
            last[aid] = msg

    def _send(self, t_ns: int, cmd: str) -> None:
        if cmd == "estop":
            self.estop_active = True
            self._send_emcy(t_ns)
        elif cmd == "estop_clear":
            self.estop_active = False
        else:
            self._cnt_cmd = (self._cnt_cmd + 1) & 0xFF
            self.port.send("BASE_CMD", {"command": self.choices[cmd], "counter": self._cnt_cmd})
        self.sent.append((t_ns, cmd))

    def _send_emcy(self, t_ns: int) -> None:
        self._cnt_emcy = (self._cnt_emcy + 1) & 0xFF
        self.port.send("EMCY_BASE", {"reason": self.emcy_reasons["operator_stop"], "detail": 0,
                                     "counter": self._cnt_emcy})
        self._next_emcy_ns = t_ns + EMCY_PERIOD_NS

    def command_now(self, cmd: str) -> None:
        """Queue an operator command for the next sub-step (interactive use, tests)."""
        self._queue.insert(self._qi, (self.world.t_ns, cmd))

    # ------------------------------------------------------------------ telemetry
    @property
    def counts(self) -> Counter[str]:
        """Frames seen per message name (unknown identifiers as ``0x...``)."""
        return Counter({self._names.get(aid) or f"0x{aid:03X}": n
                        for aid, n in self._id_counts.items()})

    def latest(self, name: str) -> dict[str, Any] | None:
        got = self._last.get(self.port.dict.message(name).frame_id)
        if got is None:
            return None
        decoded = self.port.dict.decode(got)  # hardened: a malformed frame gives None
        if decoded is None:
            return None
        return {"t_s": got.timestamp, **decoded[1]}

    def shutdown(self) -> None:
        """Release the CAN controller (end of a run)."""
        self.port.shutdown()

    def summary(self) -> dict[str, Any]:
        return {"sent": [(t * 1e-9, c) for t, c in self.sent], "frames_seen": len(self.frames),
                "counts": dict(self.counts)}
