"""PeerPort: a simulated peer's CAN controller on the pod's own message dictionary. Sends
saturate and count as a node's do, never raise; receive decodes the subscribed messages
with the dictionary's hardening and counts the malformed ones."""

from __future__ import annotations

import logging
import math
from collections import Counter

import can
import pytest

from bus.dictionary import MessageDictionary
from sim_backend.can_bus import SimCanBus
from sim_backend.peers import base_station, motor_controller
from sim_backend.peers.port import PeerPort, pod_dictionary
from sim_backend.pod import SimPod

MS = 1_000_000
D = pod_dictionary()
POWER = {"dc_bus_v": 350.0, "dc_current_a": 10.0, "output_freq_hz": 50.0, "temp_c": 30,
         "counter": 1}


def _wire() -> tuple[SimPod, PeerPort, SimCanBus]:
    pod = SimPod(seed=1)
    port = PeerPort(pod.can, "mc", subscriptions=("VC_MOTOR_CMD",))
    return pod, port, SimCanBus(pod.can, "vehicle")


def _heard(pod: SimPod, bus: SimCanBus) -> list[can.Message]:
    pod.clock.sleep_until(pod.clock.now_ns() + 2 * MS)
    out = []
    while (m := bus.recv()) is not None:
        out.append(m)
    return out


def test_every_peer_uses_the_one_port_on_the_bus_dictionary() -> None:
    assert motor_controller.PeerPort is PeerPort and base_station.PeerPort is PeerPort
    pod = SimPod(seed=1)
    port = PeerPort(pod.can, "x")
    assert isinstance(port.dict, MessageDictionary) and port.dict is D
    for own in ("by_name", "by_id", "_codecs", "_ranges", "db"):
        assert not hasattr(port, own), own  # no second dictionary in the port


def test_send_saturates_and_counts() -> None:
    pod, port, bus = _wire()
    assert port.send("MC_POWER", {**POWER, "dc_bus_v": 1e6, "temp_c": -300.0})
    assert port.send("MC_POWER", POWER)
    got = [D.decode(m) for m in _heard(pod, bus)]
    assert [g[1]["dc_bus_v"] for g in got if g] == pytest.approx([6553.5, 350.0])
    assert [g[1]["temp_c"] for g in got if g] == [-128, 30]
    assert port.tx_saturations == Counter({"MC_POWER.dc_bus_v": 1, "MC_POWER.temp_c": 1})
    assert port.tx_frames == 2 and port.tx_errors == 0


def test_send_with_nan_is_dropped_counted_and_logged_once(
        caplog: pytest.LogCaptureFixture) -> None:
    pod, port, bus = _wire()
    with caplog.at_level(logging.WARNING, logger="sim.peers"):
        assert not port.send("MC_POWER", {**POWER, "dc_current_a": math.nan})
        assert not port.send("MC_POWER", {**POWER, "dc_current_a": math.nan})
        assert port.encode("MC_POWER", {**POWER, "counter": None}) is None
    assert _heard(pod, bus) == []
    assert port.tx_errors == 3 and port.tx_frames == 0
    assert port.tx_invalid == Counter({"MC_POWER.dc_current_a": 2, "MC_POWER.counter": 1})
    assert len([r for r in caplog.records if "dropped" in r.getMessage()]) == 2


def test_receive_decodes_the_subscribed_and_counts_the_malformed() -> None:
    pod, port, bus = _wire()
    cmd = D.message("VC_MOTOR_CMD")
    good = D.encode("VC_MOTOR_CMD", {"mode": 1, "torque_cmd_nm": 12.5, "speed_cmd_mps": 0.0,
                                     "enable": 1, "counter": 4})
    bus.send(good)
    bus.send(D.encode("VC_MC_POLL", {"request": 1, "counter": 1}))  # not subscribed
    bus.send(can.Message(arbitration_id=0x7F0, is_extended_id=False, data=b"\x00"))  # unknown
    bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False, data=b"\x01"))
    bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=True, data=bytes(8)))
    bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False,
                         data=bytes([7, 0, 0, 0, 0, 1, 0, 0])))  # mode 7: out of range
    pod.clock.sleep_until(5 * MS)
    got = port.receive()
    assert [(n, s["torque_cmd_nm"], s["counter"]) for n, s, _t in got] == [
        ("VC_MOTOR_CMD", 12.5, 4)]
    assert 0 < got[0][2] < 5 * MS  # the wire time of its last bit
    assert port.rx.dropped == Counter({"wrong_dlc": 1, "unknown_id": 1, "out_of_range": 1})
    assert port.bad_frames == 3 and port.rx.accepted == 1
    assert port.rx_frames == 6


def test_a_subscription_must_be_a_dbc_message() -> None:
    with pytest.raises(KeyError, match="NO_SUCH"):
        PeerPort(SimPod(seed=1).can, "mc", subscriptions=("NO_SUCH",))


def test_motor_controller_status_saturates_to_the_dbc_range() -> None:
    pod = SimPod(seed=1)
    mc = motor_controller.MotorController(pod.world, pod.can)
    bus = SimCanBus(pod.can, "vehicle")
    mc.thrust_n = 1e6  # 100 kNm at r_eff 0.1 m: beyond MC_STATUS.torque_nm
    mc.position_m = -3.0  # a negative displacement: below MC_STATUS.position_m
    mc._send_status()
    status = [D.decode(m) for m in _heard(pod, bus)]
    assert status and status[0] is not None
    assert status[0][1]["torque_nm"] == pytest.approx(3276.7)
    assert status[0][1]["position_m"] == 0
    assert mc.port.tx_saturations == Counter({"MC_STATUS.torque_nm": 1,
                                              "MC_STATUS.position_m": 1})
    assert mc.summary()["tx_saturations"] == dict(mc.port.tx_saturations)
