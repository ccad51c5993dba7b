"""The measure/collect cycle of ``Driver`` and the ``Sample`` base, on a tiny fake driver
(no bus): measure, wait, collect at the ready time; a busy device collected again; an error
mid-cycle back to measure; a free-running device; the health code in samples; the ready
timeout."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import pytest

from drivers.base import Driver, DriverError, Sample
from hal.errors import NackError

MS = 1_000_000
CONVERSION_NS = 5 * MS


@dataclass(frozen=True, slots=True)
class FakeSample(Sample):
    reading: int


class FakeDriver(Driver):
    """Triggered conversions of ``CONVERSION_NS``; the test scripts what each step does."""

    def __init__(self) -> None:
        super().__init__("fake", None)
        self.calls: list[tuple[str, int]] = []
        self.busy_polls = 0  # collects that find the device still busy
        self.fail_collect = False
        self.config_good = True
        self.stuck = False

    def _probe(self) -> None:
        pass

    def _configure(self) -> None:
        self.calls.append(("configure", -1))

    def _config_ok(self) -> bool:
        return self.config_good

    def _measure(self, t_ns: int) -> int | None:
        self.calls.append(("measure", t_ns))
        return t_ns + CONVERSION_NS

    def _collect(self, t_ns: int) -> FakeSample | None:
        self.calls.append(("collect", t_ns))
        if self.fail_collect:
            raise NackError("fake: no ACK")
        if self.busy_polls:
            self.busy_polls -= 1
            return None
        self.health.stuck = self.stuck
        stamp = self.ready_ns
        assert stamp is not None
        return FakeSample(stamp, reading=len(self.calls))


def probed(cls: type[FakeDriver] = FakeDriver) -> FakeDriver:
    drv = cls()
    drv.probe()
    drv.calls.clear()
    return drv


def test_measure_then_wait_then_collect_at_the_ready_time() -> None:
    drv = probed()
    assert drv.poll(0) is None
    assert drv.calls == [("measure", 0)] and drv.ready_ns == CONVERSION_NS
    assert drv.poll(CONVERSION_NS - 1) is None  # not ready: the bus is not touched
    assert drv.calls == [("measure", 0)]
    s = drv.poll(CONVERSION_NS)
    assert isinstance(s, FakeSample) and s.t_ns == CONVERSION_NS
    assert drv.calls[-1] == ("collect", CONVERSION_NS) and drv.latest is s
    assert drv.ready_ns is None
    # after a sample the next poll starts the next conversion (PX4: measure again)
    assert drv.poll(CONVERSION_NS + MS) is None
    assert drv.calls[-1] == ("measure", CONVERSION_NS + MS)


def test_a_busy_device_is_collected_again_without_a_new_measure() -> None:
    drv = probed()
    drv.busy_polls = 2
    drv.poll(0)
    assert drv.poll(CONVERSION_NS) is None and drv.poll(CONVERSION_NS + MS) is None
    s = drv.poll(CONVERSION_NS + 2 * MS)
    assert s is not None and s.t_ns == CONVERSION_NS  # stamped with the conversion's time
    assert [c for c, _ in drv.calls] == ["measure", "collect", "collect", "collect"]


def test_an_error_mid_cycle_goes_back_to_measure() -> None:
    drv = probed()
    drv.poll(0)
    drv.fail_collect = True
    assert drv.poll(CONVERSION_NS) is None
    assert drv.health.errors == 1 and drv.health.consecutive_errors == 1
    assert "NackError" in (drv.health.last_error or "")
    drv.fail_collect = False
    assert drv.poll(CONVERSION_NS + MS) is None  # the conversion is lost: trigger again
    assert drv.calls[-1] == ("measure", CONVERSION_NS + MS)
    assert drv.poll(2 * CONVERSION_NS + MS) is not None
    assert drv.health.consecutive_errors == 0


class RetryingDriver(FakeDriver):
    """A chip that still holds its result after a failed read (LM75A, BQ769x0)."""

    def _on_error(self, t_ns: int) -> None:
        pass


def test_on_error_can_keep_the_conversion_for_a_retry() -> None:
    drv = probed(RetryingDriver)
    drv.poll(0)
    drv.fail_collect = True
    drv.poll(CONVERSION_NS)
    drv.fail_collect = False
    s = drv.poll(CONVERSION_NS + MS)  # collected again at once, no new measure
    assert s is not None and s.t_ns == CONVERSION_NS
    assert [c for c, _ in drv.calls] == ["measure", "collect", "collect"]


class FreeRunningDriver(FakeDriver):
    """Converts on its own every ``CONVERSION_NS``: measured once, then collected."""

    def _next_ready(self, t_ns: int) -> int:
        return t_ns + CONVERSION_NS


def test_a_free_running_device_is_measured_once_then_collected_on_its_period() -> None:
    drv = probed(FreeRunningDriver)
    drv.poll(0)
    assert drv.poll(CONVERSION_NS) is not None
    assert drv.ready_ns == 2 * CONVERSION_NS
    assert drv.poll(2 * CONVERSION_NS - 1) is None
    assert drv.poll(2 * CONVERSION_NS) is not None
    assert [c for c, _ in drv.calls] == ["measure", "collect", "collect"]


def test_a_reconfigured_chip_starts_a_new_cycle() -> None:
    drv = probed()
    drv.poll(0)  # conversion in flight
    drv.config_good = False  # the chip reset silently
    assert drv.check_config(MS) and drv.health.resets == 1
    assert drv.ready_ns is None
    drv.poll(2 * MS)
    assert drv.calls[-1] == ("measure", 2 * MS)


def test_samples_carry_the_health_code_they_were_taken_with() -> None:
    drv = probed()
    drv.poll(0)
    ok = drv.poll(CONVERSION_NS)
    assert ok is not None and ok.health == 0
    drv.stuck = True
    drv.poll(CONVERSION_NS + MS)
    stuck = drv.poll(2 * CONVERSION_NS + MS)
    assert stuck is not None and stuck.health == 2 == drv.health.code
    assert ok.health == 0  # an earlier sample keeps its own code
    with pytest.raises(FrozenInstanceError):
        stuck.health = 0  # type: ignore[misc]
    # health is keyword-only: the subclass keeps its positional fields
    assert FakeSample(7, 3) == FakeSample(t_ns=7, reading=3, health=0)


def test_sample_value_reads_a_named_quantity() -> None:
    assert FakeSample(1, 42).quantity_value("reading") == 42
    with pytest.raises(AttributeError):
        FakeSample(1, 42).quantity_value("nothing")


class TimeoutDriver(FakeDriver):
    """Never ready; reports a timeout through the base's ready-timeout clock."""

    TIMEOUT_NS = 20 * MS

    def _measure(self, t_ns: int) -> None:
        return None  # a continuously converting chip: poll its status every time

    def _collect(self, t_ns: int) -> None:
        if self._ready_timed_out(t_ns, self.TIMEOUT_NS):
            raise DriverError("fake: no conversion")
        return None


def test_the_ready_timeout_fires_once_per_timeout() -> None:
    drv = probed(TimeoutDriver)
    errors = []
    for t in range(0, 61 * MS, 5 * MS):
        drv.poll(t)
        errors.append(drv.health.errors)
    # the wait starts at the first poll (0): over 20 ms at 25 ms, then again at 50 ms
    assert errors.index(1) == 5 and errors.index(2) == 10 and errors[-1] == 2


@pytest.mark.parametrize("probe_ok", [True, False])
def test_a_probe_at_t_makes_the_next_recheck_due_one_period_later(probe_ok: bool) -> None:
    d = FakeDriver()
    if not probe_ok:
        def refuse() -> None:
            raise NackError("fake: no ACK")

        d._probe = refuse  # type: ignore[method-assign]
    t0 = 7 * MS
    assert d.try_probe(t0) is probe_ok
    assert not d.recheck_due(t0 + d.recheck_period_ns - 1)
    assert d.recheck_due(t0 + d.recheck_period_ns)
    # without a time (a test probing by hand) the re-check is due at once, as before
    d2 = FakeDriver()
    assert d2.try_probe() and d2.recheck_due(0)
