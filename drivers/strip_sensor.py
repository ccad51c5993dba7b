"""Two retro-reflective strip sensors (Pepperl+Fuchs ML100-54/102/115) voting on strip events.

Facts: none from a source; **everything about the part is UNVERIFIED** (no Pepperl+Fuchs data
sheet found): output stage, light-on/dark-on, about 1 kHz switching (0.5 ms response, typical
of ML100-class parts, from memory). Treated as a digital input with kernel edge timestamps;
all timing is in params.

One driver instance owns both sensors: ``handle`` is a list of two GPIO lines, sensor A first
(A is the one further forward, B sits ``sensor_spacing_m`` behind it).

Per sensor:
- ``polarity``: "light_on" (the output is active, high, while the sensor sees its light coming
  back from the reflective strip) or "dark_on" (inverted).
- Debounce: an active pulse counts as the sensor seeing a strip once it has lasted
  ``min_pulse_ns`` (confirmed at the trailing edge, or at a poll while still active); shorter
  pulses are glitches (``glitches``). The strip dwell width/speed must exceed this and about
  2 x the response time (a generic rule, UNVERIFIED): 0.1 m at 100 m/s is 1 ms.

Voting (the rule):
1. A confirmed pulse of one sensor pairs with a confirmed pulse of the other whose leading edge
   lies within ``coincidence_window_ns`` (default 100 ms: the spacing at 0.5 m/s). The pair is
   ONE strip event: ``sensors = 0b11``, ``t_ns`` = the first leading edge minus
   ``response_time_ns``, ``speed_mps`` = spacing / (t_B - t_A) (positive when A saw it first, i.e.
   moving forward). Pairing clears both sensors' miss streaks and any "dead" verdict.
2. A pulse left unpaired once the window (plus ``min_pulse_ns``) has passed is a lone hit. It
   adds one to the OTHER sensor's miss streak; at ``dead_after`` (2) the other sensor is declared
   dead. A lone hit is emitted as a degraded event (``sensors`` = its own bit, ``speed_mps`` NaN)
   only when the other sensor is dead -- including the hit that just declared it dead. While
   both are believed alive a lone pulse is not a strip (it may be a spurious pulse) and is only
   counted (``lone_hits``). A sensor declared dead cannot vote alone: its lone hits are counted
   and ignored until it pairs again.
So with one sensor gone, the first strip it misses is lost, the second and later ones are
emitted degraded; two spurious pulses in a row on one sensor can, likewise, declare the other
dead -- the pose filter gates strip events by expected position anyway.

``poll`` returns the latest event of this poll (or None); ``new_events`` holds every event of the
poll, oldest first (at realistic speeds strips are 30 m apart, so there is at most one).
``strip_count`` counts events.

What "probe" means: there is nothing to identify; the probe checks that there are two readable
lines and reads their levels. No activity is not an error (the pod may stand still, possibly on a
strip). ``health.stuck`` is set while a sensor declared dead holds its active level (output stuck
on); a sensor stuck inactive is a dead sensor. Both sensors stuck is indistinguishable from a
standstill. A silent reset has no state to lose (``check_config`` is a no-op).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field

from drivers.base import Driver, DriverError, DriverParams, Sample

SENSOR_NAMES = ("A", "B")


@dataclass(frozen=True, slots=True)
class StripEvent(Sample):
    """One strip; ``t_ns`` is when the first sensor reached it (response time removed)."""

    count: int  # strip_count after this event
    sensors: int  # bit 0: sensor A saw it, bit 1: sensor B saw it
    speed_mps: float  # from the two sensors' time difference; NaN for a one-sensor event

    @property
    def degraded(self) -> bool:
        return self.sensors != 0b11


class StripSensorPair(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("pepperl,ml100",)
    #: 100 Hz: edges carry kernel timestamps, so the poll rate sets only the event latency
    #: (<= 10 ms + min_pulse); strips come every 0.2 s at the fastest
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params: the output polarity and the timing of the two sensors."""

        #: ``light_on``: the output is active while the sensor sees the strip's reflection
        polarity: Literal["light_on", "dark_on"] = "light_on"
        #: shorter pulses are glitches (ns)
        min_pulse_ns: int = Field(200_000, ge=0)
        #: the two sensors' hits of one strip lie within this (ns)
        coincidence_window_ns: int = Field(100_000_000, gt=0)
        #: distance between sensor A and sensor B along the track (m)
        sensor_spacing_m: float = Field(0.05, gt=0)
        #: the sensor's response time, taken off the edge stamps (ns)
        response_time_ns: int = Field(500_000, ge=0)
        #: strips one sensor misses in a row before it is reported dead
        dead_after: int = Field(2, ge=1)
        #: resolution of the kernel's edge timestamps (ns)
        timestamp_resolution_ns: float = Field(1000.0, gt=0)
        #: a speed above this from the two stamps is implausible (m/s)
        max_speed_mps: float = Field(100.0, gt=0)

    def __init__(self, name: str, handle: Any,
                 params: StripSensorPair.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: StripSensorPair.Params = self.p
        self.polarity = p.polarity
        self.dark_on = self.polarity == "dark_on"
        self.min_pulse_ns = p.min_pulse_ns
        self.window_ns = p.coincidence_window_ns
        self.spacing_m = p.sensor_spacing_m
        self.response_time_ns = p.response_time_ns
        self.dead_after = p.dead_after
        self.timestamp_resolution_ns = p.timestamp_resolution_ns
        self.max_speed_mps = p.max_speed_mps
        self.lines: list[Any] = []
        self.strip_count = 0
        self.new_events: tuple[StripEvent, ...] = ()
        self.glitches = [0, 0]
        self.pulses = [0, 0]
        self.lone_hits = [0, 0]
        self.miss_streak = [0, 0]
        self.sensor_dead = [False, False]
        self.edge_anomalies = 0
        self._reset_state()

    def _reset_state(self) -> None:
        self._active = [False, False]
        self._lead: list[int | None] = [None, None]
        self._confirmed = [False, False]
        self._pending: list[list[int]] = [[], []]

    @property
    def degraded(self) -> bool:
        return any(self.sensor_dead)

    # bring-up -------------------------------------------------------------------------------
    def _probe(self) -> None:
        lines = list(self.handle) if isinstance(self.handle, (list, tuple)) else []
        if len(lines) != 2:
            raise DriverError(f"{self.name}: needs two GPIO lines (sensor A, sensor B)")
        for line in lines:
            line.get()  # a missing line raises a hal error here
        self.lines = lines

    def _configure(self) -> None:
        self._reset_state()
        for i, line in enumerate(self.lines):
            line.read_edge_events()  # edges from before start-up are not strips we can vote on
            self._active[i] = bool(line.get()) != self.dark_on
            # a sensor already on a strip at start-up: its leading edge is unknown, not counted

    # polling ----------------------------------------------------------------------------------
    def _collect(self, t_ns: int) -> StripEvent | None:
        events: list[StripEvent] = []
        edges = sorted((ev.t_ns, i, ev.rising)
                       for i, line in enumerate(self.lines) for ev in line.read_edge_events())
        for t, i, rising in edges:
            self._edge(i, t, rising != self.dark_on, events)
        for i in (0, 1):
            lead = self._lead[i]
            if (self._active[i] and lead is not None and not self._confirmed[i]
                    and t_ns - lead >= self.min_pulse_ns):
                self._confirmed[i] = True
                self._hit(i, lead, events)
        self._expire(t_ns, events)
        self.health.stuck = any(self.sensor_dead[i] and self._active[i] for i in (0, 1))
        events.sort(key=lambda e: e.t_ns)
        self.new_events = tuple(events)
        return events[-1] if events else None

    def _edge(self, i: int, t: int, active: bool, events: list[StripEvent]) -> None:
        if active == self._active[i]:
            self.edge_anomalies += 1  # a lost edge (kernel event overflow): resync on this one
            if not active:
                return
        self._active[i] = active
        if active:
            self._lead[i], self._confirmed[i] = t, False
            return
        lead = self._lead[i]
        self._lead[i] = None
        if lead is None or self._confirmed[i]:
            return
        if t - lead >= self.min_pulse_ns:
            self._hit(i, lead, events)
        else:
            self.glitches[i] += 1

    def _hit(self, i: int, t_lead: int, events: list[StripEvent]) -> None:
        self.pulses[i] += 1
        j = 1 - i
        for tj in self._pending[j]:
            if abs(tj - t_lead) <= self.window_ns:
                self._pending[j].remove(tj)
                t_a, t_b = (t_lead, tj) if i == 0 else (tj, t_lead)
                dt = t_b - t_a
                speed = self.spacing_m / (dt * 1e-9) if dt != 0 and self.spacing_m > 0 else math.nan
                self.miss_streak = [0, 0]
                self.sensor_dead = [False, False]
                self._emit(min(t_a, t_b), 0b11, speed, events)
                return
        self._pending[i].append(t_lead)

    def _expire(self, t_ns: int, events: list[StripEvent]) -> None:
        horizon = self.window_ns + self.min_pulse_ns
        for i in (0, 1):
            keep = []
            for t in self._pending[i]:
                if t_ns - t <= horizon:
                    keep.append(t)
                    continue
                self.lone_hits[i] += 1
                j = 1 - i
                if self.sensor_dead[i]:
                    continue  # a sensor declared dead does not vote alone
                self.miss_streak[j] += 1
                if self.miss_streak[j] >= self.dead_after and not self.sensor_dead[j]:
                    self.sensor_dead[j] = True
                    self.health.last_error = (
                        f"sensor {SENSOR_NAMES[j]} declared dead: {self.miss_streak[j]} strips "
                        f"seen by {SENSOR_NAMES[i]} alone")
                if self.sensor_dead[j]:
                    self._emit(t, 1 << i, math.nan, events)
            self._pending[i] = keep

    def _emit(self, t_first: int, sensors: int, speed: float, events: list[StripEvent]) -> None:
        self.strip_count += 1
        events.append(StripEvent(t_ns=t_first - self.response_time_ns, count=self.strip_count,
                                 sensors=sensors, speed_mps=speed))

    def resolution(self, quantity: str) -> float:
        if quantity == "speed_mps":
            # one timestamp step on the A->B time difference, at the highest speed configured
            if self.spacing_m <= 0:
                return math.inf
            return self.max_speed_mps ** 2 * self.timestamp_resolution_ns * 1e-9 / self.spacing_m
        raise KeyError(quantity)
