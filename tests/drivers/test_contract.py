"""One generic contract test over every (driver, model) pair the registries know.

For each pair: mount the model as its CONTRACT says, probe the real driver through the
simulated bus, set N physical values across the range in the model (noise off), poll the
driver on the lockstep clock until it collects, and compare within the resolution the
driver reports for its configuration. A driver without a model, or a model without a
driver, fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.registry import driver_classes
from sim_backend.clock import SimClock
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


@pytest.mark.parametrize("compatible", _pairs())
def test_contract(compatible: str) -> None:
    world, clock, model, driver, spec = make_pair(compatible)
    clock.sleep_until(spec.get("settle_ns", 50_000_000))  # power-on time
    driver.probe()
    assert driver.health.present
    period = int(spec.get("poll_period_ns", 10_000_000))
    for quantity, (lo, hi) in spec["quantities"].items():
        tol = driver.resolution(quantity)
        for value in np.linspace(lo, hi, N_VALUES):
            model.set_physical(quantity, float(value))
            # collect twice: the first sample may have been converted before the change
            poll_until_sample(clock, driver, period)
            sample = poll_until_sample(clock, driver, period)
            got = getattr(sample, quantity)
            assert abs(got - value) <= tol, (
                f"{compatible}.{quantity}: set {value}, read {got}, resolution {tol}")
    assert driver.health.errors == 0
