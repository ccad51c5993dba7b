"""MonotonicClock: absolute deadlines (never a period), early wake-ups, overruns."""

from __future__ import annotations

from hal.linux.clock import MonotonicClock


class FakeTime:
    """A time source; ``sleep`` advances it, optionally waking early or late."""

    def __init__(self, t: int = 10_000_000_000, wake_error_ns: list[int] | None = None) -> None:
        self.t = t
        self.sleeps: list[float] = []
        self.wake_error_ns = list(wake_error_ns or [])

    def now(self) -> int:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        err = self.wake_error_ns.pop(0) if self.wake_error_ns else 0
        self.t += int(round(seconds * 1e9)) + err


def test_sleeps_to_the_absolute_deadline() -> None:
    ft = FakeTime()
    c = MonotonicClock(now_ns=ft.now, sleep=ft.sleep)
    assert c.now_ns() == 10_000_000_000
    c.sleep_until(10_010_000_000)
    assert ft.t == 10_010_000_000 and ft.sleeps == [0.01]
    assert c.overruns == 0


def test_early_wake_sleeps_again_for_the_rest() -> None:
    ft = FakeTime(wake_error_ns=[-4_000_000, -1_000_000])  # a signal cut two sleeps short
    c = MonotonicClock(now_ns=ft.now, sleep=ft.sleep)
    c.sleep_until(ft.t + 10_000_000)
    assert ft.t == 10_010_000_000
    assert ft.sleeps == [0.01, 0.004, 0.001]


def test_lateness_does_not_accumulate_over_ticks() -> None:
    # every wake-up is 0.3 ms late; with absolute deadlines tick k still starts at k*10 ms
    ft = FakeTime(wake_error_ns=[300_000] * 100)
    c = MonotonicClock(now_ns=ft.now, sleep=ft.sleep)
    t0 = ft.t
    for k in range(1, 101):
        c.sleep_until(t0 + k * 10_000_000)
        assert ft.t - (t0 + k * 10_000_000) == 300_000
    assert c.overruns == 0 and c.max_late_ns == 300_000
    assert all(abs(s - 0.0097) < 1e-9 for s in ft.sleeps[1:])  # remaining, not the period


def test_past_deadlines_are_overruns_and_do_not_sleep() -> None:
    ft = FakeTime()
    c = MonotonicClock(now_ns=ft.now, sleep=ft.sleep)
    c.sleep_until(ft.t - 2_000_000)
    c.sleep_until(ft.t - 5_000_000)
    c.sleep_until(ft.t)  # exactly now: on time
    c.sleep_until(ft.t - 300_000)  # late within the 1 ms tolerance: not an overrun
    assert c.overruns == 2 and c.max_overrun_ns == 5_000_000 and ft.sleeps == []
    assert c.as_summary()["overruns"] == 2
    strict = MonotonicClock(now_ns=ft.now, sleep=ft.sleep, overrun_tolerance_ns=0)
    strict.sleep_until(ft.t - 1)  # any past deadline counts
    assert strict.overruns == 1


def test_default_time_source_is_the_real_monotonic_clock() -> None:
    import time

    c = MonotonicClock()
    a = time.monotonic_ns()
    b = c.now_ns()
    assert 0 <= b - a < 1_000_000_000
    c.sleep_until(c.now_ns() + 1_000_000)
    assert c.now_ns() - b >= 1_000_000
