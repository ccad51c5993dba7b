"""HV contactor model: coil line in, auxiliary contact line out, make/break delay, weld
fault. It drives ``world.elec.hv_contactor_closed``, which the motor controller's DC link
and the pack model see."""

from __future__ import annotations

from sim_backend.buses import SimGpioLine
from sim_backend.device_model import ContractSpec, DeviceModel
from sim_backend.world import World


class ContactorModel(DeviceModel):
    compatible = "generic,contactor"
    GPIO_LINES = ("coil", "aux")
    CONTRACT = ContractSpec(
        interface="gpio",
        quantities={"closed": (0.0, 1.0)},
        # a binary input: 0.0 or 1.0, so any wrong reading is off by 1
        tolerances={"closed": 0.5},
        poll_period_ns=20_000_000,
        settle_ns=0,
    )

    def __init__(self, world: World, name: str, params: dict | None = None) -> None:
        super().__init__(world, name, params)
        self.switch_ns = int(float(self.params.get("switch_ms", 20)) * 1e6)
        self.drives_world = bool(self.params.get("drives_world", True))
        self.welded = False
        self.coil_on = bool(self.params.get("initially_closed", True))
        self.closed = self.coil_on
        self._pending: tuple[int, bool] | None = None
        self.lines: list[SimGpioLine] = []

    def connect_gpio(self, lines: list[SimGpioLine]) -> None:
        self.lines = lines
        coil, aux = lines
        coil.value = self.coil_on
        coil.on_set = self._on_coil
        aux.value = self.closed
        self.world.on_advance(self._advance)
        self._publish()

    def _on_coil(self, value: bool) -> None:
        if value != self.coil_on:
            self.coil_on = value
            self._pending = (self.t_ns + self.switch_ns, value)

    def _advance(self, t_ns: int) -> None:
        if self._pending is not None and t_ns >= self._pending[0]:
            target = self._pending[1]
            self._pending = None
            if not (self.welded and not target):
                self.closed = target
        self._publish()

    def _publish(self) -> None:
        forced = self.overrides.get("closed")
        aux_closed = self.closed if forced is None else forced >= 0.5
        if self.lines:
            self.lines[1].drive(self.t_ns, aux_closed)
        if self.drives_world and forced is None:
            self.world.elec.hv_contactor_closed = self.closed

    def set_physical(self, quantity: str, value: float) -> None:
        super().set_physical(quantity, value)
        self._publish()

    def inject(self, kind: str, **params: object) -> None:
        if kind == "welded":
            self.welded = True
        else:
            super().inject(kind, **params)
