"""Motor controller ECU on the sim CAN wire, and the LIM thrust curve it drives."""

from __future__ import annotations

import math

import can
import cantools
import pytest

from bus.dictionary import DBC_PATH
from sim_backend.can_bus import SimCanBus
from sim_backend.peers import install_peers
from sim_backend.peers.lim import LinearInductionMotor
from sim_backend.peers.motor_controller import (
    FAULT_CMD_TIMEOUT,
    FAULT_DC_LINK,
    STATE_FAULT,
    STATE_READY,
    STATE_SPEED,
    STATE_TORQUE,
)
from sim_backend.pod import SimPod

DB = cantools.database.load_file(str(DBC_PATH), strict=True)
MS = 1_000_000


class Vc:
    """A stand-in vehicle controller on the wire (the real one is the integrator's)."""

    def __init__(self, params: dict | None = None, seed: int = 1) -> None:
        self.pod = SimPod(seed=seed)
        self.peers = install_peers(self.pod, {"base_station_enabled": False, **(params or {})})
        self.mc = self.peers["motor_controller"]
        self.bus = SimCanBus(self.pod.can, "vehicle")
        self.counter = 0
        self.rx: list[can.Message] = []

    def send(self, name: str, **sig: float) -> int:
        m = DB.get_message_by_name(name)
        self.bus.send(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                  data=m.encode(sig, strict=True)))
        return self.pod.clock.now_ns()

    def cmd(self, mode: int = 1, torque: float = 0.0, speed: float = 0.0, enable: int = 1) -> int:
        self.counter = (self.counter + 1) & 0xFF
        return self.send("VC_MOTOR_CMD", mode=mode, torque_cmd_nm=torque, speed_cmd_mps=speed,
                         enable=enable, counter=self.counter)

    def poll(self) -> int:
        return self.send("VC_MC_POLL", request=1, counter=self.counter)

    def advance(self, ns: int) -> None:
        self.pod.clock.sleep_until(self.pod.clock.now_ns() + ns)
        while (m := self.bus.recv()) is not None:
            self.rx.append(m)

    def drive(self, seconds: float, **cmd: float) -> None:
        """Command at 100 Hz (as the vehicle controller does) for ``seconds``."""
        for _ in range(int(round(seconds * 100))):
            self.cmd(**cmd)
            self.poll()
            self.advance(10 * MS)

    def frames(self, name: str) -> list[tuple[float, dict]]:
        fid = DB.get_message_by_name(name).frame_id
        return [(m.timestamp, DB.decode_message(fid, m.data, decode_choices=False))
                for m in self.rx if m.arbitration_id == fid]


# ----------------------------------------------------------------------------- LIM
def test_lim_thrust_curve() -> None:
    lim = LinearInductionMotor()
    f = 277.77
    vs = lim.sync_speed_mps(f)
    assert vs == pytest.approx(2 * 0.1 * f)
    assert lim.thrust_n(f, vs, 350.0) == pytest.approx(0.0, abs=1e-9)  # synchronous speed
    below, above = lim.thrust_n(f, vs - 2.0, 350.0), lim.thrust_n(f, vs + 2.0, 350.0)
    assert below > 0 and above < 0  # motoring below, generating above
    assert below == pytest.approx(-above)
    # breakdown at the slip frequency f_sm = 20 Hz (4 m/s of slip velocity): F_b
    assert lim.thrust_n(f, vs - 4.0, 350.0) == pytest.approx(3000.0)
    assert lim.thrust_n(f, vs - 8.0, 350.0) < 3000.0  # past breakdown it falls
    # Kloss in slip: 2 s s_m / (s^2 + s_m^2) with s_m = f_sm / f
    s = 2.0 / vs
    assert lim.thrust_from_slip(s, f, 350.0) == pytest.approx(below)
    # sized for 250 kg at 8 m/s^2 with margin, down to standstill
    assert lim.max_thrust_n >= 250 * 8.0 * 1.2
    thrust, f0, p_dc, limited = lim.operating_point(2000.0, 0.0, 350.0)
    assert thrust == pytest.approx(2000.0) and not limited
    assert lim.thrust_n(f0, 0.0, 350.0) == pytest.approx(2000.0)
    assert 0 < f0 < 20.0  # stable side of breakdown


def test_lim_inverter_limits() -> None:
    lim = LinearInductionMotor()
    # current limit
    t, _, _, limited = lim.operating_point(5000.0, 10.0, 350.0)
    assert t == pytest.approx(2600.0) and limited
    # field weakening: above the base frequency (300 Hz at 350 V) the top thrust falls
    t_lo, f_lo, _, _ = lim.operating_point(2000.0, 50.0, 350.0)
    t_sag, f_sag, _, lim_sag = lim.operating_point(2000.0, 58.0, 300.0)
    assert t_lo == pytest.approx(2000.0)
    assert lim.flux_factor(f_sag, 300.0) < 1.0
    assert lim.thrust_n(f_sag, 58.0, 300.0) == pytest.approx(t_sag)
    # DC power limit: 400 A at 350 V
    t_p, f_p, p_dc, limited = lim.operating_point(2600.0, 60.0, 350.0)
    assert limited and p_dc <= 350.0 * 400.0 + 1e-6 and t_p < 2600.0
    # regenerative demand draws negative DC power
    t_r, _, p_r, _ = lim.operating_point(-1000.0, 30.0, 350.0)
    assert t_r == pytest.approx(-1000.0) and p_r < 0


# ----------------------------------------------------------------------------- ECU
def test_poll_answered_with_decoded_values_within_ecu_latency() -> None:
    # a heavy pod without drag: the speed stays put while we look
    vc = Vc({"mass_kg": 1.0e6, "dynamics": {"c_rr": 0.0, "cd_area_m2": 0.0}})
    vc.pod.world.pod.velocity_mps = 12.0  # the truth the ECU's speed sensing sees
    vc.drive(0.5, mode=1, torque=150.0)
    vc.rx.clear()
    t_poll = vc.poll()
    vc.cmd(mode=1, torque=150.0)
    vc.advance(10 * MS)
    status = vc.frames("MC_STATUS")
    assert len(status) == 1
    t_rx, sig = status[0]
    latency = t_rx - t_poll * 1e-9
    assert 1.0e-3 <= latency <= 2.5e-3  # next 1 ms ECU step + two frames on the wire
    mc = vc.mc
    assert sig["torque_nm"] == pytest.approx(mc.thrust_n * 0.1, abs=0.11)
    assert sig["torque_nm"] == pytest.approx(150.0, abs=0.2)  # 150 N m at r_eff 0.1: 1500 N
    rpm = 12.0 / 0.1 * 60 / (2 * math.pi)
    assert sig["rpm"] == pytest.approx(rpm, abs=1.0)
    # its own integrated displacement at the reply time (0.05 m resolution)
    x_reply = mc.position_m - 12.0 * (vc.pod.world.t_ns * 1e-9 - t_rx)
    assert sig["position_m"] == pytest.approx(x_reply, abs=0.06)
    assert mc.position_m == pytest.approx(vc.pod.world.pod.position_m, abs=1e-6)
    assert sig["state"] == STATE_TORQUE and sig["fault"] == 0
    assert mc.polls_answered == mc.polls
    # thrust and the DC current it draws
    assert mc.thrust_n == pytest.approx(1500.0, rel=1e-3)
    assert vc.pod.world.elec.hv_current_a == pytest.approx(mc.dc_current_a)
    assert mc.dc_current_a > 1500.0 * 12.0 / 350.0  # P_mech / efficiency / Vdc at least


def test_power_and_heartbeat_at_10_hz() -> None:
    vc = Vc()
    vc.drive(1.0, mode=1, torque=100.0)
    hb, power = vc.frames("HB_MC"), vc.frames("MC_POWER")
    assert len(hb) == 10 and len(power) == 10
    gaps = [b[0] - a[0] for a, b in zip(hb, hb[1:], strict=False)]
    assert all(abs(g - 0.1) < 1e-3 for g in gaps)
    counters = [s["counter"] for _, s in hb]
    assert counters == list(range(1, 11))
    last = power[-1][1]
    assert last["dc_bus_v"] == pytest.approx(350.0, abs=0.1)
    # accelerating: the frequency rises with speed (slip control at constant thrust)
    assert 0.0 < last["output_freq_hz"] <= vc.mc.output_freq_hz
    assert power[0][1]["output_freq_hz"] < last["output_freq_hz"]
    assert last["dc_current_a"] > 0


def test_thrust_cut_on_mode_off_within_one_step() -> None:
    vc = Vc()
    vc.drive(0.3, mode=1, torque=200.0)
    assert vc.mc.thrust_n == pytest.approx(2000.0, rel=1e-3)
    t_off = vc.cmd(mode=0, torque=0.0, enable=0)
    # frame on the wire ~0.2 ms, then the next 1 ms ECU step cuts the gates
    vc.advance(1 * MS)
    assert vc.mc.thrust_n == 0.0
    assert vc.pod.world.t_ns - t_off <= 1 * MS
    assert vc.mc.state == STATE_READY
    vc.cmd(mode=1, torque=200.0, enable=0)  # enable 0 alone also cuts
    vc.advance(10 * MS)
    assert vc.mc.thrust_n == 0.0


def test_command_watchdog_cuts_stale_commands() -> None:
    vc = Vc()
    vc.drive(0.2, mode=1, torque=200.0)
    assert vc.mc.thrust_n > 1900.0
    t_last = vc.pod.clock.now_ns() - 10 * MS
    cut_at = None
    for _ in range(200):  # VC stops commanding; keep polling only
        vc.poll()
        vc.advance(1 * MS)
        if cut_at is None and vc.mc.thrust_n == 0.0:
            cut_at = vc.pod.world.t_ns
    assert cut_at is not None
    assert 100 * MS < cut_at - t_last <= 102 * MS
    assert vc.mc.state == STATE_FAULT and vc.mc.fault == FAULT_CMD_TIMEOUT
    assert vc.mc.watchdog_trips == 1
    status = vc.frames("MC_STATUS")[-1][1]
    assert status["fault"] == FAULT_CMD_TIMEOUT
    # fresh commands bring it back
    vc.drive(0.1, mode=1, torque=200.0)
    assert vc.mc.thrust_n > 1900.0 and vc.mc.fault == 0


def test_dc_link_lost_cuts_thrust() -> None:
    vc = Vc()
    vc.drive(0.2, mode=1, torque=200.0)
    vc.pod.world.elec.hv_bus_v = 150.0  # below min_dc_link_v
    vc.advance(1 * MS)
    assert vc.mc.thrust_n == 0.0 and vc.mc.fault == FAULT_DC_LINK
    vc.pod.world.elec.hv_bus_v = 350.0
    vc.drive(0.05, mode=1, torque=200.0)
    assert vc.mc.thrust_n > 0.0
    vc.pod.world.elec.hv_contactor_closed = False  # what the contactor model writes
    vc.advance(1 * MS)
    assert vc.mc.thrust_n == 0.0 and vc.mc.dc_link_v == 0.0
    assert vc.pod.world.elec.hv_current_a == 0.0


def test_silent_injection_stops_frames_and_thrust() -> None:
    vc = Vc()
    vc.drive(0.3, mode=1, torque=200.0)
    vc.mc.inject("silent")
    vc.advance(2 * MS)  # frames already on the wire still arrive
    vc.rx.clear()
    vc.drive(0.5, mode=1, torque=200.0)
    assert vc.rx == []  # no MC_STATUS, MC_POWER or HB_MC
    assert vc.mc.thrust_n == 0.0
    vc.mc.inject("silent", on=False)
    vc.drive(0.2, mode=1, torque=200.0)
    assert vc.frames("MC_STATUS") and vc.mc.thrust_n > 0.0


def test_stuck_thrust_ignores_commands_until_dc_link_lost() -> None:
    vc = Vc()
    vc.drive(0.2, mode=1, torque=100.0)
    vc.mc.inject("stuck_thrust")
    vc.drive(0.3, mode=0, torque=0.0, enable=0)
    assert vc.mc.thrust_n == pytest.approx(1000.0, rel=1e-3)
    vc.pod.world.elec.hv_bus_v = 0.0
    vc.advance(1 * MS)
    assert vc.mc.thrust_n == 0.0


def test_speed_mode_tracks_the_speed_command() -> None:
    vc = Vc()
    vc.drive(8.0, mode=2, speed=20.0)
    assert vc.pod.world.pod.velocity_mps == pytest.approx(20.0, abs=0.3)
    assert vc.mc.state == STATE_SPEED


def test_bad_frames_counted_never_raised() -> None:
    vc = Vc()
    fid = DB.get_message_by_name("VC_MOTOR_CMD").frame_id
    vc.bus.send(can.Message(arbitration_id=fid, is_extended_id=False, data=b"\x01\x02"))
    vc.bus.send(can.Message(arbitration_id=fid, is_extended_id=False,
                            data=bytes([7, 0, 0, 0, 0, 1, 0, 0])))  # mode 7 out of range
    vc.bus.send(can.Message(arbitration_id=fid, is_extended_id=True, data=bytes(8)))
    vc.advance(5 * MS)
    assert vc.mc.bad_frames == 3
    assert vc.mc.cmd_frames == 0 and vc.mc.thrust_n == 0.0
    vc.drive(0.1, mode=1, torque=50.0)
    assert vc.mc.thrust_n > 0.0
    hb = vc.frames("HB_MC")
    assert hb and hb[-1][1]["health"] & 0b1000  # bad-frames bit


def test_deterministic() -> None:
    def run() -> list[tuple[float, bytes]]:
        vc = Vc({"motor_controller": {"position_scale_sigma": 0.01}}, seed=5)
        vc.drive(1.0, mode=1, torque=200.0)
        return [(m.timestamp, bytes(m.data)) for m in vc.rx]
    assert run() == run()
