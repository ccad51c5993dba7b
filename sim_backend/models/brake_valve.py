"""Brake-valve model: the vehicle controller's valve solenoids and brake-line pressure switch.

Lines (``GPIO_LINES``; a board may add a fourth, ``regulator_nominal``): the two valve outputs
are read through ``SimGpioLine.on_set`` and turned into valve states with the same fail-safe
polarity as the driver (``deenergised_applies``, default True: a low line applies its path),
then handed to the pneumatic brakes model found as ``world.parts["brakes"]``
(``PneumaticBrakes.set_valves``). Without a brakes model the model runs its own brake line: a
first-order lag to ``supply_pa`` (default the reservoir, ``world.env.pneumatic_pressure_pa``)
with ``tau_fill_s`` / ``tau_exhaust_s``.

The pressure switch closes at ``switch_on_pa`` (2.0 bar gauge) and opens below
``switch_off_pa`` (1.5 bar): hysteresis, as a mechanical switch has. The model is a physics
part (stepped every sub-step, after the brakes if it was mounted after ``install_peers``), so
switch edges carry the sub-step time. ``set_physical("pressure_switch", v)`` forces the switch
closed (v >= 0.5) or open.

Faults (``inject``): ``dead`` (switch unplugged: reads open), ``stuck`` (switch frozen at its
present state), ``short`` (``line="valve_primary"|"valve_secondary"``: the output is held low,
it does not read back what the driver drives), ``primary_path_failed`` /
``secondary_path_failed`` (forwarded to the brakes model, or applied to the own line),
``silent_reset`` (the GPIO controller resets: every output falls back to low = de-energised).
"""

from __future__ import annotations

import math

from sim_backend.buses import SimGpioLine
from sim_backend.device_model import ContractSpec, DeviceModel
from sim_backend.world import World


class BrakeValveModel(DeviceModel):
    compatible = "generic,brake-valve"
    GPIO_LINES = ("valve_primary", "valve_secondary", "pressure_switch")
    CONTRACT = ContractSpec(
        interface="gpio",
        quantities={"pressure_switch": (0.0, 1.0)},
        # a binary input: 0.0 or 1.0, so any wrong reading is off by 1
        tolerances={"pressure_switch": 0.5},
        poll_period_ns=10_000_000,
        settle_ns=0,
    )

    def __init__(self, world: World, name: str, params: dict | None = None) -> None:
        super().__init__(world, name, params)
        p = self.params
        self.deenergised_applies = bool(p.get("deenergised_applies", True))
        self.switch_active_high = bool(p.get("switch_active_high", True))
        self.switch_on_pa = float(p.get("switch_on_pa", 2.0e5))
        self.switch_off_pa = float(p.get("switch_off_pa", 1.5e5))
        self.tau_fill_s = float(p.get("tau_fill_s", 0.060))
        self.tau_exhaust_s = float(p.get("tau_exhaust_s", 0.080))
        self.supply_pa = p.get("supply_pa")
        self.brakes_part = str(p.get("brakes_part", "brakes"))
        self.lines: list[SimGpioLine] = []
        self.primary = False
        self.secondary = False
        self.nominal = False
        self.switch_closed = False
        self.line_pressure_pa = 0.0  # own brake line, used only without a brakes model
        self._own_failed = {"primary": False, "secondary": False}
        self._frozen: bool | None = None
        self._shorted: set[int] = set()
        self._last_t_ns = world.t_ns
        self._registered = False

    # ------------------------------------------------------------------ wiring
    def connect_gpio(self, lines: list[SimGpioLine]) -> None:
        if len(lines) < 3:
            raise ValueError(f"{self.name}: needs lines {self.GPIO_LINES} (+ regulator_nominal)")
        self.lines = list(lines)
        for idx in self._output_indices():
            self.lines[idx].on_set = self._setter(idx)
        if not self._registered:
            self._registered = True
            self.world.add_physics(self)
        self._apply_outputs()
        self._update_switch()

    def _output_indices(self) -> list[int]:
        return [0, 1] + ([3] if len(self.lines) > 3 else [])

    def _setter(self, idx: int):
        def on_set(value: bool) -> None:
            if idx in self._shorted:
                self.lines[idx].value = False
            self._apply_outputs()
        return on_set

    def _brakes(self) -> object | None:
        return self.world.parts.get(self.brakes_part)

    def _apply_outputs(self) -> None:
        if not self.lines:
            return
        prim_line, sec_line = self.lines[0].value, self.lines[1].value
        if self.deenergised_applies:
            self.primary, self.secondary = not prim_line, not sec_line
        else:
            self.primary, self.secondary = bool(prim_line), bool(sec_line)
        self.nominal = bool(self.lines[3].value) if len(self.lines) > 3 else False
        brakes = self._brakes()
        if brakes is not None:
            brakes.set_valves(self.primary, self.secondary, nominal=self.nominal)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ physics
    def brake_line_pa(self) -> float:
        brakes = self._brakes()
        if brakes is not None:
            return float(brakes.pressure_pa)  # type: ignore[attr-defined]
        return self.line_pressure_pa

    def step(self, t_ns: int, dt_s: float) -> None:
        if self._brakes() is None:
            self._own_line(t_ns)
        self._update_switch()

    def _own_line(self, t_ns: int) -> None:
        dt = (t_ns - self._last_t_ns) * 1e-9
        self._last_t_ns = t_ns
        if dt <= 0.0:
            return
        supply = float(self.supply_pa if self.supply_pa is not None
                       else self.world.env.pneumatic_pressure_pa)
        on = ((self.primary and not self._own_failed["primary"])
              or (self.secondary and not self._own_failed["secondary"]))
        target = supply if on else 0.0
        tau = self.tau_fill_s if target > self.line_pressure_pa else self.tau_exhaust_s
        self.line_pressure_pa += (target - self.line_pressure_pa) * (1.0 - math.exp(-dt / tau))

    def _update_switch(self) -> None:
        forced = self.overrides.get("pressure_switch")
        if forced is not None:
            closed = forced >= 0.5
        elif self._frozen is not None:
            closed = self._frozen
        elif self.faults.dead:
            closed = False
        else:
            p = self.brake_line_pa()
            if self.switch_closed:
                closed = p >= self.switch_off_pa
            else:
                closed = p >= self.switch_on_pa
        self.switch_closed = closed
        if len(self.lines) > 2:
            level = closed if self.switch_active_high else not closed
            self.lines[2].drive(self.t_ns, level)

    # ------------------------------------------------------------------ backdoor and faults
    def set_physical(self, quantity: str, value: float) -> None:
        if quantity != "pressure_switch":
            raise ValueError(f"{self.name}: no quantity {quantity!r}")
        super().set_physical(quantity, value)
        self._update_switch()

    def freeze(self) -> None:
        self._frozen = self.switch_closed

    def inject(self, kind: str, **params: object) -> None:
        on = bool(params.get("on", True))
        if kind == "short":
            idx = {"valve_primary": 0, "valve_secondary": 1, "regulator_nominal": 3}[
                str(params.get("line", "valve_primary"))]
            if on:
                self._shorted.add(idx)
                if idx < len(self.lines):
                    self.lines[idx].value = False
            else:
                self._shorted.discard(idx)
            self._apply_outputs()
        elif kind in ("primary_path_failed", "secondary_path_failed"):
            brakes = self._brakes()
            if brakes is not None:
                brakes.inject(kind, on=on)  # type: ignore[attr-defined]
            else:
                self._own_failed[kind.split("_")[0]] = on
        elif kind == "stuck" and not on:
            self._frozen = None
        else:
            super().inject(kind, **params)
        self._update_switch()

    def silent_reset(self) -> None:
        super().silent_reset()
        for idx in self._output_indices():
            if idx < len(self.lines):
                self.lines[idx].value = False
        self._apply_outputs()
