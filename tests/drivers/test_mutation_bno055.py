"""Mutation test of the BNO055 driver (I2C and UART) against its device model.

Every physics <-> counts constant of ``drivers/bno055.py`` is flipped, one at a time, in the
driver alone (a module global it binds, or one function, method or property recompiled
with one token changed, ``mutate``), and the driver is then checked against the model. The
model encodes with its own transcription of [BNO-DS p33] (``output_lsb_per_si``) and takes
only register facts from ``chips/bno055.py``; it imports nothing from ``drivers``.

The check (``outputs_worst``) reads every output of the burst, not only the contract's
scalar quantities: accel, linear acceleration, gravity, gyro, Euler, quaternion,
magnetometer and temperature, under two UNIT_SEL settings (the default units, and mg / rad/s
/ rad / degF / Android, so the UNVERIFIED scales are flipped against the model's own copy
of the same assumption). The truth is the attitude, acceleration, yaw rate and temperature
set in the model, turned into the expected outputs with the model's physics; the tolerance
is half an LSB of the model's encoding. The pure helpers ``decode_euler`` and
``decode_quaternion`` are off the sample path; the check decodes the raw EUL and QUA
registers with them too. ``UnitScales.temp_lsb_per_c`` and the rest of ``resolution()`` feed
no sample; ``test_resolution_is_the_model_lsb`` is their oracle.

Not flipped: the register facts (addresses, IDs, UNIT_SEL bits, mode codes, the UART frame
bytes) are shared with the model on purpose through ``chips/bno055.py`` and pinned by the
datasheet vectors of ``test_bno055.py`` (ID bytes of a real chip, UART frame vectors, the
Euler burst vector). ``drivers/bno055_uart.py`` converts nothing: it frames the same
register reads, so the conversion flips run over I2C and the check is shown to pass over
UART too. Mode-switch and boot times are timing, not conversions (the driver waits the
datasheet maximum plus a margin; ``test_bno055.py`` checks it waits at least that long).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

import drivers.bno055 as bno
from chips.bno055 import REG_UNIT_SEL
from drivers.bno055_uart import Bno055UartTransport
from sim_backend.clock import SimClock
from sim_backend.models.bno055 import (
    Bno055Model,
    G,
    _rotate_into_body,
    euler_to_quaternion,
    half_lsb,
    output_lsb_per_si,
)
from sim_backend.mounting import mount
from sim_backend.world import World
from tests.drivers.test_contract import contract_failures
from tests.drivers.test_mutation_sensors import mutate_where

COMPATIBLE = "bosch,bno055"
UNITS: dict[str, dict[str, str]] = {
    "default": {},
    # every non-default UNIT_SEL choice at once (UNIT_SEL 0x97)
    "mg-rps-rad-degF-android": {"accel_unit": "mg", "gyro_unit": "rps", "euler_unit": "rad",
                                "temp_unit": "f", "orientation": "android"},
}
#: (heading deg, roll deg, pitch deg, linear accel x m/s^2, yaw rate rad/s, temperature degC),
#: off the round values, with negative values of every signed output and one attitude near
#: identity (quaternion w close to 1, where a one-LSB scale error shows)
POINTS = (
    (0.7, 1.3, -2.1, 0.37, 0.011, 23.4),
    (123.4, -37.9, 12.6, -73.21, -7.77, -17.6),
    (301.06, 64.2, -151.3, 88.8, 21.3, 61.2),
    (359.0, -89.0, 179.0, -99.4, -29.7, -39.6),
    (45.5, 12.1, 97.7, 14.07, 3.3, 84.6),
)


def _settled(clock: SimClock, drv: bno.Bno055, period_ns: int) -> bno.Bno055Sample:
    """The third sample after a change: the first may predate it."""
    sample = None
    for _ in range(3):
        for _ in range(200):
            sample = drv.poll(clock.now_ns())
            clock.sleep_until(clock.now_ns() + period_ns)
            if sample is not None:
                break
    assert sample is not None, "no sample"
    return sample


def _expected(point: tuple[float, ...], earth_field_ut: tuple[float, ...]) -> dict[str, Any]:
    heading, roll, pitch, lia_x, yaw, temp = point
    h, r, p = math.radians(heading % 360.0), math.radians(roll), math.radians(pitch)
    grav = (-G * math.sin(p), G * math.sin(r) * math.cos(p), G * math.cos(r) * math.cos(p))
    lia = (lia_x, 0.0, 0.0)
    return {
        "linear_accel_mps2": lia, "gravity_mps2": grav,
        "accel_mps2": tuple(a + g for a, g in zip(lia, grav, strict=True)),
        "gyro_radps": (0.0, 0.0, yaw), "euler_deg": (heading % 360.0, roll, pitch),
        "quaternion": euler_to_quaternion(h, r, p),
        "mag_ut": _rotate_into_body(earth_field_ut, h, r, p), "temperature_c": (temp,),
    }


#: sample field -> the model's output whose LSB sets its tolerance
FIELD_LSB = {"linear_accel_mps2": "accel", "gravity_mps2": "accel", "accel_mps2": "accel",
             "gyro_radps": "gyro", "euler_deg": "euler", "quaternion": "quaternion",
             "mag_ut": "mag", "temperature_c": "temperature"}


def outputs_worst(units: dict[str, str], bus: str = "i2c") -> tuple[float, str]:
    """Largest |read - true| / tolerance over every output, and where it was."""
    spec = Bno055Model.CONTRACT
    world = World(seed=3)
    clock = SimClock(world)
    model = Bno055Model(world, "imu", {"noise_scale": 0.0, **spec.model_params})
    if bus == "uart":
        handle: Any = Bno055UartTransport(mount(model, "serial"))
    else:
        handle = mount(model, "i2c", address=spec.address)
    drv = bno.Bno055("imu", handle, {**spec.driver_params, **units})
    clock.sleep_until(spec.settle_ns or 0)
    drv.probe()
    assert drv.health.present
    worst, where = 0.0, ""
    lsb: dict[str, float] = {}
    for point in POINTS:
        for q, v in zip(("heading_deg", "roll_deg", "pitch_deg", "linear_accel_x_mps2",
                         "yaw_rate_radps", "temperature_c"), point, strict=True):
            model.set_physical(q, v)
        sample = _settled(clock, drv, spec.poll_period_ns)
        unit_sel = model.page_regs[0][REG_UNIT_SEL]  # what the chip was told
        lsb = output_lsb_per_si(unit_sel)
        got: dict[str, tuple[float, ...]] = {
            f: tuple(getattr(sample, f)) if f != "temperature_c" else (sample.temperature_c,)
            for f in FIELD_LSB}
        # the off-path helpers, on the registers of the same fusion slot
        got["decode_euler"] = bno.decode_euler(drv.regmap.read_block("EUL_HEADING", 6),
                                               unit_sel)
        got["decode_quaternion"] = bno.decode_quaternion(drv.regmap.read_block("QUA_W", 8))
        want = _expected(point, model.earth_field_ut)
        want["decode_euler"], want["decode_quaternion"] = want["euler_deg"], want["quaternion"]
        for f, values in got.items():
            kind = FIELD_LSB.get(f, "euler" if f == "decode_euler" else "quaternion")
            tol = half_lsb(lsb[kind])
            for i, (g, w) in enumerate(zip(values, want[f], strict=True)):
                err = abs(g - w) / tol
                if err > worst:
                    worst, where = err, f"{f}[{i}] at {point}: read {g}, true {w}"
    return worst, where


@dataclass(frozen=True)
class Flip:
    name: str
    apply: Callable[[pytest.MonkeyPatch], None]


def src(owner: object, old: str, new: str):
    """The flip of token ``old`` in whichever member of ``owner`` holds it."""
    return lambda mp: mutate_where(mp, owner, old, new)


def const(name: str, value: object):
    return lambda mp: mp.setattr(bno, name, value)


US = bno.UnitScales

FLIPS = [
    # LSB scales the driver binds [BNO-DS p33]
    Flip("accel 100 LSB/(m/s^2) -> the mg scale 101.97", const("ACC_LSB_PER_MPS2", 1e3 / G)),
    Flip("accel 100 LSB/(m/s^2) -> 10", const("ACC_LSB_PER_MPS2", 10.0)),
    Flip("accel mg mode 1 LSB/mg -> 2 (UNVERIFIED scale)", const("ACC_LSB_PER_MG", 2.0)),
    Flip("standard gravity 9.80665 -> 9.81", const("STANDARD_GRAVITY", 9.81)),
    Flip("mag 16 LSB/uT -> 10", const("MAG_LSB_PER_UT", 10.0)),
    Flip("gyro 16 LSB/dps -> 16.4 (the MPU-6050 figure)", const("GYR_LSB_PER_DPS", 16.4)),
    Flip("gyro 900 LSB/(rad/s) -> 16 LSB/dps in rad/s", const("GYR_LSB_PER_RPS",
                                                              16.0 * 180.0 / math.pi)),
    Flip("euler 16 LSB/deg -> 900 LSB/rad in deg", const("EUL_LSB_PER_DEG", 900 * math.pi / 180)),
    Flip("euler 900 LSB/rad -> 16 LSB/deg in rad (UNVERIFIED scale)",
         const("EUL_LSB_PER_RAD", 16.0 * 180.0 / math.pi)),
    Flip("quaternion 2^14 LSB -> 2^15", const("QUA_LSB", float(1 << 15))),
    Flip("quaternion 2^14 LSB -> 2^14 - 1", const("QUA_LSB", float((1 << 14) - 1))),
    Flip("temperature 1 LSB/degC -> 2", const("TEMP_LSB_PER_C", 2.0)),
    Flip("degF 2 degF/LSB -> 0.5 (the other reading, UNVERIFIED)",
         const("TEMP_DEGF_PER_LSB", 0.5)),
    # unit conversions in UnitScales
    Flip("gyro dps -> rad/s inverted", src(US, "180.0 / math.pi",
                                           "math.pi / 180.0")),
    Flip("euler rad -> deg inverted", src(US, "math.pi / 180.0",
                                          "180.0 / math.pi")),
    Flip("mg -> m/s^2 without the 1e-3", src(US, "(STANDARD_GRAVITY * 1e-3)",
                                             "STANDARD_GRAVITY")),
    Flip("degF offset -32 -> +32", src(US, "- 32.0", "+ 32.0")),
    Flip("degF -> degC factor 5/9 -> 9/5", src(US, "* 5.0 / 9.0",
                                               "* 9.0 / 5.0")),
    Flip("degF resolution 9/5 -> 5/9 (resolution only)",
         src(US, "9.0 / 5.0 /", "5.0 / 9.0 /")),
    # the raw words of the burst
    Flip("words big-endian", const("_WORDS", struct.Struct(">22h"))),
    Flip("words unsigned", const("_WORDS", struct.Struct("<22H"))),
    Flip("TEMP not sign-extended", src(bno, "temp_raw > 127", "temp_raw > 255")),
    Flip("TEMP sign-extended by 128", src(bno, "temp_raw -= 256", "temp_raw -= 128")),
    Flip("linear accel x from the gravity word", src(bno, "(w[16] / acc_lsb",
                                                     "(w[19] / acc_lsb")),
    Flip("heading and roll words swapped", src(bno, "euler_deg=(w[9] / eul_lsb, w[10]",
                                               "euler_deg=(w[10] / eul_lsb, w[9]")),
    Flip("Android pitch flip lost", src(bno, "pitch = -pitch", "pitch = +pitch")),
    # the helpers off the sample path
    Flip("decode_euler: Android pitch flip lost", src(bno, "p = -p", "p = +p")),
    Flip("decode_quaternion: 2^13 LSB", src(bno, "s16le(raw8, i) / QUA_LSB",
                                            "s16le(raw8, i) / (QUA_LSB / 2)")),
]


@pytest.fixture(autouse=True)
def _fresh_scale_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    """``_scales`` caches per UNIT_SEL: a flip must not meet scales cached before it."""
    monkeypatch.setattr(bno, "_SCALES", {})


def resolution_worst(units: dict[str, str]) -> float:
    """Largest |driver resolution - model LSB| / model LSB over the driver's quantities."""
    spec = Bno055Model.CONTRACT
    model = Bno055Model(World(seed=3), "imu", {"noise_scale": 0.0})
    drv = bno.Bno055("imu", mount(model, "i2c", address=spec.address),
                     {**spec.driver_params, **units})
    lsb = output_lsb_per_si(bno.unit_sel_from_params(units))
    pairs = {"linear_accel_x_mps2": "accel", "gravity_mps2": "accel", "accel_mps2": "accel",
             "heading_deg": "euler", "euler_deg": "euler", "gyro_radps": "gyro",
             "yaw_rate_radps": "gyro", "quaternion": "quaternion", "mag_ut": "mag",
             "temperature_c": "temperature"}
    return max(abs(drv.resolution(q) * lsb[k] - 1.0) for q, k in pairs.items())


def caught(flip: Flip) -> list[str]:
    """Every check the flipped driver fails (empty: the flip went through)."""
    out = []
    for label, units in UNITS.items():
        worst, where = outputs_worst(units)
        if worst > 1.0:
            out.append(f"{label}: {worst:.1f} x tolerance, {where}")
        if resolution_worst(units) > 1e-9:
            out.append(f"{label}: resolution() is not the model's LSB")
    return out


@pytest.mark.parametrize("bus", ["i2c", "uart"])
@pytest.mark.parametrize("units", sorted(UNITS))
def test_unflipped_driver_reads_every_output(units: str, bus: str) -> None:
    worst, where = outputs_worst(UNITS[units], bus)
    assert worst <= 1.0, where


def test_generic_contract_passes() -> None:
    assert contract_failures(COMPATIBLE) == []


@pytest.mark.parametrize("units", sorted(UNITS))
def test_resolution_is_the_model_lsb(units: str) -> None:
    """The resolution the driver reports is one LSB of the model's encoding."""
    assert resolution_worst(UNITS[units]) <= 1e-9


@pytest.mark.parametrize("flip", FLIPS, ids=[f.name for f in FLIPS])
def test_every_flip_is_caught(flip: Flip, monkeypatch: pytest.MonkeyPatch) -> None:
    flip.apply(monkeypatch)
    assert caught(flip), f"flip {flip.name!r} went undetected"

