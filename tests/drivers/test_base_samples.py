"""Every driver's samples are ``Sample``s (time and health), and the tachometer's sample says
when the wheel stands still, so a node need not ask the driver."""

from __future__ import annotations

import types
import typing

import pytest

from drivers.base import Driver, Sample
from drivers.registry import driver_classes
from tests.drivers.test_tachometer import _rig, _run


def _sample_classes(cls: type[Driver]) -> list[type]:
    ret = typing.get_type_hints(cls._collect)["return"]
    args = typing.get_args(ret) if isinstance(ret, types.UnionType) else (ret,)
    return [a for a in args if a is not type(None)]


@pytest.mark.parametrize("compatible", sorted(driver_classes()))
def test_every_driver_collects_samples_derived_from_sample(compatible: str) -> None:
    cls = driver_classes()[compatible]
    assert cls._collect is not Driver._collect, f"{cls.__name__} does not implement _collect"
    classes = _sample_classes(cls)
    assert classes and all(issubclass(c, Sample) for c in classes), (cls.__name__, classes)


def test_tachometer_marks_the_standstill_sample() -> None:
    world, clock, model, drv, wheel = _rig(omega=20.0)
    moving = _run(clock, drv, 20)
    world.pod.wheel_omega_radps = 0.0
    wheel.step = lambda t_ns, dt_s: None  # the wheel stops dead
    tail = _run(clock, drv, 130)
    assert moving and not any(s.standstill for s in moving + tail[:-1])
    last = tail[-1]
    assert last.standstill and last.omega_radps == 0.0 and last.health == 0
    assert drv.latest is last and drv.pulses == last.pulses  # no pulse since


def test_tachometer_standstill_at_start_up() -> None:
    world, clock, model, drv, _ = _rig(omega=0.0)
    samples = _run(clock, drv, 120)
    assert [(s.omega_radps, s.standstill) for s in samples] == [(0.0, True)]
