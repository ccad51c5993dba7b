"""The real drivers on /dev/i2c-N, against the kernel's i2c-stub, with register images
taken from the sim models.

Each test runs the chip's sim model with its real driver on the simulated bus first (noise
off, physical values set through the model's backdoor) until the driver has configured the
chip and collected a sample, then lets the model finish its next conversion and dumps the
model's register file into i2c-stub through i2c-dev (nothing hand-typed). A fresh driver
then probes and reads the stub through ``hal.linux.i2c.LinuxI2cBus`` (smbus2 on
``/dev/i2c-N``): i2c-stub has no ``I2C_FUNC_I2C``, so the bus takes its SMBus fallback, with
the chip's SMBus layout (``boards/linux_build.I2C_SMBUS_LAYOUTS``).

i2c-stub (drivers/i2c/i2c-stub.c) is an SMBus *command* emulator, not a wire emulator: per
chip it keeps 256 16-bit words; byte and byte-data commands use a word's low byte, word
commands the whole word, I2C block commands the low bytes of consecutive words; a byte-data
write to ``bank_reg`` switches banks, and only byte/word-data commands honour banks. What
that means per chip:

===========  ==========  ================================================================
chip         served      why
===========  ==========  ================================================================
BMP280       yes         8-bit auto-increment registers: ID, the 24 calibration bytes and
                         the data burst are I2C block reads. The stub cannot convert:
                         STATUS always reads the image's "not measuring", and every
                         forced-mode read returns the dumped conversion.
LM75A        yes         16-bit pointer registers ("word" layout: word-data commands,
                         i2c_smbus_read_word_swapped); Conf is 8-bit (byte-data).
TMP007       yes         16-bit pointer registers ("word" layout). STATUS.CRT does not
                         clear on read (the stub has no side effects): the driver's
                         minimum gap between samples keeps it from double-counting.
BNO055       partly      PAGE_ID paging is served by a stub bank (bank_reg 0x07, mask 0x01,
                         0x08..0x7F): probe, configuration in CONFIG mode, the page-1
                         ACC_Config write and the 51-byte data burst read right. Not the
                         16-byte UNIQUE_ID on page 1: an I2C block read ignores banks, so
                         it returns page-0 bytes. No mode switch timing, no fusion.
BQ76940      without     With CRC framing (the default, a factory option on CRC parts): no.
             CRC only    The chip interleaves a CRC after every data byte and advances its
                         register per data byte; the stub stores one byte per register, so
                         the CRC bytes would have to live in the next registers' slots, and
                         the first CRC of a read depends on where the read starts. The
                         driver sees a ``CrcError`` (typed) and reports the chip missing.
                         The non-CRC part (param ``crc = false``) is served. SYS_STAT is
                         write-1-to-clear on the chip, a plain register on the stub.
HSC          no          The Honeywell HSC has no registers: a read is a bare 2-4 byte
                         I2C read with no command byte, which no SMBus command does.
                         ``LinuxI2cBus`` refuses it with a typed ``I2cAdapterError``.
===========  ==========  ================================================================
"""

from __future__ import annotations

import errno
from collections.abc import Mapping
from typing import Any

import pytest
from smbus2 import SMBus

from boards.linux_build import I2C_SMBUS_LAYOUTS
from drivers.registry import driver_classes
from hal.errors import HalError
from hal.i2c import I2cDevice
from hal.linux.i2c import I2C_FUNC_I2C, I2cAdapterError, LinuxI2cBus
from sim_backend.clock import SimClock
from sim_backend.models.registry import model_classes
from sim_backend.mounting import mount
from sim_backend.world import World

BNO_BANK_REG, BNO_BANK_FIRST, BNO_BANK_LAST = 0x07, 0x08, 0x7F


# ----------------------------------------------------------------------------- helpers


class SimRun:
    """A chip's sim model and real driver on the simulated bus, run to a sample."""

    def __init__(self, compatible: str, address: int, quantities: Mapping[str, float],
                 driver_params: Mapping[str, Any] | None = None,
                 model_params: Mapping[str, Any] | None = None) -> None:
        self.world = World(seed=11)
        self.clock = SimClock(self.world)
        cls = model_classes()[compatible]
        self.spec = cls.CONTRACT
        self.model = cls(self.world, f"sim-{compatible}", {
            "noise_scale": 0.0, **self.spec.get("model_params", {}), **(model_params or {})})
        handle = mount(self.model, "i2c", address=address, clock_now=self.clock.now_ns)
        self.driver_params = {**self.spec.get("driver_params", {}), **(driver_params or {})}
        self.driver = driver_classes()[compatible]("sim", handle, dict(self.driver_params))
        for q, v in quantities.items():
            self.model.set_physical(q, v)
        self.clock.sleep_until(self.spec.get("settle_ns", 50_000_000))
        self.driver.probe()
        self.period_ns = int(self.spec["poll_period_ns"])
        self.sample = None
        for _ in range(1000):
            s = self.driver.poll(self.clock.now_ns())
            self.clock.sleep_until(self.clock.now_ns() + self.period_ns)
            if s is not None:
                self.sample = s
                break
        assert self.sample is not None, f"{compatible}: no sample on the sim bus"
        # the model's next conversion, flags as the chip leaves them before anyone reads
        self.clock.sleep_until(self.clock.now_ns() + 2_000_000_000)
        self.model.refresh()


def stub_bus(path: str, address: int, compatible: str) -> LinuxI2cBus:
    return LinuxI2cBus("stub", path, layouts={address: I2C_SMBUS_LAYOUTS.get(compatible,
                                                                             "byte")})


def clear_chip(smb: SMBus, addr: int, banks: int = 0) -> None:
    """Every word of the chip (and of its extra banks) to 0: no image leaks between tests."""
    for reg in range(256):
        smb.write_word_data(addr, reg, 0)
    for bank in range(1, banks + 1):
        smb.write_byte_data(addr, BNO_BANK_REG, bank)
        for reg in range(BNO_BANK_FIRST, BNO_BANK_LAST + 1):
            smb.write_word_data(addr, reg, 0)
    if banks:
        smb.write_byte_data(addr, BNO_BANK_REG, 0)


def load_bytes(smb: SMBus, addr: int, regs: Mapping[int, int]) -> None:
    for reg, value in sorted(regs.items()):
        smb.write_byte_data(addr, reg, value & 0xFF)


def load_pointer_regs(smb: SMBus, addr: int, regs: Mapping[int, int],
                      widths: Mapping[int, int] | None = None) -> None:
    """16-bit registers as the wire shows them: MSB first = the SMBus word's low byte."""
    for reg, value in sorted(regs.items()):
        if widths is not None and widths.get(reg, 2) == 1:
            smb.write_byte_data(addr, reg, value & 0xFF)
        else:
            smb.write_word_data(addr, reg, ((value >> 8) & 0xFF) | ((value & 0xFF) << 8))


def poll_until_sample(drv: Any, period_ns: int, start_ns: int = 10**9, polls: int = 400):
    t = start_ns
    for _ in range(polls):
        s = drv.poll(t)
        t += period_ns
        if s is not None:
            return s
    raise AssertionError(f"{drv.name}: no sample from i2c-stub ({drv.health.last_error})")


def close_to(got: float, want: float, tol: float) -> bool:
    return abs(got - want) <= tol


# ------------------------------------------------------------------------------- tests


def test_stub_adapter_is_smbus_only_and_the_bus_falls_back(stub_path: str, kenv) -> None:
    bus = LinuxI2cBus("stub", stub_path)
    try:
        assert not bus.funcs & I2C_FUNC_I2C and bus.smbus
    finally:
        bus.close()
    forced = LinuxI2cBus("stub", stub_path, smbus=False)  # I2C_RDWR regardless
    try:
        with pytest.raises(I2cAdapterError, match="Operation not supported"):
            I2cDevice(forced, kenv.stub_chips["bmp280"]).write_read(b"\xd0", 1)
    finally:
        forced.close()


def test_absent_address_is_a_typed_error(stub_path: str) -> None:
    """i2c-stub answers an address it does not emulate with ENODEV (a real adapter says
    ENXIO): either way a typed hal error, and the driver reports the chip missing."""
    bus = LinuxI2cBus("stub", stub_path)
    try:
        drv = driver_classes()["bosch,bmp280"]("absent", I2cDevice(bus, 0x77), {})
        assert not drv.try_probe()
        assert drv.health.last_error and "0x77" in drv.health.last_error
        with pytest.raises(HalError):
            I2cDevice(bus, 0x77).write_read(b"\xd0", 1)
        assert set(bus.errors) <= {errno.errorcode[errno.ENODEV], errno.errorcode[errno.ENXIO]}
    finally:
        bus.close()


def test_bmp280_id_calibration_and_reading(stub_path: str, kenv) -> None:
    addr = kenv.stub_chips["bmp280"]
    want_p, want_t = 96_540.0, 21.37
    sim = SimRun("bosch,bmp280", addr, {"pressure_pa": want_p, "temperature_c": want_t})
    with SMBus(stub_path) as smb:
        clear_chip(smb, addr)
        load_bytes(smb, addr, sim.model.regs)
    bus = stub_bus(stub_path, addr, "bosch,bmp280")
    try:
        drv = driver_classes()["bosch,bmp280"]("stub", I2cDevice(bus, addr),
                                               dict(sim.driver_params))
        drv.probe()  # ID 0x58, then the 24 calibration bytes in one I2C block read
        assert drv.calib == sim.driver.calib
        assert bytes(sim.model.regs[0x88 + i] for i in range(24)) == sim.model.calib_bytes
        got = poll_until_sample(drv, sim.period_ns)
        assert got.pressure_pa == sim.sample.pressure_pa
        assert got.temperature_c == sim.sample.temperature_c
        assert close_to(got.pressure_pa, want_p, drv.resolution("pressure_pa"))
        assert close_to(got.temperature_c, want_t, drv.resolution("temperature_c"))
        assert drv.health.errors == 0 and bus.transfers > 0
    finally:
        bus.close()


@pytest.mark.parametrize("compatible,chip,quantities", [
    ("nxp,lm75a", "lm75a", {"temperature_c": 47.625}),
    ("nxp,lm75a", "lm75a", {"temperature_c": -12.5}),
    ("ti,tmp007", "tmp007", {"object_temperature_c": 71.25, "die_temperature_c": 23.5}),
])
def test_pointer_register_chips(stub_path: str, kenv, compatible: str, chip: str,
                                quantities: dict[str, float]) -> None:
    addr = kenv.stub_chips[chip]
    sim = SimRun(compatible, addr, quantities)
    with SMBus(stub_path) as smb:
        clear_chip(smb, addr)
        load_pointer_regs(smb, addr, sim.model.regs, getattr(sim.model, "REG_WIDTH", None))
    bus = stub_bus(stub_path, addr, compatible)
    assert bus.layouts[addr] == "word"
    try:
        drv = driver_classes()[compatible]("stub", I2cDevice(bus, addr),
                                           dict(sim.driver_params))
        drv.probe()
        got = poll_until_sample(drv, sim.period_ns)
        for q, v in quantities.items():
            assert got.quantity_value(q) == sim.sample.quantity_value(q)
            value = got.quantity_value(q)
            assert close_to(value, v, drv.resolution(q)), (q, value, v)
        assert drv.check_config(2 * 10**9) and drv.health.resets == 0  # config reads back
        assert drv.health.errors == 0
    finally:
        bus.close()


def test_bno055_paging_through_stub_banks(stub_path: str, kenv) -> None:
    addr = kenv.stub_chips["bno055"]
    acc_config = 0x0D  # page 1 ACC_Config: +-4 g, 62.5 Hz
    sim = SimRun("bosch,bno055", addr,
                 {"linear_accel_x_mps2": 3.75, "heading_deg": 123.0},
                 driver_params={"acc_config": acc_config})
    pages = sim.model.page_regs
    with SMBus(stub_path) as smb:
        clear_chip(smb, addr, banks=1)
        load_bytes(smb, addr, {a: v for a, v in pages[0].items() if a != BNO_BANK_REG})
        smb.write_byte_data(addr, BNO_BANK_REG, 1)
        load_bytes(smb, addr, {a: v for a, v in pages[1].items()
                               if BNO_BANK_FIRST <= a <= BNO_BANK_LAST})
        smb.write_byte_data(addr, BNO_BANK_REG, 0)
    bus = stub_bus(stub_path, addr, "bosch,bno055")
    try:
        drv = driver_classes()["bosch,bno055"]("stub", I2cDevice(bus, addr),
                                               dict(sim.driver_params))
        drv.probe()
        assert (drv.sw_rev, drv.bl_rev, drv.self_test) == (
            sim.driver.sw_rev, sim.driver.bl_rev, sim.driver.self_test)
        # not served: the page-1 UNIQUE_ID is an I2C block read, which i2c-stub does not bank
        assert drv.unique_id != sim.driver.unique_id
        assert drv.unique_id == bytes(pages[0].get(0x50 + i, 0) for i in range(16))
        got = poll_until_sample(drv, sim.period_ns)
        assert got.linear_accel_x_mps2 == sim.sample.linear_accel_x_mps2
        assert got.heading_deg == sim.sample.heading_deg
        assert close_to(got.linear_accel_x_mps2, 3.75, drv.resolution("linear_accel_x_mps2"))
        assert close_to(got.heading_deg, 123.0, drv.resolution("heading_deg"))
        assert drv.health.errors == 0
    finally:
        bus.close()
    with SMBus(stub_path) as smb:  # the driver paged: ACC_Config landed in bank 1 only
        assert smb.read_byte_data(addr, BNO_BANK_REG) == 0  # paged back to 0
        assert smb.read_byte_data(addr, BNO_BANK_FIRST) == pages[0][BNO_BANK_FIRST]
        smb.write_byte_data(addr, BNO_BANK_REG, 1)
        assert smb.read_byte_data(addr, BNO_BANK_FIRST) == acc_config
        smb.write_byte_data(addr, BNO_BANK_REG, 0)


def test_bq76940_without_crc_is_served(stub_path: str, kenv) -> None:
    addr = kenv.stub_chips["bq769x0"]
    cells = {"cell1_v": 3.3125, "cell15_v": 3.4}
    sim = SimRun("ti,bq76940", addr, cells, driver_params={"crc": False},
                 model_params={"crc": False})
    with SMBus(stub_path) as smb:
        clear_chip(smb, addr)
        load_bytes(smb, addr, sim.model.regs)
    bus = stub_bus(stub_path, addr, "ti,bq76940")
    try:
        drv = driver_classes()["ti,bq76940"]("stub", I2cDevice(bus, addr),
                                             dict(sim.driver_params))
        drv.probe()
        assert (drv.gain_uv, drv.offset_mv) == (sim.driver.gain_uv, sim.driver.offset_mv)
        got = poll_until_sample(drv, sim.period_ns)
        for q, v in cells.items():
            assert got.quantity_value(q) == sim.sample.quantity_value(q)
            assert close_to(got.quantity_value(q), v, drv.resolution(q)), (q, got.quantity_value(q))
        assert drv.health.errors == 0
    finally:
        bus.close()


def test_bq76940_with_crc_is_not_servable_and_fails_typed(stub_path: str, kenv) -> None:
    addr = kenv.stub_chips["bq769x0"]
    sim = SimRun("ti,bq76940", addr, {"cell1_v": 3.3})
    with SMBus(stub_path) as smb:
        clear_chip(smb, addr)
        load_bytes(smb, addr, sim.model.regs)
    bus = stub_bus(stub_path, addr, "ti,bq76940")
    try:
        drv = driver_classes()["ti,bq76940"]("stub", I2cDevice(bus, addr),
                                             dict(sim.driver_params))
        assert drv.crc
        assert not drv.try_probe()
        assert drv.health.last_error.startswith(("CrcError", "WrongDeviceError")), (
            drv.health.last_error)
        assert drv.crc_errors >= 1 or "WrongDevice" in drv.health.last_error
    finally:
        bus.close()


def test_hsc_bare_read_has_no_smbus_command(stub_path: str, kenv) -> None:
    addr = kenv.stub_chips["hsc"]
    bus = stub_bus(stub_path, addr, "honeywell,hsc")
    try:
        spec = model_classes()["honeywell,hsc"].CONTRACT
        drv = driver_classes()["honeywell,hsc"]("stub", I2cDevice(bus, addr),
                                                dict(spec["driver_params"]))
        assert not drv.try_probe()
        assert drv.health.last_error.startswith("I2cAdapterError")
        assert "needs plain I2C" in drv.health.last_error
    finally:
        bus.close()
