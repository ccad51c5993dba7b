"""The simulated pod: world, lockstep clock, the CAN wire, and the simulated peers.

The board loader asks it for buses and puts device models on them; the CLI asks it to
inject faults and for the truth it compares estimates against. It never imports firmware.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim_backend.buses import SimI2cBus
from sim_backend.can_bus import SimCanBus, SimCanNetwork
from sim_backend.clock import SimClock
from sim_backend.device_model import DeviceModel
from sim_backend.world import World


@dataclass
class ScheduledFault:
    at_ns: int
    kind: str
    target: str
    params: dict[str, Any]
    apply: Callable[[], None]
    applied: bool = False


@dataclass
class SimPod:
    seed: int
    bitrate: int = 500_000
    substep_ns: int = 1_000_000
    world: World = field(init=False)
    clock: SimClock = field(init=False)
    can: SimCanNetwork = field(init=False)
    models: dict[str, DeviceModel] = field(default_factory=dict)
    i2c_buses: dict[str, SimI2cBus] = field(default_factory=dict)
    faults: list[ScheduledFault] = field(default_factory=list)
    pacer: Callable[[int], None] | None = None

    def __post_init__(self) -> None:
        self.world = World(seed=self.seed, substep_ns=self.substep_ns)
        self.clock = SimClock(self.world, pacer=self.pacer)
        self.can = SimCanNetwork(self.bitrate, self.world.rng("can0"), name="can0")
        self.clock.add_advance_hook(self.can.advance_to)
        self.world.on_advance(self._apply_due_faults)

    # wiring -------------------------------------------------------------------------------
    def can_bus_for(self, node: str) -> SimCanBus:
        return SimCanBus(self.can, node)

    def i2c_bus(self, board: str, name: str) -> SimI2cBus:
        key = f"{board}:{name}"
        bus = self.i2c_buses.get(key)
        if bus is None:
            bus = self.i2c_buses[key] = SimI2cBus(key)
        return bus

    def add_model(self, target: str, model: DeviceModel) -> None:
        if target in self.models:
            raise ValueError(f"model {target} added twice")
        self.models[target] = model

    # faults -------------------------------------------------------------------------------
    def schedule(self, at_ns: int, kind: str, target: str, params: dict[str, Any],
                 apply: Callable[[], None]) -> None:
        self.faults.append(ScheduledFault(at_ns, kind, target, params, apply))
        self.faults.sort(key=lambda f: f.at_ns)

    def prepare_fault(self, kind: str, target: str, params: dict[str, Any]) -> Callable[[], None]:
        """Check a simulation fault against this pod; return the action that applies it."""
        from sim_backend.faults import prepare

        return prepare(self, kind, target, params)

    def _apply_due_faults(self, t_ns: int) -> None:
        for f in self.faults:
            if not f.applied and f.at_ns <= t_ns:
                f.applied = True
                f.apply()
