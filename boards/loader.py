"""The board loader: the one place that chooses a backend.

It reads board files, builds the hal objects for ``sim`` (device models on simulated
buses, all nodes on one lockstep clock and one simulated CAN wire) or ``linux`` (smbus2,
spidev, SocketCAN, gpiod, IIO, pyserial), hands them to drivers, and the drivers and a CAN
bus to the node applications.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from boards.schema import BoardFile, BoardFileError, DeviceCfg, load_board_file
from bus.dictionary import MessageDictionary
from drivers.registry import driver_classes
from firmware.nodes import NODE_CLASSES
from firmware.runtime.node import Node, NodeContext

BOARD_DIR = Path(str(resources.files("boards")))
SIM_BOARDS = ("bbb_nav", "sama5d27_front", "sama5d27_rear", "bbb_vehicle", "sama5d27_power")


def board_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return BOARD_DIR / f"{name_or_path}.toml"


@dataclass
class Assembly:
    """What a backend built: the clock, the nodes, and (sim only) the simulated pod."""

    clock: Any
    nodes: list[Node]
    boards: list[BoardFile]
    sim: Any = None
    extras: dict[str, Any] = field(default_factory=dict)


def load_boards(names: list[str], backend: str) -> list[BoardFile]:
    known = set(driver_classes())
    models: set[str] | None = None
    if backend == "sim":
        from sim_backend.models.registry import model_classes

        models = set(model_classes())
    return [load_board_file(board_path(n), known, models) for n in names]


def _sim_handle(pod: Any, board: BoardFile, dev: DeviceCfg, model: Any) -> Any:
    from sim_backend.mounting import mount

    kind = dev.transport
    if kind == "i2c":
        return mount(model, "i2c", i2c_bus=pod.i2c_bus(board.board, dev.bus), address=dev.address)
    if kind == "spi":
        return mount(model, "spi", spi_name=f"{board.board}:{dev.bus}.{dev.cs}",
                     spi_mode=dev.spi_mode, spi_speed_hz=dev.spi_speed_hz or 1_000_000)
    if kind in ("serial", "bno055_uart"):
        baud = next(s.baudrate for s in board.serial if s.name == dev.bus)
        port = mount(model, "serial", serial_name=f"{board.board}:{dev.bus}", baudrate=baud)
        if kind == "bno055_uart":
            from drivers.bno055_uart import Bno055UartTransport

            return Bno055UartTransport(port)
        return port
    if kind == "adc":
        assert board.adc is not None
        return mount(model, "adc", adc_bits=board.adc.bits, adc_full_scale_v=board.adc.full_scale_v)
    if kind == "gpio":
        return mount(model, "gpio", clock_now=pod.clock.now_ns, gpio_names=dev.line_names)
    raise BoardFileError(f"{board.board}: device {dev.name}: unsupported transport {kind}")


NODE_ORDER = {"power": 0, "rear": 1, "front": 2, "nav": 3, "vehicle": 4}


@dataclass
class SimNodeParts:
    """One node's share of a simulated pod: its config and its mounted sim handles."""

    board: BoardFile
    node: str
    config: dict[str, Any]
    devices: list[tuple[DeviceCfg, Any]]


def mount_sim(seed: int, board_names: list[str] | None = None,
              world_config: dict[str, Any] | None = None, pacer: Any = None,
              node_params: dict[str, dict[str, Any]] | None = None,
              ) -> tuple[Any, list[BoardFile], MessageDictionary, list[SimNodeParts], Any]:
    """The simulated pod with every board's device models mounted on its buses: the pod,
    the boards, the dictionary, each node's parts (in board-file order) and the world
    parts. ``world_config`` (plain data: track, pod, packs, profile) configures the world,
    its packs and peers before devices are mounted."""
    from sim_backend.models.registry import model_classes
    from sim_backend.pod import SimPod
    from sim_backend.setup import configure_world

    boards = load_boards(list(board_names or SIM_BOARDS), "sim")
    dictionary = MessageDictionary()
    pod = SimPod(seed=seed, bitrate=dictionary.bitrate, pacer=pacer)
    pod_parts = configure_world(pod, dict(world_config or {}))
    models = model_classes()
    parts: list[SimNodeParts] = []
    for board in boards:
        for node_name in board.nodes:
            mounted = []
            for dev in board.devices:
                if dev.node != node_name:
                    continue
                target = f"{node_name}.{dev.name}"
                model = models[dev.compatible](pod.world, target, dict(dev.model))
                pod.add_model(target, model)
                mounted.append((dev, _sim_handle(pod, board, dev, model)))
            params = dict(board.node.get(node_name).params) if node_name in board.node else {}
            params.update((node_params or {}).get(node_name, {}))
            parts.append(SimNodeParts(board, node_name, params, mounted))
    return pod, boards, dictionary, parts, pod_parts


def build_sim(seed: int, board_names: list[str] | None = None,
              world_config: dict[str, Any] | None = None, pacer: Any = None,
              node_params: dict[str, dict[str, Any]] | None = None) -> Assembly:
    """All five boards' nodes on one simulated pod, one lockstep clock, one CAN wire."""
    pod, boards, dictionary, parts, pod_parts = mount_sim(seed, board_names, world_config,
                                                          pacer, node_params)
    drivers = driver_classes()
    nodes: list[Node] = []
    for part in parts:
        devices = {dev.name: drivers[dev.compatible](dev.name, handle, dict(dev.params))
                   for dev, handle in part.devices}
        ctx = NodeContext(name=part.node, clock=pod.clock, can_bus=pod.can_bus_for(part.node),
                          dictionary=dictionary, devices=devices, config=part.config,
                          log=logging.getLogger(f"pod.{part.node}"))
        nodes.append(NODE_CLASSES[part.node](ctx))
    nodes.sort(key=lambda n: NODE_ORDER.get(n.name, 9))
    return Assembly(clock=pod.clock, nodes=nodes, boards=boards, sim=pod,
                    extras={"parts": pod_parts})


def build_linux(board_file: str) -> Assembly:
    """One board's node(s) on the Linux backends (see hal/linux)."""
    from boards.linux_build import build_board  # imported here: board-only dependencies

    boards = load_boards([board_file], "linux")
    return build_board(boards[0])
