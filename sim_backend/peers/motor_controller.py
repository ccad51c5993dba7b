"""Simulated motor controller ECU: a CAN peer driving the LIM through the averaged inverter.

The ECU is a physics component stepped every world sub-step (1 ms, its control loop period):

1. it brings the simulated CAN wire up to the sub-step time (``PeerPort.sync``), so frames sent
   by the nodes are seen when their last bit is on the wire, and its own replies leave at the
   sub-step time (not at the end of the firmware's 10 ms tick);
2. it subscribes to ``VC_MOTOR_CMD`` (mode 0 off / 1 torque / 2 speed, ``torque_cmd_nm``,
   ``speed_cmd_mps``, ``enable``) and ``VC_MC_POLL``; every other frame is ignored. Frames are
   decoded by the pod's dictionary (``PeerPort.receive``): a wrong length, an extended or
   remote frame on our IDs, a payload cantools cannot decode or a signal outside its DBC
   range is counted in ``bad_frames`` and dropped, never raised;
3. it answers each poll with ``MC_STATUS`` on the first 1 ms step at least ``reply_delay_ns``
   (ECU processing, default 0.2 ms) after the poll's reception; ``MC_POWER`` and ``HB_MC`` go
   out at 10 Hz (DBC cycle times);
4. it controls thrust: torque mode takes thrust = torque_cmd_nm / ``effective_radius_m``;
   speed mode runs a PI loop on (speed_cmd - v). The thrust demand becomes an inverter
   frequency by slip control (``LinearInductionMotor.operating_point``), limited by the
   inverter's voltage, current and DC power; the thrust follows with a first-order lag
   (``thrust_tau_s``, 5 ms: current loop and flux build-up). Thrust is cut to zero *on the
   same step* (gate disable, no lag) when the mode is off, enable is 0, the last valid command
   is older than ``cmd_timeout_ns`` (100 ms command watchdog), or the DC link is lost
   (``world.elec.hv_bus_v`` below ``min_dc_link_v``, or ``world.elec.hv_contactor_closed``
   False when a contactor model provides it);
5. it writes ``world.elec.hv_current_a`` = P_dc / Vdc (LIM air-gap power / efficiency + idle
   draw) so the pack model and the ACS773 see the load.

MC_STATUS fields
    ``rpm``: the shaft speed of the equivalent rotating machine of radius ``effective_radius_m``
    whose surface moves with the secondary, i.e. rpm = v / r_eff * 60 / (2 pi); with r_eff =
    the wheel radius (0.1 m default) this is the wheel rpm without slip. ``torque_nm`` = thrust
    * r_eff (the same r_eff as the vehicle controller's ``thrust_radius_m``). ``position_m``:
    the ECU's own displacement, integrated from its speed sensing with a scale error
    (``position_scale_error``, plus a seeded random part of sigma ``position_scale_sigma``,
    both 0 by default); the dictionary saturates it to the DBC range 0..3276.75 m, as every
    value the ECU sends (each saturation counted in ``port.tx_saturations``). ``state``:
    ``STATE_*`` below; ``fault``: ``FAULT_*`` below. ``HB_MC.health`` bits: ``HEALTH_*`` below.

Faults (``inject``): ``silent`` (the ECU stops: no frames at all, no thrust -- the scenario
``motor_controller_silent``), ``stuck_thrust`` (the thrust freezes at its present value and the
ECU ignores commands -- only a DC link loss stops it), ``bad_tx`` (``count`` next MC_STATUS
frames go out with a wrong length). ``on=False`` clears each.
"""

from __future__ import annotations

import math
from typing import Any

import can

from sim_backend.can_bus import SimCanNetwork
from sim_backend.peers.inverter import AveragedInverter
from sim_backend.peers.lim import LinearInductionMotor
from sim_backend.peers.port import PeerPort
from sim_backend.world import World

STATE_OFF = 0  # no DC link
STATE_READY = 1  # DC link up, not driving
STATE_TORQUE = 2
STATE_SPEED = 3
STATE_FAULT = 4

FAULT_NONE = 0
FAULT_CMD_TIMEOUT = 1
FAULT_DC_LINK = 2
FAULT_LIMIT = 3  # thrust demand cut by the inverter limits (informational)

HEALTH_CMD_TIMEOUT = 1 << 0
HEALTH_DC_LINK = 1 << 1
HEALTH_LIMIT = 1 << 2
HEALTH_BAD_FRAMES = 1 << 3
HEALTH_OVER_TEMP = 1 << 4

DEFAULTS: dict[str, Any] = {
    "effective_radius_m": 0.1,
    "cmd_timeout_ms": 100.0,
    "reply_delay_us": 200.0,
    "min_dc_link_v": 200.0,
    "thrust_tau_s": 0.005,
    "speed_kp_n_per_mps": 800.0,
    "speed_ki_n_per_m": 200.0,
    "status_period_ms": 100.0,  # MC_POWER and HB_MC (DBC: 100 ms)
    "status_phase_ms": 3.0,
    "position_scale_error": 0.0,
    "position_scale_sigma": 0.0,
    "ambient_c": 25.0,
    "thermal_r_k_per_w": 0.004,  # heat-sink to ambient
    "thermal_tau_s": 120.0,
    "over_temp_c": 90.0,
    "drives_world_current": True,
}


class MotorController:
    """The motor controller ECU (CAN node ``mc``) with its LIM and averaged inverter."""

    name = "mc"

    def __init__(self, world: World, network: SimCanNetwork, params: dict | None = None,
                 lim: LinearInductionMotor | None = None,
                 inverter: AveragedInverter | None = None) -> None:
        p = {**DEFAULTS, **(params or {})}
        self.params = p
        self.world = world
        self.port = PeerPort(network, "mc", subscriptions=("VC_MOTOR_CMD", "VC_MC_POLL"))
        self.inverter = inverter if inverter is not None else AveragedInverter(
            p.get("inverter"))
        self.lim = lim if lim is not None else LinearInductionMotor(p.get("lim"), self.inverter)
        self.rng = world.rng("peer:mc")
        self.r_eff = float(p["effective_radius_m"])
        self.cmd_timeout_ns = int(float(p["cmd_timeout_ms"]) * 1e6)
        self.reply_delay_ns = int(float(p["reply_delay_us"]) * 1e3)
        self.min_dc_link_v = float(p["min_dc_link_v"])
        self.thrust_tau_s = float(p["thrust_tau_s"])
        self.kp = float(p["speed_kp_n_per_mps"])
        self.ki = float(p["speed_ki_n_per_m"])
        self.status_period_ns = int(float(p["status_period_ms"]) * 1e6)
        self._next_status_ns = int(float(p["status_phase_ms"]) * 1e6)
        self.position_scale = 1.0 + float(p["position_scale_error"])
        sigma = float(p["position_scale_sigma"])
        if sigma > 0.0:
            self.position_scale += float(self.rng.normal(0.0, sigma))
        self.ambient_c = float(p["ambient_c"])
        self.thermal_r = float(p["thermal_r_k_per_w"])
        self.thermal_tau_s = float(p["thermal_tau_s"])
        self.over_temp_c = float(p["over_temp_c"])
        self.drives_world_current = bool(p["drives_world_current"])
        # command state
        self.mode = 0
        self.enable = False
        self.torque_cmd_nm = 0.0
        self.speed_cmd_mps = 0.0
        self.last_cmd: dict[str, float] | None = None
        self.last_cmd_t_ns: int | None = None
        self.cmd_frames = 0
        self.polls = 0
        self.polls_answered = 0
        self.watchdog_trips = 0
        self._pending_polls: list[int] = []
        # outputs
        self.thrust_n = 0.0
        self.thrust_demand_n = 0.0
        self.output_freq_hz = 0.0
        self.dc_link_v = 0.0
        self.dc_power_w = 0.0
        self.dc_current_a = 0.0
        self.position_m = 0.0
        self.speed_mps = 0.0
        self.temp_c = self.ambient_c
        self.state = STATE_OFF
        self.fault = FAULT_NONE
        self.limited = False
        self.stale = False
        self.dc_link_lost = False
        self._speed_int = 0.0
        # faults
        self.silent = False
        self.stuck_thrust = False
        self._bad_tx = 0
        # counters for transmitted frames
        self._cnt_status = 0
        self._cnt_power = 0
        self._cnt_hb = 0
        self._dt_cached = -1.0
        self._a_thrust = 1.0
        self._a_temp = 0.0

    # ------------------------------------------------------------------ faults
    def inject(self, kind: str, **params: object) -> None:
        on = bool(params.get("on", True))
        if kind == "silent":
            self.silent = on
        elif kind == "stuck_thrust":
            self.stuck_thrust = on
        elif kind == "bad_tx":
            self._bad_tx = int(params.get("count", 1)) if on else 0  # type: ignore[call-overload]
        else:
            raise ValueError(f"mc: unknown fault kind {kind!r}")

    @property
    def bad_frames(self) -> int:
        return self.port.bad_frames

    @property
    def rpm(self) -> float:
        return self.speed_mps / self.r_eff * 60.0 / (2.0 * math.pi)

    @property
    def torque_nm(self) -> float:
        return self.thrust_n * self.r_eff

    # ------------------------------------------------------------------ physics step
    def step(self, t_ns: int, dt_s: float) -> None:
        port = self.port
        port.sync(t_ns)
        if dt_s != self._dt_cached:
            self._dt_cached = dt_s
            tau = self.thrust_tau_s
            self._a_thrust = 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0
            self._a_temp = 1.0 - math.exp(-dt_s / self.thermal_tau_s)
        if self.silent:
            for _ in port.frames():  # the hung ECU reads nothing; its controller drops frames
                pass
            self._pending_polls.clear()
        else:
            for name, sig, t_rx_ns in port.receive():
                if name == "VC_MOTOR_CMD":
                    self._on_cmd(sig, t_ns)
                else:  # VC_MC_POLL
                    self.polls += 1
                    self._pending_polls.append(t_rx_ns)
        self._control(t_ns, dt_s)
        if not self.silent:
            self._transmit(t_ns)

    def _on_cmd(self, sig: dict[str, float], t_ns: int) -> None:
        self.cmd_frames += 1
        self.last_cmd = sig
        self.last_cmd_t_ns = t_ns
        if self.stuck_thrust:
            return
        mode = int(sig["mode"])
        if mode != 2 or self.mode != 2:
            self._speed_int = 0.0
        self.mode = mode
        self.enable = bool(sig["enable"])
        self.torque_cmd_nm = float(sig["torque_cmd_nm"])
        self.speed_cmd_mps = float(sig["speed_cmd_mps"])

    def _control(self, t_ns: int, dt_s: float) -> None:
        world = self.world
        elec = world.elec
        inv = self.inverter
        v = world.pod.velocity_mps
        self.speed_mps = v * self.position_scale
        self.position_m += self.speed_mps * dt_s
        vdc = elec.hv_bus_v if getattr(elec, "hv_contactor_closed", True) else 0.0
        self.dc_link_v = vdc
        self.dc_link_lost = vdc < self.min_dc_link_v
        was_stale = self.stale
        self.stale = self.last_cmd_t_ns is not None and (
            t_ns - self.last_cmd_t_ns > self.cmd_timeout_ns)
        if self.stale and not was_stale:
            self.watchdog_trips += 1
        drive = (not self.silent and not self.dc_link_lost and not self.stale
                 and self.enable and self.mode in (1, 2)) or (
            self.stuck_thrust and not self.dc_link_lost and not self.silent)
        self.limited = False
        if not drive:
            self.thrust_n = 0.0
            self.thrust_demand_n = 0.0
            self.output_freq_hz = 0.0
            self._speed_int = 0.0
            inv.frequency_hz, inv.m = 0.0, 0.0
            p_dc = self.lim.idle_w if (vdc > 0.0 and not self.silent) else 0.0
        elif self.stuck_thrust:
            thrust = self.thrust_n
            f = self.lim.frequency_for(thrust, v, vdc)
            p_dc = self.lim.dc_power_w(thrust, f)
            self.output_freq_hz = f
        else:
            if self.mode == 1:
                demand = self.torque_cmd_nm / self.r_eff
            else:
                err = self.speed_cmd_mps - self.speed_mps
                demand = self.kp * err + self._speed_int
                lim = self.lim.max_thrust_n
                if -lim < demand < lim:  # anti-windup: integrate only when not saturated
                    self._speed_int += self.ki * err * dt_s
            thrust, f, p_dc, self.limited = self.lim.operating_point(demand, v, vdc)
            self.thrust_demand_n = demand
            self.thrust_n += (thrust - self.thrust_n) * self._a_thrust
            # the DC power follows the delivered thrust, not the target
            p_dc = self.lim.dc_power_w(self.thrust_n, f)
            self.output_freq_hz = f
            m = 2.0 * self.lim.v_per_hz * abs(f) / vdc  # V/f law, clamped at the inverter's
            inv.frequency_hz, inv.m = f, m if m < inv.m_max else inv.m_max
        self.dc_power_w = p_dc
        self.dc_current_a = p_dc / vdc if vdc > 1.0 else 0.0
        if self.drives_world_current:
            elec.hv_current_a = self.dc_current_a
        loss_w = abs(p_dc) * (1.0 - self.lim.eta)
        self.temp_c += (self.ambient_c + self.thermal_r * loss_w - self.temp_c) * self._a_temp
        if self.dc_link_lost:
            self.state, self.fault = (STATE_OFF if vdc <= 0.0 else STATE_FAULT), FAULT_DC_LINK
        elif self.stale:
            self.state, self.fault = STATE_FAULT, FAULT_CMD_TIMEOUT
        elif drive:
            self.state = STATE_SPEED if self.mode == 2 else STATE_TORQUE
            self.fault = FAULT_LIMIT if self.limited else FAULT_NONE
        else:
            self.state, self.fault = STATE_READY, FAULT_NONE

    # ------------------------------------------------------------------ transmit
    def _transmit(self, t_ns: int) -> None:
        if self._pending_polls:
            due = t_ns - self.reply_delay_ns
            keep = []
            for t_rx in self._pending_polls:
                if t_rx <= due:
                    self._send_status()
                else:
                    keep.append(t_rx)
            self._pending_polls = keep
        if t_ns >= self._next_status_ns:
            self._next_status_ns += self.status_period_ns
            if self._next_status_ns <= t_ns:  # fell behind (a long advance): re-phase
                self._next_status_ns = t_ns + self.status_period_ns
            self._send_power()
            self._send_heartbeat()

    def _send_status(self) -> None:
        self._cnt_status = (self._cnt_status + 1) & 0xFF
        msg = self.port.encode("MC_STATUS", {
            "rpm": self.rpm, "torque_nm": self.torque_nm, "position_m": self.position_m,
            "state": self.state, "fault": self.fault, "counter": self._cnt_status})
        if msg is None:
            return
        if self._bad_tx > 0:
            self._bad_tx -= 1
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                              data=bytes(msg.data[:5]), dlc=5)
        if self.port.send_raw(msg):
            self.polls_answered += 1

    def _send_power(self) -> None:
        self._cnt_power = (self._cnt_power + 1) & 0xFF
        self.port.send("MC_POWER", {
            "dc_bus_v": self.dc_link_v, "dc_current_a": self.dc_current_a,
            "output_freq_hz": abs(self.output_freq_hz), "temp_c": self.temp_c,
            "counter": self._cnt_power})

    def health_bits(self) -> int:
        bits = 0
        if self.stale:
            bits |= HEALTH_CMD_TIMEOUT
        if self.dc_link_lost:
            bits |= HEALTH_DC_LINK
        if self.limited:
            bits |= HEALTH_LIMIT
        if self.port.bad_frames:
            bits |= HEALTH_BAD_FRAMES
        if self.temp_c > self.over_temp_c:
            bits |= HEALTH_OVER_TEMP
        return bits

    def _send_heartbeat(self) -> None:
        self._cnt_hb = (self._cnt_hb + 1) & 0xFF
        self.port.send("HB_MC", {"counter": self._cnt_hb, "state": self.state,
                                 "health": self.health_bits()})

    def shutdown(self) -> None:
        """Release the CAN controller (end of a run)."""
        self.port.shutdown()

    def summary(self) -> dict[str, Any]:
        return {"state": self.state, "fault": self.fault, "thrust_n": self.thrust_n,
                "position_m": self.position_m, "polls": self.polls,
                "polls_answered": self.polls_answered, "cmd_frames": self.cmd_frames,
                "bad_frames": self.port.bad_frames, "watchdog_trips": self.watchdog_trips,
                "tx_frames": self.port.tx_frames, "tx_errors": self.port.tx_errors,
                "tx_saturations": dict(self.port.tx_saturations),
                "temp_c": self.temp_c}
