"""The one clock every wait goes through."""

from typing import Protocol


class Clock(Protocol):
    """Monotonic time in integer nanoseconds.

    ``sleep_until`` takes an absolute deadline (never a period): on Linux it sleeps on
    CLOCK_MONOTONIC and counts overruns; in simulation it advances the whole world to
    ``t_ns`` (lockstep) and returns at once.
    """

    def now_ns(self) -> int: ...

    def sleep_until(self, t_ns: int) -> None: ...
