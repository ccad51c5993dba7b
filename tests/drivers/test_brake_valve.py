"""Brake valves on GPIO: driver against the model, with and without the pneumatic brakes."""

from __future__ import annotations

import pytest

from drivers.base import DriverError
from drivers.brake_valve import BrakeValve, BrakeValveSample
from sim_backend.clock import SimClock
from sim_backend.models.brake_valve import BrakeValveModel
from sim_backend.mounting import mount
from sim_backend.physics.brakes import PneumaticBrakes
from sim_backend.world import World

MS = 1_000_000


def rig(with_brakes: bool = True, names: list[str] | None = None, driver_params=None,
        model_params=None):
    world = World(seed=1)
    clock = SimClock(world)
    brakes = None
    if with_brakes:
        brakes = PneumaticBrakes(world)
        world.add_physics(brakes)
        world.parts["brakes"] = brakes
    model = BrakeValveModel(world, "valves", model_params)
    lines = mount(model, "gpio", clock_now=clock.now_ns, gpio_names=names)
    drv = BrakeValve("brake_valves", lines, driver_params)
    return world, clock, brakes, model, lines, drv


def run(clock: SimClock, drv: BrakeValve, ms: int) -> BrakeValveSample:
    s = None
    for _ in range(ms // 10):
        clock.sleep_until(clock.now_ns() + 10 * MS)
        s = drv.poll(clock.now_ns())
    assert s is not None
    return s


def test_failsafe_deenergised_lines_apply_the_brakes() -> None:
    world, clock, brakes, model, lines, drv = rig()
    # before the driver runs every line is low: both paths apply
    assert brakes.primary_open and brakes.secondary_open
    drv.probe()  # initial_state "released": energise both solenoids
    assert [ln.value for ln in lines[:2]] == [True, True]
    assert not brakes.applied
    s = run(clock, drv, 100)
    assert s.command == "release" and s.pressure_switch == 0.0 and not s.disagree


def test_apply_release_drive_the_brakes_and_the_pressure_switch() -> None:
    world, clock, brakes, model, lines, drv = rig()
    drv.probe()
    run(clock, drv, 50)
    t_apply = clock.now_ns()
    drv.apply("primary", t_ns=t_apply)
    assert [ln.value for ln in lines[:2]] == [False, True]  # primary de-energised = applying
    assert brakes.primary_open and not brakes.secondary_open
    s = run(clock, drv, 100)
    assert s.pressure_switch == 1.0 and s.primary_applied and not s.secondary_applied
    # switch point 2 bar of an 8 bar line filling with tau 60 ms: ~17 ms after the command
    assert s.switch_change_t_ns is not None
    assert 14 * MS <= s.switch_change_t_ns - t_apply <= 20 * MS
    run(clock, drv, 300)
    assert all(brakes.in_contact)
    drv.release(t_ns=clock.now_ns())
    s = run(clock, drv, 500)
    assert s.pressure_switch == 0.0 and not brakes.applied and not s.disagree
    assert all(x > 39.0 for x in world.pod.brake_target_mm)


def test_primary_path_failure_is_seen_as_disagreement() -> None:
    world, clock, brakes, model, lines, drv = rig()
    drv.probe()
    model.inject("primary_path_failed")
    drv.apply("primary", t_ns=clock.now_ns())
    s = run(clock, drv, 200)
    assert s.pressure_switch == 0.0 and not s.disagree  # not yet past the confirm timeout
    s = run(clock, drv, 100)
    assert s.disagree
    drv.apply("secondary", t_ns=clock.now_ns())  # additive: the primary stays applied
    assert drv.command == "both" and [ln.value for ln in lines[:2]] == [False, False]
    s = run(clock, drv, 100)
    assert s.pressure_switch == 1.0 and not s.disagree
    run(clock, drv, 200)
    assert all(brakes.in_contact)
    drv.apply("secondary", exclusive=True)
    assert drv.command == "secondary" and [ln.value for ln in lines[:2]] == [True, False]


def test_nominal_level_uses_the_regulator_line() -> None:
    names = ["valve_primary", "valve_secondary", "pressure_switch", "regulator_nominal"]
    world, clock, brakes, model, lines, drv = rig(names=names)
    drv.probe()
    drv.apply("primary", level="nominal")
    assert lines[3].value is True and brakes.nominal
    run(clock, drv, 800)
    assert brakes.pressure_pa == pytest.approx(6.25e5, rel=0.01)
    drv.apply("both")  # emergency: regulator de-energised, full reservoir pressure
    assert lines[3].value is False
    run(clock, drv, 800)
    assert brakes.pressure_pa == pytest.approx(8.0e5, rel=0.01)
    with pytest.raises(ValueError):
        drv.apply("third")


def test_own_brake_line_without_a_brakes_model() -> None:
    world, clock, _, model, lines, drv = rig(with_brakes=False)
    drv.probe()
    drv.apply("secondary")
    s = run(clock, drv, 100)
    assert s.pressure_switch == 1.0 and model.line_pressure_pa > 6.0e5
    model.inject("secondary_path_failed")
    s = run(clock, drv, 500)
    assert s.pressure_switch == 0.0 and s.disagree


def test_probe_plausibility_errors() -> None:
    drv = BrakeValve("bv", [object(), object()])
    with pytest.raises(DriverError):
        drv.probe()
    assert drv.try_probe() is False and drv.health.present is False
    assert drv.health.code == 3
    world, clock, brakes, model, lines, drv = rig()
    model.inject("short", line="valve_secondary")
    with pytest.raises(DriverError):
        drv.probe()  # the output does not read back
    assert drv.try_probe() is False


def test_silent_gpio_reset_is_found_counted_and_redriven() -> None:
    world, clock, brakes, model, lines, drv = rig()
    drv.probe()
    run(clock, drv, 50)
    model.inject("silent_reset")
    assert brakes.applied  # failsafe: the reset lines brake the pod
    assert drv.check_config(clock.now_ns())
    assert drv.health.resets == 1
    assert not brakes.applied
    s = run(clock, drv, 200)
    assert s.pressure_switch == 0.0 and drv.health.errors == 0


def test_stuck_and_dead_switch() -> None:
    world, clock, brakes, model, lines, drv = rig()
    drv.probe()
    drv.apply("both", t_ns=clock.now_ns())
    run(clock, drv, 200)
    model.inject("stuck")
    drv.release(t_ns=clock.now_ns())
    s = run(clock, drv, 300)
    assert s.pressure_switch == 1.0 and not s.disagree  # within the release timeout
    s = run(clock, drv, 200)
    assert s.disagree  # a stuck switch is only visible against the command
    model.inject("stuck", on=False)
    model.inject("dead")
    s = run(clock, drv, 20)
    assert s.pressure_switch == 0.0


def test_inverted_polarity() -> None:
    world, clock, brakes, model, lines, drv = rig(
        driver_params={"deenergised_applies": False, "initial_state": "applied"},
        model_params={"deenergised_applies": False})
    assert not brakes.applied  # normally-closed valves: low lines = released
    drv.probe()
    assert [ln.value for ln in lines[:2]] == [True, True] and brakes.applied
    drv.release()
    assert [ln.value for ln in lines[:2]] == [False, False] and not brakes.applied
    with pytest.raises(ValueError):
        BrakeValve("bv", lines, {"initial_state": "maybe"})


def test_resolution_and_rate() -> None:
    world, clock, brakes, model, lines, drv = rig()
    assert drv.resolution("pressure_switch") == 0.5
    assert BrakeValve.default_rate_hz == 100.0
    with pytest.raises(KeyError):
        drv.resolution("pressure_pa")
