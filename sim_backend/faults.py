"""Fault injection on the simulated pod: devices, buses, packs, the tube, the peers.

``prepare(pod, kind, target, params)`` checks a scenario's fault against what the pod has
(a bad target is a clear ``ValueError`` before the run starts) and returns the action that
applies it at its time. Faults of the firmware nodes themselves (a node that hangs, stops
its heartbeat) are applied by the runner, which owns the nodes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from sim_backend.can_bus import SimCanBus

Action = Callable[[], None]
NODE_FAULTS = ("heartbeat_loss", "node_hang")


class FaultTargetError(ValueError):
    pass


class PressureLeak:
    """A leak: ``field`` of ``world.env`` falls at ``rate_pa_per_s`` down to ``floor_pa``."""

    def __init__(self, world: Any, field: str, rate_pa_per_s: float, floor_pa: float) -> None:
        self.world = world
        self.field = field
        self.rate = rate_pa_per_s
        self.floor = floor_pa
        self.active = False

    def step(self, t_ns: int, dt_s: float) -> None:
        if self.active:
            v = getattr(self.world.env, self.field)
            setattr(self.world.env, self.field, max(self.floor, v - self.rate * dt_s))


class HeatRamp:
    """A temperature in ``world.env`` rising at ``rate_c_per_s`` up to ``max_c``."""

    def __init__(self, world: Any, field: str, rate_c_per_s: float, max_c: float) -> None:
        self.world = world
        self.field = field
        self.rate = rate_c_per_s
        self.max_c = max_c
        self.active = False

    def step(self, t_ns: int, dt_s: float) -> None:
        if self.active:
            v = getattr(self.world.env, self.field)
            setattr(self.world.env, self.field, min(self.max_c, v + self.rate * dt_s))


class Babbler:
    """A controller gone wrong: keeps a high-priority frame queued all the time, so every
    frame with a higher identifier waits for it (classic babbling idiot)."""

    def __init__(self, pod: Any, arbitration_id: int, data: bytes) -> None:
        self.bus = SimCanBus(pod.can, "babbler")
        self.msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
        self.active = False
        self.sent = 0

    def step(self, t_ns: int, dt_s: float) -> None:
        if self.active and len(self.bus.tx_queue) < 2:
            self.bus.send(self.msg)
            self.bus.send(self.msg)
            self.sent += 2
        self.bus.rx_queue.clear()


def _cell(target: str, prefix: str, n: int) -> int:
    if not target.startswith(prefix):
        raise FaultTargetError(f"target {target!r}: expected {prefix}<cell index>")
    try:
        idx = int(target[len(prefix):])
    except ValueError:
        raise FaultTargetError(f"target {target!r}: cell index is not a number") from None
    if not 0 <= idx < n:
        raise FaultTargetError(f"target {target!r}: cell index outside 0..{n - 1}")
    return idx


def prepare(pod: Any, kind: str, target: str, params: dict[str, Any]) -> Action:
    w = pod.world

    def model(tgt: str) -> Any:
        m = pod.models.get(tgt)
        if m is None:
            raise FaultTargetError(f"target {tgt!r}: no such device; devices: "
                                   + ", ".join(sorted(pod.models)))
        return m

    def part(name: str) -> Any:
        p = w.parts.get(name)
        if p is None:
            raise FaultTargetError(f"{kind}: the simulated pod has no {name}")
        return p

    if kind in ("sensor_nack", "sensor_dead", "sensor_stuck"):
        m = model(target)
        sub = {"sensor_nack": "nack", "sensor_dead": "dead", "sensor_stuck": "stuck"}[kind]
        return lambda: m.inject(sub, **({"on": True} if sub != "stuck" else {}))
    if kind == "bq_crc_storm":
        m = model(target)
        p = float(params.get("probability", 0.5))
        return lambda: m.inject("crc_storm", p=p)
    if kind == "encoder_frame_errors":
        m = model(target)
        count = int(params.get("count", 50))
        return lambda: m.inject("parity_error", count=count)
    if kind == "cell_internal_short":
        pack = part("pack_hv").pack
        idx = _cell(target, "hv:", pack.n_cells)
        r = float(params.get("resistance_ohm", 1.0))
        if r <= 0:
            raise FaultTargetError("cell_internal_short: resistance_ohm must be positive")
        return lambda: pack.inject_internal_short(idx, r)
    if kind == "over_temperature":
        if target.startswith("hv:"):
            pack = part("pack_hv").pack
            idx = _cell(target, "hv:", pack.n_cells)
            heat = float(params.get("heat_w", 3000.0))
            return lambda: pack.inject_over_temperature(idx, heat_w=heat)
        field = target.removeprefix("env:")
        if not hasattr(w.env, field) or not field.endswith("_c"):
            raise FaultTargetError(f"over_temperature target {target!r}: use hv:<cell> or "
                                   "env:<temperature field>")
        ramp = HeatRamp(w, field, float(params.get("rate_c_per_s", 5.0)),
                        float(params.get("max_c", 120.0)))
        w.add_physics(ramp)
        return lambda: setattr(ramp, "active", True)
    if kind == "pressure_loss":
        field = target.removeprefix("env:")
        if not hasattr(w.env, field) or not field.endswith("_pa"):
            raise FaultTargetError(f"pressure_loss target {target!r}: use env:<pressure field>")
        leak = PressureLeak(w, field, float(params.get("rate_pa_per_s", 20_000.0)),
                            float(params.get("floor_pa", 1000.0)))
        w.add_physics(leak)
        return lambda: setattr(leak, "active", True)
    if kind == "strip_missed":
        count = int(params.get("count", 1))

        def hide() -> None:
            nxt = int(w.pod.position_m // w.track.strip_spacing_m)  # index of the next strip
            for k in range(count):
                w.track.missing_strips.add(nxt + k)
        return hide
    if kind == "motor_controller_silent":
        mc = part("motor_controller")
        return lambda: mc.inject("silent")
    if kind == "can_frame_loss":
        p = float(params.get("probability", 0.05))
        if not 0.0 <= p <= 1.0:
            raise FaultTargetError("can_frame_loss: probability must lie in 0..1")
        return lambda: setattr(pod.can, "frame_loss_p", p)
    if kind == "can_babbler":
        b = Babbler(pod, int(params.get("id", 0x001)), bytes(int(params.get("dlc", 8))))
        w.add_physics(b)
        return lambda: setattr(b, "active", True)
    if kind == "can_bus_off":
        bus = next((n for n in pod.can.nodes if n.node_name == target), None)
        if bus is None:
            raise FaultTargetError(f"can_bus_off target {target!r}: no such CAN node")
        return lambda: setattr(bus, "bus_off", True)
    raise FaultTargetError(f"fault kind {kind!r} is not a simulation fault")
