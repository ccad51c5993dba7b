"""BQ769x0 driver + model: datasheet vectors, wire format, protection, balancing, faults.

Vectors: TI E2E forum threads 752518 (CRC) and 838739 (gain/offset), the BQ769x2 CRC
examples of TI application note SLUAA11B §4, E2E 985977/975509 (shorted inputs), E2E 1012375
(thermistor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import DriverError
from drivers.bq769x0 import (
    CC_CFG,
    CC_HI,
    CC_READY,
    CHG_ON,
    DEVICE_XREADY,
    DSG_ON,
    OCD_MV,
    OV,
    OV_TRIP,
    PROTECT1,
    PROTECT2,
    PROTECT3,
    SCD_MV,
    SYS_CTRL2,
    SYS_STAT,
    UV_TRIP,
    VARIANTS,
    Bq769x0,
    Bq769x0Sample,
    Bq76920,
    Bq76930,
    Bq76940,
    TempModel,
    balance_mask_problem,
    cell_voltage_v,
    choose_current_protection,
    default_cell_inputs,
    gain_uv_from_regs,
    offset_mv_from_reg,
    ov_trip_code,
    ov_trip_v,
    pack_voltage_v,
    uv_trip_code,
    uv_trip_v,
)
from hal.errors import NackError, WrongDeviceError
from hal.i2c import I2cMsg
from hal.regmap import PerByteCrc8Framing, crc8
from sim_backend.clock import SimClock
from sim_backend.device_model import UnexpectedAccess
from sim_backend.models.bq769x0 import (
    Bq76920Model,
    Bq76930Model,
    Bq76940Model,
    CellSource,
    FixedCells,
    TsEncoder,
    wiring_for,
)
from sim_backend.mounting import mount
from sim_backend.world import World

MS = 1_000_000
MODELS = {"ti,bq76920": (Bq76920Model, Bq76920), "ti,bq76930": (Bq76930Model, Bq76930),
          "ti,bq76940": (Bq76940Model, Bq76940)}


@dataclass
class Rig:
    world: World
    clock: SimClock
    model: Bq76940Model
    drv: Bq769x0

    def run(self, seconds: float, period_ms: int = 50) -> list[Bq769x0Sample]:
        out = []
        end = self.clock.now_ns() + int(seconds * 1e9)
        while self.clock.now_ns() < end:
            s = self.drv.poll(self.clock.now_ns())
            if s is not None:
                out.append(s)
            self.clock.sleep_until(self.clock.now_ns() + period_ms * MS)
        return out

    def next_sample(self, max_s: float = 2.0) -> Bq769x0Sample:
        end = self.clock.now_ns() + int(max_s * 1e9)
        while self.clock.now_ns() < end:
            s = self.drv.poll(self.clock.now_ns())
            self.clock.sleep_until(self.clock.now_ns() + 50 * MS)
            if s is not None:
                return s
        raise AssertionError("no sample")

    @property
    def transfers(self) -> int:
        return self.drv.handle.bus.transfers


def make_rig(compat: str = "ti,bq76940", model_params: dict | None = None,
             driver_params: dict | None = None, probe: bool = True) -> Rig:
    world = World(seed=7)
    clock = SimClock(world)
    model_cls, drv_cls = MODELS[compat]
    # the chip's cycle in phase with boot (the timing tests pin their own phases)
    model = model_cls(world, "bq", {"noise_scale": 0.0, "adc_phase_ns": 0,
                                    **(model_params or {})})
    handle = mount(model, "i2c", address=0x08)
    drv = drv_cls("bq", handle, dict(driver_params or {}))
    clock.sleep_until(20 * MS)  # t_BOOTREADY ~10 ms
    if probe:
        drv.probe()
    return Rig(world, clock, model, drv)  # type: ignore[arg-type]


def sys_stat_writes(model: Bq76940Model) -> list[int]:
    return [v for (_, kind, addr, v) in model.access_log if kind == "w" and addr == SYS_STAT]


# --- CRC-8 vectors ---------------------------------------------------------------------------
def test_crc_vectors_e2e_752518_through_framing() -> None:
    f = PerByteCrc8Framing()
    # write SYS_CTRL2 (0x05) = 0x40 at 7-bit address 0x08: CRC over 10 05 40 = 0x24
    assert f.frame_write(0x08, 0x05, b"\x40") == bytes([0x05, 0x40, 0x24])
    # reading 0x40 back: CRC over 11 40 = 0x85
    assert f.unframe_read(0x08, bytes([0x40, 0x85])) == b"\x40"
    assert crc8([0x10, 0x05, 0x40]) == 0x24 and crc8([0x11, 0x40]) == 0x85


def test_crc_vectors_bq769x2_examples() -> None:
    assert crc8([0x10, 0x3E, 0x22]) == 0x63
    assert crc8([0x00]) == 0x00
    assert crc8([0x10, 0x14, 0x11, 0x68]) == 0x33
    assert crc8([0x10, 0x14, 0x11, 0xC5]) == 0x79
    assert crc8([0x0B]) == 0x31
    # a later byte of a block read carries a CRC over itself alone (0x0B -> 0x31)
    f = PerByteCrc8Framing()
    assert f.unframe_read(0x08, bytes([0x40, 0x85, 0x0B, 0x31])) == bytes([0x40, 0x0B])


def test_model_wire_bytes_match_the_vectors() -> None:
    rig = make_rig(probe=False)
    m = rig.model
    m.i2c_transfer([I2cMsg.write(0x08, bytes([0x05, 0x40, 0x24]))])
    assert m.regs[SYS_CTRL2] == 0x40
    raw = m.i2c_transfer([I2cMsg.write(0x08, b"\x05"), I2cMsg.read_msg(0x08, 2)])[0]
    assert raw == bytes([0x40, 0x85])
    # a block read: first CRC over [addr|R, d0], later ones over the byte alone
    raw = m.i2c_transfer([I2cMsg.write(0x08, b"\x50"), I2cMsg.read_msg(0x08, 4)])[0]
    g1, off = m.trim[0], m.trim[1]
    assert raw == bytes([g1, crc8([0x11, g1]), off, crc8([off])])


def test_model_nacks_a_write_with_a_bad_crc() -> None:
    rig = make_rig(probe=False)
    m = rig.model
    with pytest.raises(NackError):
        m.i2c_transfer([I2cMsg.write(0x08, bytes([0x05, 0x40, 0x25]))])
    assert m.regs[SYS_CTRL2] == 0x00 and m.crc_rejects == 1
    with pytest.raises(UnexpectedAccess):  # a data byte without its CRC is a driver bug
        m.i2c_transfer([I2cMsg.write(0x08, bytes([0x05, 0x40]))])


def test_model_is_strict_per_variant() -> None:
    rig = make_rig("ti,bq76920", probe=False)
    m = rig.model
    with pytest.raises(UnexpectedAccess):  # VC6 does not exist on a BQ76920
        m.i2c_transfer([I2cMsg.write(0x08, b"\x16"), I2cMsg.read_msg(0x08, 2)])
    with pytest.raises(UnexpectedAccess):  # between ADCOFFSET and ADCGAIN2
        m.i2c_transfer([I2cMsg.write(0x08, b"\x52"), I2cMsg.read_msg(0x08, 2)])
    with pytest.raises(UnexpectedAccess):  # VC1 is read-only
        m.i2c_transfer([I2cMsg.write(0x08, bytes([0x0C, 0x00, crc8([0x10, 0x0C, 0x00])]))])


# --- gain / offset / encodings -------------------------------------------------------------
def test_gain_offset_worked_example_e2e_838739() -> None:
    assert gain_uv_from_regs(0b00000101, 0b10000010) == 377
    assert offset_mv_from_reg(0x30) == 48
    assert offset_mv_from_reg(0xEC) == -20
    assert gain_uv_from_regs(0x00, 0x00) == 365 and gain_uv_from_regs(0x0C, 0xE0) == 396
    # the same bytes through the model and the driver's probe
    rig = make_rig("ti,bq76920", {"adcgain1": 0b00000101, "adcgain2": 0b10000010,
                                  "adcoffset": 0x30})
    assert (rig.drv.gain_uv, rig.drv.offset_mv) == (377, 48)
    assert cell_voltage_v(10000, 377, 48) == pytest.approx(3.818)
    assert pack_voltage_v(37419, 377, 48, 14) == pytest.approx(57.099852)  # E2E-975509


def test_ov_uv_trip_encoding_examples() -> None:
    # (4250 mV - 48) / 0.377 = 11145 = 0b10_10111000_1001 -> OV_T 0xB8
    assert ov_trip_code(4.25, 377, 48) == 0xB8
    assert ov_trip_v(0xB8, 377, 48) == pytest.approx((0x2B88 * 377 + 48_000) / 1e6)
    # (2800 - 48) / 0.377 = 7299 = 0b01_11001000_0011 -> UV_T 0xC8
    assert uv_trip_code(2.8, 377, 48) == 0xC8
    assert uv_trip_v(0xC8, 377, 48) == pytest.approx((0x1C80 * 377 + 48_000) / 1e6)
    with pytest.raises(ValueError):
        ov_trip_code(2.5, 380, 0)  # bits 13:12 would not be 10
    with pytest.raises(ValueError):
        uv_trip_code(3.5, 380, 0)


@settings(max_examples=200, deadline=None)
@given(gain=st.integers(365, 396), off=st.integers(-128, 127),
       ov=st.floats(3.4, 4.3), uv=st.floats(1.8, 2.85))
def test_ov_uv_encoding_round_trip(gain: int, off: int, ov: float, uv: float) -> None:
    lsb = gain * 1e-6
    # OV: 10-OV_T-1000 is within -7..+8 LSB of the requested code (plus 1 LSB truncation)
    assert abs(ov_trip_v(ov_trip_code(ov, gain, off), gain, off) - ov) <= 9 * lsb
    # UV: 01-UV_T-0000 rounds down by up to 15 LSB (plus 1 LSB truncation)
    got = uv_trip_v(uv_trip_code(uv, gain, off), gain, off)
    assert uv - 16 * lsb <= got <= uv + 0.5e-6  # the request is taken to the nearest uV


def test_current_protection_table_choice() -> None:
    # 100 A / 40 A on 1 mOhm: RSNS=0 has 100 mV exactly and 39 mV
    r, si, oi = choose_current_protection(100.0, 40.0)
    assert (r, SCD_MV[r][si], OCD_MV[r][oi]) == (0, 100, 39)
    # 150 mV SCD only fits RSNS=1 well (133 mV); OCD 80 mV -> 78 mV
    r, si, oi = choose_current_protection(150.0, 80.0)
    assert (r, SCD_MV[r][si], OCD_MV[r][oi]) == (1, 133, 78)
    with pytest.raises(ValueError):
        choose_current_protection(10.0, 40.0)  # below every SCD entry
    rig = make_rig(driver_params={"scd_a": 150, "ocd_a": 80, "scd_delay_us": 150,
                                  "ocd_delay_ms": 100, "ov_delay_s": 3, "uv_delay_s": 10})
    m = rig.model
    assert m.regs[PROTECT1] == (1 << 7) | (1 << 3) | 4  # RSNS, 100 us, 133 mV
    assert m.regs[PROTECT2] == (3 << 4) | 11  # 80 ms, 78 mV
    assert m.regs[PROTECT3] == (2 << 6) | (1 << 4)  # UV 8 s, OV 2 s (at or below)
    assert m.regs[OV_TRIP] == ov_trip_code(3.65, 380, -20)
    assert m.regs[UV_TRIP] == uv_trip_code(2.5, 380, -20)
    assert m.regs[CC_CFG] == 0x19
    with pytest.raises(DriverError):
        Bq76940("x", rig.drv.handle, {"ocd_delay_ms": 5})


def test_default_cell_inputs_follow_the_datasheet_wiring() -> None:
    v40 = VARIANTS["ti,bq76940"]
    # 13 cells: VC9-VC8 and VC14-VC13 shorted, CB9/CB14 unused [E2E-985977]
    assert default_cell_inputs(v40, 13) == (1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 15)
    # 14 cells: VC14-VC13 shorted [E2E-975509]
    assert 14 not in default_cell_inputs(v40, 14)
    assert default_cell_inputs(v40, 12) == (1, 2, 3, 5, 6, 7, 8, 10, 11, 12, 13, 15)
    assert default_cell_inputs(VARIANTS["ti,bq76920"], 3) == (1, 2, 5)
    with pytest.raises(ValueError):
        default_cell_inputs(v40, 8)  # fewer than 3 per group
    # the model's own transcription of the (UNVERIFIED) wiring agrees everywhere
    for v in VARIANTS.values():
        for n in range(3 * v.groups, v.inputs + 1):
            assert wiring_for(v, n) == default_cell_inputs(v, n)
    with pytest.raises(ValueError):
        wiring_for(v40, 8)


# --- measurements ----------------------------------------------------------------------------
def test_sample_values_and_cc_sign() -> None:
    rig = make_rig("ti,bq76940", {"cells": 12}, {"cells": 12})
    src = rig.model.fixed
    src.set_all_v(3.2)
    src.set_cell_v(11, 3.45)
    src.set_current(20.0)  # discharge
    src.set_temperature(1, 40.0)
    rig.next_sample()
    s = rig.next_sample()
    assert len(s.cell_v) == 12
    assert all(abs(v - 3.2) <= 0.00038 for v in s.cell_v[:11])
    assert abs(s.quantity_value("cell12_v") - 3.45) <= 0.00038
    assert abs(s.pack_v - (11 * 3.2 + 3.45)) <= 4 * 0.00038
    assert s.current_a == pytest.approx(20.0, abs=0.00844)
    assert rig.model.regs[CC_HI] & 0x80  # discharge reads negative on the chip (cc_sign -1)
    assert s.temps_c[1] == pytest.approx(40.0, abs=0.05)
    assert s.temps_c[0] == pytest.approx(25.0, abs=0.05)
    assert s.faults == frozenset() and not s.chg_on and not s.dsg_on
    # shorted inputs (VC4, VC9, VC14) read the offset residual, not a cell
    vc4 = rig.model.regs[0x0C + 6] << 8 | rig.model.regs[0x0C + 7]
    assert vc4 == 53  # (0 - (-20 mV)) / 0.380 mV


def test_conversions_every_250ms_reads_in_between_return_the_previous() -> None:
    rig = make_rig()
    regs = rig.model.regs
    rig.clock.sleep_until(260 * MS)  # conversion at 250 ms
    first = bytes(regs[0x0C + i] for i in range(2))
    rig.model.fixed.set_cell_v(0, 3.5)
    rig.clock.sleep_until(490 * MS)
    assert bytes(regs[0x0C + i] for i in range(2)) == first
    rig.clock.sleep_until(500 * MS)
    assert bytes(regs[0x0C + i] for i in range(2)) != first


def test_thermistor_and_die_conversions() -> None:
    tm = TempModel()
    # E2E-1012375: 4229 LSB -> 1.615 V -> 9585 Ohm -> between 25 and 30 degC (103AT)
    t = tm.ntc_c(4229)
    assert 25.0 < t < 30.0
    enc = TsEncoder({})  # the model's own encoder, same default (UNVERIFIED) NTC and die
    for temp in (-20.0, 0.0, 25.0, 60.0, 85.0):
        assert tm.ntc_c(enc.ntc_counts(temp)) == pytest.approx(temp, abs=0.05)
        assert tm.die_c(enc.die_counts(temp)) == pytest.approx(temp, abs=0.1)
    # the UNVERIFIED beta is a param on each side: made to disagree, the round trip fails
    assert TempModel(beta_k=3380.0).ntc_c(enc.ntc_counts(60.0)) != pytest.approx(60.0, abs=0.5)
    assert np.isnan(tm.ntc_c(0)) and np.isnan(tm.ntc_c(0x3FFF))
    rig = make_rig("ti,bq76920", driver_params={"temp_source": "die"})
    rig.model.set_physical("die_c", 55.0)
    rig.next_sample()
    assert rig.next_sample().temps_c[0] == pytest.approx(55.0, abs=0.1)


def test_cc_ready_flow_and_alert() -> None:
    rig = make_rig()
    t0 = rig.clock.now_ns()
    assert rig.drv.poll(t0) is None  # first conversion is 250 ms away
    rig.clock.sleep_until(t0 + 100 * MS)
    rig.model.inject("device_xready")
    assert rig.model.alert
    rig.drv.on_alert(rig.clock.now_ns())  # the ALERT GPIO rose
    s = rig.drv.poll(rig.clock.now_ns())
    assert s is not None and s.current_a is None  # no CC reading yet
    assert "DEVICE_XREADY" in s.faults and not s.sys_stat & CC_READY
    assert not any(e[2] == CC_HI for e in rig.model.access_log if e[1] == "r")
    assert sys_stat_writes(rig.model)[-1] == DEVICE_XREADY
    # the CC's windows are the ADC's cycles (0, 250, 500 ms, ...): CC_EN at 20 ms starts
    # at 250 ms; charging from the middle of that window
    rig.clock.sleep_until(375 * MS)
    rig.model.fixed.set_current(-5.0)
    s = rig.next_sample()
    assert s.sys_stat & CC_READY and s.current_a == pytest.approx(-2.5, abs=0.00844)
    assert s.new_conversion and s.conversion_t_ns is not None
    assert abs(s.conversion_t_ns - 500 * MS) <= s.conversion_tol_ns
    s = rig.next_sample()
    assert s.sys_stat & CC_READY and s.current_a == pytest.approx(-5.0, abs=0.00844)
    assert any(e[2] == CC_HI for e in rig.model.access_log if e[1] == "r")
    assert sys_stat_writes(rig.model)[-1] == CC_READY
    assert not rig.model.regs[SYS_STAT] & CC_READY  # cleared by writing 1
    assert not rig.model.alert


# --- protection ------------------------------------------------------------------------------
def test_ov_trip_opens_chg_after_the_delay_and_is_cleared() -> None:
    rig = make_rig(driver_params={"ov_v": 3.6, "ov_delay_s": 1})
    assert rig.drv.set_fets(True, True) == (True, True)
    rig.run(0.5)
    rig.model.fixed.set_cell_v(2, 3.7)
    t_set = rig.clock.now_ns()
    samples = rig.run(0.9)
    assert rig.model.chg_on and all("OV" not in s.faults for s in samples)
    samples = rig.run(0.6)
    assert not rig.model.chg_on and rig.model.dsg_on  # OV opens CHG only
    trip_t, kind = rig.model.trips[0]
    assert kind == "OV" and 1.0e9 <= trip_t - t_set <= 1.3e9
    s = next(s for s in samples if "OV" in s.faults)
    assert not s.chg_on and s.dsg_on and s.sys_stat & OV
    assert OV | CC_READY in sys_stat_writes(rig.model)  # exactly the bits it handled
    assert rig.drv.fault_counts["OV"] >= 1
    # while the fault is latched the chip refuses CHG_ON (model fet lockout)
    rig.model.fixed.set_cell_v(2, 3.3)
    rig.run(0.3)
    assert not rig.model.regs[SYS_STAT] & OV
    assert rig.drv.set_fets(True, True) == (True, True)
    assert rig.model.chg_on


def test_fet_lockout_while_ov_latched() -> None:
    rig = make_rig(driver_params={"ov_v": 3.6, "ov_delay_s": 1, "delay_dis": True})
    rig.drv.set_fets(True, True)
    rig.model.fixed.set_cell_v(0, 3.8)
    # the cycle in progress averages 3.3 V into cell 1's slot; the next one reads 3.8 V
    rig.clock.sleep_until(rig.clock.now_ns() + 550 * MS)  # one full conversion, no delay
    assert rig.model.regs[SYS_STAT] & OV and not rig.model.chg_on
    assert rig.drv.set_fets(True, True) == (False, True)


def test_uv_trip_opens_dsg() -> None:
    rig = make_rig(driver_params={"uv_v": 2.8, "uv_delay_s": 1})
    rig.drv.set_fets(True, True)
    rig.model.fixed.set_cell_v(14, 2.7)
    samples = rig.run(1.6)
    assert rig.model.chg_on and not rig.model.dsg_on
    assert any("UV" in s.faults and not s.dsg_on for s in samples)
    assert rig.drv._fet_cmd == (True, False)  # the driver follows the chip


def test_uv_ignores_shorted_inputs() -> None:
    rig = make_rig(model_params={"cells": 13}, driver_params={"cells": 13, "uv_v": 2.8,
                                                               "uv_delay_s": 1})
    rig.drv.set_fets(True, True)
    samples = rig.run(2.0)
    assert rig.model.dsg_on and all(not s.faults for s in samples)


def test_ocd_and_scd_open_dsg() -> None:
    rig = make_rig(driver_params={"ocd_a": 40, "ocd_delay_ms": 20, "scd_a": 100,
                                  "scd_delay_us": 70})
    assert rig.drv.ocd_threshold_a == pytest.approx(39.0)
    rig.drv.set_fets(True, True)
    rig.model.fixed.set_current(45.0)
    t = rig.clock.now_ns()
    for k in range(1, 4):
        rig.clock.sleep_until(t + 5 * k * MS)
    assert rig.model.dsg_on  # 15 ms < 20 ms
    for k in range(4, 8):
        rig.clock.sleep_until(t + 5 * k * MS)
    assert not rig.model.dsg_on and rig.model.chg_on
    s = rig.next_sample()  # at once: a fault between conversions (no CC reading yet)
    assert "OCD" in s.faults and not s.dsg_on and not s.new_conversion
    assert s.current_a is None
    s = rig.next_sample()  # the first conversion (CC window 250..500 ms)
    assert s.new_conversion and s.faults == frozenset()
    assert s.current_a == pytest.approx(45.0, abs=0.01)
    # short circuit: 120 A on 1 mOhm > 100 mV, 70 us delay
    rig.model.fixed.set_current(120.0)
    rig.drv.set_fets(True, True)
    assert rig.model.dsg_on
    rig.clock.sleep_until(rig.clock.now_ns() + MS)
    rig.clock.sleep_until(rig.clock.now_ns() + MS)
    assert not rig.model.dsg_on and rig.model.trips[-1][1] == "SCD"
    assert "SCD" in rig.next_sample().faults


# --- balancing -------------------------------------------------------------------------------
def _adjacent_in_group(mask: int) -> bool:
    for i in range(14):
        if i % 5 != 4 and mask >> i & 1 and mask >> (i + 1) & 1:
            return True
    return False


def test_balance_rule_property() -> None:
    rig = make_rig()

    seen = {True: 0, False: 0}

    @settings(max_examples=250, deadline=None)
    @given(st.integers(0, (1 << 15) - 1), st.booleans())
    def check(mask: int, make_valid: bool) -> None:
        if make_valid:  # drop the upper bit of every adjacent pair so both kinds occur
            for i in range(1, 15):
                if i % 5 and mask >> i & 1 and mask >> (i - 1) & 1:
                    mask &= ~(1 << i)
        before = rig.transfers
        seen[_adjacent_in_group(mask)] += 1
        if _adjacent_in_group(mask):
            with pytest.raises(ValueError):
                rig.drv.set_balance_mask(mask)
            assert rig.transfers == before  # refused before touching the bus
        else:
            rig.drv.set_balance_mask(mask)
            assert rig.model.balance_mask == mask
            amps = rig.model.fixed.balance_a
            assert [i for i in range(15) if amps[i] > 0] == [i for i in range(15) if mask >> i & 1]

    check()
    assert seen[True] > 20 and seen[False] > 20
    # across a group boundary (CB5 + CB6) is allowed
    assert balance_mask_problem(0b110000, VARIANTS["ti,bq76940"]) is None


def test_balancing_refuses_shorted_inputs_and_maps_cells() -> None:
    rig = make_rig(model_params={"cells": 13}, driver_params={"cells": 13})
    before = rig.transfers
    with pytest.raises(ValueError):
        rig.drv.set_balance_mask(1 << 8)  # CB9: VC9-VC8 shorted
    assert rig.transfers == before
    rig.drv.set_balancing([8, 12])  # cell 9 -> CB10, cell 13 -> CB15 [E2E-985977]
    assert rig.model.balance_mask == (1 << 9) | (1 << 14)
    with pytest.raises(ValueError):
        rig.drv.set_balancing([13])


def test_device_xready_clears_balancing_and_driver_reapplies() -> None:
    rig = make_rig()
    rig.drv.set_balance_mask(0b00101_00000_10001)
    rig.next_sample()
    rig.model.inject("device_xready")
    assert rig.model.balance_mask == 0 and not rig.model.fixed.balance_a.any()
    rig.drv.set_balance_mask(rig.drv.balance_mask)  # held clear while XREADY is set
    assert rig.model.balance_mask == 0
    s = rig.next_sample()
    assert "DEVICE_XREADY" in s.faults and rig.drv.xready_events == 1
    assert not rig.model.regs[SYS_STAT] & DEVICE_XREADY
    assert rig.model.balance_mask == 0b00101_00000_10001
    assert rig.model.fixed.balance_a.sum() == pytest.approx(4 * 0.05)


# --- faults ----------------------------------------------------------------------------------
def test_crc_error_retried_and_counted() -> None:
    rig = make_rig()
    rig.next_sample()
    rig.model.inject("corrupt_next_read", count=2)
    s = rig.next_sample()
    assert s is not None and rig.drv.crc_errors == 2
    assert rig.drv.health.errors == 0


def test_persistent_crc_errors_go_stale_and_recover() -> None:
    rig = make_rig()
    rig.next_sample()
    rig.model.inject("crc_storm", p=1.0)
    samples = rig.run(0.4)
    h = rig.drv.health
    assert samples == [] and h.errors >= 3 and h.stale >= 3 and h.code == 1 and h.present
    assert rig.drv.crc_errors == 4 * h.errors  # 1 try + 3 retries per failed read
    rig.model.inject("crc_storm", p=0.0)
    assert rig.next_sample() is not None and h.consecutive_errors == 0
    # a 30 % storm: retries hide most of it
    rig.model.inject("crc_storm", p=0.3)
    samples = rig.run(3.0)
    assert len(samples) >= 10 and rig.drv.crc_errors > 4 * h.errors


def test_lost_device_is_reprobed_by_check_config() -> None:
    rig = make_rig()
    rig.model.inject("nack")
    rig.run(3.5)
    assert not rig.drv.health.present
    assert rig.drv.poll(rig.clock.now_ns()) is None  # node keeps running
    rig.model.inject("nack", on=False)
    assert rig.drv.check_config(rig.clock.now_ns())
    assert rig.drv.health.present and rig.next_sample() is not None


def test_nack_mid_run_counted_and_recovers() -> None:
    rig = make_rig()
    rig.next_sample()
    rig.model.inject("nack")
    assert rig.run(0.4) == []
    h = rig.drv.health
    assert h.errors >= 3 and h.stale >= 3 and h.present and "NackError" in (h.last_error or "")
    rig.model.inject("nack", on=False)
    assert rig.next_sample() is not None


def test_probe_nack_and_cc_cfg_readback() -> None:
    rig = make_rig(probe=False)
    rig.model.inject("nack")
    with pytest.raises(NackError):
        rig.drv.probe()
    assert not rig.drv.try_probe() and not rig.drv.health.present
    rig.model.inject("nack", on=False)
    rig.model.faults.stuck = {CC_CFG: 0x00}  # a chip whose CC_CFG does not take 0x19
    with pytest.raises(WrongDeviceError):
        rig.drv.probe()
    assert not rig.drv.try_probe() and "CC_CFG" in (rig.drv.health.last_error or "")
    rig.model.faults.stuck = None
    assert rig.drv.try_probe() and rig.drv.health.present


def test_probe_rejects_untrimmed_gain_registers() -> None:
    rig = make_rig(model_params={"adcgain1": 0xFF, "adcgain2": 0xFF, "adcoffset": 0xFF},
                   probe=False)
    with pytest.raises(DriverError):
        rig.drv.probe()


def test_silent_reset_found_by_check_config() -> None:
    rig = make_rig(driver_params={"cells": 15})
    rig.drv.set_fets(True, True)
    rig.drv.set_balance_mask(1 << 14)
    rig.next_sample()
    assert rig.drv.check_config(rig.clock.now_ns()) and rig.drv.health.resets == 0
    rig.model.inject("silent_reset")
    assert rig.model.regs[CC_CFG] == 0 and not rig.model.dsg_on
    assert rig.drv.check_config(rig.clock.now_ns())
    assert rig.drv.health.resets == 1
    assert {k for k, _, _ in rig.drv.config_mismatches} >= {"CC_CFG", "PROTECT1"}
    m = rig.model
    assert m.regs[CC_CFG] == 0x19 and m.chg_on and m.dsg_on and m.balance_mask == 1 << 14
    rig.next_sample()
    assert rig.next_sample().current_a is not None
    assert rig.drv.check_config(rig.clock.now_ns()) and rig.drv.health.resets == 1


def test_stuck_scheduler_detected_by_missing_cc_ready() -> None:
    rig = make_rig()
    rig.run(1.0)
    assert not rig.drv.health.stuck
    rig.model.inject("stuck")
    samples = rig.run(2.5)
    # at most the conversion that ended before the freeze; a stopped chip's registers are
    # not published again
    assert len(samples) <= 1 and all(s.new_conversion for s in samples)
    assert rig.drv.health.stuck and rig.drv.health.code == 2


def test_ship_mode_sequence_silences_the_chip() -> None:
    rig = make_rig()
    rig.next_sample()
    rig.drv.enter_ship_mode()
    writes = [v for (_, k, a, v) in rig.model.access_log if k == "w" and a == 0x04][-3:]
    assert [v & 0x03 for v in writes] == [0b00, 0b01, 0b10]
    assert rig.model.shipped
    assert rig.run(0.5) == [] and rig.drv.health.errors == 0 and rig.drv.health.code == 3
    with pytest.raises(NackError):
        rig.drv.probe()
    rig.model.wake()  # boot pulse on TS1
    assert rig.drv.check_config(rig.clock.now_ns()) and rig.drv.health.present
    assert rig.model.regs[CC_CFG] == 0x19 and rig.next_sample() is not None


# --- variants and params ---------------------------------------------------------------------
@pytest.mark.parametrize("compat", sorted(MODELS))
def test_each_variant_reads_its_cells(compat: str) -> None:
    rig = make_rig(compat)
    rig.model.fixed.set_all_v(3.25)
    rig.next_sample()
    s = rig.next_sample()
    v = VARIANTS[compat]
    assert len(s.cell_v) == v.inputs and len(s.temps_c) == v.ts
    assert all(abs(x - 3.25) <= 0.0004 for x in s.cell_v)


def test_driver_param_checks() -> None:
    rig = make_rig(probe=False)
    with pytest.raises(DriverError):
        Bq769x0("x", rig.drv.handle, {})  # the family class has no variant
    assert Bq76940("x", rig.drv.handle, {}).variant.inputs == 15
    with pytest.raises(DriverError, match="params.variant"):
        Bq76940("x", rig.drv.handle, {"variant": "bq76920"})  # the class names the variant
    with pytest.raises(DriverError):
        Bq76940("x", rig.drv.handle, {"cells": 16})
    with pytest.raises(DriverError):
        Bq76940("x", rig.drv.handle, {"cells": 2, "cell_inputs": [1, 1]})
    with pytest.raises(DriverError):
        Bq76940("x", rig.drv.handle, {"ov_v": 5.5}).probe()  # OV_TRIP out of range
    assert Bq76940.default_rate_hz == 4.0


def test_fixed_cells_is_a_cell_source() -> None:
    src = FixedCells(5, [3.1, 3.2, 3.3, 3.4, 3.5], current_a=2.0, n_temps=1)
    assert isinstance(src, CellSource)
    assert src.cell_voltages_v().tolist() == [3.1, 3.2, 3.3, 3.4, 3.5]
    world = World(seed=2)
    world.parts["pack"] = src
    m = Bq76920Model(world, "bq", {"cell_source": "pack", "noise_scale": 0.0})
    assert m.source is src
    drv = Bq76920("bq", mount(m, "i2c", address=0x08))
    clock = SimClock(world)
    clock.sleep_until(20 * MS)
    drv.probe()
    rig = Rig(world, clock, m, drv)  # type: ignore[arg-type]
    rig.next_sample()
    s = rig.next_sample()
    assert [round(x, 3) for x in s.cell_v] == [3.1, 3.2, 3.3, 3.4, 3.5]
    assert s.current_a == pytest.approx(2.0, abs=0.009)
    assert m.regs[SYS_CTRL2] & (CHG_ON | DSG_ON) == 0


def test_cell_source_may_register_after_the_model() -> None:
    world = World(seed=3)
    m = Bq76930Model(world, "bq", {"cell_source": "pack", "noise_scale": 0.0, "cells": 9})
    with pytest.raises(KeyError, match="pack"):
        _ = m.source
    src = FixedCells(9, 3.0, n_temps=2)
    world.parts["pack"] = src
    drv = Bq76930("bq", mount(m, "i2c", address=0x08), {"cells": 9})
    clock = SimClock(world)
    clock.sleep_until(20 * MS)
    drv.probe()
    rig = Rig(world, clock, m, drv)  # type: ignore[arg-type]
    rig.next_sample()
    s = rig.next_sample()
    assert len(s.cell_v) == 9 and s.cell_v[8] == pytest.approx(3.0, abs=0.0004)
    drv.set_balancing([8])  # cell 9 sits on input 10 (VC9-VC8 shorted)
    assert src.balance_a.tolist() == [0.0] * 8 + [0.05]
