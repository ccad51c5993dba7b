"""Fault injection on the simulated pod: devices, buses, packs, the tube, the peers.

``prepare(pod, kind, target, params)`` checks a scenario's fault against what the pod has
(a bad target is a clear ``ValueError`` before the run starts) and returns the action that
applies it at its time. Faults of the firmware nodes themselves (a node that hangs, stops
its heartbeat) are applied by the runner, which owns the nodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can

from sim_backend.can_bus import SimCanBus
from sim_backend.can_timing import frame_bits
from sim_backend.device_model import DeviceModel
from sim_backend.models.bq769x0 import Bq769x0Model
from sim_backend.models.ssi_encoder import SsiEncoderModel
from sim_backend.models.strip_sensor import StripSensorModel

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
    """A controller gone wrong (the classic babbling idiot): it always has a top-priority
    frame pending, so it wins every arbitration and the bus carries nothing else.

    The world steps before the CAN network catches up, so a queue topped up to a fixed
    depth would only fill a sliver of each advance; instead every sub-step queues as many
    frames as it takes to keep the wire busy up to the end of that sub-step."""

    def __init__(self, pod: Any, arbitration_id: int, data: bytes) -> None:
        self.bus = SimCanBus(pod.can, "babbler")
        self.msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
        self.frame_ns = math.ceil(frame_bits(arbitration_id, False, data) * pod.can.bit_ns)
        self.active = False
        self.sent = 0

    def step(self, t_ns: int, dt_s: float) -> None:
        self.bus.rx_queue.clear()
        if not self.active:
            return
        net = self.bus.network
        horizon_ns = t_ns + int(round(dt_s * 1e9))
        busy_from_ns = max(net.bus_free_ns, net.now_ns)
        # one frame in reserve, so the bus never idles between two sub-steps
        wanted = max(0, math.ceil((horizon_ns - busy_from_ns) / self.frame_ns)) + 1
        while len(self.bus.tx_queue) < wanted:
            self.bus.send(self.msg)
            self.sent += 1


class FaultWindow:
    """A fault that lasts ``duration_s`` from its injection, then goes away: ``on()`` at the
    start, ``hold()`` every world sub-step while it lasts, ``off()`` at the end."""

    def __init__(self, world: Any, duration_s: float, on: Action, off: Action,
                 hold: Action | None = None) -> None:
        self.world = world
        self.duration_ns = int(round(duration_s * 1e9))
        self.on, self.off, self.hold = on, off, hold
        self.until_ns: int | None = None

    def start(self) -> None:
        self.until_ns = self.world.t_ns + self.duration_ns
        self.on()

    def step(self, t_ns: int, dt_s: float) -> None:
        if self.until_ns is None:
            return
        if t_ns >= self.until_ns:
            self.off()
            self.until_ns = None
        elif self.hold is not None:
            self.hold()


class NackWindow(FaultWindow):
    """A NACK burst: the device stops acknowledging its address for ``duration_s``, then
    answers again (a loose connector, a bus glitch)."""

    def __init__(self, world: Any, model: Any, duration_s: float) -> None:
        super().__init__(world, duration_s, lambda: model.inject("nack", on=True),
                         lambda: model.inject("nack", on=False))
        self.model = model


def _duration(kind: str, params: dict[str, Any]) -> float | None:
    if "duration_s" not in params:
        return None
    try:
        d = float(params["duration_s"])
    except (TypeError, ValueError):
        d = math.nan
    if not (d > 0 and math.isfinite(d)):
        raise FaultTargetError(f"{kind}: duration_s must be a positive number of seconds")
    return d


def _probability(kind: str, params: dict[str, Any], default: float) -> float:
    try:
        p = float(params.get("probability", default))
    except (TypeError, ValueError):
        p = math.nan
    if not 0.0 <= p <= 1.0:
        raise FaultTargetError(f"{kind}: probability must lie in 0..1")
    return p


def _count(kind: str, params: dict[str, Any], default: int) -> int:
    try:
        n = int(params.get("count", default))
    except (TypeError, ValueError):
        n = -1
    if n < 1:
        raise FaultTargetError(f"{kind}: count must be a whole number >= 1")
    return n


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
    try:
        return _prepare(pod, kind, target, params)
    except FaultTargetError:
        raise
    except (TypeError, ValueError) as exc:  # a param of the wrong type (float("hot"), ...)
        raise FaultTargetError(f"{kind} params {params}: {exc}") from None


def _prepare(pod: Any, kind: str, target: str, params: dict[str, Any]) -> Action:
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

    if kind == "sensor_nack" and "duration_s" in params:
        window = NackWindow(w, model(target), _duration(kind, params) or 0.0)
        w.add_physics(window)
        return window.start
    if kind in ("sensor_nack", "sensor_dead", "sensor_stuck"):
        m = model(target)
        if kind == "sensor_stuck" and type(m).freeze is DeviceModel.freeze:
            raise FaultTargetError(f"sensor_stuck target {target!r}: this device has no "
                                   "output that can freeze")
        sub = {"sensor_nack": "nack", "sensor_dead": "dead", "sensor_stuck": "stuck"}[kind]
        return lambda: m.inject(sub, **({"on": True} if sub != "stuck" else {}))
    if kind == "bq_crc_storm":
        m = model(target)
        if not isinstance(m, Bq769x0Model):
            raise FaultTargetError(f"bq_crc_storm target {target!r}: not a BQ769x0 monitor")
        p = _probability(kind, params, 0.5)
        duration = _duration(kind, params)
        if duration is None:
            return lambda: m.inject("crc_storm", p=p)
        storm = FaultWindow(w, duration, lambda: m.inject("crc_storm", p=p),
                            lambda: m.inject("crc_storm", p=0.0))
        w.add_physics(storm)
        return storm.start
    if kind == "encoder_frame_errors":
        m = model(target)
        if not isinstance(m, SsiEncoderModel):
            raise FaultTargetError(f"encoder_frame_errors target {target!r}: not an SSI "
                                   "encoder")
        duration = _duration(kind, params)
        if duration is None:
            # the next ``count`` frames fail their parity check
            count = _count(kind, params, 50)
            return lambda: m.inject("parity_error", count=count)
        # interference on the line for a while: every frame read meanwhile has one bit
        # flipped (a flip in the start, data, parity or monoflop bit is caught by the
        # frame checks; one in the padding after the monoflop bit carries nothing)
        faults = m.faults

        def arm() -> None:
            faults.corrupt_next_reads = max(faults.corrupt_next_reads, 1)

        def disarm() -> None:
            faults.corrupt_next_reads = 0

        burst = FaultWindow(w, duration, arm, disarm, hold=arm)
        w.add_physics(burst)
        return burst.start
    if kind == "cell_internal_short":
        pack = part("pack_hv").pack
        idx = _cell(target, "hv:", pack.n_cells)
        r = float(params.get("resistance_ohm", 1.0))
        if r <= 0:
            raise FaultTargetError("cell_internal_short: resistance_ohm must be positive")
        return lambda: pack.inject_internal_short(idx, r)
    if kind == "cell_aged":
        pack = part("pack_hv").pack
        idx = _cell(target, "hv:", pack.n_cells)
        cap = float(params.get("capacity_fraction", 0.8))
        res = float(params.get("resistance_factor", 1.6))
        if not 0 < cap <= 1 or res < 1:
            raise FaultTargetError("cell_aged: capacity_fraction must lie in (0, 1] and "
                                   "resistance_factor be >= 1")
        return lambda: pack.inject_aging(idx, cap, res)
    if kind == "tab_loosening":
        pack = part("pack_hv").pack
        idx = _cell(target, "hv:", pack.n_cells)
        rate = float(params.get("rate_ohm_per_s", 1.0e-4))
        ceiling = float(params.get("max_ohm", 2.0e-3))
        if not (rate > 0 and ceiling > 0):
            raise FaultTargetError("tab_loosening: rate_ohm_per_s and max_ohm must be "
                                   "positive")
        return lambda: pack.inject_tab_ramp(idx, rate, ceiling)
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
        if not isinstance(model(target), StripSensorModel):
            raise FaultTargetError(f"strip_missed target {target!r}: not the strip sensors")
        count = _count(kind, params, 1)

        def hide() -> None:
            nxt = int(w.pod.position_m // w.track.strip_spacing_m)  # index of the next strip
            for k in range(count):
                w.track.missing_strips.add(nxt + k)
        return hide
    if kind == "motor_controller_silent":
        if target != "mc":
            raise FaultTargetError(f"motor_controller_silent target {target!r}: use mc")
        mc = part("motor_controller")
        return lambda: mc.inject("silent")
    if kind in ("can_frame_loss", "can_babbler") and target != pod.can.name:
        raise FaultTargetError(f"{kind} target {target!r}: the CAN bus is {pod.can.name!r}")
    if kind == "can_frame_loss":
        p = _probability(kind, params, 0.05)
        duration = _duration(kind, params)
        if duration is None:
            return lambda: setattr(pod.can, "frame_loss_p", p)
        loss = FaultWindow(w, duration, lambda: setattr(pod.can, "frame_loss_p", p),
                           lambda: setattr(pod.can, "frame_loss_p", 0.0))
        w.add_physics(loss)
        return loss.start
    if kind == "can_babbler":
        frame_id, dlc = int(params.get("id", 0x001)), int(params.get("dlc", 8))
        if not 0 <= frame_id <= 0x7FF or not 0 <= dlc <= 8:
            raise FaultTargetError("can_babbler: id must lie in 0..0x7FF and dlc in 0..8")
        b = Babbler(pod, frame_id, bytes(dlc))
        w.add_physics(b)
        return lambda: setattr(b, "active", True)
    if kind == "can_bus_off":
        bus = next((n for n in pod.can.nodes if n.node_name == target), None)
        if bus is None:
            raise FaultTargetError(f"can_bus_off target {target!r}: no such CAN node")
        return lambda: setattr(bus, "bus_off", True)
    raise FaultTargetError(f"fault kind {kind!r} is not a simulation fault")
