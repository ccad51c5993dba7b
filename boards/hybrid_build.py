"""Hybrid mode (``hil-run --can INTERFACE:CHANNEL``): sim physics, real CAN.

The host process keeps the simulated world, its device models and the simulated peers (the
motor controller and the base station); each node runs in its own process with its drivers
on ``hal.remote`` proxies of the host's simulated buses and its CAN on a real python-can bus
(SocketCAN ``vcan0`` in the kernel test). The host's gateway joins the two CAN worlds: every
frame the nodes put on the real bus is queued on the simulated wire (so the peers hear it and
the bus statistics and log see the whole pod), and every frame a peer sends on the simulated
wire is sent on the real bus.

This module builds both ends; ``harness/hybrid.py`` runs the lockstep exchange.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from boards.loader import load_pod_layout, mount_sim
from bus.dictionary import MessageDictionary
from drivers.registry import driver_classes
from firmware.nodes import NODE_CLASSES
from firmware.runtime.node import Node, NodeContext
from hal.i2c import I2cDevice
from hal.remote import (
    RemoteAdcChannel,
    RemoteGpioLine,
    RemoteI2cBus,
    RemoteLink,
    RemoteSerialPort,
    RemoteSpiDevice,
)


@dataclass
class NodeSpec:
    """What a node process needs to build its node: plain data, sent through a pipe."""

    node: str
    config: dict[str, Any]
    #: per device: name, compatible, params and ``handle`` (kind, handle ids, static attrs)
    devices: list[dict[str, Any]]


@dataclass
class HybridHost:
    """The host's end: the simulated pod, the handle table the node processes call into,
    and one spec per node in the fixed node order."""

    pod: Any
    dictionary: MessageDictionary
    handles: list[tuple[str, Any]]
    specs: list[NodeSpec]
    parts: dict[str, Any] = field(default_factory=dict)

    def open_gateway(self, can_spec: str) -> CanGateway:
        from hal.linux.can import open_can_bus

        return CanGateway(self.pod, open_can_bus(can_spec, restart=False))


def build_hybrid_host(seed: int, world_config: dict[str, Any] | None = None,
                      node_params: dict[str, dict[str, Any]] | None = None,
                      board_dir: Path | None = None) -> HybridHost:
    """The simulated pod, its handle table and the node specs; ``board_dir`` as in
    ``boards.loader.mount_sim`` (the board files, sim/pod.toml and overlays to use)."""
    pod, _boards, dictionary, parts, pod_parts = mount_sim(
        seed, world_config=world_config, node_params=node_params, board_dir=board_dir)
    layout = load_pod_layout(board_dir)
    handles: list[tuple[str, Any]] = []
    shared: dict[int, int] = {}  # id(host object) -> handle id: an I2C bus is shared

    def register(kind: str, obj: Any) -> int:
        key = id(obj)
        if key not in shared:
            shared[key] = len(handles)
            handles.append((kind, obj))
        return shared[key]

    specs = []
    for part in sorted(parts, key=lambda p: layout.rank(p.node)):
        devices = []
        for dev, h in part.devices:
            devices.append({"name": dev.name, "compatible": dev.compatible,
                            "params": dict(dev.params), "poll_hz": dev.poll_hz,
                            "handle": _export_handle(dev.transport, h, register)})
        specs.append(NodeSpec(part.node, dict(part.config), devices))
    return HybridHost(pod, dictionary, handles, specs, dict(pod_parts))


def _export_handle(transport: str, h: Any, register: Any) -> dict[str, Any]:
    """The plain-data description of a simulated handle for the node's proxy."""
    if transport == "i2c":
        return {"kind": "i2c", "id": register("i2c", h.bus), "bus_name": h.bus.name,
                "addr": h.addr}
    if transport == "spi":
        return {"kind": "spi", "id": register("spi", h), "name": h.name, "mode": h.mode,
                "speed_hz": h.speed_hz}
    if transport in ("serial", "bno055_uart"):
        port = h.port if transport == "bno055_uart" else h
        return {"kind": transport, "id": register("serial", port), "name": port.name,
                "baudrate": port.baudrate}
    if transport == "adc":
        return {"kind": "adc", "id": register("adc", h), "name": h.name, "bits": h.bits,
                "volts_per_count": h.volts_per_count}
    if transport == "gpio":
        return {"kind": "gpio", "lines": [(register("gpio", line), line.name) for line in h]}
    raise ValueError(f"hybrid mode: no remote handle for transport {transport!r}")


class CanGateway:
    """Joins the real bus the nodes are on to the simulated wire the peers are on."""

    def __init__(self, pod: Any, real_bus: can.BusABC) -> None:
        from sim_backend.can_bus import SimCanBus

        self.real = real_bus
        self.sim = SimCanBus(pod.can, "gateway")
        self.to_sim = 0
        self.to_real = 0
        self.real_errors = 0

    def pump_real_to_sim(self) -> None:
        """Frames the nodes sent since the last pump go onto the simulated wire now."""
        while True:
            try:
                msg = self.real.recv(timeout=0.0)
            except (can.CanError, OSError):
                self.real_errors += 1
                return
            if msg is None:
                return
            if msg.is_error_frame:
                continue
            self.sim.send(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                      is_extended_id=msg.is_extended_id,
                                      is_remote_frame=msg.is_remote_frame, dlc=msg.dlc))
            self.to_sim += 1

    def pump_sim_to_real(self) -> None:
        """Frames the simulated peers finished on the wire go out on the real bus."""
        while (msg := self.sim.recv(timeout=0.0)) is not None:
            try:
                self.real.send(can.Message(arbitration_id=msg.arbitration_id,
                                           data=bytes(msg.data),
                                           is_extended_id=msg.is_extended_id,
                                           is_remote_frame=msg.is_remote_frame, dlc=msg.dlc))
                self.to_real += 1
            except (can.CanError, OSError):
                self.real_errors += 1

    def shutdown(self) -> None:
        self.real.shutdown()


# ------------------------------------------------------------------------- node process


class LockstepClock:
    """The node process's clock: the host's lockstep time, set tick by tick. Waiting is
    the host's business, so ``sleep_until`` only moves the time forward."""

    def __init__(self, t_ns: int = 0) -> None:
        self._now = int(t_ns)

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, t_ns: int) -> None:
        if t_ns > self._now:
            self._now = int(t_ns)


class LockstepStampedBus(can.BusABC):
    """A real bus whose received frames carry the lockstep time of the tick that reads
    them: the kernel's receive stamps are wall time, which means nothing to a node whose
    clock is the simulation's."""

    def __init__(self, inner: can.BusABC, clock: LockstepClock) -> None:
        self.inner = inner
        self.clock = clock
        super().__init__(channel=getattr(inner, "channel", None))
        self.channel_info = f"lockstep:{getattr(inner, 'channel_info', '')}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout=0.0)
        if msg is not None:
            msg.timestamp = self.clock.now_ns() * 1e-9
        return msg, True  # the inner bus (the kernel, on SocketCAN) has filtered already

    def _apply_filters(self, filters: Any) -> None:
        if hasattr(self, "inner"):
            self.inner.set_filters(filters)

    @property
    def state(self) -> can.BusState:
        return self.inner.state

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def _proxy(h: dict[str, Any], link: RemoteLink, i2c_buses: dict[int, RemoteI2cBus]) -> Any:
    kind = h["kind"]
    if kind == "i2c":
        bus = i2c_buses.get(h["id"])
        if bus is None:
            bus = i2c_buses[h["id"]] = RemoteI2cBus(link, h["id"], h["bus_name"])
        return I2cDevice(bus, h["addr"])
    if kind == "spi":
        return RemoteSpiDevice(link, h["id"], h["name"], h["mode"], h["speed_hz"])
    if kind in ("serial", "bno055_uart"):
        port = RemoteSerialPort(link, h["id"], h["name"], h["baudrate"])
        if kind == "bno055_uart":
            from drivers.bno055_uart import Bno055UartTransport

            return Bno055UartTransport(port)
        return port
    if kind == "adc":
        return RemoteAdcChannel(link, h["id"], h["name"], h["bits"], h["volts_per_count"])
    if kind == "gpio":
        return [RemoteGpioLine(link, i, name) for i, name in h["lines"]]
    raise ValueError(f"hybrid mode: unknown handle kind {kind!r}")


def build_hybrid_node(spec: NodeSpec, link: RemoteLink, can_spec: str,
                      ) -> tuple[Node, LockstepClock]:
    """In the node's own process: drivers on remote handles, CAN on the real bus."""
    from hal.linux.can import open_can_bus

    clock = LockstepClock()
    drivers = driver_classes()
    i2c_buses: dict[int, RemoteI2cBus] = {}
    devices = {d["name"]: drivers[d["compatible"]](d["name"], _proxy(d["handle"], link,
                                                                      i2c_buses),
                                                   dict(d["params"]))
               for d in spec.devices}
    bus = LockstepStampedBus(open_can_bus(can_spec, restart=False), clock)
    ctx = NodeContext(name=spec.node, clock=clock, can_bus=bus, dictionary=MessageDictionary(),
                      devices=devices, config=dict(spec.config),
                      log=logging.getLogger(f"pod.{spec.node}"),
                      device_rates={d["name"]: d["poll_hz"] for d in spec.devices})
    return NODE_CLASSES[spec.node](ctx), clock
