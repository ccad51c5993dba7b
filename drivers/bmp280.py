"""Bosch BMP280 barometric pressure and temperature sensor, over I2C or SPI.

Datasheet: BST-BMP280-DS001 rev 1.23 ([BMP-DS pNN] below); the register facts and
datasheet tables are in ``chips/bmp280.py``. Also: the Linux header
``drivers/iio/pressure/bmp280.h`` [LNX-bmp280.h] and the Bosch API ``bmp280.c`` of
BoschSensortec/BMP280_driver [BOSCH-bmp280.c]. Compensation uses the
datasheet's integer formulas with arithmetic shifts (§3.11.3, p22): t_fine for the Bosch
reference vector is 128422, not the 128423 the Bosch C API gets by replacing shifts with
truncating divisions. Pressure uses the 64-bit integer formula (Q24.8 Pa).

Reading is a forced-mode state machine by default: trigger, wait the datasheet maximum
measurement time on the scheduler, check ``status.measuring``, burst-read 0xF7..0xFC.
Normal mode (continuous cycling, ``mode = "normal"``) burst-reads at the poll rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from chips.bmp280 import (
    CALIB_LEN,
    CALIB_UNSIGNED,
    CALIB_WORDS,
    CHIP_ID,
    FILTER_CODE,
    MODE_FORCED,
    MODE_NORMAL,
    MODE_SLEEP,
    OSRS_CODE,
    P_RESOLUTION_PA,
    REG_CALIB,
    REG_CONFIG,
    REG_CTRL_MEAS,
    REG_ID,
    REG_PRESS_MSB,
    REG_RESET,
    REG_STATUS,
    REG_TEMP_MSB,
    RESET_WORD,
    SKIPPED,
    STATUS_MEASURING,
    T_SB_CODE,
)
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import WrongDeviceError
from hal.regmap import Reg, RegisterMap, register_transport

REGS = (
    *(Reg(f"calib{i:02d}", REG_CALIB + i, access="r") for i in range(CALIB_LEN)),
    Reg("id", REG_ID, access="r"),
    Reg("reset", REG_RESET, access="w", volatile=True),
    Reg("status", REG_STATUS, access="r", volatile=True),
    Reg("ctrl_meas", REG_CTRL_MEAS),
    Reg("config", REG_CONFIG),
    Reg("press_msb", REG_PRESS_MSB, access="r", volatile=True),
    Reg("press_lsb", REG_PRESS_MSB + 1, access="r", volatile=True),
    Reg("press_xlsb", REG_PRESS_MSB + 2, access="r", volatile=True),
    Reg("temp_msb", REG_TEMP_MSB, access="r", volatile=True),
    Reg("temp_lsb", REG_TEMP_MSB + 1, access="r", volatile=True),
    Reg("temp_xlsb", REG_TEMP_MSB + 2, access="r", volatile=True),
)


@dataclass(frozen=True, slots=True)
class Calibration:
    T1: int
    T2: int
    T3: int
    P1: int
    P2: int
    P3: int
    P4: int
    P5: int
    P6: int
    P7: int
    P8: int
    P9: int

    @staticmethod
    def from_bytes(raw: bytes) -> Calibration:
        """24 bytes from 0x88: T1 and P1 unsigned, the rest signed, little-endian [BMP-DS p21]."""
        if len(raw) != CALIB_LEN:
            raise ValueError(f"BMP280 calibration is {CALIB_LEN} bytes")
        words = [int.from_bytes(raw[2 * i:2 * i + 2], "little",
                                signed=name not in CALIB_UNSIGNED)
                 for i, name in enumerate(CALIB_WORDS)]
        return Calibration(*words)


def compensate_temperature(adc_T: int, c: Calibration) -> tuple[int, int]:
    """Datasheet 32-bit integer formula [BMP-DS p22]. Returns (T in 0.01 degC, t_fine)."""
    var1 = (((adc_T >> 3) - (c.T1 << 1)) * c.T2) >> 11
    var2 = (((((adc_T >> 4) - c.T1) * ((adc_T >> 4) - c.T1)) >> 12) * c.T3) >> 14
    t_fine = var1 + var2
    return (t_fine * 5 + 128) >> 8, t_fine


def _div_trunc(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def compensate_pressure_q24_8(adc_P: int, t_fine: int, c: Calibration) -> int:
    """Datasheet 64-bit integer formula [BMP-DS p22]: pressure in Pa as Q24.8 (Pa * 256)."""
    v1 = t_fine - 128000
    v2 = v1 * v1 * c.P6
    v2 = v2 + ((v1 * c.P5) << 17)
    v2 = v2 + (c.P4 << 35)
    v1 = ((v1 * v1 * c.P3) >> 8) + ((v1 * c.P2) << 12)
    v1 = (((1 << 47) + v1) * c.P1) >> 33
    if v1 == 0:
        return 0  # avoid division by zero (datasheet does the same)
    p = 1048576 - adc_P
    p = _div_trunc(((p << 31) - v2) * 3125, v1)
    v1 = (c.P9 * (p >> 13) * (p >> 13)) >> 25
    v2 = (c.P8 * p) >> 19
    return ((p + v1 + v2) >> 8) + (c.P7 << 4)


def measurement_time_max_ns(osrs_t: int, osrs_p: int) -> int:
    """Bosch typical time (1 + 2*Nt + 0.5 + 2*Np ms) plus 15 % [BOSCH-bmp280.c]."""
    typ_ms = 1.0 + 2.0 * osrs_t + ((2.0 * osrs_p + 0.5) if osrs_p else 0.0)
    return int(typ_ms * 1.15 * 1e6)


@dataclass(frozen=True, slots=True)
class Bmp280Sample(Sample):
    """``t_ns`` is the end of the conversion (forced mode: its datasheet-maximum ready time;
    normal mode: the poll that read it)."""

    pressure_pa: float
    temperature_c: float


class Bmp280(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("bosch,bmp280",)

    class Params(DriverParams):
        """Board-file params; the oversampling and filter choices are the chip's codes
        (``OSRS_CODE``, ``FILTER_CODE``) [BMP-DS p12-p13, p25-p26]."""

        #: temperature oversampling (0 = temperature skipped)
        osrs_t: Literal[0, 1, 2, 4, 8, 16] = 1
        #: pressure oversampling (0 = pressure skipped)
        osrs_p: Literal[0, 1, 2, 4, 8, 16] = 4
        #: IIR filter coefficient (0 = off)
        filter: Literal[0, 2, 4, 8, 16] = 0
        #: ``forced``: one conversion per trigger; ``normal``: the chip cycles on its own
        mode: Literal["forced", "normal"] = "forced"
        #: normal-mode standby between conversions, ms (one of ``T_SB_CODE``)
        t_sb_ms: float = 62.5
        #: this many identical raw bursts in a row mark the output stuck
        stuck_after: int = Field(25, ge=1)

        @model_validator(mode="after")
        def _standby_is_a_code(self) -> Bmp280.Params:
            if self.mode == "normal" and self.t_sb_ms not in T_SB_CODE:
                raise ValueError(f"t_sb_ms={self.t_sb_ms} not in {sorted(T_SB_CODE)}")
            return self

    def __init__(self, name: str, handle: Any,
                 params: Bmp280.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Bmp280.Params = self.p
        self.osrs_t = p.osrs_t
        self.osrs_p = p.osrs_p
        self.filter = p.filter
        self.mode = p.mode
        self.t_sb_ms = p.t_sb_ms
        self.regmap = RegisterMap(register_transport(handle), REGS, name=name)
        self.calib: Calibration | None = None
        self.not_ready_polls = 0
        # a live 20-bit ADC with oversampling never repeats its raw burst many times in a row:
        # that many identical bursts means a stuck output register
        self.stuck_after = p.stuck_after
        self._last_raw: bytes | None = None
        self._same_raw = 0

    # identity and setup -------------------------------------------------------------------
    def _probe(self) -> None:
        chip = self.regmap.read("id")
        if chip != CHIP_ID:
            raise WrongDeviceError(self.name, "id", CHIP_ID, chip)
        self.calib = Calibration.from_bytes(self.regmap.read_block("calib00", CALIB_LEN))
        if self.calib.P1 == 0:
            raise DriverError(f"{self.name}: calibration P1 is zero (NVM not loaded)")

    def _ctrl_meas(self, mode: int) -> int:
        return (OSRS_CODE[self.osrs_t] << 5) | (OSRS_CODE[self.osrs_p] << 2) | mode

    def _config_word(self) -> int:
        t_sb = T_SB_CODE.get(self.t_sb_ms, 0)
        return (t_sb << 5) | (FILTER_CODE[self.filter] << 2)

    def _configure(self) -> None:
        # config is written while asleep: in normal mode a write may be ignored [BMP-DS p24]
        self.regmap.write("ctrl_meas", self._ctrl_meas(MODE_SLEEP))
        self.regmap.write("config", self._config_word())
        if self.mode == "normal":
            self.regmap.write("ctrl_meas", self._ctrl_meas(MODE_NORMAL))

    def _config_ok(self) -> bool:
        # forced mode returns the mode bits to sleep by itself; compare oversampling only
        ctrl = self.regmap.read("ctrl_meas")
        want = self._ctrl_meas(MODE_NORMAL if self.mode == "normal" else MODE_SLEEP)
        mask = 0xFF if self.mode == "normal" else 0xFC
        return (ctrl & mask) == (want & mask) and self.regmap.read("config") == self._config_word()

    def soft_reset(self) -> None:
        self.regmap.write("reset", RESET_WORD)
        self.regmap.invalidate()

    # measure / collect ----------------------------------------------------------------------
    def _measure(self, t_ns: int) -> int | None:
        if self.mode != "forced":
            return None  # normal mode: the chip cycles on its own, read at the poll rate
        self.regmap.write("ctrl_meas", self._ctrl_meas(MODE_FORCED))
        return t_ns + measurement_time_max_ns(self.osrs_t, self.osrs_p)

    def _collect(self, t_ns: int) -> Bmp280Sample | None:
        if self.mode == "forced":
            if self.regmap.read("status") & STATUS_MEASURING:
                self.not_ready_polls += 1  # slow conversion: try again next poll
                return None
            stamp = self.ready_ns
            assert stamp is not None
        else:
            stamp = t_ns
        raw = self.regmap.read_block("press_msb", 6)  # one burst keeps P and T consistent
        self._same_raw = self._same_raw + 1 if raw == self._last_raw else 0
        self._last_raw = raw
        self.health.stuck = self._same_raw >= self.stuck_after
        adc_P = (raw[0] << 12) | (raw[1] << 4) | (raw[2] >> 4)
        adc_T = (raw[3] << 12) | (raw[4] << 4) | (raw[5] >> 4)
        if adc_T == SKIPPED or adc_P == SKIPPED:
            raise DriverError(f"{self.name}: measurement skipped (raw 0x80000)")
        assert self.calib is not None
        t_centi, t_fine = compensate_temperature(adc_T, self.calib)
        p_q = compensate_pressure_q24_8(adc_P, t_fine, self.calib)
        if p_q <= 0:
            raise DriverError(f"{self.name}: pressure compensation out of range")
        # Q24.8 Pa and 0.01 degC [BMP-DS p22]
        return Bmp280Sample(t_ns=stamp, pressure_pa=p_q / 256.0, temperature_c=t_centi / 100.0)

    def resolution(self, quantity: str) -> float:
        if quantity == "pressure_pa":
            return P_RESOLUTION_PA[self.osrs_p] + 1 / 256
        if quantity == "temperature_c":
            return 0.01 + 0.005 / self.osrs_t
        raise KeyError(quantity)
