"""Brake valves of the vehicle controller: two solenoid valve paths and a pressure switch on GPIO.

Hardware (board file ``lines`` / ``line_names``, in this order):

0. ``valve_primary``   output: solenoid of the primary valve path (3/2 valve: supply -> brake line)
1. ``valve_secondary`` output: solenoid of the secondary (redundant) valve path
2. ``pressure_switch`` input: brake-line pressure switch (closed = line pressurised)
3. ``regulator_nominal`` optional output: selects the service-pressure regulator on the brake
   line (nominal braking, ~0.9 g); without it every apply is at full reservoir pressure.

Fail-safe polarity (param ``deenergised_applies``, default **True**): a de-energised solenoid
*applies* its path (normally-open to the supply), so a dead controller, a cut wire or a
GPIO controller reset brakes the pod on both paths. ``release()`` therefore energises both
solenoids; ``apply(path)`` de-energises the chosen one(s). The optional regulator line is
energised to select the *reduced* (nominal) pressure, so losing it gives full braking.
``deenergised_applies=False`` inverts the valve outputs (energise to apply) for a rig with
normally-closed valves. ``switch_active_high`` (default True) is the pressure switch polarity.

``initial_state`` ("released" default, or "applied") is what ``probe`` drives: the vehicle
controller applies and releases through ``apply``/``release`` afterwards. ``apply`` is
additive (the emergency protocol's "apply the secondary path too" keeps the primary applied).

``poll(t_ns)`` returns a ``BrakeValveSample`` every call (a GPIO read has no conversion time;
``default_rate_hz`` = 100 Hz is the vehicle controller's tick, and well inside the valve and
line time constants of tens of ms). It carries the pressure switch as 0.0/1.0
(``pressure_switch``, the contract quantity; ``resolution`` = 0.5: a binary input resolves half
of its 0..1 range), the commanded outputs, the edge time of the last switch change (from the
line's edge events) and ``disagree``: the switch has not followed the command for longer than
``confirm_timeout_ms`` (apply) / ``release_timeout_ms`` (release) -- a failed valve path, a
leak or a dead switch. The emergency braking protocol uses pad travel from the front module
as its primary confirmation; ``disagree`` is a second, local one.

What probe checks: an output has no identity, so it is a plausibility check: the board gave at
least the three lines, and every output reads back the level just driven (an output shorted to
a rail, or a line another consumer holds, does not). A mismatch is a ``DriverError``.
``check_config`` re-reads the outputs: a line that lost its level (a GPIO controller reset) is
a counted reset and is driven again. A GPIO read has no bus transaction that can fail (no
NACK, no CRC), so the only counted errors are failed re-configurations. A stuck pressure
switch is only visible as ``disagree`` (the switch does not follow a command); at rest it is
indistinguishable from a healthy one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field

from drivers.base import Driver, DriverError, DriverParams, Sample

PATHS = ("primary", "secondary", "both")


@dataclass(frozen=True, slots=True)
class BrakeValveSample(Sample):
    pressure_switch: float  # 1.0 = brake line pressurised
    primary_applied: bool
    secondary_applied: bool
    nominal: bool
    command: str  # "release" | "primary" | "secondary" | "both"
    command_t_ns: int | None
    switch_change_t_ns: int | None
    disagree: bool


class BrakeValve(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("generic,brake-valve",)
    default_rate_hz: ClassVar[float] = 100.0
    recheck_period_ns: ClassVar[int] = 100_000_000  # outputs are safety-relevant: 10 Hz

    class Params(DriverParams):
        """Board-file params: the valve and switch polarities, the start state, timeouts."""

        #: a de-energised valve applies the brake (fail-safe valves)
        deenergised_applies: bool = True
        #: the pressure switch reads high when the brake is applied
        switch_active_high: bool = True
        #: the command the outputs take at probe
        initial_state: Literal["released", "applied"] = "released"
        #: the switch must confirm an apply within this (ms)
        confirm_timeout_ms: float = Field(250.0, gt=0)
        #: the switch must confirm a release within this (ms)
        release_timeout_ms: float = Field(400.0, gt=0)

    def __init__(self, name: str, handle: Any,
                 params: BrakeValve.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: BrakeValve.Params = self.p
        self.deenergised_applies = p.deenergised_applies
        self.switch_active_high = p.switch_active_high
        self.initial_state = p.initial_state
        self.confirm_timeout_ns = int(p.confirm_timeout_ms * 1e6)
        self.release_timeout_ns = int(p.release_timeout_ms * 1e6)
        self.lines: list[Any] = list(handle) if isinstance(handle, Sequence) else []
        self.command = "release" if self.initial_state == "released" else "both"
        self.nominal = False
        self.command_t_ns: int | None = None
        self._stamp_pending = True
        self.switch_change_t_ns: int | None = None
        self.disagree = False

    # ------------------------------------------------------------------ commands
    def apply(self, path: str = "both", level: str = "emergency", t_ns: int | None = None,
              exclusive: bool = False) -> None:
        """Apply the brakes on ``path`` ("primary" | "secondary" | "both").

        Additive by default: a path already applied stays applied (applying the secondary
        path after the primary one gives "both" -- more braking never releases any);
        ``exclusive=True`` applies exactly ``path``. ``level`` "nominal" selects the
        service-pressure regulator when the board wired one (any "emergency" apply clears it).
        """
        if path not in PATHS:
            raise ValueError(f"{self.name}: unknown brake path {path!r}")
        if level not in ("emergency", "nominal"):
            raise ValueError(f"{self.name}: unknown brake level {level!r}")
        prim = path in ("primary", "both")
        sec = path in ("secondary", "both")
        if not exclusive:
            prim = prim or self.command in ("primary", "both")
            sec = sec or self.command in ("secondary", "both")
        command = "both" if prim and sec else "primary" if prim else "secondary"
        self._command(command, level == "nominal", t_ns)

    def release(self, t_ns: int | None = None) -> None:
        self._command("release", False, t_ns)

    def _command(self, command: str, nominal: bool, t_ns: int | None) -> None:
        if command != self.command or nominal != self.nominal:
            self.command, self.nominal = command, nominal
            self.command_t_ns = t_ns
            self._stamp_pending = t_ns is None
        self._drive_outputs()

    @property
    def applied(self) -> bool:
        return self.command != "release"

    # ------------------------------------------------------------------ line levels
    def _valve_levels(self) -> list[bool]:
        """Wanted line levels of the outputs (primary, secondary[, regulator])."""
        prim = self.command in ("primary", "both")
        sec = self.command in ("secondary", "both")
        if self.deenergised_applies:
            levels = [not prim, not sec]
        else:
            levels = [prim, sec]
        if len(self.lines) > 3:
            levels.append(self.nominal and self.applied)
        return levels

    def _outputs(self) -> list[Any]:
        return [self.lines[0], self.lines[1]] + ([self.lines[3]] if len(self.lines) > 3 else [])

    def _drive_outputs(self) -> None:
        if len(self.lines) < 3:
            return
        for line, level in zip(self._outputs(), self._valve_levels(), strict=True):
            line.set(level)

    def _outputs_ok(self) -> bool:
        return all(bool(line.get()) == level
                   for line, level in zip(self._outputs(), self._valve_levels(), strict=True))

    def _switch(self) -> bool:
        v = bool(self.lines[2].get())
        return v if self.switch_active_high else not v

    # ------------------------------------------------------------------ Driver hooks
    def _probe(self) -> None:
        if len(self.lines) < 3 or not all(hasattr(x, "get") and hasattr(x, "set")
                                          for x in self.lines):
            raise DriverError(f"{self.name}: needs GPIO lines (valve_primary, valve_secondary, "
                              f"pressure_switch[, regulator_nominal]), got {self.handle!r}")

    def _configure(self) -> None:
        self._drive_outputs()
        if not self._outputs_ok():
            raise DriverError(f"{self.name}: a valve output does not read back the level "
                              f"driven (shorted or held line)")

    def _config_ok(self) -> bool:
        return self._outputs_ok()

    def _collect(self, t_ns: int) -> BrakeValveSample:
        if self._stamp_pending:
            self.command_t_ns = t_ns
            self._stamp_pending = False
        edges = self.lines[2].read_edge_events()
        if edges:
            self.switch_change_t_ns = edges[-1].t_ns
        on = self._switch()
        since = t_ns - (self.command_t_ns if self.command_t_ns is not None else t_ns)
        if self.applied:
            self.disagree = not on and since > self.confirm_timeout_ns
        else:
            self.disagree = on and since > self.release_timeout_ns
        return BrakeValveSample(
            t_ns=t_ns, pressure_switch=1.0 if on else 0.0,
            primary_applied=self.command in ("primary", "both"),
            secondary_applied=self.command in ("secondary", "both"),
            nominal=self.nominal and self.applied, command=self.command,
            command_t_ns=self.command_t_ns, switch_change_t_ns=self.switch_change_t_ns,
            disagree=self.disagree)

    def resolution(self, quantity: str) -> float:
        if quantity == "pressure_switch":
            return 0.5
        raise KeyError(f"{self.name}: no quantity {quantity!r}")
