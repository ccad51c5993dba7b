"""The one loop: fixed order per tick, task rates, stats, containment of a crashing node."""

from __future__ import annotations

import pytest

from bus.dictionary import MessageDictionary
from firmware.runtime.node import Node, NodeContext, Task
from firmware.runtime.scheduler import RateTableError, Scheduler


class FakeClock:
    def __init__(self) -> None:
        self.t = 0
        self.sleeps: list[int] = []

    def now_ns(self) -> int:
        return self.t

    def sleep_until(self, t_ns: int) -> None:
        self.sleeps.append(t_ns)
        self.t = max(self.t, t_ns)


class Recorder(Node):
    tick_hz = 100

    def __init__(self, ctx, trace, rates=(100, 50, 10), boom_at=None) -> None:
        super().__init__(ctx)
        self.trace = trace
        self.rates = rates
        self.boom_at = boom_at

    def rate_table(self):
        def mk(tag):
            def fn(t):
                if self.boom_at is not None and t >= self.boom_at:
                    raise RuntimeError("boom")
                self.trace.append((t, self.name, tag))
            return fn
        r_logic, r_poll, r_tx = self.rates
        return [Task("logic", r_logic, 100, mk("logic"), "logic"),
                Task("tx", r_tx, 100, mk("tx"), "tx"),
                Task("poll", r_poll, 100, mk("poll"), "poll")]


def _node(name, clock, trace, **kw):
    n = Recorder(NodeContext(name=name, clock=clock, can_bus=None,
                             dictionary=MessageDictionary()), trace, **kw)
    n.setup()
    return n


def test_fixed_order_and_rates() -> None:
    clock, trace = FakeClock(), []
    a, b = _node("a", clock, trace), _node("b", clock, trace)
    Scheduler(clock, [a, b], cost_ns=lambda: 0).run_until(100_000_000)
    first_tick = [e for e in trace if e[0] == 0]
    assert first_tick == [(0, "a", "poll"), (0, "a", "logic"), (0, "a", "tx"),
                          (0, "b", "poll"), (0, "b", "logic"), (0, "b", "tx")]
    assert sum(1 for e in trace if e[1] == "a" and e[2] == "logic") == 10
    assert sum(1 for e in trace if e[1] == "a" and e[2] == "poll") == 5
    assert sum(1 for e in trace if e[1] == "a" and e[2] == "tx") == 1
    assert a.stats.ticks == 10
    assert clock.sleeps[:3] == [0, 10_000_000, 20_000_000]  # absolute deadlines


def test_rate_that_does_not_divide_the_tick_is_refused() -> None:
    clock, trace = FakeClock(), []
    with pytest.raises(RateTableError):
        Scheduler(clock, [_node("a", clock, trace, rates=(100, 30, 10))])


def test_costs_are_measured_by_the_injected_meter() -> None:
    clock, trace = FakeClock(), []
    a = _node("a", clock, trace)
    ticks = iter(range(0, 10**9, 1000))
    Scheduler(clock, [a], cost_ns=lambda: next(ticks)).run_until(50_000_000)
    assert a.stats.tasks["logic"].runs == 5
    assert a.stats.percentile_us(50) > 0


def test_overrun_counted_when_the_clock_is_late() -> None:
    class LateClock(FakeClock):
        def sleep_until(self, t_ns):
            super().sleep_until(t_ns)
            self.t += 25_000_000  # every tick ends 25 ms late

    clock, trace = LateClock(), []
    a = _node("a", clock, trace)
    Scheduler(clock, [a]).run_until(200_000_000)
    assert a.stats.overruns > 0


def test_a_crashing_node_does_not_take_the_others_down() -> None:
    clock, trace = FakeClock(), []
    a = _node("a", clock, trace, boom_at=30_000_000)
    b = _node("b", clock, trace)
    Scheduler(clock, [a, b]).run_until(100_000_000)
    assert a.crashed and "boom" in a.crashed
    assert sum(1 for e in trace if e[1] == "b" and e[2] == "logic") == 10


def test_topics_blackboard() -> None:
    from firmware.runtime.topics import Topics

    t = Topics()
    t.publish("x", 1.5, 10)
    assert t.get("x") == 1.5 and t.stamp("x") == 10 and t.age_ns("x", 25) == 15
    assert t.get("y", "none") == "none"
