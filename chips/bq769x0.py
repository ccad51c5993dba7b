"""TI BQ769x0 battery monitor/protector (BQ76920, BQ76930, BQ76940): facts only.

Sources (facts restated, no code copied):
- [BQ-DS]   TI SLUSBK2I, BQ76920/30/40 datasheet (Oct 2013, rev. Mar 2022).
- [LibreSolar] LibreSolar/bms-firmware on GitHub, ``app/src/bq769x0/`` (registers.h and
  bms_bq769x0.c); [NuttX] apache/nuttx, ``include/nuttx/power/bq769x0.h`` and its driver.
- [E2E-nnnnnn]: threads of TI's E2E power-management forum (e2e.ti.com), by thread id.
- [E2E-752518] CRC vectors: write 10 05 40 -> CRC 0x24, read 11 40 -> CRC 0x85.
- [E2E-838739] ADC gain/offset worked example and the OV/UV trip encoding steps.
- [E2E-975509] 16-bit pack voltage formula quoted from [BQ-DS] §8.3.1.1.6.
- [E2E-985977] 13-cell BQ76940: VC9-VC8 and VC14-VC13 shorted (CB9/CB14 unused).
- [E2E-1012375] thermistor: V_TSx = ADC x 382 uV/LSB, R_TS = 10k x V_TSx / (3.3 - V_TSx).

No conversion lives here: the driver decodes and the model encodes, each on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

# --- registers [BQ-DS §8.5; LibreSolar registers.h, NuttX bq769x0.h] ----------------------
SYS_STAT = 0x00
CELLBAL1 = 0x01
SYS_CTRL1 = 0x04
SYS_CTRL2 = 0x05
PROTECT1 = 0x06
PROTECT2 = 0x07
PROTECT3 = 0x08
OV_TRIP = 0x09
UV_TRIP = 0x0A
CC_CFG = 0x0B
VC1_HI = 0x0C
BAT_HI = 0x2A
TS1_HI = 0x2C
CC_HI = 0x32
ADCGAIN1 = 0x50
ADCOFFSET = 0x51
ADCGAIN2 = 0x59

I2C_ADDRESS = 0x08  # basic part [TI E2E 929619, TI E2E 752518]
CC_CFG_VALUE = 0x19  # "CC_CFG must be written 0x19" [LibreSolar], [NuttX]

# SYS_STAT bits, cleared by writing 1 [LibreSolar], [NuttX]; bit 6 reserved
CC_READY = 0x80
DEVICE_XREADY = 0x20
OVRD_ALERT = 0x10
UV = 0x08
OV = 0x04
SCD = 0x02
OCD = 0x01
SYS_STAT_CLEARABLE = 0xBF

# SYS_CTRL1 / SYS_CTRL2 bits [LibreSolar], [NuttX]
LOAD_PRESENT = 0x80
ADC_EN = 0x10
TEMP_SEL = 0x08
SHUT_A = 0x02
SHUT_B = 0x01
DELAY_DIS = 0x80
CC_EN = 0x40
CC_ONESHOT = 0x20
DSG_ON = 0x02
CHG_ON = 0x01

# writable bits of the control registers [BQ-DS §8.5], [LibreSolar registers.h]
CELLBAL_MASK = 0x1F
SYS_CTRL1_WRITE_MASK = 0x1B
SYS_CTRL2_WRITE_MASK = 0xE3
PROTECT1_MASK = 0x9F
PROTECT2_MASK = 0x7F
PROTECT3_MASK = 0xF0
CC_CFG_MASK = 0x3F

# PROTECT1..3 fields [NuttX], [LibreSolar]
RSNS_SHIFT = 7
SCD_DELAY_SHIFT, SCD_DELAY_MASK = 3, 0x03
SCD_THRESH_MASK = 0x07
OCD_DELAY_SHIFT, OCD_DELAY_MASK = 4, 0x07
OCD_THRESH_MASK = 0x0F
UV_DELAY_SHIFT, OV_DELAY_SHIFT, DELAY_FIELD_MASK = 6, 4, 0x03

# --- ADC facts [LibreSolar], [NuttX], [E2E-838739] -----------------------------------------
GAIN_BASE_UV = 365  # GAIN = 365 uV/LSB + 5-bit trim code (1 uV per code step)
GAIN_CODE_MAX = 31
# trim code bits: code[4:3] = ADCGAIN1[3:2], code[2:0] = ADCGAIN2[7:5]
ADCGAIN1_SHIFT, ADCGAIN1_MASK = 2, 0x03
ADCGAIN2_SHIFT, ADCGAIN2_MASK = 5, 0x07
ADCOFFSET_LSB_MV = 1  # ADCOFFSET: signed 8-bit, mV [NuttX: int8]
VC_MASK = 0x3FFF  # 14-bit cell ADC; V = GAIN x ADC + OFFSET
BAT_MASK = 0xFFFF  # 16-bit; V_BAT = 4 x GAIN x ADC + #Cells x OFFSET [E2E-975509]
BAT_GAIN_FACTOR = 4
TS_MASK = 0x3FFF  # 14-bit TS ADC
CC_LSB_V = 8.44e-6  # coulomb counter, signed 16-bit
ADC_PERIOD_NS = 250_000_000  # scheduler: cells/BAT/TS and one CC reading every 250 ms
# cell ADC timing [BQ-DS §8.3.1.1.2]: "For each contiguous set of five cells (VC1 to VC5, VC6
# to VC10, ...), when no cells in that set are being balanced, each cell is measured over a
# 50 ms decimation window and a complete update is available every 250 ms"; in the BQ76930
# and BQ76940 "every set of five cells above the primary five is measured in parallel";
# "when any cells in a set of 5 are being balanced, those affected cells are measured in a
# reduced 12.5 ms decimation period". Which window an input takes within the 250 ms (its
# slot) is not stated: (VC input - 1) mod 5 in input order is the models' reading (UNVERIFIED)
ADC_SLOTS = 5
ADC_SLOT_NS = 50_000_000
ADC_SLOT_BALANCING_NS = 12_500_000
# "a nominal full-scale unsigned range of 0-6.275 V and LSB of 382 uV" [BQ-DS §8.3.1.1.2];
# the trimmed GAIN is 365..396 uV/LSB (GAIN_BASE_UV + code)
VC_LSB_NOMINAL_V = 382e-6
# OV/UV trip: the 14-bit threshold is 10-OV_T-1000 / 01-UV_T-0000 [E2E-838739], [LibreSolar]
OV_TRIP_BASE = 0x2008
UV_TRIP_BASE = 0x1000
TRIP_SHIFT = 4
OV_TRIP_TOP_BITS = 0b10  # ADC bits 13:12 of every OV threshold
UV_TRIP_TOP_BITS = 0b01

# --- TS input [E2E-1012375] -----------------------------------------------------------------
TS_LSB_V = 382e-6
TS_PULLUP_OHM = 10_000.0
TS_VREF_V = 3.3
# the board's thermistor and the die sensor: UNVERIFIED defaults (params on both sides)
NTC_R25_OHM = 10_000.0  # UNVERIFIED: the board's NTC
NTC_BETA_K = 3435.0  # UNVERIFIED: the board's NTC
NTC_T25_C = 25.0
DIE_V25_V = 1.200  # UNVERIFIED
DIE_SLOPE_V_PER_C = 0.0042  # UNVERIFIED

# --- protection tables [NuttX], [LibreSolar] -----------------------------------------------
SCD_MV: dict[int, tuple[int, ...]] = {
    0: (22, 33, 44, 56, 67, 78, 89, 100),
    1: (44, 67, 89, 111, 133, 155, 178, 200),
}
SCD_DELAY_US: tuple[int, ...] = (70, 100, 200, 400)
OCD_MV: dict[int, tuple[int, ...]] = {
    0: (8, 11, 14, 17, 19, 22, 25, 28, 31, 33, 36, 39, 42, 44, 47, 50),
    1: (17, 22, 28, 33, 39, 44, 50, 56, 61, 67, 72, 78, 83, 89, 94, 100),
}
OCD_DELAY_MS: tuple[int, ...] = (8, 20, 40, 80, 160, 320, 640, 1280)
OV_DELAY_S: tuple[int, ...] = (1, 2, 4, 8)
UV_DELAY_S: tuple[int, ...] = (1, 4, 8, 16)

# --- reset values ----------------------------------------------------------------------------
# all registers 0x00 except SYS_CTRL1 (ADC_EN on NORMAL-mode entry, UNVERIFIED) and the
# factory trim (UNVERIFIED: the datasheet's OV_TRIP/UV_TRIP power-up values were not retrieved)
RESET_VALUE = 0x00


@dataclass(frozen=True, slots=True)
class Variant:
    """One member of the family: cell inputs (groups of 5), CELLBAL registers, TS inputs."""

    compatible: str
    inputs: int
    ts: int

    @property
    def groups(self) -> int:
        return self.inputs // 5


CELLS_PER_GROUP = 5
MIN_CELLS_PER_GROUP = 3  # [BQ-DS], [E2E-985977]

VARIANTS: dict[str, Variant] = {
    "ti,bq76920": Variant("ti,bq76920", inputs=5, ts=1),
    "ti,bq76930": Variant("ti,bq76930", inputs=10, ts=2),
    "ti,bq76940": Variant("ti,bq76940", inputs=15, ts=3),
}
