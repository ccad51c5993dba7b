"""One generic contract test over every (driver, model) pair the registries know.

For each pair: mount the model as its CONTRACT says, probe the real driver through the
simulated bus, set N physical values across the range in the model (noise off), poll the
driver on the lockstep clock until it collects, and compare within the tolerance of the
quantity. A model whose CONTRACT is a ``ContractSpec`` carries that tolerance itself, taken
from the datasheet, so a driver cannot widen its own check; the older dict form still takes
the resolution the driver reports (during the transition). A driver without a model, or a
model without a driver, fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.base import DriverError
from drivers.registry import driver_classes
from hal.errors import HalError
from sim_backend.clock import SimClock
from sim_backend.device_model import ContractSpec
from sim_backend.models.registry import model_classes
from sim_backend.mounting import mount
from sim_backend.world import World

N_VALUES = 7


def test_every_driver_has_a_model_and_back() -> None:
    drivers = set(driver_classes())
    models = set(model_classes())
    assert drivers - models == set(), f"drivers without a model: {sorted(drivers - models)}"
    assert models - drivers == set(), f"models without a driver: {sorted(models - drivers)}"


def _pairs() -> list[str]:
    return sorted(set(driver_classes()) & set(model_classes()))


def make_pair(compatible: str, seed: int = 3):
    world = World(seed=seed)
    clock = SimClock(world)
    model_cls = model_classes()[compatible]
    spec = model_cls.CONTRACT
    assert spec, f"{model_cls.__name__} has no CONTRACT"
    params = {"noise_scale": 0.0, **spec.get("model_params", {})}
    model = model_cls(world, f"dut-{compatible}", params)
    mount_kw = dict(spec.get("mount", {}))
    handle = mount(model, spec["interface"], address=spec.get("address"),
                   clock_now=clock.now_ns, **mount_kw)
    driver = driver_classes()[compatible](f"dut-{compatible}", handle,
                                          dict(spec.get("driver_params", {})))
    return world, clock, model, driver, spec


def poll_until_sample(clock: SimClock, driver, period_ns: int, max_polls: int = 2000):
    for _ in range(max_polls):
        s = driver.poll(clock.now_ns())
        clock.sleep_until(clock.now_ns() + period_ns)
        if s is not None:
            return s
    raise AssertionError(f"{driver.name}: no sample after {max_polls} polls")


def tolerance(spec, driver, quantity: str) -> float:
    """The datasheet tolerance a ``ContractSpec`` carries; the driver's resolution for a
    model still on the dict form."""
    if isinstance(spec, ContractSpec):
        return float(spec.tolerances[quantity])
    return driver.resolution(quantity)


def contract_failures(compatible: str, n_values: int = N_VALUES,
                      first_only: bool = False) -> list[str]:
    """Run the contract for one pair; every value read outside its tolerance, a missing
    sample or a driver error is one line of the result (empty: the pair agrees).
    ``first_only`` returns at the first failure (the mutation test needs no more)."""
    world, clock, model, driver, spec = make_pair(compatible)
    clock.sleep_until(spec.get("settle_ns", 50_000_000))  # power-on time
    try:
        driver.probe()
    except (HalError, DriverError) as exc:
        return [f"{compatible}: probe failed: {type(exc).__name__}: {exc}"]
    if not driver.health.present:
        return [f"{compatible}: not present after the probe"]
    failures: list[str] = []
    period = int(spec.get("poll_period_ns", 10_000_000))
    for quantity, (lo, hi) in spec["quantities"].items():
        tol = tolerance(spec, driver, quantity)
        for value in np.linspace(lo, hi, n_values):
            model.set_physical(quantity, float(value))
            try:
                # collect twice: the first sample may have been converted before the change
                poll_until_sample(clock, driver, period)
                sample = poll_until_sample(clock, driver, period)
            except AssertionError as exc:
                failures.append(str(exc))
                break
            got = sample.quantity_value(quantity)
            if not abs(got - value) <= tol:
                failures.append(f"{compatible}.{quantity}: set {value}, read {got}, "
                                f"tolerance {tol}")
                if first_only:
                    return failures
    if driver.health.errors:
        failures.append(f"{compatible}: {driver.health.errors} driver errors "
                        f"(last: {driver.health.last_error})")
    return failures


@pytest.mark.parametrize("compatible", _pairs())
def test_contract(compatible: str) -> None:
    failures = contract_failures(compatible)
    assert not failures, "\n".join(failures)
