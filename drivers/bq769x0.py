"""TI BQ769x0 battery monitor/protector (BQ76920, BQ76930, BQ76940), over I2C with CRC-8.

Sources: the list in ``chips/bq769x0.py`` ([BQ-DS], [LibreSolar], [NuttX], [E2E-nnnnnn]),
and what this driver takes from them besides the facts:
- [E2E-985977] CBx bits map to physical inputs; balancing runs at ~70 % duty.
- [E2E-1100450] a write with a wrong CRC byte fails on the host ("Write failed"), i.e. the
  chip NACKs it (inferred).

What the driver does
- Every register access goes through ``hal.regmap.PerByteCrc8Framing`` (param ``crc``,
  default True: CRC is a factory option that cannot be turned off on CRC parts). A read
  whose CRC does not match raises ``CrcError``; the driver retries it up to
  ``crc_retries`` (default 3) times and counts every bad frame in ``crc_errors``. When all
  attempts fail the step fails (``health.errors``/``stale``), the node keeps running.
- Probe: the chip has no ID register. CC_CFG must be written 0x19 [BQ-DS]: the probe writes
  it and reads it back (mismatch -> ``WrongDeviceError``), then reads the factory ADC gain
  and offset (ADCGAIN1[3:2], ADCGAIN2[7:5] -> 365..396 uV/LSB; ADCOFFSET signed mV) and
  rejects all-0x00 / all-0xFF trim bytes as implausible (floating bus or an untrimmed part).
- Configure: protection (PROTECT1-3, OV_TRIP/UV_TRIP from volts with the chip's own gain and
  offset), ADC_EN + TEMP_SEL, CC_EN continuous, FETs as last commanded, balancing as last
  requested. ``check_config`` compares CC_CFG, PROTECT1-3, OV/UV_TRIP, SYS_CTRL1
  (ADC_EN|TEMP_SEL) and SYS_CTRL2 (DELAY_DIS|CC_EN|CC_ONESHOT): a mismatch is a silent reset,
  counted and re-initialised.
- Poll at 4 Hz (``default_rate_hz``): the chip's scheduler converts every cell, BAT and TS
  every 250 ms and the coulomb counter integrates over 250 ms [NuttX], [LibreSolar]. With
  CC_EN on, CC_READY rises at the end of every cycle (UNVERIFIED: the CC's 250 ms window
  taken to be the cell ADC's cycle), so CC_READY is the new-conversion flag: a step
  reads SYS_STAT and, only when CC_READY is set, the coulomb counter, the VCx block, BAT and
  the TS block, then writes 1 to exactly the SYS_STAT bits it handled (CC_READY and the
  fault bits it reported), so a bit that rises between the read and the write is never
  lost. A step that finds CC_READY clear returns nothing (the registers still hold the
  conversion already collected), unless a fault bit is set: that sample repeats the last
  conversion's readings (``new_conversion`` False) with the new faults. So each conversion
  is collected once whatever the chip's phase, and a conversion lost between two steps
  (two cycle ends between them) is counted in ``missed_conversions``.
- Conversion time: each sample says when the cycle whose readings it holds ended
  (``conversion_t_ns``, within +-``conversion_tol_ns``). With the ALERT pin wired (the
  handle's ``alert_line``, a GPIO line with timestamped edges; ``attach_alert``) it is the
  rising edge that CC_READY made, exact; that edge is trusted only when ALERT was low after
  the previous step and SYS_STAT holds nothing but CC_READY, OV and UV (a fault rising
  first would own the edge). Otherwise it is bracketed: after the step that saw CC_READY
  clear (or cleared it) and at or before the step that saw it set, and within the last
  250 ms; the bracket is intersected with the previous one carried on by whole cycles
  (widened by ``cycle_drift_ns`` per cycle, UNVERIFIED), so steps at different phases of the
  cycle narrow it. Polled at exactly 4 Hz without ALERT it stays 250 ms wide (+-125 ms).
  The steps lock onto the chip's cycle: after a conversion the next bus access is at its
  earliest possible next one.
- Per cell: ``cell_slots`` (slot s = (VC input - 1) mod 5: the input is converted over
  [s x 50 ms, (s + 1) x 50 ms) of the cycle, the groups of 5 in parallel [BQ-DS]),
  ``cell_balancing`` (its group had a CELLBAL bit set, as this driver wrote it, when its
  slot began: the chip then converts it over the last 12.5 ms of the slot, placement
  UNVERIFIED; the driver reads no clock, so a write is dated by the step it follows) and
  ``cell_windows_ns`` (the window each reading is the mean over, from ``conversion_t_ns``).
- Faults: OCD, SCD, OV, UV, OVRD_ALERT, DEVICE_XREADY decoded into ``sample.faults`` and
  counted in ``fault_counts``. The chip opens the FETs itself on OV (CHG) and UV/OCD/SCD
  (DSG); the driver then takes the chip's FET state as the commanded one, so a later re-init
  after a silent reset does not re-close a FET the protection opened. The application
  re-closes FETs with ``set_fets``. DEVICE_XREADY (internal fault) clears all CELLBAL bits
  [E2E-878519, quoting BQ-DS p29]: the driver clears the flag, then re-applies balancing.
- ALERT: the chip raises ALERT with any SYS_STAT bit; a node with the ALERT GPIO calls
  ``on_alert(t_ns)`` and the next poll collects at once. Without the GPIO the 4 Hz poll of
  SYS_STAT is the fallback.
- Stuck: with CC_EN on, CC_READY must come every 250 ms whatever the physics. No CC_READY
  for ``cc_timeout_polls`` cycles (default 8, 2 s) sets ``health.stuck`` (the chip's
  scheduler has stopped; no sample comes either: a stopped chip's registers are not new);
  identical cell frames alone are not a fault (a resting pack with a quiet ADC legitimately
  repeats), so the frame comparison is off unless ``stuck_frames`` > 0.

UNVERIFIED assumptions (all configurable)
- ``cc_sign`` = -1: CC counts are negative for discharge (LibreSolar treats positive CC as
  charge); ``current_a`` in the sample is + = discharge either way.
- ``bat_offset_cells``: the "#Cells" in V_BAT = 4 x GAIN x ADC + #Cells x OFFSET; default the
  cells in use (E2E-975509's own numbers fit 14 for a 14-cell pack, the poster argued 15).
- ``cell_inputs``: default wiring for fewer cells than inputs. Cells are spread over the
  groups of 5, the lower groups taking the remainder (13 on a BQ76940 -> 5, 4, 4 as in
  E2E-985977); in a group with 4 cells input 4 of the group (VC4-VC3, VC9-VC8, VC14-VC13)
  is shorted [E2E-985977, E2E-975509]; with 3 cells inputs 3 and 4 are shorted (the top
  input of each group is always used). At least 3 cells per group.
- Thermistor: 382 uV/LSB, 10 kOhm pull-up to 3.3 V [E2E-1012375]; the NTC is a beta model
  (``ntc_r25_ohm`` 10 k, ``ntc_beta`` 3435 K). Die temperature (TEMP_SEL = 0):
  T = 25 - (V - ``die_v25_v`` 1.200) / ``die_slope_v_per_c`` 0.0042.
- Reading a VCx/TS register a smaller variant does not have is not done (the driver's
  register map only holds the variant's registers).
"""

from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, ValidationInfo, model_validator

from chips.bq769x0 import (
    ADC_EN,
    ADC_PERIOD_NS,
    ADC_SLOT_BALANCING_NS,
    ADC_SLOT_NS,
    ADC_SLOTS,
    ADCGAIN1,
    ADCGAIN1_MASK,
    ADCGAIN1_SHIFT,
    ADCGAIN2,
    ADCGAIN2_MASK,
    ADCGAIN2_SHIFT,
    ADCOFFSET,
    BAT_HI,
    BAT_MASK,
    CC_CFG,
    CC_CFG_MASK,
    CC_CFG_VALUE,
    CC_EN,
    CC_HI,
    CC_ONESHOT,
    CC_READY,
    CELLBAL1,
    CELLS_PER_GROUP,
    CHG_ON,
    DELAY_DIS,
    DEVICE_XREADY,
    DIE_SLOPE_V_PER_C,
    DIE_V25_V,
    DSG_ON,
    NTC_BETA_K,
    NTC_R25_OHM,
    NTC_T25_C,
    OCD,
    OCD_DELAY_MS,
    OCD_MV,
    OV,
    OV_DELAY_S,
    OV_TRIP,
    OV_TRIP_BASE,
    OV_TRIP_TOP_BITS,
    OVRD_ALERT,
    PROTECT1,
    PROTECT1_MASK,
    PROTECT2,
    PROTECT2_MASK,
    PROTECT3,
    PROTECT3_MASK,
    SCD,
    SCD_DELAY_US,
    SCD_MV,
    SHUT_A,
    SHUT_B,
    SYS_CTRL1,
    SYS_CTRL2,
    SYS_STAT,
    TEMP_SEL,
    TRIP_SHIFT,
    TS1_HI,
    TS_MASK,
    TS_PULLUP_OHM,
    TS_VREF_V,
    UV,
    UV_DELAY_S,
    UV_TRIP,
    UV_TRIP_BASE,
    UV_TRIP_TOP_BITS,
    VARIANTS,
    VC1_HI,
    VC_MASK,
    Variant,
)
from chips.bq769x0 import CC_LSB_V as _CHIP_CC_LSB_V
from chips.bq769x0 import GAIN_BASE_UV as _CHIP_GAIN_BASE_UV
from chips.bq769x0 import TS_LSB_V as _CHIP_TS_LSB_V
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import CrcError, WrongDeviceError
from hal.regmap import PerByteCrc8Framing, Reg, RegisterMap, RegisterTransport, register_transport

FAULT_BITS: dict[str, int] = {
    "OCD": OCD, "SCD": SCD, "OV": OV, "UV": UV, "OVRD_ALERT": OVRD_ALERT,
    "DEVICE_XREADY": DEVICE_XREADY,
}
FAULT_MASK = OCD | SCD | OV | UV | OVRD_ALERT | DEVICE_XREADY
PROTECTION_MASK = OCD | SCD | OV | UV  # the chip opens a FET on these
#: SYS_STAT bits that may share CC_READY's ALERT edge (OV/UV are compared on a conversion's
#: codes, so they rise with it: UNVERIFIED); any other bit may have raised ALERT first
EDGE_SHARING_BITS = CC_READY | OV | UV

# config bits compared by check_config (reserved / read-only / self-changing bits masked)
CONFIG_MASKS: dict[str, int] = {
    "SYS_CTRL1": ADC_EN | TEMP_SEL,
    "SYS_CTRL2": DELAY_DIS | CC_EN | CC_ONESHOT,
    "PROTECT1": PROTECT1_MASK, "PROTECT2": PROTECT2_MASK, "PROTECT3": PROTECT3_MASK,
    "OV_TRIP": 0xFF, "UV_TRIP": 0xFF, "CC_CFG": CC_CFG_MASK,
}

# --- the decoder's own conversion constants (module globals the mutation test flips) -------
GAIN_BASE_UV = _CHIP_GAIN_BASE_UV  # GAIN = 365 uV/LSB + 5-bit trim code
GAIN_STEP_UV = 1  # uV per trim code step
OFFSET_LSB_MV = 1  # ADCOFFSET LSB
CC_LSB_V = _CHIP_CC_LSB_V  # coulomb counter, signed 16-bit
TS_LSB_V = _CHIP_TS_LSB_V


def variant_for(key: str) -> Variant:
    """Look up a variant by compatible ("ti,bq76940") or part name ("bq76940")."""
    k = key.lower()
    if not k.startswith("ti,"):
        k = "ti," + k
    try:
        return VARIANTS[k]
    except KeyError:
        raise DriverError(f"unknown BQ769x0 variant {key!r}; know {sorted(VARIANTS)}") from None


# --- conversions ---------------------------------------------------------------------------
def gain_uv_from_regs(adcgain1: int, adcgain2: int) -> int:
    """GAIN in uV/LSB: 365 + code, code[4:3] = ADCGAIN1[3:2], code[2:0] = ADCGAIN2[7:5]
    [LibreSolar; E2E-838739: 0b00000101, 0b10000010 -> 377]."""
    code = (((adcgain1 >> ADCGAIN1_SHIFT) & ADCGAIN1_MASK) << 3) | (
        (adcgain2 >> ADCGAIN2_SHIFT) & ADCGAIN2_MASK)
    return GAIN_BASE_UV + GAIN_STEP_UV * code


def offset_mv_from_reg(adcoffset: int) -> int:
    """ADCOFFSET is a signed 8-bit value in mV [NuttX: int8]."""
    return OFFSET_LSB_MV * (adcoffset - 256 if adcoffset & 0x80 else adcoffset)


def cell_voltage_v(adc: int, gain_uv: int, offset_mv: int) -> float:
    """V = GAIN x ADC(14-bit) + OFFSET [LibreSolar], [NuttX]."""
    return ((adc & VC_MASK) * gain_uv + offset_mv * 1000) / 1e6


def pack_voltage_v(adc: int, gain_uv: int, offset_mv: int, n_offset_cells: int) -> float:
    """V_BAT = 4 x GAIN x ADC(16-bit) + #cells x OFFSET [E2E-975509, quoting BQ-DS §8.3.1.1.6]."""
    return (4 * gain_uv * (adc & BAT_MASK) + n_offset_cells * offset_mv * 1000) / 1e6


def ov_trip_code(ov_v: float, gain_uv: int, offset_mv: int) -> int:
    """OV_T = ((OV - OFFSET)/GAIN >> 4) & 0xFF; the full 14-bit threshold is 10-OV_T-1000,
    so the ADC value must have bits 13:12 = 10 [E2E-838739], [NuttX]."""
    adc = int((round(ov_v * 1e6) - offset_mv * 1000) // gain_uv)
    if adc >> 12 != OV_TRIP_TOP_BITS:
        raise ValueError(f"OV trip {ov_v} V outside the OV_TRIP range "
                         f"({ov_trip_v(0, gain_uv, offset_mv):.3f}.."
                         f"{ov_trip_v(0xFF, gain_uv, offset_mv):.3f} V)")
    return (adc >> TRIP_SHIFT) & 0xFF


def ov_trip_v(code: int, gain_uv: int, offset_mv: int) -> float:
    return cell_voltage_v(OV_TRIP_BASE | (code & 0xFF) << TRIP_SHIFT, gain_uv, offset_mv)


def uv_trip_code(uv_v: float, gain_uv: int, offset_mv: int) -> int:
    """UV_T: the full 14-bit threshold is 01-UV_T-0000 [LibreSolar: 1 << 12 | t << 4]."""
    adc = int((round(uv_v * 1e6) - offset_mv * 1000) // gain_uv)
    if adc >> 12 != UV_TRIP_TOP_BITS:
        raise ValueError(f"UV trip {uv_v} V outside the UV_TRIP range "
                         f"({uv_trip_v(0, gain_uv, offset_mv):.3f}.."
                         f"{uv_trip_v(0xFF, gain_uv, offset_mv):.3f} V)")
    return (adc >> TRIP_SHIFT) & 0xFF


def uv_trip_v(code: int, gain_uv: int, offset_mv: int) -> float:
    return cell_voltage_v(UV_TRIP_BASE | (code & 0xFF) << TRIP_SHIFT, gain_uv, offset_mv)


def at_or_below(table: Sequence[float], value: float) -> int | None:
    """Index of the largest entry <= value (tables are ascending), None if all are above."""
    best = None
    for i, entry in enumerate(table):
        if entry <= value + 1e-9:
            best = i
    return best


def choose_current_protection(scd_mv: float, ocd_mv: float,
                              rsns: int | None = None) -> tuple[int, int, int]:
    """(RSNS, SCD index, OCD index): for each allowed RSNS take the table entries at or below
    the requested sense voltages, then the RSNS with the smaller total relative shortfall
    (RSNS is shared by SCD and OCD). Raises ValueError when nothing fits."""
    options = []
    for r in (0, 1) if rsns is None else (int(rsns),):
        si, oi = at_or_below(SCD_MV[r], scd_mv), at_or_below(OCD_MV[r], ocd_mv)
        if si is None or oi is None:
            continue
        err = (scd_mv - SCD_MV[r][si]) / scd_mv + (ocd_mv - OCD_MV[r][oi]) / ocd_mv
        options.append((err, r, si, oi))
    if not options:
        raise ValueError(f"no SCD/OCD table entry at or below SCD {scd_mv:.1f} mV, "
                         f"OCD {ocd_mv:.1f} mV (RSNS {rsns})")
    _, r, si, oi = min(options)
    return r, si, oi


def _delay_index(table: Sequence[int], value: float, what: str) -> int:
    i = at_or_below(table, value)
    if i is None:
        raise ValueError(f"{what} {value} below the shortest delay {table[0]}")
    return i


def default_cell_inputs(variant: Variant, cells: int) -> tuple[int, ...]:
    """1-based VC inputs holding a cell, for ``cells`` cells (UNVERIFIED wiring, see module
    docstring): lower groups take the remainder; within a group of k cells the inputs used
    are 1..k-1 of the group plus its top input."""
    g = variant.groups
    if not 3 * g <= cells <= variant.inputs:
        raise ValueError(f"{variant.compatible}: {cells} cells, need {3 * g}..{variant.inputs}")
    base, extra = divmod(cells, g)
    out: list[int] = []
    for grp in range(g):
        k = base + (1 if grp < extra else 0)
        first = 5 * grp + 1
        out += [first + i for i in range(k - 1)] + [first + 4]
    return tuple(out)


def balance_mask_problem(mask: int, variant: Variant,
                         cell_inputs: Iterable[int] | None = None) -> str | None:
    """Why ``mask`` (bit n-1 = CBn = input n) may not be applied, or None when it may.

    Adjacent cells within one group of 5 must not balance together [LibreSolar], [NuttX]; bits
    beyond the variant or on shorted (unused) inputs are refused too.
    """
    if mask < 0 or mask >> variant.inputs:
        return f"mask 0x{mask:X} has bits beyond CB{variant.inputs}"
    if cell_inputs is not None:
        used = 0
        for inp in cell_inputs:
            used |= 1 << (inp - 1)
        if mask & ~used:
            bad = [i + 1 for i in range(variant.inputs) if (mask & ~used) >> i & 1]
            return f"inputs {bad} hold no cell (shorted)"
    for grp in range(variant.groups):
        bits = (mask >> (5 * grp)) & 0x1F
        if bits & (bits >> 1):
            return f"adjacent cells in group {grp + 1} (CELLBAL{grp + 1} = 0b{bits:05b})"
    return None


@dataclass(frozen=True, slots=True)
class TempModel:
    """TS decoding: thermistor on the internal pull-up, or the die sensor (TEMP_SEL = 0).
    Counts -> degC only; the model encodes on its own."""

    lsb_v: float = TS_LSB_V  # [E2E-1012375]
    pullup_ohm: float = TS_PULLUP_OHM  # [E2E-1012375]
    vref_v: float = TS_VREF_V  # [E2E-1012375]
    r25_ohm: float = NTC_R25_OHM  # UNVERIFIED: the board's NTC
    beta_k: float = NTC_BETA_K  # UNVERIFIED: the board's NTC
    t25_c: float = NTC_T25_C
    die_v25_v: float = DIE_V25_V  # UNVERIFIED
    die_slope_v_per_c: float = DIE_SLOPE_V_PER_C  # UNVERIFIED

    @staticmethod
    def from_params(p: Bq769x0.Params) -> TempModel:
        """The params' figures; each one not given is the module's (read now, so a test
        that flips a module constant reaches the driver)."""
        def pick(value: float | None, default: float) -> float:
            return default if value is None else value

        return TempModel(
            lsb_v=pick(p.ts_lsb_v, TS_LSB_V),
            pullup_ohm=pick(p.ts_pullup_ohm, TS_PULLUP_OHM),
            vref_v=pick(p.ts_vref_v, TS_VREF_V),
            r25_ohm=pick(p.ntc_r25_ohm, NTC_R25_OHM),
            beta_k=pick(p.ntc_beta, NTC_BETA_K),
            t25_c=pick(p.ntc_t25_c, NTC_T25_C),
            die_v25_v=pick(p.die_v25_v, DIE_V25_V),
            die_slope_v_per_c=pick(p.die_slope_v_per_c, DIE_SLOPE_V_PER_C),
        )

    def ntc_c(self, adc: int) -> float:
        """R_TS = R_pu x V / (Vref - V) [E2E-1012375], then the beta equation."""
        v = (adc & TS_MASK) * self.lsb_v
        if v <= 0.0 or v >= self.vref_v:
            return math.nan  # shorted or open thermistor
        r = self.pullup_ohm * v / (self.vref_v - v)
        inv_t = 1.0 / (self.t25_c + 273.15) + math.log(r / self.r25_ohm) / self.beta_k
        return 1.0 / inv_t - 273.15

    def die_c(self, adc: int) -> float:
        v = (adc & TS_MASK) * self.lsb_v
        return 25.0 - (v - self.die_v25_v) / self.die_slope_v_per_c

    def ntc_step_c(self, lo_c: float = -40.0, hi_c: float = 85.0) -> float:
        """Largest temperature step between adjacent TS codes whose temperature lies in
        [lo_c, hi_c] (for ``resolution``); decodes only."""
        worst = 0.0
        prev = self.ntc_c(1)
        for code in range(2, TS_MASK):
            t = self.ntc_c(code)
            if not math.isnan(t) and not math.isnan(prev) and (
                    lo_c <= t <= hi_c or lo_c <= prev <= hi_c):
                worst = max(worst, abs(t - prev))
            prev = t
        return worst


def registers(variant: Variant) -> tuple[Reg, ...]:
    """The variant's register map [BQ-DS §8.5], [LibreSolar]; multi-byte values are HI byte
    first."""
    return (
        Reg("SYS_STAT", SYS_STAT, volatile=True),
        *(Reg(f"CELLBAL{i + 1}", CELLBAL1 + i) for i in range(variant.groups)),
        Reg("SYS_CTRL1", SYS_CTRL1, volatile=True),  # LOAD_PRESENT is set by the chip
        Reg("SYS_CTRL2", SYS_CTRL2, volatile=True),  # protection clears CHG_ON/DSG_ON
        Reg("PROTECT1", PROTECT1),
        Reg("PROTECT2", PROTECT2),
        Reg("PROTECT3", PROTECT3),
        Reg("OV_TRIP", OV_TRIP),
        Reg("UV_TRIP", UV_TRIP),
        Reg("CC_CFG", CC_CFG),
        *(Reg(f"VC{i + 1}", VC1_HI + 2 * i, width=2, access="r", volatile=True)
          for i in range(variant.inputs)),
        Reg("BAT", BAT_HI, width=2, access="r", volatile=True),
        *(Reg(f"TS{i + 1}", TS1_HI + 2 * i, width=2, access="r", volatile=True)
          for i in range(variant.ts)),
        Reg("CC", CC_HI, width=2, access="r", volatile=True, signed=True),
        Reg("ADCGAIN1", ADCGAIN1, access="r"),
        Reg("ADCOFFSET", ADCOFFSET, access="r", signed=True),
        Reg("ADCGAIN2", ADCGAIN2, access="r"),
    )


_CELL_Q = re.compile(r"cell(\d+)_v")
_TS_Q = re.compile(r"ts(\d+)_c")


@dataclass(frozen=True, slots=True)
class Bq769x0Sample(Sample):
    """One 250 ms conversion. ``cell_v`` holds only the cells in use (index 0 = cell 1,
    the bottom cell), ``current_a`` is + = discharge and None until the first CC reading,
    ``temps_c`` one value per TS input (thermistor or die). ``quantity_value`` reads single
    entries by the device model's names, ``cellN_v`` / ``tsN_c`` (1-based)."""

    cell_v: tuple[float, ...]
    pack_v: float
    current_a: float | None
    temps_c: tuple[float, ...]
    sys_stat: int
    faults: frozenset[str]
    chg_on: bool
    dsg_on: bool
    #: end of the 250 ms cycle whose readings this sample holds, on the clock the driver is
    #: polled with (ns); exact from the ALERT edge, else the middle of the driver's bracket;
    #: None when no conversion has been collected yet
    conversion_t_ns: int | None = None
    #: the true cycle end lies within +-this of ``conversion_t_ns`` (0 from an ALERT edge)
    conversion_tol_ns: int | None = None
    #: False for a fault-only sample between conversions: its readings are those of the
    #: sample before (same ``conversion_t_ns``), not read again
    new_conversion: bool = True
    #: per cell in use: its conversion slot 0..4 ((VC input - 1) mod 5)
    cell_slots: tuple[int, ...] = ()
    #: per cell in use: its group of 5 was being balanced when its slot began (12.5 ms
    #: window, noisier), as far as the driver knows its own CELLBAL writes
    cell_balancing: tuple[bool, ...] = ()
    #: per cell in use: (start, end) ns of the window its reading is the mean over, from
    #: ``conversion_t_ns`` (None with it)
    cell_windows_ns: tuple[tuple[int, int], ...] | None = None

    def quantity_value(self, quantity: str) -> Any:
        for pattern, values in ((_CELL_Q, self.cell_v), (_TS_Q, self.temps_c)):
            m = pattern.fullmatch(quantity)
            if m:
                n = int(m.group(1))
                if not 1 <= n <= len(values):
                    raise KeyError(f"{quantity}: this sample has {len(values)}")
                return values[n - 1]
        return getattr(self, quantity)


@dataclass
class CrcErrorCount:
    """Bad CRC frames seen by a retrying transport: every failed attempt, retried or not."""

    frames: int = 0


class _CrcRetryTransport:
    """Retries reads whose CRC failed, counting each bad frame in ``count``."""

    def __init__(self, inner: RegisterTransport, retries: int, count: CrcErrorCount) -> None:
        self.inner = inner
        self.retries = retries
        self.count = count

    def read(self, addr: int, length: int) -> bytes:
        for attempt in range(self.retries + 1):
            try:
                return self.inner.read(addr, length)
            except CrcError:
                self.count.frames += 1
                if attempt == self.retries:
                    raise
        raise AssertionError("unreachable")

    def write(self, addr: int, data: bytes) -> None:
        self.inner.write(addr, data)


class Bq769x0(Driver):
    """The family driver; a chip's subclass (``Bq76920``/``Bq76930``/``Bq76940``) names the
    variant by its ``compatible`` string, the one way to choose it."""

    compatible: ClassVar[tuple[str, ...]] = ()
    default_rate_hz: ClassVar[float] = 4.0  # one conversion per 250 ms [NuttX]

    class Params(DriverParams):
        """Board-file params. Checked against the variant of the driver class that
        validates them (the cell count, the VC inputs), and the protection settings
        against the chip's tables, so a bad one is refused at load time."""

        #: cells on this monitor (default: every VC input of the variant)
        cells: int | None = Field(None, ge=3, le=15)
        #: 1-based VC inputs holding a cell (default: ``default_cell_inputs``)
        cell_inputs: tuple[int, ...] | None = None
        #: the part is a CRC part (a factory option that cannot be turned off)
        crc: bool = True
        #: re-reads of a frame whose CRC failed
        crc_retries: int = Field(3, ge=0)
        #: current sense resistor (ohm)
        rsense_ohm: float = Field(0.001, gt=0)
        #: sign of the coulomb counter: -1 makes discharge current positive
        cc_sign: Literal[-1, 1] = -1
        #: cell overvoltage trip (V) and its delay (s, one of ``OV_DELAY_S``)
        ov_v: float = Field(3.65, gt=0)
        ov_delay_s: float = 2
        #: cell undervoltage trip (V) and its delay (s, one of ``UV_DELAY_S``)
        uv_v: float = Field(2.5, gt=0)
        uv_delay_s: float = 4
        #: overcurrent in discharge (A) and its delay (ms, ``OCD_DELAY_MS``)
        ocd_a: float = Field(40.0, gt=0)
        ocd_delay_ms: float = 320
        #: short circuit in discharge (A) and its delay (us, ``SCD_DELAY_US``)
        scd_a: float = Field(100.0, gt=0)
        scd_delay_us: float = 200
        #: the PROTECT1 RSNS bit (None: the one whose thresholds fit best)
        rsns: Literal[0, 1] | None = None
        #: SYS_CTRL2 DELAY_DIS (the chip's protection delays disabled)
        delay_dis: bool = False
        #: what the TS inputs measure: an external thermistor or the die
        temp_source: Literal["external", "die"] = "external"
        #: thermistor and die figures of ``TempModel`` (None: the module's)
        ts_lsb_v: float | None = Field(None, gt=0)
        ts_pullup_ohm: float | None = Field(None, gt=0)
        ts_vref_v: float | None = Field(None, gt=0)
        ntc_r25_ohm: float | None = Field(None, gt=0)
        ntc_beta: float | None = Field(None, gt=0)
        ntc_t25_c: float | None = None
        die_v25_v: float | None = None
        die_slope_v_per_c: float | None = None
        #: the "#Cells" of V_BAT = 4 x GAIN x ADC + #Cells x OFFSET (UNVERIFIED; default
        #: ``cells``)
        bat_offset_cells: int | None = Field(None, ge=0)
        #: close CHG and DSG at start
        fets_on_start: bool = False
        #: 250 ms cycles without CC_READY that mark the chip's scheduler stopped (stuck)
        cc_timeout_polls: int = Field(8, ge=1)
        #: identical cell frames in a row that mark the output stuck (0 = off: a resting
        #: pack legitimately repeats)
        stuck_frames: int = Field(0, ge=0)
        #: how far (ns) the chip's 250 ms cycle may move per cycle against the host's clock,
        #: when the conversion time is carried on from the previous cycle (UNVERIFIED: the
        #: datasheet's oscillator tolerance was not retrieved; 0.2 % of a cycle)
        cycle_drift_ns: int = Field(500_000, ge=0, le=ADC_PERIOD_NS // 4)

        @model_validator(mode="after")
        def _fits_chip(self, info: ValidationInfo) -> Bq769x0.Params:
            driver = (info.context or {}).get("driver")
            if driver is not None and driver.compatible:
                v = variant_for(driver.compatible[0])
                if self.cells is not None and self.cells > v.inputs:
                    raise ValueError(f"cells {self.cells}: a {v.compatible} has {v.inputs} "
                                     "inputs")
                self.cell_inputs_for(v)
            choose_current_protection(self.scd_a * self.rsense_ohm * 1e3,
                                      self.ocd_a * self.rsense_ohm * 1e3, self.rsns)
            _delay_index(SCD_DELAY_US, self.scd_delay_us, "scd_delay_us")
            _delay_index(OCD_DELAY_MS, self.ocd_delay_ms, "ocd_delay_ms")
            _delay_index(OV_DELAY_S, self.ov_delay_s, "ov_delay_s")
            _delay_index(UV_DELAY_S, self.uv_delay_s, "uv_delay_s")
            return self

        def cell_inputs_for(self, v: Variant) -> tuple[int, ...]:
            """The VC inputs holding a cell, sorted; ValueError when they do not fit ``v``."""
            cells = v.inputs if self.cells is None else self.cells
            inputs = (self.cell_inputs if self.cell_inputs is not None
                      else default_cell_inputs(v, cells))
            if (len(inputs) != cells or len(set(inputs)) != cells
                    or not all(1 <= i <= v.inputs for i in inputs)):
                raise ValueError(f"cell_inputs {inputs} must be {cells} distinct inputs in "
                                 f"1..{v.inputs}")
            return tuple(sorted(inputs))

    def __init__(self, name: str, handle: Any,
                 params: Bq769x0.Params | dict[str, Any] | None = None) -> None:
        if not self.compatible:
            raise DriverError(f"{name}: the BQ769x0 family class has no variant; use "
                              "Bq76920, Bq76930 or Bq76940")
        super().__init__(name, handle, params)
        p: Bq769x0.Params = self.p
        self.variant = variant_for(self.compatible[0])
        v = self.variant
        self.cells = v.inputs if p.cells is None else p.cells
        self.cell_inputs = p.cell_inputs_for(v)
        self.crc = p.crc
        self.crc_retries = p.crc_retries
        self.rsense_ohm = p.rsense_ohm
        self.cc_sign = p.cc_sign
        self.bat_offset_cells = self.cells if p.bat_offset_cells is None else p.bat_offset_cells
        self.temp_source = p.temp_source
        self.temp_model = TempModel.from_params(p)
        self._ntc_step: float | None = None
        self.cc_timeout_polls = p.cc_timeout_polls
        self.stuck_frames = p.stuck_frames
        # protection from params; OV/UV are encoded once the chip's gain is known
        self.ov_v = p.ov_v
        self.uv_v = p.uv_v
        self.delay_dis = p.delay_dis
        # the params' validator has checked that these fit the chip's tables
        self.rsns, self._scd_i, self._ocd_i = choose_current_protection(
            p.scd_a * self.rsense_ohm * 1e3, p.ocd_a * self.rsense_ohm * 1e3, p.rsns)
        self._scd_delay_i = _delay_index(SCD_DELAY_US, p.scd_delay_us, "scd_delay_us")
        self._ocd_delay_i = _delay_index(OCD_DELAY_MS, p.ocd_delay_ms, "ocd_delay_ms")
        self._ov_delay_i = _delay_index(OV_DELAY_S, p.ov_delay_s, "ov_delay_s")
        self._uv_delay_i = _delay_index(UV_DELAY_S, p.uv_delay_s, "uv_delay_s")
        framing = PerByteCrc8Framing() if self.crc else None
        self.crc_count = CrcErrorCount()
        self.regmap = RegisterMap(
            _CrcRetryTransport(register_transport(handle, framing=framing), self.crc_retries,
                               self.crc_count),
            registers(v), byte_order="big", name=name)
        self.gain_uv: int | None = None
        self.offset_mv: int | None = None
        self.balance_mask = 0
        on = p.fets_on_start
        self._fet_cmd = (on, on)
        self._current_a: float | None = None
        self._cc_missing = 0
        self._last_frame: bytes | None = None
        self._same_frames = 0
        self.fault_counts: dict[str, int] = {k: 0 for k in FAULT_BITS}
        self.xready_events = 0
        self.config_mismatches: list[tuple[str, int, int]] = []
        self.cycle_drift_ns = p.cycle_drift_ns
        #: per cell in use: conversion slot and group of 5 (from ``cell_inputs``)
        self.cell_slots = tuple((i - 1) % ADC_SLOTS for i in self.cell_inputs)
        self.cell_groups = tuple((i - 1) // CELLS_PER_GROUP for i in self.cell_inputs)
        #: new conversions collected, and those lost between two steps (counted by time)
        self.conversions = 0
        self.missed_conversions = 0
        #: the chip's ALERT pin as a GPIO line with timestamped edges, when the board wires it
        self.alert_line: Any = None
        self._now_ns: int | None = None  # the time of the step in progress (or the last)
        self._balance_log: deque[tuple[int, int]] = deque(maxlen=16)
        self._reset_timing()
        line = getattr(handle, "alert_line", None)
        if line is not None:
            self.attach_alert(line)

    # derived register values -----------------------------------------------------------------
    @property
    def scd_threshold_a(self) -> float:
        return SCD_MV[self.rsns][self._scd_i] * 1e-3 / self.rsense_ohm

    @property
    def ocd_threshold_a(self) -> float:
        return OCD_MV[self.rsns][self._ocd_i] * 1e-3 / self.rsense_ohm

    def _expected_config(self) -> dict[str, int]:
        assert self.gain_uv is not None and self.offset_mv is not None
        try:
            ov = ov_trip_code(self.ov_v, self.gain_uv, self.offset_mv)
            uv = uv_trip_code(self.uv_v, self.gain_uv, self.offset_mv)
        except ValueError as exc:
            raise DriverError(f"{self.name}: {exc}") from None
        return {
            "PROTECT1": (self.rsns << 7) | (self._scd_delay_i << 3) | self._scd_i,
            "PROTECT2": (self._ocd_delay_i << 4) | self._ocd_i,
            "PROTECT3": (self._uv_delay_i << 6) | (self._ov_delay_i << 4),
            "OV_TRIP": ov,
            "UV_TRIP": uv,
            "CC_CFG": CC_CFG_VALUE,
            "SYS_CTRL1": ADC_EN | (TEMP_SEL if self.temp_source == "external" else 0),
            "SYS_CTRL2": self._sys_ctrl2(),
        }

    def _sys_ctrl2(self) -> int:
        chg, dsg = self._fet_cmd
        return ((DELAY_DIS if self.delay_dis else 0) | CC_EN
                | (CHG_ON if chg else 0) | (DSG_ON if dsg else 0))

    @property
    def ov_trip_actual_v(self) -> float:
        """The OV threshold the chip really uses after encoding (V)."""
        assert self.gain_uv is not None and self.offset_mv is not None
        return ov_trip_v(ov_trip_code(self.ov_v, self.gain_uv, self.offset_mv),
                         self.gain_uv, self.offset_mv)

    @property
    def uv_trip_actual_v(self) -> float:
        assert self.gain_uv is not None and self.offset_mv is not None
        return uv_trip_v(uv_trip_code(self.uv_v, self.gain_uv, self.offset_mv),
                         self.gain_uv, self.offset_mv)

    # identity and setup ------------------------------------------------------------------------
    def _probe(self) -> None:
        self.regmap.invalidate()
        self.regmap.write("CC_CFG", CC_CFG_VALUE)
        got = self.regmap.read("CC_CFG")
        if got & CONFIG_MASKS["CC_CFG"] != CC_CFG_VALUE:
            raise WrongDeviceError(self.name, "CC_CFG", CC_CFG_VALUE, got)
        g1, off = self.regmap.read_block("ADCGAIN1", 2)
        g2 = self.regmap.read("ADCGAIN2")
        if g1 == off == g2 and g1 in (0x00, 0xFF):
            raise DriverError(f"{self.name}: ADC trim registers all 0x{g1:02X} (not a trimmed "
                              "BQ769x0)")
        self.gain_uv = gain_uv_from_regs(g1, g2)
        self.offset_mv = offset_mv_from_reg(off)

    def _configure(self) -> None:
        want = self._expected_config()
        for reg in ("CC_CFG", "PROTECT1", "PROTECT2", "PROTECT3", "OV_TRIP", "UV_TRIP",
                    "SYS_CTRL1", "SYS_CTRL2"):
            self.regmap.write(reg, want[reg])
        self._write_balance(self.balance_mask)
        self._cc_missing = 0
        self._same_frames = 0
        self.health.stuck = False
        # a (re)configured chip may have restarted its cycle (a reset moves its phase)
        self._reset_timing()

    def _reset_timing(self) -> None:
        """Forget what is known of the chip's cycle and of ALERT's state."""
        #: the latest time SYS_STAT was seen or made clear (the next conversion is later)
        self._clear_ns: int | None = None
        #: the bracket (lo, hi] of the last collected conversion's true time
        self._conv_lo: int | None = None
        self._conv_hi: int | None = None
        #: ALERT is known to have been low since ``_clear_ns`` began (its next rising edge
        #: is the next SYS_STAT bit)
        self._alert_low = False
        self._cc_wait_from: int | None = None
        self._overdue_from: int | None = None
        if self.alert_line is not None:
            self.alert_line.read_edge_events()  # edges from before now own no conversion

    def _config_ok(self) -> bool:
        want = self._expected_config()
        raw = self.regmap.read_block("SYS_CTRL1", 8)  # SYS_CTRL1 .. CC_CFG, one burst
        got = dict(zip(("SYS_CTRL1", "SYS_CTRL2", "PROTECT1", "PROTECT2", "PROTECT3",
                        "OV_TRIP", "UV_TRIP", "CC_CFG"), raw, strict=True))
        self.config_mismatches = [(k, want[k], got[k]) for k, mask in CONFIG_MASKS.items()
                                  if (got[k] ^ want[k]) & mask]
        return not self.config_mismatches

    # application controls ----------------------------------------------------------------------
    def set_fets(self, chg: bool, dsg: bool) -> tuple[bool, bool]:
        """Command CHG_ON/DSG_ON; returns the state read back (the chip may refuse while a
        protection fault is latched). Bus errors raise typed ``HalError``s."""
        self._fet_cmd = (bool(chg), bool(dsg))
        self.regmap.write("SYS_CTRL2", self._sys_ctrl2())
        back = self.regmap.read("SYS_CTRL2")
        return bool(back & CHG_ON), bool(back & DSG_ON)

    def set_balance_mask(self, mask: int) -> None:
        """Balance the inputs whose bits are set (bit n-1 = CBn). A mask that breaks the
        no-adjacent-cells-in-a-group rule, or names a shorted input, raises ValueError before
        the bus is touched."""
        problem = balance_mask_problem(mask, self.variant, self.cell_inputs)
        if problem is not None:
            raise ValueError(f"{self.name}: {problem}")
        self._write_balance(mask)
        self.balance_mask = mask

    def set_balancing(self, cells: Iterable[int]) -> None:
        """Balance the given cells (0-based indices over the cells in use)."""
        mask = 0
        for c in cells:
            if not 0 <= c < self.cells:
                raise ValueError(f"{self.name}: cell index {c} outside 0..{self.cells - 1}")
            mask |= 1 << (self.cell_inputs[c] - 1)
        self.set_balance_mask(mask)

    def _write_balance(self, mask: int) -> None:
        for grp in range(self.variant.groups):
            self.regmap.write(f"CELLBAL{grp + 1}", (mask >> (5 * grp)) & 0x1F)
        self._log_balance(mask)

    def _log_balance(self, mask: int) -> None:
        """The CELLBAL state from the present step on (the driver reads no clock: the step's
        time stands for a write between steps)."""
        t = self._now_ns if self._now_ns is not None else 0
        log = self._balance_log
        if log and log[-1][0] >= t:
            log[-1] = (log[-1][0], mask)  # a later write in the same step replaces it
        else:
            log.append((t, mask))

    def _balance_at(self, t_ns: int) -> int:
        """The CELLBAL mask this driver had written by ``t_ns``."""
        mask = 0
        for t, m in self._balance_log:
            if t > t_ns:
                break
            mask = m
        return mask

    def enter_ship_mode(self) -> None:
        """SHIP mode: SHUT_A/SHUT_B written 00 -> 01 -> 10 [LibreSolar], [NuttX]. The chip stops
        answering until a boot pulse on TS1 wakes it; the device is then reported missing
        (not failing) and ``check_config``/``probe`` bring it back."""
        base = self._expected_config()["SYS_CTRL1"]
        for shut in (0b00, SHUT_B, SHUT_A):
            self.regmap.write("SYS_CTRL1", base | shut)
        self.health.present = False
        self._restart_cycle()

    @property
    def crc_errors(self) -> int:
        """Bad CRC frames so far (every failed attempt, retried or not)."""
        return self.crc_count.frames

    def on_alert(self, t_ns: int) -> None:
        """The ALERT GPIO rose: collect (and read SYS_STAT) on the next poll."""
        ready = self.ready_ns
        if ready is not None and t_ns < ready:
            self._collect_at(t_ns)

    def attach_alert(self, line: Any) -> None:
        """Take the chip's ALERT pin: a GPIO line (``hal.gpio.GpioLine``) whose rising edges
        carry the time CC_READY rose, i.e. the conversion's end."""
        self.alert_line = line
        line.read_edge_events()
        self._alert_low = False

    # measure / collect ---------------------------------------------------------------------
    # The chip's scheduler converts every ADC_PERIOD_NS on its own; CC_READY says a new one is
    # there. After each the next bus access waits for the earliest time the next can be.
    def _step(self, t_ns: int) -> Bq769x0Sample | None:
        self._now_ns = t_ns
        return super()._step(t_ns)

    def recheck_due(self, t_ns: int) -> bool:
        """Also due, once, when CC_READY is overdue (a cycle and the drift after the latest
        time the last conversion can have been): a chip that reset silently has lost CC_EN
        and gives no more samples, so its config is checked now rather than at the next
        periodic re-check (up to 1 s later)."""
        hi = self._conv_hi
        if (hi is not None and self._overdue_from != hi
                and t_ns - hi > ADC_PERIOD_NS + self.cycle_drift_ns):
            self._overdue_from = hi
            return True
        return super().recheck_due(t_ns)

    def _measure(self, t_ns: int) -> None:
        if self._cc_wait_from is None:
            self._cc_wait_from = t_ns  # CC_EN was set by the configure before this step
        return None  # read SYS_STAT at once

    def _next_ready(self, t_ns: int) -> int | None:
        lo = self._conv_lo
        if lo is None:
            return None  # the cycle is not known yet: look at every step
        return lo + ADC_PERIOD_NS - self.cycle_drift_ns

    def _rising_edges(self) -> list[int]:
        line = self.alert_line
        if line is None:
            return []
        return [e.t_ns for e in line.read_edge_events() if e.rising]

    def _bracket(self, low: int | None, high: int, edge: int | None) -> tuple[int, int]:
        """(lo, hi]: where the conversion the registers hold ended, seen set at ``high``
        after SYS_STAT was clear at ``low``; exact from a trusted ALERT ``edge``."""
        period = ADC_PERIOD_NS
        plo, phi = self._conv_lo, self._conv_hi
        if edge is not None:
            if plo is not None and phi is not None:
                mid = phi - (phi - plo) // 2
                self.missed_conversions += max(0, round((edge - mid) / period) - 1)
            return edge - 1, edge
        # the latest conversion before ``high`` ended within the last cycle
        lo = high - period if low is None else max(low, high - period)
        hi = high
        if plo is None or phi is None:
            return lo, hi
        # the previous conversion carried on by whole cycles, widened by the drift
        pieces = []
        first = max(1, (lo - phi) // period)
        for k in range(first, first + 3):
            m = k * self.cycle_drift_ns
            a, b = max(lo, plo + k * period - m), min(hi, phi + k * period + m)
            if a < b:
                pieces.append((k, a, b))
        if not pieces:
            return lo, hi  # the chip's cycle moved (a reset): start over from this bracket
        if len(pieces) == 1:
            self.missed_conversions += pieces[0][0] - 1
        return min(p[1] for p in pieces), max(p[2] for p in pieces)

    def _on_error(self, t_ns: int) -> None:
        """A failed step loses nothing: the result registers hold the conversion until the
        next one, so the next poll collects again."""

    def _collect(self, t_ns: int) -> Bq769x0Sample | None:
        assert self.gain_uv is not None and self.offset_mv is not None
        stat = self.regmap.read("SYS_STAT")
        rising = self._rising_edges()
        new = bool(stat & CC_READY)
        if not new and not stat & FAULT_MASK:
            # nothing since the last step: the next conversion ends after now
            self._clear_ns = t_ns
            self._alert_low = True  # SYS_STAT is 0: ALERT is low
            self._watch_cc(t_ns)
            return None
        prev = self.latest if isinstance(self.latest, Bq769x0Sample) else None
        clear = 0
        current = self._current_a
        if new:
            raw_cc = self.regmap.read("CC")
            current = self.cc_sign * raw_cc * CC_LSB_V / self.rsense_ohm
            clear |= CC_READY
        v = self.variant
        reread = new or prev is None
        if reread:
            vc = self.regmap.read_block("VC1", 2 * v.inputs)
            bat = self.regmap.read("BAT")
            ts = self.regmap.read_block("TS1", 2 * v.ts)
        faults = frozenset(k for k, bit in FAULT_BITS.items() if stat & bit)
        clear |= stat & FAULT_MASK
        if clear:
            self.regmap.write("SYS_STAT", clear)
        if stat & DEVICE_XREADY:
            # internal fault: the chip cleared every CELLBAL bit (at the latest since the last
            # step); flag cleared above first, then balancing re-applied
            self.xready_events += 1
            since = self._clear_ns
            if since is not None and (not self._balance_log or self._balance_log[-1][0] < since):
                self._balance_log.append((since, 0))
            self._write_balance(self.balance_mask)
        ctrl2 = self.regmap.read("SYS_CTRL2")
        chg, dsg = bool(ctrl2 & CHG_ON), bool(ctrl2 & DSG_ON)
        if stat & PROTECTION_MASK:
            self._fet_cmd = (chg and self._fet_cmd[0], dsg and self._fet_cmd[1])
        # --- commit: everything was read ------------------------------------------------------
        for k in faults:
            self.fault_counts[k] += 1
        self._current_a = current
        if new:
            edge = None
            low = self._clear_ns
            if (rising and self._alert_low and not stat & ~EDGE_SHARING_BITS
                    and (low is None or rising[0] > low)):
                edge = rising[0]  # CC_READY raised ALERT: the cycle's end
            lo, hi = self._bracket(low, t_ns, edge)
            self._conv_lo, self._conv_hi = lo, hi
            self.conversions += 1
            self._watch_cc(t_ns, ready=True)
            self._watch_frames(vc + ts + bat.to_bytes(2, "big"))
        else:
            self._watch_cc(t_ns)
        self._clear_ns = t_ns
        self._alert_low = True  # every bit seen was cleared
        if not reread:
            assert prev is not None
            return Bq769x0Sample(
                t_ns=t_ns, cell_v=prev.cell_v, pack_v=prev.pack_v, current_a=current,
                temps_c=prev.temps_c, sys_stat=stat, faults=faults, chg_on=chg, dsg_on=dsg,
                conversion_t_ns=prev.conversion_t_ns, conversion_tol_ns=prev.conversion_tol_ns,
                new_conversion=False, cell_slots=prev.cell_slots,
                cell_balancing=prev.cell_balancing, cell_windows_ns=prev.cell_windows_ns)
        gain, off = self.gain_uv, self.offset_mv
        cell_v = tuple(cell_voltage_v(int.from_bytes(vc[2 * (i - 1):2 * i], "big"), gain, off)
                       for i in self.cell_inputs)
        conv = self.temp_model.ntc_c if self.temp_source == "external" else self.temp_model.die_c
        temps = tuple(conv(int.from_bytes(ts[2 * i:2 * i + 2], "big")) for i in range(v.ts))
        conv_t = tol = None
        windows = None
        if new:
            lo, hi = self._conv_lo, self._conv_hi
            assert lo is not None and hi is not None
            conv_t, tol = hi - (hi - lo) // 2, (hi - lo) // 2
        balancing, windows = self._cell_timing(conv_t)
        return Bq769x0Sample(
            t_ns=t_ns, cell_v=cell_v,
            pack_v=pack_voltage_v(bat, gain, off, self.bat_offset_cells),
            current_a=current, temps_c=temps, sys_stat=stat, faults=faults,
            chg_on=chg, dsg_on=dsg, conversion_t_ns=conv_t, conversion_tol_ns=tol,
            new_conversion=new, cell_slots=self.cell_slots, cell_balancing=balancing,
            cell_windows_ns=windows)

    def _cell_timing(self, conv_t: int | None
                     ) -> tuple[tuple[bool, ...], tuple[tuple[int, int], ...] | None]:
        """Per cell: its group balancing when its slot began, and its window (absolute)."""
        if conv_t is None:
            mask = self.balance_mask
            return tuple(bool((mask >> (5 * g)) & 0x1F) for g in self.cell_groups), None
        start = conv_t - ADC_PERIOD_NS
        bal = []
        windows = []
        for s, g in zip(self.cell_slots, self.cell_groups, strict=True):
            t0 = start + s * ADC_SLOT_NS
            reduced = bool((self._balance_at(t0) >> (5 * g)) & 0x1F)
            end = t0 + ADC_SLOT_NS
            bal.append(reduced)
            windows.append((end - ADC_SLOT_BALANCING_NS if reduced else t0, end))
        return tuple(bal), tuple(windows)

    def _watch_cc(self, t_ns: int, ready: bool = False) -> None:
        """Stuck when CC_READY has not come for ``cc_timeout_polls`` cycles."""
        if ready or self._cc_wait_from is None:
            self._cc_wait_from = t_ns
        self._cc_missing = (t_ns - self._cc_wait_from) // ADC_PERIOD_NS
        self._set_stuck()

    def _watch_frames(self, frame: bytes) -> None:
        if self.stuck_frames > 0:
            self._same_frames = self._same_frames + 1 if frame == self._last_frame else 0
        self._last_frame = frame
        self._set_stuck()

    def _set_stuck(self) -> None:
        self.health.stuck = (self._cc_missing >= self.cc_timeout_polls
                             or (self.stuck_frames > 0 and self._same_frames >= self.stuck_frames))

    def resolution(self, quantity: str) -> float:
        gain_v = (self.gain_uv or 396) * 1e-6
        if _CELL_Q.fullmatch(quantity):
            return gain_v  # 1 LSB (quantisation is +-0.5 LSB)
        if quantity == "pack_v":
            return 4 * gain_v
        if quantity == "current_a":
            return CC_LSB_V / self.rsense_ohm
        if _TS_Q.fullmatch(quantity):
            tm = self.temp_model
            if self.temp_source == "die":
                return tm.lsb_v / tm.die_slope_v_per_c
            if self._ntc_step is None:
                self._ntc_step = tm.ntc_step_c()
            return self._ntc_step
        raise KeyError(quantity)


class Bq76920(Bq769x0):
    """BQ76920: 5 cells, CELLBAL1, TS1."""

    compatible: ClassVar[tuple[str, ...]] = ("ti,bq76920",)


class Bq76930(Bq769x0):
    """BQ76930: 10 cells, CELLBAL1-2, TS1-2."""

    compatible: ClassVar[tuple[str, ...]] = ("ti,bq76930",)


class Bq76940(Bq769x0):
    """BQ76940: 15 cells, CELLBAL1-3, TS1-3."""

    compatible: ClassVar[tuple[str, ...]] = ("ti,bq76940",)
