"""The five node applications: their typed configs accept what the board files and the run
plans give them, they poll the board's devices in their own order at the board's rates, every
frame encodes a device's health by one rule, and values go out as the physical quantity (the
dictionary saturates to the DBC range, not the node)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import can
import pytest
from pydantic import ValidationError

from boards.loader import SIM_BOARDS, build_sim, load_boards
from bus.dictionary import MessageDictionary
from drivers.base import Health
from firmware.nodes import NODE_CLASSES, FrontModule, PowerNode, RearModule
from firmware.runtime.node import Node, NodeContext
from harness.run import SimRun
from harness.scenario import builtin_names, load_scenario

MS = 1_000_000
DICT = MessageDictionary()


class FakeClock:
    def now_ns(self) -> int:
        return 0

    def sleep_until(self, t_ns: int) -> None:
        pass


class FakeBus:
    """Keeps what the node sends."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float = 0.0) -> None:
        return None

    def set_filters(self, filters: Any) -> None:
        pass


class FakeDriver:
    startup_ns = 0

    def __init__(self) -> None:
        self.health = Health(present=True)
        self.probed = True

    def recheck_due(self, t_ns: int) -> bool:
        return False


def _node(cls: type[Node], name: str, devices: list[str]) -> tuple[Node, FakeBus]:
    bus = FakeBus()
    n = cls(NodeContext(name=name, clock=FakeClock(), can_bus=bus, dictionary=DICT,
                        devices={d: FakeDriver() for d in devices},
                        device_rates=dict.fromkeys(devices, 10.0)))
    n.setup()
    return n, bus


def _sent(node: Node, bus: FakeBus, message: str) -> dict[str, Any]:
    node.flush_tx()
    frames = [DICT.decode(m) for m in bus.sent]
    bus.sent.clear()
    values = [v for name, v in frames if name == message]
    assert len(values) == 1, frames
    return values[0]


def _pressure(t_ns: int, pa: float = 95_000.0) -> SimpleNamespace:
    return SimpleNamespace(t_ns=t_ns, pressure_pa=pa, temperature_c=21.0)


# --------------------------------------------------------------------------- config

def test_every_config_has_its_defaults_and_refuses_an_unknown_key() -> None:
    for name, cls in NODE_CLASSES.items():
        assert cls.Config.model_validate({}) == cls.Config(), name
        with pytest.raises(ValidationError):
            cls.Config.model_validate({"no_such_setting": 1})


def test_the_board_files_node_params_validate() -> None:
    seen = set()
    for board in load_boards(list(SIM_BOARDS), "sim"):
        for name, node_cfg in board.node.items():
            NODE_CLASSES[name].Config.model_validate(node_cfg.params)
            seen.add(name)
    assert {"nav", "power"} <= seen


def test_every_scenario_run_plan_validates_over_the_board_params() -> None:
    boards = {n: b for b in load_boards(list(SIM_BOARDS), "sim") for n in b.nodes}
    for scenario in builtin_names():
        plan = SimRun(load_scenario(scenario)).node_params()
        assert set(plan) == {"vehicle", "nav"}
        for name, params in plan.items():
            base = boards[name].node[name].params if name in boards[name].node else {}
            cfg = NODE_CLASSES[name].Config.model_validate({**base, **params})
            assert cfg.accel_mps2 == params["accel_mps2"], scenario


def test_power_refuses_a_pack_that_does_not_split_into_monitors() -> None:
    with pytest.raises(ValidationError, match="cells_per_monitor"):
        PowerNode.Config.model_validate({"hv_cells": 100, "cells_per_monitor": 12})
    with pytest.raises(ValidationError, match="cell_uv_v"):
        PowerNode.Config.model_validate({"cell_uv_v": 3.7})


def test_power_lv_soc_filter_takes_the_configured_cell_model() -> None:
    from firmware.bms.cell_model import LV_CELL

    n, _ = _node(PowerNode, "power", [])
    assert n.lv_soc_filter.config.capacity_ah == LV_CELL.capacity_ah  # its fitted model
    p = PowerNode(NodeContext(name="power", clock=FakeClock(), can_bus=None, dictionary=DICT,
                              config={"lv_cell_capacity_ah": 20.0, "lv_cell_r0_ohm": 0.002}))
    p.setup()
    assert (p.lv_soc_filter.config.capacity_ah, p.lv_soc_filter.config.r0_ohm) == (20.0, 0.002)


# --------------------------------------------------------------------------- rate tables

def test_nodes_poll_the_board_devices_in_their_own_order_at_the_board_rates() -> None:
    asm = build_sim(1)
    boards = {n: b for b in asm.boards for n in b.nodes}
    for node in asm.nodes:
        node.setup()
        rates = {d.name: d.poll_hz for d in boards[node.name].devices if d.node == node.name}
        polls = [(t.name.removeprefix("poll_"), t.rate_hz) for t in node.tasks
                 if t.phase == "poll"]
        assert [d for d, _ in polls] == [d for d in node.device_order() if d in rates]
        assert sorted(d for d, _ in polls) == sorted(rates), node.name
        assert all(hz == rates[d] for d, hz in polls), node.name
    rear = next(n for n in asm.nodes if n.name == "rear")
    # the rear board lists the BNO055 first; the node polls it after the odometry
    assert [t.name for t in rear.tasks][:4] == ["poll_strips", "poll_tachometer",
                                               "poll_encoder", "poll_bno055"]


# --------------------------------------------------------------------------- health fields

def test_front_and_rear_encode_a_stale_bmp280_the_same_way() -> None:
    front, fbus = _node(FrontModule, "front", ["bmp280"])
    rear, rbus = _node(RearModule, "rear", ["bmp280"])
    for n in (front, rear):
        n.topics.publish("bmp280", _pressure(0), 0)
    # fresh (both frames take a pressure up to 500 ms old)
    front._send_env(100 * MS)
    rear._send_pressure(100 * MS)
    assert _sent(front, fbus, "FRONT_ENV")["bmp_health"] == 0
    assert _sent(rear, rbus, "REAR_PRESSURE")["bmp_health"] == 0
    # stale: no sample for 600 ms, the driver still answers
    front._send_env(600 * MS)
    rear._send_pressure(600 * MS)
    env = _sent(front, fbus, "FRONT_ENV")
    pressure = _sent(rear, rbus, "REAR_PRESSURE")
    assert env["bmp_health"] == pressure["bmp_health"] == 1
    # not fitted: missing
    assert env["tmp_health"] == pressure["hsc_health"] == 3


def test_a_stuck_device_is_suspect_and_a_lost_one_missing_in_every_frame() -> None:
    front, fbus = _node(FrontModule, "front", ["bmp280"])
    rear, rbus = _node(RearModule, "rear", ["bmp280"])
    for n in (front, rear):
        n.topics.publish("bmp280", _pressure(0), 0)
        n.devices["bmp280"].health.stuck = True
    front._send_env(100 * MS)
    rear._send_pressure(100 * MS)
    assert _sent(front, fbus, "FRONT_ENV")["bmp_health"] == 2
    assert _sent(rear, rbus, "REAR_PRESSURE")["bmp_health"] == 2
    for n in (front, rear):
        n.devices["bmp280"].health.present = False
    front._send_env(600 * MS)
    rear._send_pressure(600 * MS)
    assert _sent(front, fbus, "FRONT_ENV")["bmp_health"] == 3
    assert _sent(rear, rbus, "REAR_PRESSURE")["bmp_health"] == 3


# --------------------------------------------------------------------------- physical values

def test_an_out_of_range_value_goes_out_saturated_and_counted() -> None:
    rear, bus = _node(RearModule, "rear", ["hsc", "bmp280"])
    rear.topics.publish("hsc", _pressure(0, 300_000.0), 0)  # above the 18-bit field
    rear.topics.publish("bmp280", _pressure(0, 95_000.4), 0)
    rear._send_pressure(10 * MS)
    sig = _sent(rear, bus, "REAR_PRESSURE")
    assert sig["tube_pressure_pa"] == 262143 and sig["internal_bmp_pa"] == 95_000
    assert rear.tx_saturations == {"REAR_PRESSURE.tube_pressure_pa": 1}
