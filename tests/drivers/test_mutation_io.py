"""Mutation test of the analog and GPIO drivers: FESTO SPTW, tachometer, strip sensors, brake
valves, contactor.

Each physics <-> counts (or level <-> state) conversion of a driver is flipped, one at a
time, in the driver alone, and the driver is checked against its device model, which
encodes with its own transcription (``LOOP_SPAN_A``, the wheel pitch, the strip geometry,
the valve polarity ...) and imports nothing from ``drivers``. A flip is one of:

* ``src``: one function, method or property of the driver recompiled from its own source
  with one token changed (``test_mutation_sensors.mutate``);
* ``param``: a board-file param given to the driver only, for a conversion constant that is
  a param default (SPTW thresholds, tachometer PPR, strip spacing and response time): the
  driver then converts with a value the model does not.

The checks: ``pair_worst`` is the generic contract sweep (the model's ``ContractSpec``
tolerance, per config), plus, where a conversion feeds no contract quantity, an oracle of
its own: the NE 43 bands for the SPTW fault thresholds, the true strip time for the
response-time correction, the deceleration bound of the tachometer, 1 rev/s = 60 rpm, and
the actuator state the model sees for the valve and coil outputs.

No chip facts are shared for these parts: none has an identity, a register or a datasheet
(every SPTW, ML100 and wheel figure is UNVERIFIED and a board-file param), so there is no
``chips/`` module to take facts from; the model and the driver each carry their own copy of
every assumption, which is what lets the flips show.

Not flipped, with the reason:

* tachometer ``decay_factor``, ``min_period_ns``, ``max_alpha_radps2`` and the strip
  sensors' ``min_pulse_ns``, ``coincidence_window_ns``, ``dead_after``: plausibility and
  voting thresholds that convert nothing (they decide whether an edge counts); they are
  covered by the debounce, glitch, missing-pulse and voting tests of ``test_tachometer.py``
  and ``test_strip_sensor.py``;
* ``resolution()`` of the tachometer and the strip sensors: the driver's own error bound
  from its ``timestamp_resolution_ns`` and top speed, not an encoding, so the model has no
  LSB to compare it with (the contract takes the model's tolerance instead);
* the SPTW ADC rail margin and ``stuck_after``: fault detection, tested in
  ``test_festo_sptw.py``;
* wheel radius: the tachometer driver publishes omega only; omega -> speed is the
  navigation filter's business, not a driver conversion.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from typing import Any

import numpy as np
import pytest

import drivers.brake_valve as bv
import drivers.contactor as ct
import drivers.festo_sptw as sptw
import drivers.strip_sensor as strip
import drivers.tachometer as tach
from drivers.base import DriverError
from drivers.registry import driver_classes
from hal.errors import HalError
from sim_backend.clock import SimClock
from sim_backend.models.festo_sptw import pressure_per_count_pa
from sim_backend.models.registry import model_classes
from sim_backend.mounting import mount
from sim_backend.world import World
from tests.drivers.test_contract import contract_failures
from tests.drivers.test_mutation_sensors import mutate_where

SPTW, TACH, STRIP = "festo,sptw", "generic,tachometer", "pepperl,ml100"
VALVE, COIL = "generic,brake-valve", "generic,contactor"


@dataclass
class Rig:
    world: World
    clock: SimClock
    model: Any
    driver: Any
    spec: Any

    def poll(self, n: int = 1) -> Any:
        """The n-th sample from now (None polls skipped)."""
        sample = None
        for _ in range(n):
            for _ in range(400):
                sample = self.driver.poll(self.clock.now_ns())
                self.clock.sleep_until(self.clock.now_ns() + self.spec.poll_period_ns)
                if sample is not None:
                    break
            assert sample is not None, f"{self.driver.name}: no sample"
        return sample


def read(sample: Any, quantity: str) -> float:
    """A sample's named quantity (``Sample.value`` where the sample has it)."""
    value = getattr(type(sample), "value", None)
    return value(sample, quantity) if callable(value) else getattr(sample, quantity)


def rig(compatible: str, driver_params: dict | None = None,
        model_params: dict | None = None) -> Rig:
    """Model and driver as the ContractSpec mounts them, with extra params on either side;
    probed after the settle time."""
    spec = model_classes()[compatible].CONTRACT
    world = World(seed=3)
    clock = SimClock(world)
    model = model_classes()[compatible](
        world, "m", {"noise_scale": 0.0, **spec.model_params, **(model_params or {})})
    handle = mount(model, spec.interface, address=spec.address, clock_now=clock.now_ns,
                   **dict(spec.mount or {}))
    drv = driver_classes()[compatible]("d", handle, {**spec.driver_params,
                                                     **(driver_params or {})})
    clock.sleep_until(spec.settle_ns or 50_000_000)
    drv.probe()
    assert drv.health.present
    return Rig(world, clock, model, drv, spec)


def pair_worst(compatible: str, driver_params: dict | None = None,
               model_params: dict | None = None, tolerance: float | None = None,
               values: tuple[float, ...] | None = None) -> float:
    """The contract sweep for one config: largest |read - set| / tolerance (> 1 fails).
    The third sample after each change is read: at low speed the first one may end at a
    pulse from before the change and the second straddle it."""
    r = rig(compatible, driver_params, model_params)
    (q, (lo, hi)), = r.spec.quantities.items()
    tol = r.spec.tolerances[q] if tolerance is None else tolerance
    worst = 0.0
    for value in values or np.linspace(lo, hi, 6):
        r.model.set_physical(q, float(value))
        worst = max(worst, abs(read(r.poll(3), q) - value) / tol)
    return worst


# SPTW -------------------------------------------------------------------------------------
VOLTAGE = {"output": "voltage", "divider_ratio": 0.15}
_VPC = 1.8 / 4095  # the ContractSpec mount: 12 bits over 1.8 V
OFFSET = {"pmin_pa": 50_000.0, "pmax_pa": 250_000.0}
SPTW_CONFIGS = {
    "current": ({}, {}, None),
    "current, 0.5..2.5 bar": (OFFSET, OFFSET, None),
    "voltage": (VOLTAGE, VOLTAGE,
                0.5 * pressure_per_count_pa("voltage", 200_000.0, _VPC, divider_ratio=0.15)
                + 1e-6),
}
#: NAMUR NE 43 signal bands: < 3.6 mA failure (open loop), 3.6..3.8 under range, 3.8..20.5
#: measuring, 20.5..21 over range, > 21 mA failure (the loop shorted)
NE43 = ((3.5e-3, "open_loop"), (3.7e-3, "under_range"), (3.9e-3, None), (12e-3, None),
        (20.4e-3, None), (20.7e-3, "over_range"), (21.5e-3, "short"))
#: 0-10 V: over range above 10.5 V
VOLTAGE_BANDS = ((10.3, None), (10.7, "over_range"))


def _sptw_values(model_params: dict) -> tuple[float, ...]:
    lo, hi = model_params.get("pmin_pa", 0.0), model_params.get("pmax_pa", 200_000.0)
    return tuple(np.linspace(lo + 0.025 * (hi - lo), hi - 0.025 * (hi - lo), 6))


def sptw_worst(driver_params: dict) -> float:
    worst = 0.0
    for drv_p, mod_p, tol in SPTW_CONFIGS.values():
        worst = max(worst, pair_worst(SPTW, {**drv_p, **driver_params}, mod_p, tol,
                                      _sptw_values(mod_p)))
    return worst


def sptw_band_errors(driver_params: dict) -> list[str]:
    """Forced loop currents / output voltages the driver must classify as NE 43 says."""
    out = []
    for output, kind, bands in (("current", "signal_a", NE43),
                                ("voltage", "signal_v", VOLTAGE_BANDS)):
        cfg = VOLTAGE if output == "voltage" else {}
        r = rig(SPTW, {**cfg, **driver_params}, cfg)
        for signal, want in bands:
            r.model.inject(kind, value=signal)
            r.driver.poll(r.clock.now_ns())
            got = r.driver.last_fault
            if got != want:
                out.append(f"{output} {signal}: {got}, NE 43 says {want}")
    return out


def sptw_resolution_errors(driver_params: dict) -> list[str]:
    """``resolution()`` is one ADC count in Pa, as the model's wiring gives it."""
    out = []
    for name, (drv_p, mod_p, _) in SPTW_CONFIGS.items():
        r = rig(SPTW, {**drv_p, **driver_params}, mod_p)
        m = r.model
        want = pressure_per_count_pa(m.output, m.pmax_pa - m.pmin_pa, _VPC, m.shunt_ohm,
                                     m.divider_ratio)
        got = r.driver.resolution("pressure_pa")
        if abs(got / want - 1.0) > 1e-9:
            out.append(f"{name}: resolution {got} Pa, one count is {want} Pa")
    return out


def sptw_caught(driver_params: dict) -> bool:
    return (sptw_worst(driver_params) > 1.0 or bool(sptw_band_errors(driver_params))
            or bool(sptw_resolution_errors(driver_params)))


# tachometer -------------------------------------------------------------------------------
TACH_CONFIGS = ({}, {"edge": "both"})


def tach_bound_errors(driver_params: dict) -> list[str]:
    """A wheel that slows from 100 to 1 rad/s: between two pulses it has turned less than
    one pitch of the model's wheel since the last pulse, so the tightest bound is that
    pitch over the time since; the published bounds must be it, at least one must come
    before the next pulse (0.785 s away at 1 rad/s), and none may be below the truth."""
    r = rig(TACH, driver_params)
    r.model.set_physical("omega_radps", 100.0)
    last_pulse_ns = r.poll(3).t_ns
    r.model.set_physical("omega_radps", 1.0)
    out, bounds = [], 0
    t_end = r.clock.now_ns() + 500_000_000
    while r.clock.now_ns() < t_end:
        s = r.driver.poll(r.clock.now_ns())
        r.clock.sleep_until(r.clock.now_ns() + r.spec.poll_period_ns)
        if s is None:
            continue
        if not s.bound:
            last_pulse_ns = s.t_ns  # a measurement ends at its last pulse
            continue
        bounds += 1
        want = r.model.pitch / ((s.t_ns - last_pulse_ns) * 1e-9)
        if abs(s.omega_radps / want - 1.0) > 1e-9 or s.omega_radps < 1.0:
            out.append(f"bound {s.omega_radps} rad/s, one pitch over the time since is {want}")
    return out if bounds else ["no bound published while the wheel slowed"]


def tach_rpm_errors() -> list[str]:
    """1 rev/s is 60 rpm."""
    need = {f.name: 0 for f in fields(tach.TachSample)
            if f.default is MISSING and f.default_factory is MISSING}
    s = tach.TachSample(**{**need, "omega_radps": 2 * math.pi})
    return [] if abs(s.rpm - 60.0) < 1e-9 else [f"1 rev/s read as {s.rpm} rpm"]


def tach_caught(driver_params: dict) -> bool:
    worst = max(pair_worst(TACH, {**cfg, **driver_params}, cfg) for cfg in TACH_CONFIGS)
    return worst > 1.0 or bool(tach_bound_errors(driver_params)) or bool(tach_rpm_errors())


# strip sensors ----------------------------------------------------------------------------
def strip_time_errors(driver_params: dict) -> list[str]:
    """Each event's time is when sensor A reached the strip: the model's virtual strips
    start one ``override_period_ns`` apart from the ``set_physical`` call, and A sits at
    the pod's reference point (``sensor_offset_m`` 0)."""
    r = rig(STRIP, driver_params)
    period = r.model.override_period_ns
    out = []
    for speed in (3.7, 41.0, 97.0):
        t_set = r.clock.now_ns()
        r.model.set_physical("speed_mps", speed)
        ev = r.poll(2)
        k = round((ev.t_ns - t_set) / period)
        err = ev.t_ns - (t_set + k * period)
        if abs(err) > 2:  # edges at integer ns
            out.append(f"{speed} m/s: event {err} ns from the strip")
    return out


def strip_caught(driver_params: dict) -> bool:
    return pair_worst(STRIP, driver_params) > 1.0 or bool(strip_time_errors(driver_params))


# brake valves and contactor ---------------------------------------------------------------
def valve_errors(driver_params: dict) -> list[str]:
    """The switch read back as the model sets it, and the valve paths the model sees open
    for each command (de-energised applies, the board default)."""
    out = []
    if pair_worst(VALVE, driver_params, values=(0.0, 1.0, 0.0)) > 1.0:
        out.append("pressure switch misread")
    r = rig(VALVE, driver_params)
    for command, want in (("release", (False, False)), ("primary", (True, False)),
                          ("secondary", (False, True)), ("both", (True, True))):
        if command == "release":
            r.driver.release(t_ns=r.clock.now_ns())
        else:
            r.driver.apply(command, t_ns=r.clock.now_ns(), exclusive=True)
        got = (r.model.primary, r.model.secondary)
        if got != want:
            out.append(f"{command}: model paths {got}, want {want}")
    return out


def coil_errors(driver_params: dict) -> list[str]:
    """The aux contact read back as the model sets it, and the contactor following the
    coil command after its switch time."""
    out = []
    if pair_worst(COIL, driver_params, values=(0.0, 1.0, 0.0)) > 1.0:
        out.append("aux contact misread")
    r = rig(COIL, driver_params)
    for closed in (False, True, False):
        r.driver.command(closed, r.clock.now_ns())
        r.clock.sleep_until(r.clock.now_ns() + r.model.switch_ns + 1)
        if r.model.closed != closed:
            out.append(f"command {closed}: the contactor is {r.model.closed}")
    return out


# the flips --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Flip:
    compatible: str
    name: str
    apply: Callable[[pytest.MonkeyPatch], None] | None = None
    params: dict | None = None


def src(owner: object, old: str, new: str):
    """The flip of token ``old`` in whichever member of ``owner`` holds it."""
    return lambda mp: mutate_where(mp, owner, old, new)


FS, TA, SP = sptw.FestoSptw, tach.Tachometer, strip.StripSensorPair
FLIPS = [
    # SPTW: the generic scalings and the ADC conversion
    Flip(SPTW, "live zero 4 mA -> 0 (0-20 mA scaling)",
         src(FS, "(signal - 4e-3)", "(signal - 0.0)")),
    Flip(SPTW, "loop span 16 mA -> 20 mA",
         src(FS, "(signal - 4e-3) / 16e-3 * span", "(signal - 4e-3) / 20e-3 * span")),
    Flip(SPTW, "voltage span 10 V -> 5 V",
         src(FS, "signal / 10.0 * span", "signal / 5.0 * span")),
    Flip(SPTW, "Pmin offset dropped",
         src(FS, "return self.pmin_pa + (signal",
             "return 0.0 + (signal")),
    Flip(SPTW, "ADC full scale 2^n - 1 -> 2^n counts",
         src(FS, "mean_counts * self.volts_per_count",
             "mean_counts * self.volts_per_count * 4095 / 4096")),
    Flip(SPTW, "shunt: V * R instead of V / R",
         src(FS, "v_pin / self.shunt_ohm", "v_pin * self.shunt_ohm")),
    Flip(SPTW, "divider ratio inverted",
         src(FS, "v_pin / self.divider_ratio",
             "v_pin * self.divider_ratio")),
    Flip(SPTW, "resolution: loop span 16 mA -> 20 mA (resolution only)",
         src(FS, "/ self.shunt_ohm / 16e-3 * span", "/ self.shunt_ohm / 20e-3 * span")),
    Flip(SPTW, "resolution: voltage span 10 V -> 5 V (resolution only)",
         src(FS, "/ self.divider_ratio / 10.0 * span", "/ self.divider_ratio / 5.0 * span")),
    Flip(SPTW, "driver's shunt 75 -> 82 ohm", params={"shunt_ohm": 82.0}),
    Flip(SPTW, "driver's range 0..2 bar -> 0..2.5 bar", params={"pmax_pa": 250_000.0}),
    # SPTW: the NE 43 thresholds (param defaults)
    Flip(SPTW, "open loop below 3.6 mA -> 3.75 mA", params={"open_loop_a": 3.75e-3}),
    Flip(SPTW, "under range below 3.8 mA -> 3.65 mA", params={"under_range_a": 3.65e-3}),
    Flip(SPTW, "over range above 20.5 mA -> 20.8 mA", params={"over_range_a": 20.8e-3}),
    Flip(SPTW, "failure above 21 mA -> 21.6 mA", params={"failure_high_a": 21.6e-3}),
    Flip(SPTW, "voltage over range above 10.5 V -> 10.8 V", params={"over_range_v": 10.8}),
    # tachometer
    Flip(TACH, "pitch 2 pi / PPR -> pi / PPR",
         src(TA, "2 * math.pi / per_rev", "math.pi / per_rev")),
    Flip(TACH, "both edges not doubling the pulses per revolution",
         src(TA, "(2 if self.edge", "(1 if self.edge")),
    Flip(TACH, "N pulses counted as N pitches (fencepost)",
         src(TA, "steps * self.step_rad", "(steps + 1) * self.step_rad")),
    Flip(TACH, "edge stamps read as microseconds",
         src(TA, "((t1 - t0) * 1e-9)", "((t1 - t0) * 1e-6)")),
    Flip(TACH, "deceleration bound in microseconds",
         src(TA, "(since * 1e-9)", "(since * 1e-6)")),
    Flip(TACH, "deceleration bound two pitches",
         src(TA, "bound = self.step_rad /", "bound = 2 * self.step_rad /")),
    Flip(TACH, "rpm = omega * 60 / pi", src(tach.TachSample, "(2 * math.pi)",
                                            "math.pi")),
    Flip(TACH, "driver's PPR 8 -> 9", params={"ppr": 9}),
    # strip sensors
    Flip(STRIP, "speed: stamps read as microseconds",
         src(SP, "(dt * 1e-9)", "(dt * 1e-6)")),
    Flip(STRIP, "A and B swapped (speed sign)",
         src(SP, "(t_lead, tj) if i == 0 else (tj, t_lead)",
             "(tj, t_lead) if i == 0 else (t_lead, tj)")),
    Flip(STRIP, "response time added, not removed",
         src(SP, "t_first - self.response_time_ns", "t_first + self.response_time_ns")),
    Flip(STRIP, "driver's spacing 50 -> 55 mm", params={"sensor_spacing_m": 0.055}),
    Flip(STRIP, "driver's response time 0.5 ms -> 0", params={"response_time_ns": 0}),
    # brake valves: switch and solenoid polarities
    Flip(VALVE, "switch polarity inverted",
         src(bv.BrakeValve, "v if self.switch_active_high else not v",
             "not v if self.switch_active_high else v")),
    Flip(VALVE, "switch state 1.0 <-> 0.0",
         src(bv.BrakeValve, "1.0 if on else 0.0", "0.0 if on else 1.0")),
    Flip(VALVE, "solenoids energised to apply",
         src(bv.BrakeValve, "levels = [not prim, not sec]",
             "levels = [prim, sec]")),
    Flip(VALVE, "primary and secondary lines swapped",
         src(bv.BrakeValve, "levels = [not prim, not sec]",
             "levels = [not sec, not prim]")),
    # contactor
    Flip(COIL, "aux contact 1.0 <-> 0.0",
         src(ct.Contactor, "1.0 if aux else 0.0", "0.0 if aux else 1.0")),
    Flip(COIL, "coil driven inverted",
         src(ct.Contactor, "self.coil.set(self.commanded)",
             "self.coil.set(not self.commanded)")),
]

CAUGHT: dict[str, Callable[[dict], bool]] = {
    SPTW: sptw_caught, TACH: tach_caught, STRIP: strip_caught,
    VALVE: lambda p: bool(valve_errors(p)), COIL: lambda p: bool(coil_errors(p)),
}


@pytest.mark.parametrize("compatible", sorted(CAUGHT))
def test_generic_contract_passes(compatible: str) -> None:
    assert contract_failures(compatible) == []


@pytest.mark.parametrize("config", sorted(SPTW_CONFIGS))
def test_sptw_unflipped(config: str) -> None:
    drv_p, mod_p, tol = SPTW_CONFIGS[config]
    assert pair_worst(SPTW, drv_p, mod_p, tol, _sptw_values(mod_p)) <= 1.0


def test_sptw_ne43_bands_and_resolution() -> None:
    assert sptw_band_errors({}) == [] and sptw_resolution_errors({}) == []


@pytest.mark.parametrize("edge", [cfg.get("edge", "rising") for cfg in TACH_CONFIGS])
def test_tachometer_unflipped(edge: str) -> None:
    assert pair_worst(TACH, {"edge": edge}, {}) <= 1.0


def test_tachometer_bound_and_rpm() -> None:
    assert tach_bound_errors({}) == [] and tach_rpm_errors() == []


def test_strip_unflipped() -> None:
    assert pair_worst(STRIP) <= 1.0 and strip_time_errors({}) == []


def test_valve_and_contactor_unflipped() -> None:
    assert valve_errors({}) == [] and coil_errors({}) == []


@pytest.mark.parametrize("flip", FLIPS, ids=[f"{f.compatible}:{f.name}" for f in FLIPS])
def test_every_flip_is_caught(flip: Flip, monkeypatch: pytest.MonkeyPatch) -> None:
    if flip.apply is not None:
        flip.apply(monkeypatch)
    try:
        caught = CAUGHT[flip.compatible](dict(flip.params or {}))
    except (AssertionError, HalError, DriverError):
        caught = True  # the flipped driver no longer even runs against the model
    assert caught, f"{flip.compatible}: flip {flip.name!r} went undetected"


def test_flip_kinds_are_one_each() -> None:
    """A flip changes the driver's code or its params, never both (the report counts
    them per kind)."""
    assert all((f.apply is None) != (f.params is None) for f in FLIPS)
