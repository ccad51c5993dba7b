"""Base station: scheduled operator commands and telemetry recording; install_peers wiring."""

from __future__ import annotations

import can
import cantools
import pytest

from bus.dictionary import DBC_PATH
from sim_backend.can_bus import SimCanBus
from sim_backend.peers import install_peers
from sim_backend.peers.base_station import BaseStation
from sim_backend.pod import SimPod

DB = cantools.database.load_file(str(DBC_PATH), strict=True)
MS = 1_000_000


def _listen(pod: SimPod, until_ns: int, step_ns: int = 10 * MS) -> list[can.Message]:
    bus = SimCanBus(pod.can, "vehicle")
    out = []
    t = pod.clock.now_ns()
    while t < until_ns:
        t += step_ns
        pod.clock.sleep_until(t)
        while (m := bus.recv()) is not None:
            out.append(m)
    return out


def test_default_schedule_arm_then_launch_at_the_right_times() -> None:
    pod = SimPod(seed=1)
    peers = install_peers(pod, {"launch_at_s": 2.0})
    frames = _listen(pod, 3_000 * MS)
    fid = DB.get_message_by_name("BASE_CMD").frame_id
    cmds = [(m.timestamp, DB.decode_message(fid, m.data)) for m in frames
            if m.arbitration_id == fid]
    assert [str(s["command"]) for _, s in cmds] == ["arm", "launch"]
    # queued on the 1 ms sub-step at the scheduled time, on the wire ~0.1 ms later
    assert 0.5 < cmds[0][0] < 0.5005
    assert 2.0 < cmds[1][0] < 2.0005
    assert [s["counter"] for _, s in cmds] == [1, 2]
    base = peers["base_station"]
    assert base.sent == [(500 * MS, "arm"), (2_000 * MS, "launch")]


def test_custom_schedule_stop_clear_and_repeat() -> None:
    pod = SimPod(seed=1)
    base = BaseStation(pod.world, pod.can, [{"at_s": 0.3, "command": "stop"},
                                            (0.1, "clear_fault")],
                       {"repeat": 2, "repeat_interval_ms": 20})
    pod.world.add_physics(base)
    frames = _listen(pod, 500 * MS)
    got = [(round(m.timestamp, 2), str(DB.decode_message(m.arbitration_id, m.data)["command"]))
           for m in frames]
    assert got == [(0.1, "clear_fault"), (0.12, "clear_fault"), (0.3, "stop"), (0.32, "stop")]
    with pytest.raises(ValueError):
        BaseStation(pod.world, pod.can, [(1.0, "self_destruct")])


def test_estop_repeats_emcy_base_until_cleared() -> None:
    pod = SimPod(seed=1)
    base = BaseStation(pod.world, pod.can, [(0.2, "estop"), (0.55, "estop_clear")])
    pod.world.add_physics(base)
    frames = _listen(pod, 1_000 * MS)
    emcy = [m for m in frames if m.arbitration_id == DB.get_message_by_name("EMCY_BASE").frame_id]
    assert [round(m.timestamp, 1) for m in emcy] == [0.2, 0.3, 0.4, 0.5]
    sig = DB.decode_message(emcy[0].arbitration_id, emcy[0].data)
    assert str(sig["reason"]) == "operator_stop"


def test_records_every_frame_it_sees() -> None:
    pod = SimPod(seed=1)
    peers = install_peers(pod, {})
    base = peers["base_station"]
    vc = SimCanBus(pod.can, "vehicle")
    m = DB.get_message_by_name("VC_STATE")
    for k in range(5):
        vc.send(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                            data=m.encode({"state": 3, "fault_latched": 0, "emergency": 0,
                                           "reason": 0, "planned_speed_mps": 1.0 * k,
                                           "stop_target_m": 1150.0, "counter": k})))
        pod.clock.sleep_until(pod.clock.now_ns() + 100 * MS)
    pod.clock.sleep_until(pod.clock.now_ns() + 20 * MS)
    assert base.counts["VC_STATE"] == 5
    # the mc peer's 10 Hz frames (phase 3 ms): 3, 103, ..., 503 ms
    assert base.counts["HB_MC"] == 6 and base.counts["MC_POWER"] == 6
    last = base.latest("VC_STATE")
    assert last is not None and last["planned_speed_mps"] == pytest.approx(4.0)
    assert base.latest("NAV_POSE") is None
    ts = [f.timestamp for f in base.frames]
    assert ts == sorted(ts) and len(base.frames) == sum(base.counts.values())


def test_install_peers_registers_everything() -> None:
    pod = SimPod(seed=2)
    peers = install_peers(pod, {"mass_kg": 300.0, "brakes": {"mu": 0.5}})
    assert set(peers) == {"motor_controller", "lim", "inverter", "brakes", "dynamics",
                          "base_station"}
    for name, obj in peers.items():
        assert pod.world.parts[name] is obj
    assert peers["dynamics"].mass_kg == 300.0
    assert peers["brakes"].mu == 0.5
    assert peers["dynamics"].propulsion is peers["motor_controller"]
    assert peers["dynamics"].brakes is peers["brakes"]
    order = [p for p in pod.world._physics if p in peers.values()]
    assert order == [peers["motor_controller"], peers["brakes"], peers["dynamics"],
                     peers["base_station"]]


def test_install_peers_reads_the_scenario_shaped_config() -> None:
    pod = SimPod(seed=2)
    peers = install_peers(pod, {"track": {"length_m": 1250.0}, "pod": {"mass_kg": 280.0},
                                "profile": {"launch_at_s": 3.5}})
    assert peers["dynamics"].mass_kg == 280.0
    assert peers["base_station"].schedule == [(500 * MS, "arm"), (3_500 * MS, "launch")]
