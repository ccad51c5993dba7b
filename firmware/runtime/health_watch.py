"""When a node's devices went degraded: the moment a fault is noticed even when it is not an
emergency (a stuck IMU set aside, a NACK burst ridden through).

A device's 2-bit health code (0 ok, 1 stale, 2 suspect/stuck, 3 missing) is sampled every
node tick; each change is recorded with the node's clock time. The record is the evidence
for "detected, handled by redundancy" in a run summary.
"""

from __future__ import annotations

from typing import Any

#: a flapping device must not grow the record without bound over a long run
MAX_EVENTS = 200


class HealthWatch:
    def __init__(self, devices: dict[str, Any]) -> None:
        self.devices = devices
        self.codes: dict[str, int] = {}
        #: (t_ns, device name, new health code)
        self.events: list[tuple[int, str, int]] = []
        self.dropped = 0

    def update(self, t_ns: int) -> None:
        """Record every health-code change since the last call (a device not probed yet is
        booting, not degraded: it is skipped until its first probe)."""
        for name, drv in self.devices.items():
            if not drv.probed:
                continue
            code = drv.health.code
            if self.codes.get(name, 0) != code:
                self.codes[name] = code
                if len(self.events) < MAX_EVENTS:
                    self.events.append((t_ns, name, code))
                else:
                    self.dropped += 1

    def first_degraded_s(self, device: str, after_ns: int = 0) -> float | None:
        """Time (s) the device first left health 0 at or after ``after_ns``."""
        for t, name, code in self.events:
            if name == device and code != 0 and t >= after_ns:
                return t * 1e-9
        return None

    def summary(self) -> list[list[Any]]:
        """[t_s, device, code] per change, for summary.json."""
        return [[round(t * 1e-9, 4), name, code] for t, name, code in self.events]


class SequenceWatch:
    """Rolling-counter supervision of received frames: a jump in a stream's counter is that
    many frames that never arrived (lost on the bus, or never sent). The jumps are counted
    per stream and the first ``MAX_EVENTS`` are kept with their time: the evidence that a
    lossy bus was noticed even when no timeout fired."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        #: frames missed per stream
        self.missed: dict[str, int] = {}
        #: (t_ns, stream, frames missed)
        self.events: list[tuple[int, str, int]] = []
        self.dropped = 0

    def check(self, stream: str, counter: int, modulus: int, t_ns: int) -> int:
        """Frames missed before this one (0 when it is the next in sequence)."""
        last = self.last.get(stream)
        self.last[stream] = counter
        if last is None:
            return 0
        missed = (counter - last - 1) % modulus
        if missed:
            self.missed[stream] = self.missed.get(stream, 0) + missed
            if len(self.events) < MAX_EVENTS:
                self.events.append((t_ns, stream, missed))
            else:
                self.dropped += 1
        return missed

    def summary(self) -> list[list[Any]]:
        """[t_s, stream, frames missed] per jump, for summary.json."""
        return [[round(t * 1e-9, 4), name, n] for t, name, n in self.events]
