"""The node base class: typed config, the rate table from ``DEVICES``/``TASKS`` and the board's
poll rates, the set-up every node shares, and the one rule for a device's health field."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
from pydantic import Field, ValidationError

from bus.dictionary import MessageDictionary
from drivers.base import Health
from firmware.runtime.node import Node, NodeConfig, NodeContext
from tests.runtime.test_scheduler import FakeClock


class FakeDriver:
    """What the node base uses of a driver: health, probe state, re-check and poll."""

    startup_ns = 0

    def __init__(self, probe_ok: bool = True) -> None:
        self.health = Health()
        self.probed = False
        self.probe_ok = probe_ok
        self.probes = 0
        self.rechecks: list[int] = []
        self.recheck_asked: list[int] = []
        self.probe_times: list[int | None] = []

    def try_probe(self, t_ns: int | None = None) -> bool:
        self.probed = True
        self.probes += 1
        self.probe_times.append(t_ns)
        self.health.present = self.probe_ok
        return self.probe_ok

    def recheck_due(self, t_ns: int) -> bool:
        self.recheck_asked.append(t_ns)
        return t_ns % 1_000_000_000 == 0

    def check_config(self, t_ns: int) -> bool:
        self.rechecks.append(t_ns)
        return True

    def poll(self, t_ns: int) -> Any:
        return SimpleNamespace(t_ns=t_ns)


def ctx(devices: dict[str, Any] | None = None, rates: dict[str, float] | None = None,
        config: dict[str, Any] | None = None, name: str = "t") -> NodeContext:
    return NodeContext(name=name, clock=FakeClock(), can_bus=None,
                       dictionary=MessageDictionary(), devices=devices or {},
                       config=config or {}, device_rates=rates or {})


class Tabled(Node):
    class Config(NodeConfig):
        limit_c: float = Field(70.0, gt=0.0)
        samples: int = Field(3, ge=1)

    DEVICES = ("b", "a", "absent")
    TASKS = (("send", 10, 200, "tx", "_send"), ("think", 50, 100, "logic", "_think"))

    def _send(self, t_ns: int) -> None:
        pass

    def _think(self, t_ns: int) -> None:
        pass


def test_config_is_validated_once_typed_with_defaults() -> None:
    n = Tabled(ctx(config={"limit_c": 80}))
    assert isinstance(n.cfg, Tabled.Config)
    assert n.cfg.limit_c == 80.0 and n.cfg.samples == 3


@pytest.mark.parametrize("config", [{"limit": 80.0}, {"limit_c": "80"}, {"limit_c": -1.0},
                                    {"samples": 2.5}])
def test_config_refuses_unknown_keys_wrong_types_and_out_of_range(config) -> None:
    with pytest.raises(ValidationError):
        Tabled(ctx(config=config))


def test_base_config_is_an_empty_strict_model() -> None:
    assert Node(ctx()).cfg.model_dump() == {}
    with pytest.raises(ValidationError):
        Node(ctx(config={"anything": 1}))


def test_rate_table_polls_devices_in_declared_order_at_the_board_rates() -> None:
    devs = {"a": FakeDriver(), "b": FakeDriver()}  # the board lists a first
    n = Tabled(ctx(devs, rates={"a": 20, "b": 50}))
    n.setup()
    assert [(t.name, t.rate_hz, t.phase) for t in n.tasks] == [
        ("poll_b", 50, "poll"), ("poll_a", 20, "poll"),  # DEVICES order; "absent" left out
        ("think", 50, "logic"), ("health_watch", 100.0, "logic"), ("send", 10, "tx")]


def test_setup_probes_and_starts_the_health_watch_once() -> None:
    devs = {"a": FakeDriver(), "b": FakeDriver(probe_ok=False)}
    n = Tabled(ctx(devs, rates={"a": 20, "b": 50}))
    n.setup()
    assert [d.probes for d in devs.values()] == [1, 1]
    # the probe time is handed over: the next re-check (or re-probe) is due from it
    assert [d.probe_times for d in devs.values()] == [[n.clock.now_ns()]] * 2
    assert [t.name for t in n.tasks].count("health_watch") == 1
    assert n.health_watch.devices is devs


def test_device_rate_comes_from_the_board_and_a_missing_one_is_an_error() -> None:
    drv = FakeDriver()
    assert Node(ctx({"x": drv}, rates={"x": 25})).device_task("x", 100).rate_hz == 25
    assert Node(ctx({"x": drv})).device_task("x", 100).rate_hz == 100  # unit tests only
    with pytest.raises(KeyError, match="poll_hz"):
        Node(ctx({"x": drv})).device_task("x")


def test_device_task_asks_the_driver_whether_its_recheck_is_due() -> None:
    drv = FakeDriver()
    drv.probed = True
    drv.health.present = True
    n = Node(ctx({"x": drv}, rates={"x": 100}))
    task = n.device_task("x")
    for t in (0, 10_000_000, 1_000_000_000):
        task.fn(t)
    assert drv.recheck_asked == [0, 10_000_000, 1_000_000_000]
    assert drv.rechecks == [0, 1_000_000_000]
    assert n.topics.get("x").t_ns == 1_000_000_000


@pytest.mark.parametrize(("fitted", "present", "stuck", "errors", "sample", "code"), [
    (True, True, False, 0, "fresh", 0),
    (True, True, False, 0, None, 1),         # no fresh sample: stale
    (True, True, False, 2, "fresh", 1),      # the last reads failed: stale
    (True, True, False, 0, "suspect", 2),    # the sample says suspect
    (True, True, True, 0, "fresh", 2),       # the driver found it stuck
    (True, True, True, 0, None, 2),          # stuck outranks stale
    (True, False, False, 0, None, 3),        # lost: missing outranks stale
    (True, False, False, 0, "suspect", 3),
    (False, False, False, 0, None, 3),       # not fitted
])
def test_sensor_code_is_the_worst_that_applies(fitted, present, stuck, errors, sample,
                                               code) -> None:
    drv = FakeDriver()
    drv.health = Health(present=present, stuck=stuck, consecutive_errors=errors)
    n = Node(ctx({"x": drv} if fitted else {}))
    s = None if sample is None else SimpleNamespace(suspect=sample == "suspect")
    assert n.sensor_code("x", s) == code
