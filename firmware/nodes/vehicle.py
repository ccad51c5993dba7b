"""Vehicle controller (BeagleBone Black): pod state machine, motor control loop, nominal
braking trigger and the emergency braking protocol.

It polls the motor controller (VC_MC_POLL -> MC_STATUS) at 100 Hz and commands torque from
the planned speed profile; it supervises every node's heartbeat; any emergency frame or local
fault runs the emergency braking protocol.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import Field

from firmware.nodes.profile import PlannedProfileConfig
from firmware.runtime.health_watch import SequenceWatch
from firmware.runtime.heartbeat import HeartbeatMonitor
from firmware.runtime.node import Node
from firmware.runtime.topic_types import EmergencyInfo, VehicleState
from firmware.vehicle.ebp import EbpConfig, EmergencyBrakingProtocol, Phase
from firmware.vehicle.profile import RunPlan
from firmware.vehicle.state_machine import MOVING, PodState, StateMachine

PEERS = ("nav", "front", "rear", "power", "mc")
EMCY_SENDERS = {"EMCY_NAV": "nav", "EMCY_FRONT": "front", "EMCY_REAR": "rear",
                "EMCY_POWER": "power", "EMCY_BASE": "base"}
S = PodState


class VehicleController(Node):
    tick_hz = 100
    heartbeat_message = "HB_VEHICLE"

    class Config(PlannedProfileConfig):
        """The planned profile and pod constants (the run plan states them for a run), the
        speed loop and the supervision timing."""

        stop_target_m: float = Field(1150.0, gt=0.0, le=100_000.0)
        mass_kg: float = Field(250.0, gt=0.0, le=100_000.0)
        #: effective radius of the thrust: torque = force * r
        thrust_radius_m: float = Field(0.1, gt=0.0, le=2.0)
        speed_kp_n_per_mps: float = Field(800.0, ge=0.0)
        #: time from start to SAFE
        boot_s: float = Field(0.5, ge=0.0, le=60.0)
        heartbeat_timeout_s: float = Field(0.2, gt=0.0, le=10.0)
        #: how long the brakes have to confirm before the secondary path is applied
        brake_confirm_s: float = Field(0.3, gt=0.0, le=10.0)

    cfg: Config
    DEVICES = ("brake_valves",)
    TASKS = (  # name, Hz, budget us, phase, method
        ("supervise", 100, 300, "logic", "_supervise"),
        ("control", 100, 300, "logic", "_control"),
        ("mc_poll", 100, 100, "tx", "_send_mc"),
        ("brake_cmd", 50, 100, "tx", "_send_brake_cmd"),
        ("contactor_cmd", 10, 100, "tx", "_send_contactor_cmd"),
        ("state", 10, 100, "tx", "_send_state"),
        ("observe", 100, 50, "tx", "_publish_state"),
    )

    def setup(self) -> None:
        c = self.cfg
        self.plan = RunPlan(accel_mps2=c.accel_mps2, top_speed_mps=c.top_speed_mps,
                            brake_decel_mps2=c.brake_decel_mps2, stop_target_m=c.stop_target_m)
        self.sm = StateMachine()
        self.hb = HeartbeatMonitor(PEERS, timeout_ns=int(c.heartbeat_timeout_s * 1e9),
                                   start_ns=self.clock.now_ns())
        self.ebp = EmergencyBrakingProtocol(self, EbpConfig(
            confirm_deadline_ns=int(c.brake_confirm_s * 1e9)))
        self.pose: dict[str, Any] | None = None
        self.pose_t: int | None = None
        self.pads: list[float | None] = [None] * 4
        self.pads_t: int | None = None
        self.mc_status: dict[str, Any] | None = None
        self.mc_status_t: int | None = None
        self.hv_closed: bool | None = None
        self.launch_t: int | None = None
        self.coast_t: int | None = None
        self.brake_cmd = 0
        self.brake_path = 0
        self.contactors_close = True
        self.motor_enabled = False
        self.torque_cmd_nm = 0.0
        self.front_env_frames = 0
        self.operator_cmds: list[tuple[int, str]] = []
        for name in ("HB_NAV", "HB_FRONT", "HB_REAR", "HB_POWER", "HB_MC"):
            self.subscribe(name, self._heartbeat_handler(name[3:].lower()))
        for name in EMCY_SENDERS:
            self.subscribe(name, self._emergency_handler(EMCY_SENDERS[name]))
        self.subscribe("NAV_POSE", self._on_pose)
        self.subscribe("FRONT_BRAKE_GAP", self._on_pads)
        self.subscribe("MC_STATUS", self._on_mc_status)
        self.subscribe("BMS_PACK", self._on_bms_pack)
        self.subscribe("BASE_CMD", self._on_base_cmd)
        self.subscribe("FRONT_ENV", self._on_front_env)
        #: rolling counters of the frames the supervision relies on (the heartbeats, the
        #: pose, the pads, the motor controller): a jump is a frame that never arrived
        self.sequence_watch = SequenceWatch()
        self._transitions: tuple[tuple[int, int, int, str], ...] = ()
        self._publish_state(self.clock.now_ns())
        super().setup()

    def _publish_state(self, t_ns: int) -> None:
        """``vehicle.state`` at the end of every tick (firmware.runtime.topic_types)."""
        h = self.sm.history
        if len(h) != len(self._transitions):
            self._transitions = tuple((t, int(a), int(b), why) for t, a, b, why in h)
        r = self.ebp.record
        self.topics.publish("vehicle.state", VehicleState(
            int(self.sm.state), self.sm.name, int(self.brake_cmd), int(self.brake_path),
            bool(self.contactors_close), bool(self.motor_enabled), float(self.torque_cmd_nm),
            None if r is None else EmergencyInfo(r.reason, r.sender, r.t_trigger_ns,
                                                 r.t_brake_cmd_ns),
            self._transitions), t_ns)

    @property
    def state_value(self) -> int:
        return int(self.sm.state)

    # receive handlers ---------------------------------------------------------------------
    def _heartbeat_handler(self, peer: str):
        stream = f"HB_{peer.upper()}"

        def on(sig: dict[str, Any], t_ns: int) -> None:
            self.sequence_watch.check(stream, int(sig["counter"]), 256, t_ns)
            self.hb.beat(peer, int(sig["counter"]), int(sig["state"]), int(sig["health"]), t_ns)
        return on

    def _emergency_handler(self, sender: str):
        reasons = self.dict.choices("EMCY_NAV", "reason")

        def on(sig: dict[str, Any], t_ns: int) -> None:
            reason = reasons.get(int(sig["reason"]), f"code_{int(sig['reason'])}")
            self._emergency(self.clock.now_ns(), reason, sender, int(sig["detail"]))
        return on

    def _on_pose(self, sig: dict[str, Any], t_ns: int) -> None:
        self.sequence_watch.check("NAV_POSE", int(sig["counter"]), 16, t_ns)
        self.pose, self.pose_t = sig, t_ns

    def _on_pads(self, sig: dict[str, Any], t_ns: int) -> None:
        self.sequence_watch.check("FRONT_BRAKE_GAP", int(sig["counter"]), 256, t_ns)
        self.pads = [float(sig[f"gap{i}_mm"]) if int(sig[f"health{i}"]) == 0 else None
                     for i in range(1, 5)]
        self.pads_t = t_ns

    def _on_mc_status(self, sig: dict[str, Any], t_ns: int) -> None:
        self.sequence_watch.check("MC_STATUS", int(sig["counter"]), 256, t_ns)
        self.mc_status, self.mc_status_t = sig, t_ns

    def _on_bms_pack(self, sig: dict[str, Any], t_ns: int) -> None:
        self.hv_closed = bool(sig["hv_contactor_closed"])

    def _on_front_env(self, sig: dict[str, Any], t_ns: int) -> None:
        self.front_env_frames += 1
        self.topics.publish("cabin_pressure_pa", sig["cabin_pressure_pa"], t_ns)

    def _on_base_cmd(self, sig: dict[str, Any], t_ns: int) -> None:
        cmd = self.dict.choices("BASE_CMD", "command").get(int(sig["command"]), "none")
        now = self.clock.now_ns()
        self.operator_cmds.append((now, cmd))
        st = self.sm.state
        if cmd == "arm" and st is S.SAFE and self.hb.all_alive(now) and not self.ebp.active:
            self.sm.go(S.READY, now, "operator arm")
        elif cmd == "launch" and st is S.READY:
            if self.hb.all_alive(now) and not self.ebp.active and self._pose_fresh(now):
                self.sm.go(S.ACCELERATING, now, "operator launch")
                self.launch_t = now
            else:
                self.log.warning("vehicle: launch refused (heartbeats %s, fault %s)",
                                 self.hb.lost(), self.ebp.active)
        elif cmd == "stop":
            if st in MOVING:
                # a remote stop while moving brakes through the emergency protocol
                self._emergency(now, "operator_stop", "base", 0)
            elif st is S.READY:
                self.sm.go(S.SAFE, now, "operator stop")
        elif cmd == "clear_fault" and st is S.FAULT_LATCHED:
            if self.ebp.clear(now, self._speed()):
                self.sm.go(S.SAFE, now, "operator clear")
                for reason in list(self._active_emergencies):
                    self.clear_emergency(reason)
                self.contactors_close = True

    # helpers ------------------------------------------------------------------------------
    def _speed(self) -> float | None:
        """Pod speed: the navigation pose while it is valid and fresh, else the motor
        controller's speed (its rpm is the wheel-equivalent rpm), so a lost or diverged
        estimator cannot keep the protocol from seeing the pod stop."""
        now = self.clock.now_ns()
        if self.pose is not None and self._pose_fresh(now) and not bool(self.pose["diverged"]):
            return float(self.pose["velocity_mps"])
        if self.mc_status is not None and self.mc_status_t is not None and \
                now - self.mc_status_t <= 100_000_000:
            return float(self.mc_status["rpm"]) * 2 * math.pi * self.cfg.thrust_radius_m / 60.0
        return None if self.pose is None else float(self.pose["velocity_mps"])

    def _pose_fresh(self, now: int) -> bool:
        return self.pose_t is not None and now - self.pose_t <= 100_000_000 and bool(
            self.pose["valid"])

    def _emergency(self, t_ns: int, reason: str, sender: str, detail: int) -> None:
        started = self.ebp.trigger(t_ns, reason, sender, detail)
        if started and self.sm.can(S.EMERGENCY_BRAKING):
            self.sm.go(S.EMERGENCY_BRAKING, t_ns, f"{reason} from {sender}")
        if sender == "vehicle":
            self.raise_emergency(reason, detail, t_ns)

    # Actuators interface used by the emergency braking protocol ---------------------------
    def cut_propulsion(self, t_ns: int) -> None:
        self.motor_enabled = False
        self.torque_cmd_nm = 0.0
        self._send_mc(t_ns)  # this tick, not at the next 10 ms slot

    def apply_brakes(self, path: str, t_ns: int) -> None:
        self.brake_cmd = 2
        self.brake_path = {"primary": 1, "secondary": 2, "both": 3}[path]
        valves = self.devices.get("brake_valves")
        if valves is not None:
            try:
                valves.apply(path)
            except Exception as exc:  # noqa: BLE001 - a valve fault must not stop the protocol
                self.log.error("vehicle: brake valve command failed: %s", exc)
        self._send_brake_cmd(t_ns)

    def open_contactors(self, t_ns: int) -> None:
        self.contactors_close = False
        self._send_contactor_cmd(t_ns)

    # logic --------------------------------------------------------------------------------
    def _supervise(self, t_ns: int) -> None:
        if self.sm.state is S.BOOT and t_ns - self.hb.start_ns >= int(self.cfg.boot_s * 1e9):
            self.sm.go(S.SAFE, t_ns, "boot complete")
        for peer in self.hb.check(t_ns):
            reason = "motor_controller_lost" if peer == "mc" else "heartbeat_lost"
            self._emergency(t_ns, reason, "vehicle", PEERS.index(peer))
        moving = self.sm.state in MOVING
        if moving and self.pose is not None and bool(self.pose["diverged"]):
            self._emergency(t_ns, "estimator_divergence", "vehicle", 0)
        if moving and (self.pose_t is None or t_ns - self.pose_t > 200_000_000):
            self._emergency(t_ns, "no_position_source", "vehicle", 0)
        if self.ebp.active:
            self.ebp.step(t_ns, self.pads, self._speed(), self.hv_closed)
            if self.ebp.phase is Phase.LATCHED and self.sm.state is S.EMERGENCY_BRAKING:
                self.sm.go(S.FAULT_LATCHED, t_ns, "stopped, contactors open")

    def _control(self, t_ns: int) -> None:
        st = self.sm.state
        if st not in MOVING:
            self.motor_enabled = False
            self.torque_cmd_nm = 0.0
            return
        assert self.launch_t is not None
        t_s = (t_ns - self.launch_t) * 1e-9
        x = float(self.pose["position_m"]) if self.pose else 0.0
        v = self._speed() or 0.0
        if st is S.ACCELERATING:
            if v >= self.plan.top_speed_mps - 0.2:
                self.sm.go(S.COASTING, t_ns, "top speed")
                self.coast_t = t_ns
            elif self.plan.should_brake(x, v):
                self.sm.go(S.BRAKING, t_ns, "braking point reached while accelerating")
        if self.sm.state is S.COASTING and self.plan.should_brake(x, v):
            self.sm.go(S.BRAKING, t_ns, "braking point")
        st = self.sm.state
        if st is S.ACCELERATING:
            v_plan = self.plan.planned_speed(t_s + 0.01)
            c = self.cfg
            force = c.mass_kg * self.plan.accel_mps2 + c.speed_kp_n_per_mps * (v_plan - v)
            self.motor_enabled = True
            self.torque_cmd_nm = max(0.0, min(force * self.cfg.thrust_radius_m, 3000.0))
        else:
            self.motor_enabled = False
            self.torque_cmd_nm = 0.0
        if st is S.BRAKING:
            if self.brake_cmd != 1:
                self.brake_cmd, self.brake_path = 1, 1
                valves = self.devices.get("brake_valves")
                if valves is not None:
                    valves.apply("primary", level="nominal")
            if abs(v) <= 0.05:
                self.sm.go(S.STOPPED, t_ns, "standstill")

    # transmit -----------------------------------------------------------------------------
    def _send_mc(self, t_ns: int) -> None:
        self.send("VC_MOTOR_CMD", {
            "mode": 1 if self.motor_enabled else 0,
            "torque_cmd_nm": self.torque_cmd_nm if self.motor_enabled else 0.0,
            "speed_cmd_mps": 0.0, "enable": 1 if self.motor_enabled else 0,
            "counter": self._count("VC_MOTOR_CMD")})
        self.send("VC_MC_POLL", {"request": 1, "counter": self._count("VC_MC_POLL")})

    def _send_brake_cmd(self, t_ns: int) -> None:
        self.send("VC_BRAKE_CMD", {"brake_cmd": self.brake_cmd, "path": self.brake_path,
                                   "counter": self._count("VC_BRAKE_CMD")})

    def _send_contactor_cmd(self, t_ns: int) -> None:
        self.send("VC_CONTACTOR_CMD", {"hv_close": int(self.contactors_close),
                                       "lv_close": 1, "counter": self._count("VC_CONTACTOR_CMD")})

    def _send_state(self, t_ns: int) -> None:
        r = self.ebp.record
        self.send("VC_STATE", {
            "state": int(self.sm.state), "fault_latched": int(self.sm.state is S.FAULT_LATCHED),
            "emergency": int(self.ebp.active),
            "reason": self.dict.code("VC_STATE", "reason", r.reason) if r and r.reason in
            self.dict.choices("VC_STATE", "reason").values() else 0,
            "planned_speed_mps": 0.0 if self.launch_t is None else
            self.plan.planned_speed((t_ns - self.launch_t) * 1e-9),
            "stop_target_m": self.plan.stop_target_m,
            "counter": self._count("VC_STATE")})

    def _send_heartbeat(self, t_ns: int) -> None:
        self.state = int(self.sm.state)
        super()._send_heartbeat(t_ns)

    # summary ------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        r = self.ebp.record
        return {
            "front_env_frames": self.front_env_frames,
            "cabin_pressure_pa": self.topics.get("cabin_pressure_pa"),
            "final_state": self.sm.name,
            "transitions": [(round(t * 1e-9, 4), a.name.lower(), b.name.lower(), why)
                            for t, a, b, why in self.sm.history],
            "ebp": None if r is None else {
                "reason": r.reason, "sender": r.sender, "detail": r.detail,
                "t_trigger_s": r.t_trigger_ns * 1e-9,
                "t_brake_cmd_s": None if r.t_brake_cmd_ns is None else r.t_brake_cmd_ns * 1e-9,
                "t_confirmed_s": None if r.t_confirmed_ns is None else r.t_confirmed_ns * 1e-9,
                "t_secondary_s": None if r.t_secondary_ns is None else r.t_secondary_ns * 1e-9,
                "t_contactors_open_s": None if r.t_contactors_open_ns is None
                else r.t_contactors_open_ns * 1e-9,
                "secondary_reasons": list(r.secondary_reasons),
                "phase": self.ebp.phase.value},
            "heartbeats_lost": self.hb.lost(),
            # a jump in a peer's rolling counter is a heartbeat that never arrived
            "heartbeat_counter_jumps": {p: s.counter_jumps for p, s in self.hb.state.items()},
            "health_events": self.health_watch.summary(),
            "frames_missed": dict(sorted(self.sequence_watch.missed.items())),
            "counter_gaps": self.sequence_watch.summary(),
        }
