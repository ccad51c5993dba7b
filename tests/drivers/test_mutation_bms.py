"""Mutation test of the BMS-side drivers (BQ769x0, Honeywell HSC, optoNCDT 1700, ACS773).

Each conversion constant the driver decodes with is flipped, one at a time, in the driver
alone (its module global, or the UNVERIFIED param it reads); the driver is then checked
against its device model, which encodes with its own transcription of the datasheet and the
shared facts of ``chips/``. Every flip must make the check fail, and the unflipped driver
must pass it. The tolerances are the model's ``ContractSpec`` ones (datasheet resolution),
never the driver's.

Before the models stopped importing the drivers' encoders and tables, 9 of these 10 flips
(all but the optoNCDT offset, which the model's fast path had inlined) went undetected: the
model encoded with the mutated driver code and agreed with it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import drivers.acs773 as acs_drv
import drivers.bq769x0 as bq_drv
import drivers.honeywell_hsc as hsc_drv
import drivers.optoncdt1700 as ild_drv
from chips.acs773 import VARIANTS as ACS_VARIANTS
from sim_backend.clock import SimClock
from sim_backend.models.acs773 import Acs773Model
from sim_backend.models.bq769x0 import Bq76940Model
from sim_backend.models.honeywell_hsc import HoneywellHscModel
from sim_backend.models.optoncdt1700 import OptoNcdt1700Model
from sim_backend.mounting import mount
from sim_backend.world import World

PAIRS: dict[str, tuple[type, type]] = {
    "bq": (Bq76940Model, bq_drv.Bq76940),
    "hsc": (HoneywellHscModel, hsc_drv.HoneywellHsc),
    "ild": (OptoNcdt1700Model, ild_drv.OptoNcdt1700),
    "acs": (Acs773Model, acs_drv.Acs773),
}


def worst_error(pair: str, quantities: tuple[str, ...], driver_params: dict[str, Any],
                n_values: int = 5) -> float:
    """Largest |read - set| / tolerance over the sweep; > 1 means the check fails."""
    model_cls, driver_cls = PAIRS[pair]
    spec = model_cls.CONTRACT
    world = World(seed=3)
    clock = SimClock(world)
    model = model_cls(world, "m", {"noise_scale": 0.0, **spec.model_params})
    handle = mount(model, spec.interface, address=spec.address, clock_now=clock.now_ns,
                   **dict(spec.mount or {}))
    drv = driver_cls("d", handle, {**spec.driver_params, **driver_params})
    clock.sleep_until(spec.settle_ns or 50_000_000)
    drv.probe()
    assert drv.health.present
    worst = 0.0
    for q in quantities:
        lo, hi = spec.quantities[q]
        for value in np.linspace(lo, hi, n_values):
            model.set_physical(q, float(value))
            sample = None
            for _ in range(2):  # the first sample may predate the change
                for _ in range(200):
                    sample = drv.poll(clock.now_ns())
                    clock.sleep_until(clock.now_ns() + spec.poll_period_ns)
                    if sample is not None:
                        break
            assert sample is not None
            worst = max(worst, abs(sample.quantity_value(q) - value) / spec.tolerances[q])
    return worst


def _acs(**change: float) -> dict:
    table = dict(acs_drv.VARIANTS)
    v = table["LCB-100B"]
    table["LCB-100B"] = type(v)(v.part, v.range_a, change.get("sens", v.sens_mv_per_a),
                                change.get("zero", v.zero_frac), v.bidirectional, v.verified)
    return table


# (id, pair, quantities, driver module, global name, flipped value, or driver params)
FLIPS: list[tuple[str, str, tuple[str, ...], Any, str | None, Any]] = [
    ("bq-ntc-beta", "bq", ("ts1_c",), bq_drv, "NTC_BETA_K", 3380.0),
    ("bq-ntc-beta-param", "bq", ("ts1_c",), None, None, {"ntc_beta": 3950.0}),
    ("bq-ts-lsb", "bq", ("ts1_c",), bq_drv, "TS_LSB_V", 380e-6),
    ("bq-adc-gain-base", "bq", ("cell1_v",), bq_drv, "GAIN_BASE_UV", 366),
    ("bq-adc-gain-step", "bq", ("cell1_v",), bq_drv, "GAIN_STEP_UV", 2),
    ("bq-adc-offset-lsb", "bq", ("cell1_v",), bq_drv, "OFFSET_LSB_MV", 2),
    ("bq-cc-lsb", "bq", ("current_a",), bq_drv, "CC_LSB_V", 8.5e-6),
    ("bq-cc-sign", "bq", ("current_a",), None, None, {"cc_sign": 1}),
    ("hsc-omax", "hsc", ("pressure_pa",), hsc_drv, "TRANSFER_FUNCTIONS",
     {**hsc_drv.TRANSFER_FUNCTIONS, "A": (1638, 14745)}),
    ("hsc-omin", "hsc", ("pressure_pa",), hsc_drv, "TRANSFER_FUNCTIONS",
     {**hsc_drv.TRANSFER_FUNCTIONS, "A": (1640, 14746)}),
    ("hsc-temp-span", "hsc", ("temperature_c",), hsc_drv, "TEMP_SPAN_C", 201.0),
    ("hsc-temp-min", "hsc", ("temperature_c",), hsc_drv, "TEMP_MIN_C", -49.9),
    ("ild-scale", "ild", ("distance_mm",), ild_drv, "SCALE", 1.02 / 16383),
    ("ild-offset", "ild", ("distance_mm",), ild_drv, "START", -0.0101),
    ("acs-sensitivity", "acs", ("current_a",), acs_drv, "VARIANTS", _acs(sens=20.2)),
    ("acs-offset", "acs", ("current_a",), acs_drv, "VARIANTS", _acs(zero=0.502)),
    ("acs-trim-vcc", "acs", ("current_a",), acs_drv, "TRIM_VCC_V", 5.05),
]


@pytest.mark.parametrize("pair,quantities", sorted({(f[1], f[2]) for f in FLIPS}))
def test_unflipped_driver_passes(pair: str, quantities: tuple[str, ...]) -> None:
    assert worst_error(pair, quantities, {}) <= 1.0


@pytest.mark.parametrize("flip", FLIPS, ids=[f[0] for f in FLIPS])
def test_every_flip_is_caught(flip, monkeypatch: pytest.MonkeyPatch) -> None:
    _, pair, quantities, module, name, value = flip
    params: dict[str, Any] = {}
    if module is None:
        params = value
    else:
        monkeypatch.setattr(module, name, value)
    assert worst_error(pair, quantities, params) > 1.0, f"{flip[0]} went undetected"


def test_flips_touch_the_driver_only() -> None:
    """The model's facts do not move with the driver's copies."""
    assert acs_drv.VARIANTS is not ACS_VARIANTS
    for mod in ("sim_backend.models.bq769x0", "sim_backend.models.honeywell_hsc",
                "sim_backend.models.optoncdt1700", "sim_backend.models.acs773"):
        src = open(__import__(mod, fromlist=["x"]).__file__).read()
        assert "from drivers" not in src and "import drivers" not in src, mod
