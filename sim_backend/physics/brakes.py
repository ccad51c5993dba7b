"""Pneumatic friction brakes: four actuators (one per optoNCDT displacement sensor).

Pneumatics
    Two valve paths feed one brake line that fills the four actuator chambers: the *primary*
    and the *secondary* path, each a 3/2 solenoid valve (open = supply to the line, closed =
    line to exhaust). The line pressure follows a first-order lag towards its target: the
    supply pressure of the open, working path(s) (the higher one wins, as through a shuttle
    valve) with ``tau_fill_s`` (60 ms), or 0 (gauge, vented) with ``tau_exhaust_s`` when no path
    supplies it. Supply = the reservoir, ``world.env.pneumatic_pressure_pa``, read as a gauge
    pressure (8 bar default), optionally capped per path by ``primary_supply_pa`` /
    ``secondary_supply_pa``. A nominal-pressure regulator on the line, selected by
    ``set_valves(..., nominal=True)``, caps the target at ``nominal_pressure_pa``: service
    braking at ~0.9 g; without it (emergency) the full reservoir pressure gives ~1.2 g.

Actuators
    Pad travel follows pressure against a preloaded return spring: the pistons stay at
    ``released_mm`` up to ``preload_pressure_pa`` (0.3 bar), travel linearly to ``contact_mm``
    (pads touch the rail) at ``contact_pressure_pa`` (1 bar), then ``compression_mm`` more
    up to ``reference_pressure_pa`` (pad and caliper compliance), moving at most
    ``travel_speed_mm_s``. The distance is what the optoNCDT sees (mm from its start of
    measuring range) and is written to ``world.pod.brake_target_mm[i]``; each actuator has a
    seeded mounting offset (``position_spread_mm`` sigma). An actuator in contact clamps with
    ``piston_area_m2 * (p - contact_pressure_pa)``; the friction it can give is ``mu`` times that.
    ``friction_n`` (sum over the actuators) is the Coulomb friction the dynamics applies against
    the motion (and as sticking friction at standstill).

Sizing (defaults): 4 x 0.4 x (8 bar - 1 bar) x 2.628e-3 m^2 = 2943 N = 1.2 g for 250 kg at the
8 bar reservoir; with the 6.25 bar regulator 4 x 0.4 x 5.25 bar x 2.628e-3 m^2 = 2207 N = 0.9 g.

Faults (``inject``): ``stuck_released`` (``actuator=i``: that piston does not move, no clamp
force), ``primary_path_failed`` / ``secondary_path_failed`` (opening that valve does nothing);
``on=False`` clears.
"""

from __future__ import annotations

import math
from typing import Any

from sim_backend.world import World

DEFAULTS: dict[str, Any] = {
    "n_actuators": 4,
    "tau_fill_s": 0.060,
    "tau_exhaust_s": 0.080,
    "primary_supply_pa": None,
    "secondary_supply_pa": None,
    "nominal_pressure_pa": 6.25e5,
    "preload_pressure_pa": 0.3e5,
    "contact_pressure_pa": 1.0e5,
    "reference_pressure_pa": 8.0e5,
    "released_mm": 40.0,
    "contact_mm": 15.0,
    "compression_mm": 0.5,
    "travel_speed_mm_s": 500.0,
    "mu": 0.4,
    "piston_area_m2": 2.628e-3,
    "position_spread_mm": 0.1,
}


class PneumaticBrakes:
    """Physics component: line pressure, pad travel, clamp and friction force."""

    name = "brakes"

    def __init__(self, world: World, params: dict | None = None) -> None:
        p = {**DEFAULTS, **(params or {})}
        self.params = p
        self.world = world
        self.n = int(p["n_actuators"])
        if self.n != len(world.pod.brake_target_mm):
            raise ValueError(f"brakes: {self.n} actuators but the world has "
                             f"{len(world.pod.brake_target_mm)} brake targets")
        self.tau_fill_s = float(p["tau_fill_s"])
        self.tau_exhaust_s = float(p["tau_exhaust_s"])
        self.primary_supply_pa = p["primary_supply_pa"]
        self.secondary_supply_pa = p["secondary_supply_pa"]
        self.nominal_pressure_pa = float(p["nominal_pressure_pa"])
        self.p_contact = float(p["contact_pressure_pa"])
        self.p_preload = min(float(p["preload_pressure_pa"]), self.p_contact)
        self.p_ref = float(p["reference_pressure_pa"])
        self.released_mm = float(p["released_mm"])
        self.contact_mm = float(p["contact_mm"])
        self.compression_mm = float(p["compression_mm"])
        self.travel_speed = float(p["travel_speed_mm_s"])
        self.mu = float(p["mu"])
        self.area = float(p["piston_area_m2"])
        rng = world.rng("physics:brakes")
        spread = float(p["position_spread_mm"])
        self.offset_mm = [float(rng.normal(0.0, spread)) if spread > 0 else 0.0
                          for _ in range(self.n)]
        # valve state
        self.primary_open = False
        self.secondary_open = False
        self.nominal = False
        # faults
        self.primary_failed = False
        self.secondary_failed = False
        self.stuck_released = [False] * self.n
        # state
        self.pressure_pa = 0.0
        self.travel_mm = [self.released_mm] * self.n  # without the mounting offset
        self.in_contact = [False] * self.n
        self.clamp_n = [0.0] * self.n
        self.friction_n = 0.0
        self.target_pa = 0.0
        self._dt = -1.0
        self._a_fill = 0.0
        self._a_exh = 0.0
        self._settled = False
        self._publish()

    # ------------------------------------------------------------------ commands
    def set_valves(self, primary: bool, secondary: bool, nominal: bool = False) -> None:
        """Valve outputs as the vehicle controller drives them (True = path open/applying)."""
        self.primary_open = bool(primary)
        self.secondary_open = bool(secondary)
        self.nominal = bool(nominal)
        self._settled = False

    def command(self, brake_cmd: str, path: str = "both") -> None:
        """Convenience in VC_BRAKE_CMD terms: ``release`` / ``nominal`` / ``emergency`` on
        ``primary`` / ``secondary`` / ``both``."""
        if brake_cmd == "release":
            self.set_valves(False, False)
            return
        if brake_cmd not in ("nominal", "emergency"):
            raise ValueError(f"brakes: unknown command {brake_cmd!r}")
        if path not in ("primary", "secondary", "both"):
            raise ValueError(f"brakes: unknown path {path!r}")
        self.set_valves(path in ("primary", "both"), path in ("secondary", "both"),
                        nominal=brake_cmd == "nominal")

    @property
    def applied(self) -> bool:
        return self.primary_open or self.secondary_open

    def inject(self, kind: str, **params: object) -> None:
        on = bool(params.get("on", True))
        if kind == "stuck_released":
            i = int(params.get("actuator", 0))  # type: ignore[call-overload]
            if not 0 <= i < self.n:
                raise ValueError(f"brakes: no actuator {i}")
            self.stuck_released[i] = on
            if on:
                self.travel_mm[i] = self.released_mm
        elif kind == "primary_path_failed":
            self.primary_failed = on
        elif kind == "secondary_path_failed":
            self.secondary_failed = on
        else:
            raise ValueError(f"brakes: unknown fault kind {kind!r}")
        self._settled = False

    # ------------------------------------------------------------------ physics
    def _target(self) -> float:
        res = max(0.0, float(self.world.env.pneumatic_pressure_pa))
        target = 0.0
        if self.primary_open and not self.primary_failed:
            cap = self.primary_supply_pa
            target = res if cap is None else min(res, float(cap))
        if self.secondary_open and not self.secondary_failed:
            cap = self.secondary_supply_pa
            target = max(target, res if cap is None else min(res, float(cap)))
        if self.nominal and target > self.nominal_pressure_pa:
            target = self.nominal_pressure_pa
        return target

    def travel_for(self, p_pa: float) -> float:
        """Static pad position (mm from the SMR, no offset) at chamber pressure ``p_pa``."""
        if p_pa <= self.p_preload:
            return self.released_mm
        if p_pa < self.p_contact:
            frac = (p_pa - self.p_preload) / (self.p_contact - self.p_preload)
            return self.released_mm - (self.released_mm - self.contact_mm) * frac
        extra = (p_pa - self.p_contact) / (self.p_ref - self.p_contact)
        return self.contact_mm - self.compression_mm * min(extra, 1.5)

    def step(self, t_ns: int, dt_s: float) -> None:
        if self._settled and self.pressure_pa == 0.0 and not self.applied:
            return  # released and at rest: nothing moves
        if dt_s != self._dt:
            self._dt = dt_s
            self._a_fill = 1.0 - math.exp(-dt_s / self.tau_fill_s)
            self._a_exh = 1.0 - math.exp(-dt_s / self.tau_exhaust_s)
        target = self._target()
        self.target_pa = target
        p = self.pressure_pa
        p += (target - p) * (self._a_fill if target > p else self._a_exh)
        if target == 0.0 and p < 100.0:  # vented: below 1 mbar gauge counts as empty
            p = 0.0
        self.pressure_pa = p
        goal = self.travel_for(p)
        max_move = self.travel_speed * dt_s
        contact_mm = self.contact_mm + 1e-9
        clamp_each = self.area * (p - self.p_contact) if p > self.p_contact else 0.0
        total = 0.0
        travel = self.travel_mm
        settled = True
        for i in range(self.n):
            if self.stuck_released[i]:
                self.in_contact[i] = False
                self.clamp_n[i] = 0.0
                continue
            x = travel[i]
            d = goal - x
            if d > max_move:
                x += max_move
                settled = False
            elif d < -max_move:
                x -= max_move
                settled = False
            else:
                x = goal
            travel[i] = x
            touching = x <= contact_mm
            self.in_contact[i] = touching
            c = clamp_each if touching else 0.0
            self.clamp_n[i] = c
            total += c
        self.friction_n = self.mu * total
        self._settled = settled and p == 0.0
        self._publish()

    def _publish(self) -> None:
        out = self.world.pod.brake_target_mm
        for i in range(self.n):
            out[i] = self.travel_mm[i] + self.offset_mm[i]

    def summary(self) -> dict[str, Any]:
        return {"pressure_pa": self.pressure_pa, "travel_mm": list(self.travel_mm),
                "friction_n": self.friction_n, "primary_open": self.primary_open,
                "secondary_open": self.secondary_open, "nominal": self.nominal}
