"""sd_notify against a real AF_UNIX datagram socket: READY, STATUS, WATCHDOG pings that come
from scheduler ticks, and a stopped loop that a deadline-keeping consumer flags."""

from __future__ import annotations

import itertools
import logging
import os

import pytest

from bus.dictionary import MessageDictionary
from firmware.runtime.node import Node, NodeContext, Task
from firmware.runtime.scheduler import Scheduler
from hal.linux.clock import MonotonicClock
from hal.linux.watchdog import NotifyListener, SystemdNotifier

_n = itertools.count()


class FakeTime:
    def __init__(self) -> None:
        self.t = 50_000_000_000

    def now(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += int(round(s * 1e9))


class Idle(Node):
    tick_hz = 100

    def rate_table(self) -> list[Task]:
        return [Task("noop", 100, 100, lambda t: None)]


@pytest.fixture
def ft() -> FakeTime:
    return FakeTime()


@pytest.fixture
def listener(tmp_path, ft):
    ls = NotifyListener(str(tmp_path / f"n{next(_n)}.sock"), watchdog_usec=200_000,
                        now_ns=ft.now)
    yield ls
    ls.close()


def loop(ft: FakeTime) -> tuple[Scheduler, MonotonicClock]:
    clock = MonotonicClock(now_ns=ft.now, sleep=ft.sleep)
    node = Idle(NodeContext(name="idle", clock=clock, can_bus=None,
                            dictionary=MessageDictionary(), log=logging.getLogger("t")))
    node.setup()
    return Scheduler(clock, [node]), clock


def test_disabled_without_notify_socket() -> None:
    n = SystemdNotifier(env={})
    assert not n.enabled and n.watchdog_usec is None
    assert n.ready("x") is False and n.ping() is False
    n.on_tick(0)
    assert n.sent == 0


def test_ready_status_and_pings_from_ticks(listener, ft) -> None:
    sched, clock = loop(ft)
    n = SystemdNotifier(env=listener.env, status_fn=lambda: "ticks ok",
                        status_interval_ns=500_000_000)
    assert n.enabled and n.watchdog_usec == 200_000 and n.ping_interval_ns == 100_000_000
    sched.on_tick.append(n.on_tick)
    sched.on_tick.append(lambda t: listener.poll())  # systemd reads as datagrams come
    n.ready("running idle", t_ns=clock.now_ns())
    sched.run_until(sched.t0_ns + 1_000_000_000)
    listener.poll()
    assert listener.ready
    assert listener.messages[0].fields == {"READY": "1", "STATUS": "running idle"}
    pings = n.pings
    assert pings == 10  # every 100 ms of loop time over 1 s
    statuses = [m.fields["STATUS"] for m in listener.messages if "STATUS" in m.fields][1:]
    assert statuses == ["ticks ok"]  # at +0.5 s; +1.0 s is the end of the run


def test_pings_stop_with_the_loop_and_the_deadline_is_flagged(listener, ft) -> None:
    sched, clock = loop(ft)
    n = SystemdNotifier(env=listener.env)
    sched.on_tick.append(n.on_tick)
    n.ready(t_ns=clock.now_ns())

    gaps = []
    last = [None]

    def consumer(t_ns: int) -> None:  # systemd's side, polled as time goes by
        for m in listener.poll():
            if m.fields.get("WATCHDOG") == "1":
                if last[0] is not None:
                    gaps.append(m.t_ns - last[0])
                last[0] = m.t_ns
        assert not listener.watchdog_expired()

    sched.on_tick.append(consumer)
    sched.run_until(sched.t0_ns + 2_000_000_000)
    assert gaps and max(gaps) <= 200_000_000 / 2 + 10_000_000
    # the loop stops (a hang, or a crash): time goes on, no ping arrives
    before = len(listener.pings())
    last_ping = listener.pings()[-1]
    ft.t = last_ping + 150_000_000
    assert listener.poll() == [] and not listener.watchdog_expired()
    ft.t = last_ping + 250_000_000  # past WATCHDOG_USEC (200 ms) since the last ping
    assert listener.poll() == []
    assert len(listener.pings()) == before
    assert listener.watchdog_expired()  # systemd would kill and restart the service now


def test_abstract_namespace_socket(ft) -> None:
    name = f"@pod-notify-test-{os.getpid()}-{next(_n)}"
    ls = NotifyListener(name, now_ns=ft.now)
    try:
        n = SystemdNotifier(env={"NOTIFY_SOCKET": name})
        assert n.ready("abstract") and n.stopping()
        got = ls.poll()
        assert [m.fields for m in got] == [{"READY": "1", "STATUS": "abstract"},
                                           {"STOPPING": "1"}]
    finally:
        ls.close()


def test_watchdog_for_another_pid_is_ignored(listener) -> None:
    env = dict(listener.env, WATCHDOG_PID=str(os.getpid() + 1))
    n = SystemdNotifier(env=env)
    assert n.enabled and n.watchdog_usec is None
    n.ready(t_ns=0)
    n.on_tick(10**9)
    assert n.pings == 0


def test_send_errors_never_raise_or_block(tmp_path, ft) -> None:
    n = SystemdNotifier(env={"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert n.ready() is False and n.send_errors == 1
    ls = NotifyListener(str(tmp_path / "full.sock"), now_ns=ft.now)  # nobody reads it
    try:
        n = SystemdNotifier(env=ls.env)
        results = [n.status(f"line {i}") for i in range(200)]
        assert results[0] and not all(results) and n.send_errors > 0
    finally:
        ls.close()
