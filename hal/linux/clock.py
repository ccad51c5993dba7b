"""The board clock: CLOCK_MONOTONIC, absolute deadlines, overruns counted.

This is the only place in the project that sleeps on the wall clock. Python has no
``clock_nanosleep(TIMER_ABSTIME)``, so ``sleep_until`` recomputes the time left to the
absolute deadline before every ``time.sleep`` and loops until it is reached: an early
wake-up (a signal) sleeps again for the rest, and lateness never accumulates from tick to
tick as it would with ``sleep(period)``.

An *overrun* is a call whose deadline had already passed, by more than
``overrun_tolerance_ns`` (default 1 ms, a tenth of the 100 Hz tick; 0 counts every late
call): the loop is late. Without a tolerance the first tick would always count, since the
scheduler takes its start time from the clock just before it asks to sleep until it.
``max_overrun_ns`` is the worst lateness seen on entry (tolerated or not), ``max_late_ns``
the worst wake-up lateness (time after the deadline when ``sleep_until`` returned).

``time.monotonic_ns`` is CLOCK_MONOTONIC on Linux, the clock the kernel also stamps GPIO
edge events with (gpiod's default event clock), so edge times and loop times compare.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class MonotonicClock:
    """``hal.Clock`` on CLOCK_MONOTONIC; ``now_ns`` and ``sleep`` are injectable (tests)."""

    def __init__(self, now_ns: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep,
                 overrun_tolerance_ns: int = 1_000_000) -> None:
        self._now = now_ns
        self._sleep = sleep
        self.overrun_tolerance_ns = int(overrun_tolerance_ns)
        self.overruns = 0
        self.sleeps = 0
        self.max_overrun_ns = 0
        self.max_late_ns = 0

    def now_ns(self) -> int:
        return self._now()

    def sleep_until(self, t_ns: int) -> None:
        now = self._now()
        if now > t_ns:
            if now - t_ns > self.overrun_tolerance_ns:
                self.overruns += 1
            self.max_overrun_ns = max(self.max_overrun_ns, now - t_ns)
            return
        while now < t_ns:
            self.sleeps += 1
            self._sleep((t_ns - now) / 1e9)
            now = self._now()
        self.max_late_ns = max(self.max_late_ns, now - t_ns)

    def as_summary(self) -> dict[str, float | int]:
        return {"overruns": self.overruns, "max_overrun_us": round(self.max_overrun_ns / 1e3, 1),
                "max_wake_late_us": round(self.max_late_ns / 1e3, 1)}
