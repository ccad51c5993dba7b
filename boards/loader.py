"""The board loader: the one place that chooses a backend.

It reads board files, builds the hal objects for ``sim`` (device models on simulated
buses, all nodes on one lockstep clock and one simulated CAN wire) or ``linux`` (smbus2,
spidev, SocketCAN, gpiod, IIO, pyserial), hands them to drivers, and the drivers and a CAN
bus to the node applications.

Where the files come from: the packaged ``boards/`` directory, or a ``board_dir`` (``hil-run
--boards DIR``) holding the five board files, and optionally its own ``sim/pod.toml`` and
``sim/<board>.toml`` overlays (each one missing there is the packaged one). ``sim/pod.toml``
names the pod's board files and the nodes' step order: facts of the simulated pod (a board
runs its own nodes), kept out of ``boards/*.toml``, which are the deployable board files.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from boards.schema import (
    BoardFile,
    BoardFileError,
    DeviceCfg,
    SimOverlay,
    device_rates,
    load_board_file,
    load_sim_overlay,
)
from bus.dictionary import MessageDictionary
from drivers.base import DriverError
from drivers.registry import driver_classes
from firmware.nodes import NODE_CLASSES
from firmware.runtime.node import Node, NodeContext

BOARD_DIR = Path(str(resources.files("boards")))
#: the simulation-only overlays (``sim/<board>.toml``) beside the board files
SIM_DIR = "sim"


@dataclass(frozen=True)
class PodLayout:
    """``sim/pod.toml``: the pod's board files (simulated in this order) and the nodes' step
    order within a tick."""

    boards: tuple[str, ...]
    node_order: dict[str, int]

    def rank(self, node: str) -> int:
        return self.node_order.get(node, len(self.node_order))


def load_pod_layout(board_dir: Path | None = None) -> PodLayout:
    """``board_dir``/sim/pod.toml when there is one, else the packaged one."""
    path = board_dir / SIM_DIR / "pod.toml" if board_dir is not None else None
    if path is None or not path.is_file():
        path = BOARD_DIR / SIM_DIR / "pod.toml"
    try:
        raw = tomllib.loads(path.read_text())
        boards, order = raw["boards"], raw["node_order"]
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError) as exc:
        raise BoardFileError(f"{path}: not a pod file (boards, node_order): {exc}") from None
    if not (isinstance(boards, list) and isinstance(order, list)
            and all(isinstance(x, str) for x in boards + order)
            and len(set(order)) == len(order)):
        raise BoardFileError(f"{path}: boards and node_order must be lists of distinct names")
    return PodLayout(tuple(boards), {n: i for i, n in enumerate(order)})


POD = load_pod_layout()
SIM_BOARDS = POD.boards
NODE_ORDER = POD.node_order


def board_path(name_or_path: str, board_dir: Path | None = None) -> Path:
    """A board file by path, or by name in ``board_dir`` (default the packaged boards)."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return (board_dir or BOARD_DIR) / f"{name_or_path}.toml"


def sim_overlay_path(board_file: Path, board: BoardFile) -> Path | None:
    """The board's simulation overlay: ``sim/<file name>`` beside the board file, else the
    packaged ``sim/<board>.toml``, else None (no overlay: every model on its defaults)."""
    own = board_file.parent / SIM_DIR / board_file.name
    if own.is_file():
        return own
    packaged = BOARD_DIR / SIM_DIR / f"{board.board}.toml"
    return packaged if packaged.is_file() else None


@dataclass
class Assembly:
    """What a backend built: the clock, the nodes, and (sim only) the simulated pod."""

    clock: Any
    nodes: list[Node]
    boards: list[BoardFile]
    sim: Any = None
    extras: dict[str, Any] = field(default_factory=dict)


def load_boards(names: list[str], backend: str, board_dir: Path | None = None,
                ) -> list[BoardFile]:
    """The board files, validated (params included) for ``backend``."""
    return [board for board, _ in _load(names, backend, board_dir)]


def _load(names: list[str], backend: str, board_dir: Path | None,
          ) -> list[tuple[BoardFile, Path]]:
    """Each board file with the path it was read from."""
    known = set(driver_classes())
    models: set[str] | None = None
    if backend == "sim":
        from sim_backend.models.registry import model_classes

        models = set(model_classes())
    paths = [board_path(n, board_dir) for n in names]
    return [(load_board_file(p, known, models), p) for p in paths]


def check_board(path: Path, backend: str = "linux") -> tuple[BoardFile, Path | None]:
    """Load one board file as ``backend`` does, and its simulation overlay (if it has one),
    opening nothing: the board and the overlay's path. BoardFileError on a bad one."""
    [(board, _)] = _load([str(path)], backend, None)
    overlay = sim_overlay_path(path, board)
    load_sim_overlay(overlay, board)
    return board, overlay


def load_sim_boards(names: list[str], board_dir: Path | None = None,
                    ) -> list[tuple[BoardFile, SimOverlay]]:
    """The board files for the sim backend, each with its simulation overlay."""
    return [(board, load_sim_overlay(sim_overlay_path(path, board), board))
            for board, path in _load(names, "sim", board_dir)]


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
              board_dir: Path | None = None,
              ) -> tuple[Any, list[BoardFile], MessageDictionary, list[SimNodeParts], Any]:
    """The simulated pod with every board's device models mounted on its buses: the pod,
    the boards, the dictionary, each node's parts (in board-file order) and the world
    parts. ``world_config`` (plain data: track, pod, packs, profile) configures the world,
    its packs and peers before devices are mounted. ``board_dir`` replaces the packaged
    board files (and, where it has them, sim/pod.toml and the overlays)."""
    from sim_backend.models.registry import model_classes
    from sim_backend.pod import SimPod
    from sim_backend.setup import configure_world

    names = list(board_names or load_pod_layout(board_dir).boards)
    loaded = load_sim_boards(names, board_dir)
    boards = [board for board, _ in loaded]
    dictionary = MessageDictionary()
    pod = SimPod(seed=seed, bitrate=dictionary.bitrate, pacer=pacer)
    pod_parts = configure_world(pod, dict(world_config or {}))
    models = model_classes()
    parts: list[SimNodeParts] = []
    for board, overlay in loaded:
        for node_name in board.nodes:
            mounted = []
            for dev in board.devices:
                if dev.node != node_name:
                    continue
                target = f"{node_name}.{dev.name}"
                model = models[dev.compatible](pod.world, target,
                                               overlay.model_params(dev.name))
                pod.add_model(target, model)
                mounted.append((dev, _sim_handle(pod, board, dev, model)))
            params = dict(board.node.get(node_name).params) if node_name in board.node else {}
            params.update((node_params or {}).get(node_name, {}))
            parts.append(SimNodeParts(board, node_name, params, mounted))
    return pod, boards, dictionary, parts, pod_parts


def build_sim(seed: int, board_names: list[str] | None = None,
              world_config: dict[str, Any] | None = None, pacer: Any = None,
              node_params: dict[str, dict[str, Any]] | None = None,
              board_dir: Path | None = None) -> Assembly:
    """All five boards' nodes on one simulated pod, one lockstep clock, one CAN wire."""
    pod, boards, dictionary, parts, pod_parts = mount_sim(seed, board_names, world_config,
                                                          pacer, node_params, board_dir)
    drivers = driver_classes()
    layout = load_pod_layout(board_dir)
    nodes: list[Node] = []
    for part in parts:
        devices = {}
        for dev, handle in part.devices:
            try:
                devices[dev.name] = drivers[dev.compatible](dev.name, handle, dict(dev.params))
            except DriverError as exc:  # a param that does not fit its handle (a baud rate)
                raise BoardFileError(f"{part.board.board}: device {dev.name}: {exc}") from None
        ctx = NodeContext(name=part.node, clock=pod.clock, can_bus=pod.can_bus_for(part.node),
                          dictionary=dictionary, devices=devices, config=part.config,
                          device_rates=device_rates(part.board, part.node),
                          log=logging.getLogger(f"pod.{part.node}"))
        nodes.append(NODE_CLASSES[part.node](ctx))
    nodes.sort(key=lambda n: layout.rank(n.name))
    return Assembly(clock=pod.clock, nodes=nodes, boards=boards, sim=pod,
                    extras={"parts": pod_parts})


def build_linux(board_file: str) -> Assembly:
    """One board's node(s) on the Linux backends (see hal/linux)."""
    from boards.linux_build import build_board  # imported here: board-only dependencies

    boards = load_boards([board_file], "linux")
    return build_board(boards[0])
