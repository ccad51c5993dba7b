"""Wheel tachometer: one GPIO input with timestamped edges, ``ppr`` pulses per revolution.

Standard pulse-wheel relations (textbook formulas, not from a specific source): f = pulses / time,
rpm = 60 f / PPR, omega = 2 pi f / PPR; the period method (1/T) suits low speed, counting
(N / T_gate) high speed.

Method: period averaging over the pulses of this poll, with the kernel's edge timestamps.
N >= 2 new pulses at t_1..t_N give omega = (N - 1) * (2 pi / PPR) / (t_N - t_1); a single new
pulse gives the period since the previous pulse t_0 (the period method). Many pulses per poll
is counting with an exact gate (no +-1 pulse quantisation). The interval t_0 -> t_1 is left out
when later ones exist because it may straddle a change of speed that they already show.

When a poll brings no pulse the speed cannot be higher than one pitch over the time since the
last pulse: once that time exceeds ``decay_factor`` (2.5) times the last period, a sample with
that upper bound is published (so a decelerating wheel reads down towards zero instead of
holding its last value; 2.5 rather than 1 so that one missed pulse does not produce a false
bound), and after ``standstill_timeout_ns`` without a pulse omega is 0 (published once on
entering standstill, also at start-up when no pulse came within the timeout).
A poll with nothing new returns None: a consumer keeps the latest sample.

Plausibility, both configurable:
- an edge closer than ``min_period_ns`` (one pitch at ``max_omega_radps``) to the previous pulse
  is a glitch and dropped (``glitches``);
- a missing pulse: an interval close to k >= 2 times the previous one, when the speed drop it
  would imply exceeds what ``max_alpha_radps2`` allows in that time, is counted as k - 1 missed
  pulses (``missed_pulses``) and credited as k pitches.

``edge`` selects "rising" (default), "falling" or "both" (twice the resolution, assumes the
wheel's ``duty`` of 0.5, UNVERIFIED for a given wheel). A single channel has no direction: omega
is a magnitude.

What "probe" means: there is nothing to identify. The probe reads the line once (a GPIO that does
not exist raises a typed error from the hal); no pulses at all is a standstill, not an error. A
dead or stuck sensor is indistinguishable from a standstill here; the navigation filter finds it
against the encoder and the IMU. A silent reset has no state to lose (``check_config`` is a no-op).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field

from drivers.base import Driver, DriverParams, Sample


@dataclass(frozen=True, slots=True)
class TachSample(Sample):
    """``t_ns`` is the time of the last pulse used (the poll time for a bound or standstill
    sample).

    ``standstill``: no pulse for ``standstill_timeout_ns``, so the wheel turns slower than
    one pitch per timeout (0.79 rad/s at 8 PPR and 1 s) and omega is reported as 0 (``bound``
    stays True: the speed is below that limit). It holds until the next pulse; the driver
    publishes it once, on entering standstill. The first pulse after a standstill only
    starts a period and publishes nothing: a consumer holding a standstill sample learns of
    it from the next sample (two pulses later) or from ``pulses`` growing on the driver.
    """

    omega_radps: float
    pulses: int  # pulses counted since probe (missed pulses credited)
    window_ns: int  # averaging interval ending at t_ns (0 for bound / standstill samples)
    bound: bool  # True: omega is an upper bound (no pulse since), not a measurement
    standstill: bool

    @property
    def rpm(self) -> float:
        return self.omega_radps * 60.0 / (2 * math.pi)


class Tachometer(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("generic,tachometer",)
    #: 100 Hz: the velocity update rate of the pose filter; with kernel edge timestamps the
    #: poll rate only sets latency, not accuracy
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params: the wheel's pulses and the plausibility limits."""

        #: pulses per revolution
        ppr: int = Field(8, ge=1)
        #: which edges count (``both`` doubles the pulses per revolution)
        edge: Literal["rising", "falling", "both"] = "rising"
        #: faster than this is implausible (rad/s)
        max_omega_radps: float = Field(1000.0, gt=0)
        #: shorter pulse periods are glitches (ns; default: one step at ``max_omega_radps``)
        min_period_ns: int | None = Field(None, ge=0)
        #: a larger change of speed between pulses is implausible (rad/s^2)
        max_alpha_radps2: float = Field(400.0, gt=0)
        #: no pulse for this long means standstill (ns)
        standstill_timeout_ns: int = Field(1_000_000_000, gt=0)
        #: the speed estimate decays once the gap exceeds this many pulse periods
        decay_factor: float = Field(2.5, gt=0)
        #: resolution of the kernel's edge timestamps (ns)
        timestamp_resolution_ns: float = Field(1000.0, gt=0)

    def __init__(self, name: str, handle: Any,
                 params: Tachometer.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Tachometer.Params = self.p
        self.line = handle[0] if isinstance(handle, (list, tuple)) else handle
        self.ppr = p.ppr
        self.edge = p.edge
        per_rev = self.ppr * (2 if self.edge == "both" else 1)
        self.step_rad = 2 * math.pi / per_rev
        self.max_omega = p.max_omega_radps
        self.min_period_ns = (int(self.step_rad / self.max_omega * 1e9)
                              if p.min_period_ns is None else p.min_period_ns)
        self.max_alpha = p.max_alpha_radps2
        self.standstill_timeout_ns = p.standstill_timeout_ns
        self.decay_factor = p.decay_factor
        self.timestamp_resolution_ns = p.timestamp_resolution_ns
        self.pulses = 0
        self.glitches = 0
        self.missed_pulses = 0
        self._last_pulse_ns: int | None = None
        self._last_period_ns: int | None = None
        self._omega = 0.0
        self._moving = False
        self._zero_reported = False
        self._first_poll_ns: int | None = None

    def _probe(self) -> None:
        self.line.get()

    def _configure(self) -> None:
        self.line.read_edge_events()  # edges from before the driver started mean nothing
        self._last_pulse_ns = None
        self._last_period_ns = None
        self._omega = 0.0
        self._moving = False
        self._zero_reported = False
        self._first_poll_ns = None

    def _counts(self, rising: bool) -> bool:
        return self.edge == "both" or (rising == (self.edge == "rising"))

    def _collect(self, t_ns: int) -> TachSample | None:
        if self._first_poll_ns is None:
            self._first_poll_ns = t_ns
        intervals: list[tuple[int, int, int]] = []  # (start, end, pitches)
        for ev in self.line.read_edge_events():
            if not self._counts(ev.rising):
                continue
            t = ev.t_ns
            prev = self._last_pulse_ns
            if prev is not None and t - prev < self.min_period_ns:
                self.glitches += 1
                continue
            self._last_pulse_ns = t
            if prev is None or t - prev > self.standstill_timeout_ns:
                # first pulse after a standstill: it starts a period, it does not end one
                self._last_period_ns = None
                self.pulses += 1
                continue
            k = self._pitches(t - prev)
            self.pulses += k
            self._last_period_ns = (t - prev) // k
            intervals.append((prev, t, k))
        if intervals:
            # with two or more intervals, drop the one that began before this poll's window:
            # it may straddle a change of speed the later ones already show
            use = intervals[1:] if len(intervals) >= 2 else intervals
            t0, t1 = use[0][0], use[-1][1]
            steps = sum(k for _, _, k in use)
            self._omega = steps * self.step_rad / ((t1 - t0) * 1e-9)
            self._moving, self._zero_reported = True, False
            return TachSample(t_ns=t1, omega_radps=self._omega, pulses=self.pulses,
                              window_ns=t1 - t0, bound=False, standstill=False)
        return self._no_pulse_sample(t_ns)

    def _pitches(self, interval_ns: int) -> int:
        """Pitches in an interval: 1, or k when k - 1 pulses were evidently missed."""
        prev = self._last_period_ns
        if prev is None or prev <= 0:
            return 1
        ratio = interval_ns / prev
        k = round(ratio)
        if k < 2 or abs(ratio - k) > 0.25:
            return 1
        omega_prev = self.step_rad / (prev * 1e-9)
        omega_if_one = self.step_rad / (interval_ns * 1e-9)
        if omega_prev - omega_if_one > self.max_alpha * interval_ns * 1e-9:
            self.missed_pulses += k - 1
            return k
        return 1

    def _no_pulse_sample(self, t_ns: int) -> TachSample | None:
        ref = self._last_pulse_ns if self._last_pulse_ns is not None else self._first_poll_ns
        assert ref is not None
        since = t_ns - ref
        if since > self.standstill_timeout_ns:
            if self._zero_reported:
                return None
            self._moving, self._zero_reported = False, True
            self._omega = 0.0
            return TachSample(t_ns=t_ns, omega_radps=0.0, pulses=self.pulses, window_ns=0,
                              bound=True, standstill=True)
        period = self._last_period_ns
        if not self._moving or period is None or since <= self.decay_factor * period:
            return None
        bound = self.step_rad / (since * 1e-9)
        if bound >= self._omega:
            return None
        self._omega = bound
        return TachSample(t_ns=t_ns, omega_radps=bound, pulses=self.pulses, window_ns=0,
                          bound=True, standstill=False)

    def resolution(self, quantity: str) -> float:
        if quantity == "omega_radps":
            # one timestamp step over one pitch, at the highest speed configured
            return self.max_omega ** 2 * self.timestamp_resolution_ns * 1e-9 / self.step_rad
        raise KeyError(quantity)
