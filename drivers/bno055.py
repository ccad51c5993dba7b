"""Bosch BNO055 9-axis IMU with on-chip sensor fusion, over I2C or UART.

Datasheet: BST-BNO055-DS000-14 rev 1.4 ([BNO-DS pNN], NN the page). Other sources: the Linux
drivers ``drivers/iio/imu/bno055/bno055.c`` [LNX-bno055.c] and ``bno055_ser_core.c``
[LNX-bno055-ser]; adafruit/Adafruit_BNO055 ``Adafruit_BNO055.h`` [ADA-BNO-h] and the comment
block of its ``getSystemStatus()`` [ADA-BNO-status]; adafruit/Adafruit_CircuitPython_BNO055
``adafruit_bno055.py`` [ADA-BNO-py]; raw register bytes from a real chip in a mbientlab
forum post, mbientlab.com/community/discussion/comment/1783 [MBIENT]. The register facts
(addresses, IDs, mode codes, UNIT_SEL bits, status codes) are in ``chips/bno055.py``; the LSB
scales are this driver's own transcription of [BNO-DS p33] (the device model has another).

Transport
    The register transport comes from ``hal.regmap.register_transport(handle)``: an
    ``I2cDevice`` (address 0x28 with COM3 low, 0x29 with COM3 high, [BNO-DS p91]) or, for
    UART, a ``drivers.bno055_uart.Bno055UartTransport`` the board loader built around the
    serial port (it is passed through unchanged). The driver never branches on the bus; the one
    capability it asks about is ``supports_soft_reset`` (False over UART: a write that sets
    RST_SYS gets no UART reply, so Linux requires the reset pin there, [LNX-bno055-ser]).

Paging
    PAGE_ID sits at 0x07 on both pages ([LNX-bno055.c], [ADA-BNO-py]). Page 0 holds data,
    status and most configuration; page 1 holds the sensor configuration (ACC_Config 0x08
    ...) and the 16-byte unique ID (0x50..0x5F). The regmap selects the page before each
    access, so a page-1 access switches to page 1 and the next page-0 access switches back.

State machine (``poll``), nothing ever sleeps:
    probe()     burst-read 0x00..0x06 (CHIP_ID 0xA0, ACC 0xFB, MAG 0x32, GYR 0x0F, SW and
                BL revision, [BNO-DS p55]), ST_RESULT (POST, 0x0F = all pass), the unique
                ID on page 1; then start configuration: write OPR_MODE = CONFIG if the chip is in
                an operating mode.
    poll        wait 19 ms (operating mode -> CONFIG, [BNO-DS p21 Table 3-6]) from the first
                poll after that write; write PWR_MODE, UNIT_SEL, AXIS_MAP, the optional
                page-1 ACC_Config and calibration profile (all writable only in CONFIG,
                [BNO-DS p22]); write OPR_MODE = NDOF; wait 7 ms (CONFIG -> operating mode);
                then every poll burst-reads 0x08..0x3A (51 bytes: accel, mag, gyro, Euler,
                quaternion, linear acceleration, gravity, temperature, CALIB_STAT,
                ST_RESULT, INT_STA, SYS_CLK_STATUS, SYS_STATUS, SYS_ERR) in one transfer.
    Waits are measured from the poll that follows a write, plus a 1 ms margin
    (``switch_margin_ns``), so the wait is never shorter than the datasheet time.
    soft_reset() writes RST_SYS (0x20 to SYS_TRIGGER 0x3F) and waits ``boot_time_ns``
    (700 ms, Adafruit; typical 650 ms, [ADA-BNO-py], [LNX-bno055.c]) on the scheduler
    before re-identifying and configuring. The chip NACKs while it boots.

Health
    - SYS_STATUS == 1 (system error, [ADA-BNO-status]) is a device fault: counted in
      ``device_faults`` and ``health.errors``, reason in ``health.last_error``, the sample
      is ``suspect``.
    - SYS_STATUS other than 5 (fusion running) in a fusion mode, or 6 (running without
      fusion) in a non-fusion mode (a chip that reset back to CONFIG outputs zeros with
      SYS_STATUS 0), or a quaternion whose norm is not 1 in a fusion mode (a corrupted
      read has no CRC on this chip), makes the sample ``suspect``.
    - Stuck: ``stuck_after`` (default 50, i.e. 0.5 s at 100 Hz) identical raw bursts of
      the accel + fusion outputs (0x08..0x0D, 0x14..0x33) in a row set ``health.stuck``.
      Sensor noise (gyro and linear-acceleration LSBs are far below the noise floor) makes
      consecutive bursts of a live chip differ. ``stuck_after = 0`` disables the check.
    - ``check_config`` reads back OPR_MODE, PWR_MODE, UNIT_SEL and AXIS_MAP; a chip that
      silently reset (back in CONFIG, defaults) is re-initialised and ``health.resets``
      counted. A chip that vanished (NACKs through its 650 ms reboot) and comes back in
      CONFIG mode when it is re-probed is counted as a reset too.

Sample units: SI whatever UNIT_SEL says (the driver converts with the UNIT_SEL scales,
[LNX-bno055.c], [BNO-DS p33]): m/s^2, rad/s, degrees for Euler angles (heading, roll,
pitch), unit quaternion (w, x, y, z), microtesla, degC.

UNVERIFIED assumptions (configurable):
    - mg scale 1 LSB = 1 mg and radian Euler scale 900 LSB/rad (no source found): used only
      when ``accel_unit="mg"`` / ``euler_unit="rad"``.
    - degF: 1 LSB = 2 degF (``temp_unit="f"``). A summary without a source gives
      "1 degF = 2 LSB" (UNVERIFIED), but TEMP is an s8, which could then not hold room
      temperature (24 degC = 75.2 degF = 150 LSB); a register summary on espruino.com reads
      "Fahrenheit (F = 2*reading)", so the inverse is used here.
    - Android orientation (``orientation="android"``) flips the sign of pitch relative to
      Windows (datasheet Table 3-13 was not captured, [BNO-DS p30]); the driver undoes the
      flip so samples are always in the Windows convention.
    - In fusion modes the fusion firmware manages the sensor ranges; ``acc_config`` (page 1,
      ACC_Config) is written in CONFIG mode when given, but only governs non-fusion modes.

Default rate: 100 Hz, the fusion data output rate in NDOF / IMU / NDOF_FMC_OFF
[BNO-DS p31 Table 3-14].
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator

from chips import bno055 as chip
from chips.bno055 import (
    ACC_ID,
    BURST_LEN,
    CALIB_PROFILE_LEN,
    CHIP_ID,
    DATA_FIRST,
    FUSION_MODES,
    GYR_ID,
    MAG_ID,
    OPR_CONFIG,
    OPR_MODE_MASK,
    OPR_MODES,
    PWR_NORMAL,
    ST_ALL_PASS,
    SYS_ERR_TEXT,
    SYS_STATUS_ERROR,
    SYS_STATUS_FUSION,
    SYS_STATUS_NO_FUSION,
    SYS_TRIGGER_CLK_SEL,
    SYS_TRIGGER_RST_SYS,
    UNIT_ACC_MG,
    UNIT_EUL_RAD,
    UNIT_GYR_RPS,
    UNIT_ORI_ANDROID,
    UNIT_TEMP_F,
)
from chips.bno055 import REG_PAGE_ID as PAGE_ID_ADDR
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import WrongDeviceError
from hal.regmap import Reg, RegisterMap, register_transport

# register addresses, IDs, mode codes, UNIT_SEL bits, status codes: ``chips/bno055.py``
ID_REGS = (("CHIP_ID", CHIP_ID), ("ACC_ID", ACC_ID), ("MAG_ID", MAG_ID), ("GYR_ID", GYR_ID))

# mode switching times [BNO-DS p21 Table 3-6]
CONFIG_TO_OP_NS = 7_000_000
OP_TO_CONFIG_NS = 19_000_000
BOOT_TYP_NS = 650_000_000  # after RST_SYS or power-on [ADA-BNO-py], [LNX-bno055.c]
BOOT_WAIT_NS = 700_000_000  # Adafruit waits 0.7 s [ADA-BNO-py]

# LSB scales [LNX-bno055.c] (it names the datasheet tables), [BNO-DS p33]
ACC_LSB_PER_MPS2 = 100.0  # Table 3-17/3-35 [LNX-bno055.c]
ACC_LSB_PER_MG = 1.0  # UNVERIFIED
STANDARD_GRAVITY = 9.80665
MAG_LSB_PER_UT = 16.0  # Table 3-19
GYR_LSB_PER_DPS = 16.0  # [BNO-DS p33 Table 3-22]
GYR_LSB_PER_RPS = 900.0  # [BNO-DS p33 Table 3-22]
EUL_LSB_PER_DEG = 16.0  # Table 3-28
EUL_LSB_PER_RAD = 900.0  # UNVERIFIED
QUA_LSB = float(1 << 14)  # Table 3-31: 1 unit = 2^14 LSB
TEMP_LSB_PER_C = 1.0
TEMP_DEGF_PER_LSB = 2.0  # UNVERIFIED: F = 2 * reading (s8 range), see docstring


def _s16_regs(prefix: str, addr: int, axes: tuple[str, ...]) -> tuple[Reg, ...]:
    return tuple(Reg(f"{prefix}_{a}", addr + 2 * i, width=2, access="r", volatile=True,
                     page=0, signed=True) for i, a in enumerate(axes))


XYZ = ("X", "Y", "Z")

# page-0 map [ADA-BNO-h], [LNX-bno055.c], [BNO-DS p53]; page-1 subset [ADA-BNO-py]
REGS: tuple[Reg, ...] = (
    Reg("CHIP_ID", chip.REG_CHIP_ID, access="r", page=0),
    Reg("ACC_ID", chip.REG_ACC_ID, access="r", page=0),
    Reg("MAG_ID", chip.REG_MAG_ID, access="r", page=0),
    Reg("GYR_ID", chip.REG_GYR_ID, access="r", page=0),
    Reg("SW_REV_ID", chip.REG_SW_REV_ID, width=2, access="r", page=0),
    Reg("BL_REV_ID", chip.REG_BL_REV_ID, access="r", page=0),
    *_s16_regs("ACC_DATA", chip.REG_ACC_DATA, XYZ),
    *_s16_regs("MAG_DATA", chip.REG_MAG_DATA, XYZ),
    *_s16_regs("GYR_DATA", chip.REG_GYR_DATA, XYZ),
    *_s16_regs("EUL", chip.REG_EUL_DATA, ("HEADING", "ROLL", "PITCH")),
    *_s16_regs("QUA", chip.REG_QUA_DATA, ("W", "X", "Y", "Z")),
    *_s16_regs("LIA", chip.REG_LIA_DATA, XYZ),
    *_s16_regs("GRV", chip.REG_GRV_DATA, XYZ),
    Reg("TEMP", chip.REG_TEMP, access="r", volatile=True, page=0, signed=True),
    Reg("CALIB_STAT", chip.REG_CALIB_STAT, access="r", volatile=True, page=0),
    Reg("ST_RESULT", chip.REG_ST_RESULT, access="r", volatile=True, page=0),
    Reg("INT_STA", chip.REG_INT_STA, access="r", volatile=True, page=0),
    Reg("SYS_CLK_STATUS", chip.REG_SYS_CLK_STATUS, access="r", volatile=True, page=0),
    Reg("SYS_STATUS", chip.REG_SYS_STATUS, access="r", volatile=True, page=0),
    Reg("SYS_ERR", chip.REG_SYS_ERR, access="r", volatile=True, page=0),
    Reg("UNIT_SEL", chip.REG_UNIT_SEL, page=0),
    # 0x3C is reserved: the Linux driver treats it as unreadable [LNX-bno055.c]
    Reg("OPR_MODE", chip.REG_OPR_MODE, page=0),
    Reg("PWR_MODE", chip.REG_PWR_MODE, page=0),
    Reg("SYS_TRIGGER", chip.REG_SYS_TRIGGER, access="w", volatile=True, page=0),
    Reg("TEMP_SOURCE", chip.REG_TEMP_SOURCE, page=0),
    Reg("AXIS_MAP_CONFIG", chip.REG_AXIS_MAP_CONFIG, page=0),
    Reg("AXIS_MAP_SIGN", chip.REG_AXIS_MAP_SIGN, page=0),
    *(Reg(f"{name}_OFFSET_{a}", base + 2 * i, width=2, page=0, signed=True)
      for name, base in (("ACC", chip.REG_ACC_OFFSET), ("MAG", chip.REG_MAG_OFFSET),
                         ("GYR", chip.REG_GYR_OFFSET))
      for i, a in enumerate(XYZ)),
    Reg("ACC_RADIUS", chip.REG_ACC_RADIUS, width=2, page=0, signed=True),
    Reg("MAG_RADIUS", chip.REG_MAG_RADIUS, width=2, page=0, signed=True),
    # page 1 [ADA-BNO-py], [LNX-bno055.c]
    Reg("ACC_CONFIG", chip.REG_ACC_CONFIG, page=1),
    Reg("MAG_CONFIG", chip.REG_MAG_CONFIG, page=1),
    Reg("GYR_CONFIG_0", chip.REG_GYR_CONFIG_0, page=1),
    Reg("GYR_CONFIG_1", chip.REG_GYR_CONFIG_1, page=1),
    Reg("UNIQUE_ID", chip.REG_UNIQUE_ID, width=16, access="r", page=1),
)
PAGE_REG = Reg("PAGE_ID", PAGE_ID_ADDR, access="rw", volatile=True)
CALIB_PROFILE_REGS = (
    *(f"{n}_OFFSET_{a}" for n in ("ACC", "MAG", "GYR") for a in XYZ),
    "ACC_RADIUS", "MAG_RADIUS",
)
VERIFY_REGS = ("OPR_MODE", "PWR_MODE", "UNIT_SEL", "AXIS_MAP_CONFIG", "AXIS_MAP_SIGN")


# decoding (pure functions, datasheet vectors in the tests) -------------------------------
def s16le(raw: bytes, offset: int) -> int:
    return int.from_bytes(raw[offset:offset + 2], "little", signed=True)


def decode_calib_stat(value: int) -> tuple[int, int, int, int]:
    """CALIB_STAT (0x35): (sys, gyr, acc, mag), bits 7:6, 5:4, 3:2, 1:0; 3 = calibrated."""
    return ((value >> 6) & 3, (value >> 4) & 3, (value >> 2) & 3, value & 3)


@dataclass(frozen=True, slots=True)
class UnitScales:
    """LSB per unit for the units UNIT_SEL selects, and the factor to SI [LNX-bno055.c],
    [BNO-DS p33]."""

    unit_sel: int

    @property
    def accel_lsb_per_mps2(self) -> float:
        if self.unit_sel & UNIT_ACC_MG:
            return ACC_LSB_PER_MG / (STANDARD_GRAVITY * 1e-3)
        return ACC_LSB_PER_MPS2

    @property
    def gyro_lsb_per_radps(self) -> float:
        if self.unit_sel & UNIT_GYR_RPS:
            return GYR_LSB_PER_RPS
        return GYR_LSB_PER_DPS * 180.0 / math.pi

    @property
    def euler_lsb_per_deg(self) -> float:
        if self.unit_sel & UNIT_EUL_RAD:
            return EUL_LSB_PER_RAD * math.pi / 180.0
        return EUL_LSB_PER_DEG

    @property
    def temp_lsb_per_c(self) -> float:
        """LSB per degC of difference (degF: 1 LSB = 2 degF = 10/9 degC)."""
        if self.unit_sel & UNIT_TEMP_F:
            return 9.0 / 5.0 / TEMP_DEGF_PER_LSB
        return TEMP_LSB_PER_C

    @property
    def android(self) -> bool:
        return bool(self.unit_sel & UNIT_ORI_ANDROID)

    def temperature_c(self, raw: int) -> float:
        if self.unit_sel & UNIT_TEMP_F:
            return (raw * TEMP_DEGF_PER_LSB - 32.0) * 5.0 / 9.0
        return raw / TEMP_LSB_PER_C


def decode_euler(raw6: bytes, unit_sel: int = 0x00) -> tuple[float, float, float]:
    """EUL burst from 0x1A: (heading, roll, pitch) in degrees, Windows convention."""
    sc = UnitScales(unit_sel)
    h, r, p = (s16le(raw6, i) / sc.euler_lsb_per_deg for i in (0, 2, 4))
    if sc.android:
        p = -p  # UNVERIFIED: Android pitch decreases clockwise (Table 3-13)
    return (h, r, p)


def decode_quaternion(raw8: bytes) -> tuple[float, float, float, float]:
    """QUA burst from 0x20: (w, x, y, z), 2^14 LSB per unit."""
    return tuple(s16le(raw8, i) / QUA_LSB for i in range(0, 8, 2))  # type: ignore[return-value]


def _vec(raw: bytes, offset: int, lsb: float) -> tuple[float, float, float]:
    return (s16le(raw, offset) / lsb, s16le(raw, offset + 2) / lsb, s16le(raw, offset + 4) / lsb)


@dataclass(frozen=True, slots=True)
class Bno055Sample(Sample):
    """One burst of the BNO055 outputs in SI units.

    ``euler_deg`` is (heading, roll, pitch); ``quaternion`` is (w, x, y, z);
    ``calib`` is (sys, gyr, acc, mag), each 0..3 (3 = fully calibrated).
    ``suspect`` is True when the chip reported a system error, is not running the
    configured mode, returned an implausible quaternion, or the outputs are stuck.
    """

    linear_accel_mps2: tuple[float, float, float]
    gravity_mps2: tuple[float, float, float]
    accel_mps2: tuple[float, float, float]
    mag_ut: tuple[float, float, float]
    gyro_radps: tuple[float, float, float]
    euler_deg: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    calib: tuple[int, int, int, int]
    sys_status: int
    sys_err: int
    temperature_c: float
    suspect: bool = False

    @property
    def linear_accel_x_mps2(self) -> float:
        """Along the IMU's x axis, the pod's longitudinal axis as mounted."""
        return self.linear_accel_mps2[0]

    @property
    def heading_deg(self) -> float:
        return self.euler_deg[0]

    @property
    def roll_deg(self) -> float:
        return self.euler_deg[1]

    @property
    def pitch_deg(self) -> float:
        return self.euler_deg[2]

    @property
    def yaw_rate_radps(self) -> float:
        return self.gyro_radps[2]

    @property
    def fully_calibrated(self) -> bool:
        return self.calib == (3, 3, 3, 3)


_WORDS = struct.Struct("<22h")  # the 22 little-endian words 0x08..0x33
_SCALES: dict[int, tuple[float, float, float, bool, UnitScales]] = {}


def _scales(unit_sel: int) -> tuple[float, float, float, bool, UnitScales]:
    got = _SCALES.get(unit_sel)
    if got is None:
        sc = UnitScales(unit_sel)
        got = (sc.accel_lsb_per_mps2, sc.gyro_lsb_per_radps, sc.euler_lsb_per_deg,
               sc.android, sc)
        _SCALES[unit_sel] = got
    return got


def decode_burst(raw: bytes, unit_sel: int, t_ns: int = 0) -> Bno055Sample:
    """Decode the 51-byte burst 0x08..0x3A (``suspect`` left False)."""
    if len(raw) != BURST_LEN:
        raise ValueError(f"BNO055 burst is {BURST_LEN} bytes, got {len(raw)}")
    acc_lsb, gyr_lsb, eul_lsb, android, sc = _scales(unit_sel)
    # word i is the s16 at 0x08 + 2 i: ACC 0..2, MAG 3..5, GYR 6..8, EUL 9..11,
    # QUA 12..15, LIA 16..18, GRV 19..21
    w = _WORDS.unpack_from(raw, 0)
    pitch = w[11] / eul_lsb
    if android:
        pitch = -pitch  # UNVERIFIED: Android pitch decreases clockwise (Table 3-13)
    temp_raw = raw[0x34 - DATA_FIRST]
    if temp_raw > 127:
        temp_raw -= 256
    return Bno055Sample(
        t_ns=t_ns,
        linear_accel_mps2=(w[16] / acc_lsb, w[17] / acc_lsb, w[18] / acc_lsb),
        gravity_mps2=(w[19] / acc_lsb, w[20] / acc_lsb, w[21] / acc_lsb),
        accel_mps2=(w[0] / acc_lsb, w[1] / acc_lsb, w[2] / acc_lsb),
        mag_ut=(w[3] / MAG_LSB_PER_UT, w[4] / MAG_LSB_PER_UT, w[5] / MAG_LSB_PER_UT),
        gyro_radps=(w[6] / gyr_lsb, w[7] / gyr_lsb, w[8] / gyr_lsb),
        euler_deg=(w[9] / eul_lsb, w[10] / eul_lsb, pitch),
        quaternion=(w[12] / QUA_LSB, w[13] / QUA_LSB, w[14] / QUA_LSB, w[15] / QUA_LSB),
        calib=decode_calib_stat(raw[0x35 - DATA_FIRST]),
        sys_status=raw[0x39 - DATA_FIRST],
        sys_err=raw[0x3A - DATA_FIRST],
        temperature_c=sc.temperature_c(temp_raw),
    )


def unit_sel_from_params(params: dict[str, Any]) -> int:
    """UNIT_SEL word from the board-file unit names."""
    choices = {
        "accel_unit": ({"mps2": 0, "mg": UNIT_ACC_MG}, "mps2"),
        "gyro_unit": ({"dps": 0, "rps": UNIT_GYR_RPS}, "dps"),
        "euler_unit": ({"deg": 0, "rad": UNIT_EUL_RAD}, "deg"),
        "temp_unit": ({"c": 0, "f": UNIT_TEMP_F}, "c"),
        "orientation": ({"windows": 0, "android": UNIT_ORI_ANDROID}, "windows"),
    }
    word = 0
    for key, (table, default) in choices.items():
        value = str(params.get(key, default)).lower()
        if value not in table:
            raise DriverError(f"BNO055: {key}={value!r} not in {sorted(table)}")
        word |= table[value]
    return word


class Bno055(Driver):
    """BNO055 in a fusion mode (NDOF by default), polled at the fusion output rate."""

    compatible: ClassVar[tuple[str, ...]] = ("bosch,bno055",)
    #: reset/power-on to I2C ready, 650 ms typ [ADA-BNO-py], [LNX-bno055.c]
    startup_ns: ClassVar[int] = BOOT_WAIT_NS
    #: fusion data output rate in NDOF [BNO-DS p31 Table 3-14]
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params: operating mode, units, axis remap, calibration, timing."""

        #: operating mode, by name (a key of ``OPR_MODES``, any case) or OPR_MODE value;
        #: validated to the OPR_MODE value
        mode: str | int = "NDOF"
        #: output units (UNIT_SEL) [BNO-DS p30]
        accel_unit: Literal["mps2", "mg"] = "mps2"
        gyro_unit: Literal["dps", "rps"] = "dps"
        euler_unit: Literal["deg", "rad"] = "deg"
        temp_unit: Literal["c", "f"] = "c"
        orientation: Literal["windows", "android"] = "windows"
        #: AXIS_MAP_CONFIG / AXIS_MAP_SIGN for the mounting (defaults [BNO-DS p24])
        axis_map_config: int = Field(0x24, ge=0, le=0xFF)
        axis_map_sign: int = Field(0x00, ge=0, le=0x07)
        #: the board has the external 32 kHz crystal
        ext_crystal: bool = False
        #: ACC_CONFIG (page 1) to write; None keeps the chip's
        acc_config: int | None = Field(None, ge=0, le=0xFF)
        #: the 22 calibration profile bytes 0x55..0x6A as hex; None: calibrate in place
        calibration_profile: str | None = None
        #: RST_SYS at the first probe
        reset_on_probe: bool = False
        #: refuse a chip whose power-on self-test failed
        require_self_test: bool = True
        #: read the 16-byte unique id at the first probe (page 1)
        read_unique_id: bool = True
        #: waits of the mode switches and the boot (ns) [BNO-DS p21]
        boot_time_ns: int = Field(BOOT_WAIT_NS, ge=0)
        config_to_op_ns: int = Field(CONFIG_TO_OP_NS, ge=0)
        op_to_config_ns: int = Field(OP_TO_CONFIG_NS, ge=0)
        switch_margin_ns: int = Field(1_000_000, ge=0)
        #: identical raw bursts in a row that mark the output stuck (0 = off)
        stuck_after: int = Field(50, ge=0)
        #: a quaternion whose norm is further than this from 1 is refused
        quat_norm_tol: float = Field(0.02, gt=0)

        @field_validator("accel_unit", "gyro_unit", "euler_unit", "temp_unit", "orientation",
                         mode="before")
        @classmethod
        def _lower(cls, v: Any) -> Any:
            return v.lower() if isinstance(v, str) else v

        @field_validator("mode")
        @classmethod
        def _operating_mode(cls, v: str | int) -> int:
            if isinstance(v, str):
                if v.upper() not in OPR_MODES:
                    raise ValueError(f"mode {v!r} not in {sorted(OPR_MODES)}")
                v = OPR_MODES[v.upper()]
            if v == OPR_CONFIG or v not in OPR_MODES.values():
                raise ValueError(f"mode 0x{v:02X} is not an operating mode")
            return v

        @field_validator("calibration_profile")
        @classmethod
        def _profile_bytes(cls, v: str | None) -> str | None:
            if v:
                try:
                    n = len(bytes.fromhex(v))
                except ValueError:
                    raise ValueError("calibration_profile is not hex") from None
                if n != CALIB_PROFILE_LEN:
                    raise ValueError(f"calibration_profile must be {CALIB_PROFILE_LEN} bytes")
            return v

    def __init__(self, name: str, handle: Any,
                 params: Bno055.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Bno055.Params = self.p
        self.mode = int(p.mode)
        self.unit_sel = unit_sel_from_params(p.model_dump())
        self.scales = UnitScales(self.unit_sel)
        self.axis_map_config = p.axis_map_config
        self.axis_map_sign = p.axis_map_sign
        self.ext_crystal = p.ext_crystal
        self.acc_config = p.acc_config
        profile = p.calibration_profile
        self.calibration_profile = bytes.fromhex(profile) if profile else None
        self.reset_on_probe = p.reset_on_probe
        self.require_self_test = p.require_self_test
        self.read_unique_id = p.read_unique_id
        self.boot_time_ns = p.boot_time_ns
        self.config_to_op_ns = p.config_to_op_ns
        self.op_to_config_ns = p.op_to_config_ns
        self.switch_margin_ns = p.switch_margin_ns
        self.stuck_after = p.stuck_after
        self.quat_norm_tol = p.quat_norm_tol

        self.transport = register_transport(handle)
        self.regmap = RegisterMap(self.transport, REGS, page_reg=PAGE_REG, name=name)
        self.sw_rev: int | None = None
        self.bl_rev: int | None = None
        self.self_test: int | None = None
        self.unique_id: bytes | None = None
        #: SYS_STATUS == 1 reports seen (device faults)
        self.device_faults = 0
        self.stuck_frames = 0
        self._state = "idle"
        self._wait_ns = 0
        self._reset_pending = False
        self._ever_configured = False
        self._reprobe = False
        self._last_frame: bytes | None = None

    # identity ---------------------------------------------------------------------------
    def _probe(self) -> None:
        ident = self.regmap.read_block("CHIP_ID", 7)  # 0x00..0x06 in one burst [MBIENT]
        for i, (reg, want) in enumerate(ID_REGS):
            if ident[i] != want:
                raise WrongDeviceError(self.name, reg, want, ident[i])
        self.sw_rev = ident[4] | (ident[5] << 8)
        self.bl_rev = ident[6]
        self.self_test = self.regmap.read("ST_RESULT")
        if self.require_self_test and (self.self_test & ST_ALL_PASS) != ST_ALL_PASS:
            raise DriverError(f"{self.name}: power-on self-test failed "
                              f"(ST_RESULT 0x{self.self_test:02X})")
        if self.read_unique_id and self.unique_id is None:
            self.unique_id = self.regmap.read_block("UNIQUE_ID", 16)  # page 1
        self._reprobe = self._ever_configured
        self._reset_pending = self.reset_on_probe and not self._ever_configured

    # configuration ----------------------------------------------------------------------
    def _configure(self) -> None:
        """Start (re)configuration; the rest runs on later polls."""
        self.regmap.invalidate()
        self._last_frame = None
        self.stuck_frames = 0
        self.health.stuck = False
        if self._reset_pending:
            self._reset_pending = False
            self.soft_reset()
            return
        self._begin_config()

    def _begin_config(self) -> None:
        current = self.regmap.read("OPR_MODE") & OPR_MODE_MASK
        if self._reprobe and current == OPR_CONFIG:
            # the chip vanished and came back in its reset state: it rebooted
            self.health.resets += 1
        self._reprobe = False
        if current != OPR_CONFIG:
            self.regmap.write("OPR_MODE", OPR_CONFIG)
            self._wait_ns = self.op_to_config_ns + self.switch_margin_ns
        else:
            self._wait_ns = 0
        self._state = "enter_config"

    def _write_config(self) -> None:
        """Registers writable only in CONFIG mode [BNO-DS p22]."""
        rm = self.regmap
        rm.write("PWR_MODE", PWR_NORMAL)
        if self.ext_crystal:
            rm.write("SYS_TRIGGER", SYS_TRIGGER_CLK_SEL)
        rm.write("UNIT_SEL", self.unit_sel)
        rm.write("AXIS_MAP_CONFIG", self.axis_map_config)
        rm.write("AXIS_MAP_SIGN", self.axis_map_sign)
        if self.acc_config is not None:
            rm.write("ACC_CONFIG", self.acc_config)  # page 1; the next write pages back
        if self.calibration_profile is not None:
            # 22 bytes 0x55..0x6A, LSB first; a radius takes effect with its MSB [BNO-DS p33]
            for i, reg in enumerate(CALIB_PROFILE_REGS):
                rm.write(reg, s16le(self.calibration_profile, 2 * i))

    def _config_ok(self) -> bool:
        if self._state != "run":
            return True  # configuration in progress: the state machine finishes it
        return not self.regmap.verify(VERIFY_REGS)

    def soft_reset(self) -> None:
        """RST_SYS, then wait the boot time on the scheduler and configure again."""
        if not getattr(self.transport, "supports_soft_reset", True):
            raise DriverError(f"{self.name}: RST_SYS not possible on this transport "
                              "(no UART reply to a reset); use the reset pin")
        self.regmap.write("SYS_TRIGGER", SYS_TRIGGER_RST_SYS)
        self.regmap.invalidate()
        self._state = "boot"
        self._restart_cycle()  # the boot wait starts at the next poll

    @property
    def state(self) -> str:
        return self._state

    @property
    def configured(self) -> bool:
        return self._state == "run"

    # state machine ------------------------------------------------------------------------
    # Bring-up runs on the measure/collect cycle: ``_measure`` starts a stage's wait (from
    # the first poll in that stage), ``_collect`` finishes the stage once the wait is over
    # and starts the next one's within the same poll (``_collect_at``). In "run" there is
    # nothing to start: the chip streams its fusion output and every poll reads it.
    def _on_error(self, t_ns: int) -> None:
        # a failed step elsewhere (boot, restart, run) is retried by the next poll
        if self._state in ("enter_config", "wait_op"):
            self._state = "restart"
            self._restart_cycle()

    def _measure(self, t_ns: int) -> int | None:
        state = self._state
        if state == "idle":
            raise DriverError(f"{self.name}: polled before probe")
        if state == "boot":
            return t_ns + self.boot_time_ns
        if state == "enter_config" and self._wait_ns:
            return t_ns + self._wait_ns
        return None  # restart, no CONFIG switch to wait for, or running: collect now

    def _collect(self, t_ns: int) -> Bno055Sample | None:
        state = self._state
        if state == "restart":
            self._configure()
            self._restart_cycle()  # the configuration's first wait starts at the next poll
            return None
        if state == "boot":
            self._probe()  # it must come back as a BNO055
            self._reset_pending = False
            self._reprobe = False
            self._begin_config()
            if self._wait_ns:
                self._collect_at(t_ns + self._wait_ns)
                return None
            state = "enter_config"
        if state == "enter_config":
            self._write_config()
            self.regmap.write("OPR_MODE", self.mode)
            self._state = "wait_op"
            self._collect_at(t_ns + self.config_to_op_ns + self.switch_margin_ns)
            return None
        if state == "wait_op":
            self._state = "run"
            self._ever_configured = True
        return self._read_burst(t_ns)

    def _read_burst(self, t_ns: int) -> Bno055Sample:
        raw = self.regmap.read_block("ACC_DATA_X", BURST_LEN)
        sample = decode_burst(raw, self.unit_sel, t_ns)
        suspect = False
        # stuck: accel + all fusion outputs identical, frame after frame
        frame = raw[0:6] + raw[0x14 - DATA_FIRST:0x34 - DATA_FIRST]
        if frame == self._last_frame:
            self.stuck_frames += 1
        else:
            self.stuck_frames = 1
            self._last_frame = frame
        self.health.stuck = self.stuck_after > 0 and self.stuck_frames >= self.stuck_after
        suspect |= self.health.stuck
        fusion = self.mode in FUSION_MODES
        if sample.sys_status == SYS_STATUS_ERROR:
            self.device_faults += 1
            self.health.errors += 1
            text = SYS_ERR_TEXT.get(sample.sys_err, "unknown")
            self.health.last_error = f"SYS_ERR {sample.sys_err}: {text}"
            suspect = True
        elif sample.sys_status != (SYS_STATUS_FUSION if fusion else SYS_STATUS_NO_FUSION):
            suspect = True
        if fusion:
            qw, qx, qy, qz = sample.quaternion
            norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            if abs(norm - 1.0) > self.quat_norm_tol:
                suspect = True
        if suspect:
            sample = replace(sample, suspect=True)
        return sample

    # contract ---------------------------------------------------------------------------
    def resolution(self, quantity: str) -> float:
        sc = self.scales
        if quantity in ("linear_accel_x_mps2", "linear_accel_mps2", "gravity_mps2",
                        "accel_mps2"):
            return 1.0 / sc.accel_lsb_per_mps2
        if quantity in ("heading_deg", "roll_deg", "pitch_deg", "euler_deg"):
            return 1.0 / sc.euler_lsb_per_deg
        if quantity in ("gyro_radps", "yaw_rate_radps"):
            return 1.0 / sc.gyro_lsb_per_radps
        if quantity == "quaternion":
            return 1.0 / QUA_LSB
        if quantity == "temperature_c":
            return 1.0 / sc.temp_lsb_per_c
        if quantity == "mag_ut":
            return 1.0 / MAG_LSB_PER_UT
        raise KeyError(quantity)
