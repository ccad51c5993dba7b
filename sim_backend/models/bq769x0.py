"""TI BQ769x0 model (BQ76920/30/40): strict register file behind the chip's CRC-8 framing,
250 ms ADC scheduler, coulomb counter, hardware protection that really opens the FETs,
cell balancing through a cell source, and the chip's fault modes.

Facts from ``chips/bq769x0.py`` (TI SLUSBK2I datasheet, the LibreSolar and NuttX bq769x0
drivers, TI E2E threads); the encoding below is this model's own transcription, written apart
from the driver's decoding so that the one checks the other. Modelling decisions (UNVERIFIED where
marked, all params):

- Wire format with CRC (param ``crc``, default True): a write is [reg, d0, crc0, d1, crc1 ..]
  with crc0 over [addr<<1, reg, d0] and later CRCs over their byte alone; a read returns
  d0 crc0 d1 crc1 .. with crc0 over [(addr<<1)|1, d0]. A read length that is odd ends on a
  data byte (the host stopped early). A write whose CRC byte is wrong is NACKed
  (``NackError``) and that byte and the rest of the write are dropped; bytes before it are
  already written (the chip handles a block write byte by byte) [E2E-1100450, inferred].
  A data byte without its CRC (odd write payload) raises ``UnexpectedAccess`` (a driver bug).
- Scheduler: one 250 ms cycle grid per chip, its boundaries at boot (or reset) + the phase
  + k x 250 ms; the phase (param ``adc_phase_ns``, default drawn from the model's seeded rng
  in [0, 250 ms)) stands for the chip's power-up instant against the host's clock, so no two
  chips of a pod convert in step. The first cycle starts at boot + phase; ADC_EN or CC_EN
  set later starts at the next cycle boundary (UNVERIFIED: one timebase for both).
- ADC [BQ-DS §8.3.1.1.2]: with ADC_EN set, each input is converted over its own window of
  every cycle: slot s = (VC input - 1) mod 5 occupies [s x 50 ms, (s + 1) x 50 ms) of the
  cycle, the groups of 5 in parallel (the slot order is UNVERIFIED). A reading is the mean of
  the input's voltage over its window (the cell source is read at each world advance and
  its value held back to the previous advance, as the coulomb counter does; the integral is
  taken against the cycle's first value, so a constant input reads back bit-exactly); all VCx,
  BAT (the sum of the cell means) and TSx (at the cycle end) update at the cycle end. An
  input whose group of 5 has a CELLBAL bit set when its slot starts is measured over 12.5
  ms at the end of its slot instead (the placement is UNVERIFIED), with noise x
  sqrt(50/12.5) (a quarter of the samples in the decimation). Reads in between return the
  previous conversion. ``adc_en_at_boot`` (True, UNVERIFIED) sets ADC_EN at power-up/reset
  as the datasheet's NORMAL-mode entry does.
- Cell noise and offsets: ``CELL_ADC_NOISE_V`` (below) per 50 ms reading; a static offset
  per input and a drift with the die temperature per input, the imperfection terms
  ``bq769x0.cell_offset_v`` and ``bq769x0.cell_offset_drift_v_per_c``
  (sim_backend/imperfections.py; 0 with ``noise_scale`` 0: the ideal chip).
- Coulomb counter: with CC_EN (or one CC_ONESHOT) the sense voltage I x ``rsense_ohm`` is
  integrated over 250 ms windows that are the ADC's cycles (UNVERIFIED: the datasheet says
  one CC reading per 250 ms, not that it shares the cell ADC's cycle); an enable mid-cycle
  starts at the next boundary. At the end of each the mean, in 8.44 uV LSBs times
  ``cc_sign`` (-1: discharge reads negative, UNVERIFIED), goes to CC_HI/LO and CC_READY is
  set, so CC_READY (and ALERT) rises at every cycle end while CC_EN is on. The current is
  taken piecewise constant between world advances.
- ALERT: high while any SYS_STAT bit is set. With param ``alert_gpio`` (the board wires the
  pin to a host GPIO) ``sim_backend.mounting.mount`` connects a ``SimGpioLine`` that this
  model drives with every change at its true time (a cycle end, a trip, the host's clear).
- Protection: OV/UV are compared on the ADC codes at each conversion against the 14-bit
  thresholds 10-OV_T-1000 / 01-UV_T-0000 and trip after OV_DELAY/UV_DELAY (0 with DELAY_DIS):
  OV sets SYS_STAT.OV and clears CHG_ON, UV sets UV and clears DSG_ON. Inputs below
  ``uv_ignore_below_v`` (0.5 V, the shorted inputs) are left out of UV (E2E-985977: the part
  "is designed not to include low voltage cells in the UV comparison"). OCD/SCD compare the
  discharge sense voltage with the PROTECT1/2 thresholds continuously (at world advances)
  while DSG_ON is set (an open DSG FET carries no discharge current) and clear DSG_ON after
  the delay. ``fet_lockout`` (True, UNVERIFIED): CHG_ON cannot be set while OV is latched,
  DSG_ON not while UV/OCD/SCD are.
- Balancing: CELLBAL bits bleed ``balance_current_a`` (0.05 A, UNVERIFIED: set by the
  board's balance resistors) from the cells on those inputs, passed to the cell source as
  an array of amps per cell in use. DEVICE_XREADY clears every CELLBAL bit and, in this model,
  holds them clear until the host clears XREADY (UNVERIFIED; forces re-apply after clearing).
  ``xready_opens_fets`` (False, UNVERIFIED).
- SHIP mode: SYS_CTRL1 SHUT_A/SHUT_B written 00 -> 01 -> 10 puts the chip to sleep (it then
  NACKs until ``wake()``, which boots it with reset values).
- Reset values: all registers 0x00 except SYS_CTRL1 (ADC_EN, see above) and the factory
  trim (UNVERIFIED: the datasheet's OV_TRIP/UV_TRIP power-up values were not retrieved).

Faults: ``nack``, ``dead``, ``corrupt_next_read`` (flips a bit of a CRC or data byte of the
next read frames), ``stuck`` (the scheduler stops: no conversions, no CC_READY),
``silent_reset``, ``device_xready``, ``crc_storm`` (p = fraction of reads corrupted).

The cells come from a ``CellSource`` (see below): ``world.parts[params["cell_source"]]``
when that param is given, else a ``FixedCells`` with the variant's cells at 3.3 V. Test
backdoors (``set_physical``): ``cellN_v`` (cell N of the cells in use), ``pack_v`` (what the
BAT pin sees; default the sum of the cells), ``current_a`` (+ = discharge), ``tsN_c``
(thermistor N, or the die temperature on that input with TEMP_SEL = 0), ``die_c``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from chips import bq769x0 as chip
from chips.bq769x0 import (
    ADC_EN,
    ADC_PERIOD_NS,
    ADCGAIN1,
    ADCGAIN2,
    ADCOFFSET,
    BAT_HI,
    CC_CFG,
    CC_EN,
    CC_HI,
    CC_ONESHOT,
    CC_READY,
    CELLBAL1,
    CHG_ON,
    DELAY_DIS,
    DEVICE_XREADY,
    DSG_ON,
    OCD,
    OCD_DELAY_MS,
    OCD_MV,
    OV,
    OV_DELAY_S,
    OV_TRIP,
    PROTECT1,
    PROTECT2,
    PROTECT3,
    SCD,
    SCD_DELAY_US,
    SCD_MV,
    SYS_CTRL1,
    SYS_CTRL2,
    SYS_STAT,
    TEMP_SEL,
    TS1_HI,
    UV,
    UV_DELAY_S,
    UV_TRIP,
    VARIANTS,
    VC1_HI,
    VC_MASK,
    Variant,
)
from hal.errors import NackError
from hal.i2c import I2cMsg
from hal.regmap import crc8
from sim_backend.buses import SimGpioLine
from sim_backend.device_model import (
    ContractSpec,
    RegDef,
    RegisterFileModel,
    UnexpectedAccess,
)
from sim_backend.world import World

#: crc8([b]) for every byte (the table ``crc8`` itself walks: poly 0x07, init 0)
_CRC8 = tuple(crc8([b]) for b in range(256))

#: The one cell-ADC noise figure (1 sigma, V) of a reading over the full 50 ms window, for
#: the model (param ``cell_noise_v`` overrides it) and the cell-fault bench (nothing else
#: imports it). The BQ769x0 datasheet (SLUSBK2I) states no noise figure. Taken: 1 LSB of the
#: 14-bit ADC (382 uV nominal, [BQ-DS §8.3.1.1.2]), reading the sibling BQ7690x datasheets'
#: definition of effective resolution, "the data exhibits 1-sigma variation with +/-1 LSB"
#: (SLUSE97, BQ76905), as the 14-bit code being this part's effective resolution:
#: UNVERIFIED (an inference, not a stated figure).
CELL_ADC_NOISE_V = chip.VC_LSB_NOMINAL_V
#: noise factor of a reading over the reduced (balancing) window: sqrt(50 ms / 12.5 ms)
_REDUCED_NOISE = math.sqrt(chip.ADC_SLOT_NS / chip.ADC_SLOT_BALANCING_NS)
#: die temperature at which the per-input offset drift is 0 (the trim temperature is not
#: stated: UNVERIFIED)
_DRIFT_REF_C = 25.0


@runtime_checkable
class CellSource(Protocol):
    """What the BQ769x0 model needs from the pack (the integrator adapts the pack model).

    - ``cell_voltages_v()``: terminal voltage of each cell on this chip, bottom cell first,
      one entry per cell in use (V).
    - ``current_a()``: pack current through the sense resistor, + = discharge (A).
    - ``temperatures_c()``: one temperature per TS input of the chip (degC).
    - ``set_balance_current(amps)``: bleed current per cell in use (A, 0 = off), called when
      the CELLBAL bits change (including their auto-clear).
    """

    def cell_voltages_v(self) -> np.ndarray: ...

    def current_a(self) -> float: ...

    def temperatures_c(self) -> np.ndarray: ...

    def set_balance_current(self, mask_or_amps: np.ndarray) -> None: ...


class FixedCells:
    """Constant cells, settable: the default source and the one tests use."""

    def __init__(self, n_cells: int, cell_v: float | Sequence[float] = 3.3,
                 current_a: float = 0.0, temps_c: float | Sequence[float] = 25.0,
                 n_temps: int = 3) -> None:
        self.v = np.broadcast_to(np.asarray(cell_v, dtype=float), (n_cells,)).copy()
        self.i = float(current_a)
        self.t = np.broadcast_to(np.asarray(temps_c, dtype=float), (n_temps,)).copy()
        self.balance_a = np.zeros(n_cells)

    def cell_voltages_v(self) -> np.ndarray:
        return self.v.copy()

    def current_a(self) -> float:
        return self.i

    def temperatures_c(self) -> np.ndarray:
        return self.t.copy()

    def set_balance_current(self, mask_or_amps: np.ndarray) -> None:
        self.balance_a = np.asarray(mask_or_amps, dtype=float).copy()

    # setters for tests
    def set_cell_v(self, index: int, volts: float) -> None:
        self.v[index] = volts

    def set_all_v(self, volts: float) -> None:
        self.v[:] = volts

    def set_current(self, amps: float) -> None:
        self.i = float(amps)

    def set_temperature(self, index: int, temp_c: float) -> None:
        self.t[index] = temp_c


def _gain_code(gain_uv: int) -> int:
    lo = chip.GAIN_BASE_UV
    if not lo <= gain_uv <= lo + chip.GAIN_CODE_MAX:
        raise ValueError(f"gain {gain_uv} uV/LSB outside {lo}..{lo + chip.GAIN_CODE_MAX}")
    return gain_uv - lo


def _trim_gain_uv(adcgain1: int, adcgain2: int) -> int:
    """The gain the trim bytes stand for: 365 uV + code, code[4:3] in ADCGAIN1[3:2] and
    code[2:0] in ADCGAIN2[7:5] [TI E2E 838739]."""
    high = (adcgain1 >> chip.ADCGAIN1_SHIFT) & chip.ADCGAIN1_MASK
    low = (adcgain2 >> chip.ADCGAIN2_SHIFT) & chip.ADCGAIN2_MASK
    return chip.GAIN_BASE_UV + (high * 8 + low)


def _trim_offset_mv(adcoffset: int) -> int:
    """ADCOFFSET is two's complement, 1 mV per LSB."""
    b = adcoffset & 0xFF
    return (b if b < 0x80 else b - 0x100) * chip.ADCOFFSET_LSB_MV


def _lookup_variant(key: str) -> Variant:
    k = key.lower()
    return VARIANTS[k if k.startswith("ti,") else "ti," + k]


def wiring_for(variant: Variant, cells: int) -> tuple[int, ...]:
    """Default VC inputs of ``cells`` cells (UNVERIFIED wiring, param ``cell_inputs``): the
    cells are dealt to the groups of 5 from the bottom, so lower groups hold the remainder;
    a group always uses its top input, the inputs just below it are the shorted ones
    [E2E-985977, E2E-975509]."""
    groups = variant.inputs // chip.CELLS_PER_GROUP
    if not chip.MIN_CELLS_PER_GROUP * groups <= cells <= variant.inputs:
        raise ValueError(f"{variant.compatible}: {cells} cells on {variant.inputs} inputs")
    per_group = [0] * groups
    for k in range(cells):
        per_group[k % groups] += 1
    used: list[int] = []
    for g, n in enumerate(per_group):
        top = chip.CELLS_PER_GROUP * (g + 1)
        used += list(range(top - chip.CELLS_PER_GROUP + 1, top - chip.CELLS_PER_GROUP + n))
        used.append(top)
    return tuple(used)


class TsEncoder:
    """What the chip's TS ADC reads for a temperature: a beta-model NTC on the internal 10 k
    pull-up to 3.3 V at 382 uV/LSB [E2E-1012375], or the die sensor with TEMP_SEL = 0.
    NTC and die numbers are UNVERIFIED params (``ntc_beta``, ``ntc_r25_ohm``, ``ntc_t25_c``,
    ``die_v25_v``, ``die_slope_v_per_c``, ``ts_lsb_v``, ``ts_pullup_ohm``, ``ts_vref_v``)."""

    def __init__(self, p: dict) -> None:
        self.lsb_v = float(p.get("ts_lsb_v", chip.TS_LSB_V))
        self.pullup_ohm = float(p.get("ts_pullup_ohm", chip.TS_PULLUP_OHM))
        self.vref_v = float(p.get("ts_vref_v", chip.TS_VREF_V))
        self.r25_ohm = float(p.get("ntc_r25_ohm", chip.NTC_R25_OHM))
        self.beta_k = float(p.get("ntc_beta", chip.NTC_BETA_K))
        self.t25_c = float(p.get("ntc_t25_c", chip.NTC_T25_C))
        self.die_v25_v = float(p.get("die_v25_v", chip.DIE_V25_V))
        self.die_slope_v_per_c = float(p.get("die_slope_v_per_c", chip.DIE_SLOPE_V_PER_C))

    def _counts(self, volts: float) -> int:
        return max(0, min(chip.TS_MASK, round(volts / self.lsb_v)))

    def ntc_counts(self, temp_c: float) -> int:
        """R(T) = R25 exp(B (1/T - 1/T25)); the pin sits on the divider R / (R_pu + R)."""
        r = self.r25_ohm * math.exp(self.beta_k * (1.0 / (temp_c + 273.15)
                                                   - 1.0 / (self.t25_c + 273.15)))
        return self._counts(self.vref_v * r / (self.pullup_ohm + r))

    def die_counts(self, temp_c: float) -> int:
        return self._counts(self.die_v25_v - (temp_c - 25.0) * self.die_slope_v_per_c)


def _model_regs(v: Variant, trim: tuple[int, int, int], sys_ctrl1_reset: int
                ) -> tuple[RegDef, ...]:
    g1, off, g2 = trim
    return (
        RegDef(SYS_STAT, writable=True, write_mask=0x00),  # write-1-to-clear in on_write
        *(RegDef(CELLBAL1 + i, writable=True, write_mask=chip.CELLBAL_MASK)
          for i in range(v.groups)),
        RegDef(SYS_CTRL1, reset=sys_ctrl1_reset, writable=True,
               write_mask=chip.SYS_CTRL1_WRITE_MASK),
        RegDef(SYS_CTRL2, writable=True, write_mask=chip.SYS_CTRL2_WRITE_MASK),
        RegDef(PROTECT1, writable=True, write_mask=chip.PROTECT1_MASK),
        RegDef(PROTECT2, writable=True, write_mask=chip.PROTECT2_MASK),
        RegDef(PROTECT3, writable=True, write_mask=chip.PROTECT3_MASK),
        RegDef(OV_TRIP, writable=True),
        RegDef(UV_TRIP, writable=True),
        RegDef(CC_CFG, writable=True, write_mask=chip.CC_CFG_MASK),
        *(RegDef(VC1_HI + i) for i in range(2 * v.inputs)),
        RegDef(BAT_HI), RegDef(BAT_HI + 1),
        *(RegDef(TS1_HI + i) for i in range(2 * v.ts)),
        RegDef(CC_HI), RegDef(CC_HI + 1),
        RegDef(ADCGAIN1, reset=g1), RegDef(ADCOFFSET, reset=off), RegDef(ADCGAIN2, reset=g2),
    )


class Bq769x0Model(RegisterFileModel):
    """The family model; ``Bq76920Model``/``Bq76930Model``/``Bq76940Model`` fix the variant.

    Params: ``variant`` (base class only), ``cells``, ``cell_inputs``, ``cell_source``,
    ``crc`` (True), ``gain_uv`` (380) / ``offset_mv`` (-20) or raw ``adcgain1``,
    ``adcoffset``, ``adcgain2``; ``rsense_ohm`` (0.001), ``cc_sign`` (-1),
    ``bat_offset_cells`` (cells), ``adc_phase_ns`` (None: drawn), noise ``cell_noise_v``
    (``CELL_ADC_NOISE_V``), ``cc_noise_counts`` (1), ``ts_noise_counts`` (1), residual trim
    bias ``gain_error_uv`` / ``offset_error_mv`` (0; both scaled by ``noise_scale``), the
    per-input offset terms' sigmas ``cell_offset_v`` / ``cell_offset_drift_v_per_c`` (None:
    the imperfection table's), ``balance_current_a`` (0.05), ``uv_ignore_below_v`` (0.5),
    ``adc_en_at_boot``, ``fet_lockout``, ``xready_opens_fets``, ``alert_gpio`` (False), TS
    params of ``TsEncoder``, ``cc_lsb_v``, ``die_source`` (world.env field,
    "power_board_temp_c").

    Truth for tests: ``adc_phase_ns``, ``cycle_origin_ns`` (the first cycle start after the
    last boot), ``last_conversion_ns`` and ``conversion_times`` (cycle ends that converted),
    ``last_means_v`` (the window means of the cells in use), ``last_windows_ns`` (each cell's
    window, absolute) and ``last_reduced`` (per input: measured over 12.5 ms).
    """

    VARIANT: ClassVar[str] = ""

    def __init__(self, world: World, name: str, params: dict | None = None) -> None:
        p = dict(params or {})
        self.variant = _lookup_variant(str(p.get("variant", self.VARIANT or "ti,bq76940")))
        v = self.variant
        gain_uv = int(p.get("gain_uv", 380))
        offset_mv = int(p.get("offset_mv", -20))
        code = _gain_code(gain_uv)
        # reserved trim bits are not zero on real parts (E2E-838739: ADCGAIN1 0b00000101)
        g1 = int(p.get("adcgain1", 0x01 | ((code >> 3) << 2)))
        g2 = int(p.get("adcgain2", ((code & 0x07) << 5) | 0x02))
        off = int(p.get("adcoffset", offset_mv & 0xFF))
        self.trim = (g1 & 0xFF, off & 0xFF, g2 & 0xFF)
        self.adc_en_at_boot = bool(p.get("adc_en_at_boot", True))
        self.REGS = _model_regs(v, self.trim, ADC_EN if self.adc_en_at_boot else 0x00)
        self.gain_uv = _trim_gain_uv(g1, g2)
        self.offset_mv = _trim_offset_mv(off)
        self.cells = int(p.get("cells", v.inputs))
        inputs = p.get("cell_inputs")
        self.cell_inputs = tuple(sorted(int(i) for i in inputs)) if inputs is not None \
            else wiring_for(v, self.cells)
        if len(self.cell_inputs) != self.cells:
            raise ValueError(f"{name}: cell_inputs {self.cell_inputs} != {self.cells} cells")
        self._fixed = FixedCells(self.cells, 3.3, n_temps=v.ts)
        self._cells_shape = (self.cells,)
        self._state_ready = False
        self._alert_line: SimGpioLine | None = None
        super().__init__(world, name, p)
        q = self.params
        # the phase first: the model's stream is seeded per name, so the same seed gives the
        # same phase whatever the params
        phase = q.get("adc_phase_ns")
        self.adc_phase_ns = (int(self.rng.integers(0, ADC_PERIOD_NS)) if phase is None
                             else int(phase) % ADC_PERIOD_NS)
        self.crc = bool(q.get("crc", True))
        self.rsense_ohm = float(q.get("rsense_ohm", 0.001))
        self.cc_sign = -1 if int(q.get("cc_sign", -1)) < 0 else 1
        self.bat_offset_cells = int(q.get("bat_offset_cells", self.cells))
        self.cell_noise_v = float(q.get("cell_noise_v", CELL_ADC_NOISE_V))
        self.cc_noise_counts = float(q.get("cc_noise_counts", 1.0))
        self.ts_noise_counts = float(q.get("ts_noise_counts", 1.0))
        self.true_gain_uv = self.gain_uv + float(q.get("gain_error_uv", 0.0)) * self.noise_scale
        self.true_offset_mv = (self.offset_mv
                               + float(q.get("offset_error_mv", 0.0)) * self.noise_scale)
        # per-input trim residual and its drift with the die temperature: one draw per input
        # of this unit (0 on the ideal chip)
        base_off = q.get("cell_offset_v")
        base_drift = q.get("cell_offset_drift_v_per_c")
        self.cell_offset_v = np.asarray(self.imperfection_draw(
            "bq769x0.cell_offset_v", v.inputs,
            None if base_off is None else float(base_off)), dtype=float)
        self.cell_offset_drift_v_per_c = np.asarray(self.imperfection_draw(
            "bq769x0.cell_offset_drift_v_per_c", v.inputs,
            None if base_drift is None else float(base_drift)), dtype=float)
        self._has_offsets = bool(self.cell_offset_v.any() or self.cell_offset_drift_v_per_c.any())
        self.balance_current_a = float(q.get("balance_current_a", 0.05))
        self.uv_ignore_below_v = float(q.get("uv_ignore_below_v", 0.5))
        self._uv_floor = self._adc14(self.uv_ignore_below_v)
        self.fet_lockout = bool(q.get("fet_lockout", True))
        self.xready_opens_fets = bool(q.get("xready_opens_fets", False))
        self.alert_wired = bool(q.get("alert_gpio", False))
        self.ts_encoder = TsEncoder(q)
        #: the CC LSB this chip uses (a fact; a param only so a test can make it disagree)
        self.cc_lsb_v = float(q.get("cc_lsb_v", chip.CC_LSB_V))
        self.die_source = str(q.get("die_source", "power_board_temp_c"))
        self.source_name = q.get("cell_source")
        self._source: CellSource | None = None
        self.crc_storm_p = 0.0
        self.crc_rejects = 0
        self.conversions = 0
        self.cc_readings = 0
        self.trips: list[tuple[int, str]] = []
        self.shipped = False
        self._frozen = False
        self._last_ns = self.t_ns
        self._init_windows()
        self.last_conversion_ns: int | None = None
        self.conversion_times: deque[int] = deque(maxlen=4096)
        self.last_means_v: list[float] = [0.0] * self.cells
        self._sig_key: tuple | None = None
        self._sig = np.zeros(0)
        self._offs: list[float] = []
        self._offs_die = math.nan
        self._last_windows: tuple[int, np.ndarray] | None = None
        self.last_reduced = np.zeros(v.inputs, dtype=bool)
        self._state_ready = True
        self._reset_state()
        world.on_advance(self._advance)

    def _init_windows(self) -> None:
        """The fixed part of the slot windows: per input its slot's start and end within the
        cycle and the start of the reduced window; the cells' input indices."""
        v = self.variant
        slot_ns = chip.ADC_SLOT_NS
        per_input = np.arange(v.inputs)
        slot = per_input % chip.ADC_SLOTS
        self._group_of_input = per_input // chip.CELLS_PER_GROUP
        self._slot_start_in = (slot * slot_ns).astype(float)
        self._hi_in = ((slot + 1) * slot_ns).astype(float)
        self._lo_red_in = self._hi_in - chip.ADC_SLOT_BALANCING_NS
        self._cell_idx = np.array([i - 1 for i in self.cell_inputs], dtype=int)
        self._hi_c = self._hi_in[self._cell_idx].copy()
        self._lo_full_c = self._slot_start_in[self._cell_idx].copy()
        self._slot_c = [int(x) for x in (self._cell_idx % chip.ADC_SLOTS)]
        self._wlen_full = (self._hi_c - self._lo_full_c).tolist()
        self._cell_idx_l = self._cell_idx.tolist()
        self._slot_cells_full = self._slot_table(self._lo_full_c)
        self._no_reduced = np.zeros(v.inputs, dtype=bool)

    # state ---------------------------------------------------------------------------------
    def reset_registers(self) -> None:
        super().reset_registers()
        if self._state_ready:
            self._reset_state()

    def _reset_state(self) -> None:
        t = self.t_ns
        #: the first cycle boundary after this boot; the grid is this + k x 250 ms
        self.cycle_origin_ns = t + self.adc_phase_ns
        self._next_b = self.cycle_origin_ns
        self._cyc_start = self.cycle_origin_ns - ADC_PERIOD_NS  # no cycle has started yet
        self._adc_on = bool(self.regs[SYS_CTRL1] & ADC_EN)
        self._adc_cycle = False  # the cycle in progress is being converted
        self._start_windows()
        self._cc_from: int | None = None
        self._cc_next: int | None = None
        self._cc_acc_vs = 0.0
        self._since: dict[str, int | None] = {"OV": None, "UV": None, "OCD": None, "SCD": None}
        self._shut_seq: list[int] = []
        self._push_balance()
        self._update_alert(t)

    @property
    def source(self) -> CellSource:
        src = self._source
        if src is not None:
            return src
        if self.source_name:
            try:
                src = self.world.parts[str(self.source_name)]  # type: ignore[assignment]
            except KeyError:
                raise KeyError(f"{self.name}: cell_source {self.source_name!r} is not in "
                               f"world.parts (have {sorted(self.world.parts)})") from None
            self._source = src
            return src  # type: ignore[return-value]
        return self._fixed

    @property
    def last_windows_ns(self) -> list[tuple[int, int]]:
        """Each cell's window (start, end) ns of the last conversion."""
        if self._last_windows is None:
            return []
        cs, lo = self._last_windows
        return [(cs + int(a), cs + int(b)) for a, b in zip(lo.tolist(), self._hi_c.tolist(),
                                                           strict=True)]

    @property
    def fixed(self) -> FixedCells:
        """The built-in constant source (used when no ``cell_source`` is given)."""
        return self._fixed

    @property
    def chg_on(self) -> bool:
        return bool(self.regs[SYS_CTRL2] & CHG_ON)

    @property
    def dsg_on(self) -> bool:
        return bool(self.regs[SYS_CTRL2] & DSG_ON)

    @property
    def alert(self) -> bool:
        """Level of the ALERT pin: high while any SYS_STAT bit is set."""
        return self.regs[SYS_STAT] != 0

    def connect_alert(self, line: SimGpioLine) -> None:
        """Drive ``line`` with the ALERT level from now on (``mount`` does this when the
        board wires the pin, param ``alert_gpio``)."""
        self._alert_line = line
        self._update_alert(self.t_ns)

    def _update_alert(self, t_ns: int) -> None:
        line = self._alert_line
        if line is not None:
            line.drive(t_ns, self.regs[SYS_STAT] != 0)

    @property
    def balance_mask(self) -> int:
        m = 0
        for g in range(self.variant.groups):
            m |= (self.regs[CELLBAL1 + g] & 0x1F) << (5 * g)
        return m

    # faults --------------------------------------------------------------------------------
    def inject(self, kind: str, **params: object) -> None:
        if kind == "device_xready":
            self._advance(self.t_ns)
            self.regs[SYS_STAT] |= DEVICE_XREADY
            self._clear_balance()
            if self.xready_opens_fets:
                self.regs[SYS_CTRL2] &= ~(CHG_ON | DSG_ON)
            self._update_alert(self.t_ns)
        elif kind == "crc_storm":
            self.crc_storm_p = float(params.get("p", 0.3))  # type: ignore[arg-type]
        else:
            super().inject(kind, **params)

    def freeze(self) -> None:
        self._frozen = True

    def wake(self) -> None:
        """Leave SHIP mode (TS1 boot pulse): a commanded power-up with reset values."""
        self.shipped = False
        self.reset_registers()

    # time ----------------------------------------------------------------------------------
    def _advance(self, t_ns: int) -> None:
        """Run the scheduler (the slot windows, conversions, coulomb counter) and the current
        comparators up to t_ns. The source's values at t_ns hold over (last, t_ns]."""
        last = self._last_ns
        if t_ns <= last:
            return
        if self._frozen or self.shipped:
            self._last_ns = t_ns
            return
        src = self._source if self._source is not None else self.source
        current = float(src.current_a())
        if self.overrides:
            current = self.truth("current_a", current)
        sense_v = current * self.rsense_ohm
        cells = self._cell_truth() if self._adc_on else None
        nb = self._next_b
        if nb > t_ns:
            # no cycle boundary due (the common case): one more segment, the CC, the
            # comparators (inlined: this runs at every world advance of every chip)
            if self._adc_cycle:
                self._integrate_cells(last, t_ns, cells)  # type: ignore[arg-type]
            if self._cc_next is not None:
                start = self._cc_from
                a = start if start is not None and start > last else last
                if t_ns > a:
                    self._cc_acc_vs += sense_v * (t_ns - a) * 1e-9
            self._check_current(t_ns, sense_v)
            self._last_ns = t_ns
            return
        a = last
        while nb <= t_ns:
            if self._adc_cycle:
                self._integrate_cells(a, nb, cells)  # type: ignore[arg-type]
            if self._cc_next is not None:
                self._integrate_cc(a, nb, sense_v)
            self._next_b = nb + ADC_PERIOD_NS
            self._boundary(nb)
            a = nb
            nb = self._next_b
        if self._adc_cycle:
            self._integrate_cells(a, t_ns, cells)  # type: ignore[arg-type]
        if self._cc_next is not None:
            self._integrate_cc(a, t_ns, sense_v)
        self._check_current(t_ns, sense_v)
        self._last_ns = t_ns

    def _boundary(self, b_ns: int) -> None:
        """A cycle ends and the next starts at ``b_ns``: convert, finish the CC reading."""
        if self._adc_cycle:
            self._convert(b_ns)
        if self._cc_next == b_ns:
            self._finish_cc(b_ns)
        self._cyc_start = b_ns
        self._adc_cycle = self._adc_on
        if self._adc_cycle:
            self._start_windows()
        self._update_alert(b_ns)

    def _slot_table(self, lo_c: np.ndarray) -> list[list[tuple[int, int, int]]]:
        """Per slot, its cells as (cell index, window start, window end), ns into the cycle."""
        table: list[list[tuple[int, int, int]]] = [[] for _ in range(chip.ADC_SLOTS)]
        for i, (lo, hi) in enumerate(zip(lo_c.tolist(), self._hi_c.tolist(), strict=True)):
            table[self._slot_c[i]].append((i, int(lo), int(hi)))
        return table

    def _start_windows(self) -> None:
        """A new cycle: nothing integrated yet, every input's window decided afresh."""
        #: the cycle's first cell voltages (the means are accumulated against them) and per
        #: cell the integral of (v - first) over its window so far (V ns)
        self._first: list[float] | None = None
        self._acc = [0.0] * self.cells
        self._reduced_in = self._no_reduced
        self._lo_c = self._lo_full_c
        self._slot_cells = self._slot_cells_full
        if self._adc_cycle:
            self._decide_windows(0.0)

    def _decide_windows(self, from_rel: float) -> None:
        """The window of each input whose slot starts at or after ``from_rel`` (ns into the
        cycle): the reduced 12.5 ms one while its group of 5 has a CELLBAL bit set. Inputs
        whose slot has begun keep theirs."""
        mask = self.balance_mask
        if not mask and self._reduced_in is self._no_reduced:
            return  # nothing balancing now or before in this cycle: the full windows stand
        bal = np.array([(mask >> (5 * g)) & 0x1F != 0 for g in range(self.variant.groups)])
        undecided = self._slot_start_in >= from_rel
        self._reduced_in = np.where(undecided, bal[self._group_of_input], self._reduced_in)
        red_c = self._reduced_in[self._cell_idx]
        self._lo_c = np.where(red_c, self._lo_red_in[self._cell_idx], self._lo_full_c)
        self._slot_cells = self._slot_table(self._lo_c)

    def _integrate_cells(self, a: int, b: int, vals: list[float]) -> None:
        """The cells held ``cells`` over (a, b]: add (v - first) x overlap to each cell whose
        window (a, b] overlaps. Only the slots the interval touches are visited (one, mostly:
        an advance is far shorter than a slot), in plain floats: cheaper at this size than
        any array operation, and exact (a constant input adds 0.0)."""
        cs = self._cyc_start
        ra, rb = a - cs, b - cs
        first = self._first
        if first is None:
            first = self._first = vals
        slot_ns = chip.ADC_SLOT_NS
        s0 = ra // slot_ns
        s1 = (rb - 1) // slot_ns
        if s1 >= chip.ADC_SLOTS:
            s1 = chip.ADC_SLOTS - 1
        acc = self._acc
        table = self._slot_cells
        for s in range(s0 if s0 > 0 else 0, s1 + 1):
            for i, lo, hi in table[s]:
                ov = (rb if rb < hi else hi) - (ra if ra > lo else lo)
                if ov > 0:
                    acc[i] += (vals[i] - first[i]) * ov

    def _window_means(self) -> list[float]:
        """Each cell's mean over its window: first + integral of (v - first) / window, so a
        constant input gives back exactly its own value."""
        first = self._first
        if first is None:  # no time passed in the cycle (cannot happen on the grid)
            return self._cell_truth()
        wlen = self._wlen_full if self._lo_c is self._lo_full_c else \
            (self._hi_c - self._lo_c).tolist()
        return [f + a / w for f, a, w in zip(first, self._acc, wlen, strict=True)]

    def _integrate_cc(self, a: int, b: int, sense_v: float) -> None:
        start = self._cc_from
        if start is not None and start > a:
            a = start
        if b > a:
            self._cc_acc_vs += sense_v * (b - a) * 1e-9

    def _finish_cc(self, t_ns: int) -> None:
        mean_v = self._cc_acc_vs / (ADC_PERIOD_NS * 1e-9)
        counts = round(self.cc_sign * mean_v / self.cc_lsb_v + self.noise(self.cc_noise_counts))
        counts = max(-32768, min(32767, counts))
        self.regs[CC_HI], self.regs[CC_HI + 1] = (counts & 0xFFFF).to_bytes(2, "big")
        self.regs[SYS_STAT] |= CC_READY
        self.cc_readings += 1
        self._cc_acc_vs = 0.0
        if self.regs[SYS_CTRL2] & CC_EN:
            self._cc_from = t_ns
            self._cc_next = t_ns + ADC_PERIOD_NS
        else:  # one-shot reading done
            self.regs[SYS_CTRL2] &= ~CC_ONESHOT
            self._cc_from = None
            self._cc_next = None

    def _cell_truth(self) -> list[float]:
        """The cells now, as plain floats (the backdoor's ``cellN_v`` over the source's)."""
        src = self._source if self._source is not None else self.source
        cells = src.cell_voltages_v()
        vals = cells.tolist() if isinstance(cells, np.ndarray) else [float(x) for x in cells]
        if len(vals) != self.cells or (vals and isinstance(vals[0], list)):
            raise ValueError(f"{self.name}: cell source gave {np.shape(cells)}, want "
                             f"{self._cells_shape}")
        if self.overrides:
            truth = self.truth
            vals = [truth(f"cell{i + 1}_v", x) for i, x in enumerate(vals)]
        return vals

    def _adc14(self, volts: float) -> int:
        counts = round((volts * 1e6 - self.true_offset_mv * 1e3) / self.true_gain_uv)
        return max(0, min(VC_MASK, counts))

    def _conversion_noise(self, reduced: np.ndarray) -> tuple[list[float], list[float]]:
        """Noise of one conversion in one vectorised draw: one N(0, 1) per cell input (times
        ``cell_noise_v``, x sqrt(50/12.5) where ``reduced``) then one per TS input (times
        ``ts_noise_counts``), all times ``noise_scale``; no draw on the ideal chip."""
        v = self.variant
        scale = self.noise_scale
        if scale == 0.0:
            return [0.0] * v.inputs, [0.0] * v.ts
        key = (reduced is self._no_reduced, self.cell_noise_v, self.ts_noise_counts, scale)
        if key != self._sig_key or not key[0]:
            cell = np.where(reduced, self.cell_noise_v * _REDUCED_NOISE, self.cell_noise_v)
            self._sig = np.concatenate([cell * scale,
                                        np.full(v.ts, self.ts_noise_counts * scale)])
            self._sig_key = key
        z = (self.rng.standard_normal(v.inputs + v.ts) * self._sig).tolist()
        return z[:v.inputs], z[v.inputs:]

    def _convert(self, t_conv: int) -> None:
        """The cycle ending at ``t_conv``: every input's window mean, encoded."""
        v = self.variant
        regs = self.regs
        means = self._window_means()
        reduced = self._reduced_in
        cell_noise, ts_noise = self._conversion_noise(reduced)
        volts = [0.0] * v.inputs  # shorted inputs read 0 V
        for k, i in enumerate(self._cell_idx_l):
            volts[i] = means[k]
        die = self.truth("die_c", float(getattr(self.world.env, self.die_source)))
        offs = None
        if self._has_offsets:
            if die != self._offs_die:  # offset + drift at this die temperature (cached)
                self._offs = (self.cell_offset_v
                              + self.cell_offset_drift_v_per_c * (die - _DRIFT_REF_C)).tolist()
                self._offs_die = die
            offs = self._offs
        # the 14-bit code: ADC = (V - OFFSET) / GAIN, rounded, clipped to the range
        off_uv = self.true_offset_mv * 1e3
        gain = self.true_gain_uv
        codes = []
        for i in range(v.inputs):
            x = volts[i] + cell_noise[i]
            if offs is not None:
                x += offs[i]
            code = round((x * 1e6 - off_uv) / gain)
            code = 0 if code < 0 else VC_MASK if code > VC_MASK else code
            codes.append(code)
            regs[VC1_HI + 2 * i] = code >> 8
            regs[VC1_HI + 2 * i + 1] = code & 0xFF
        pack = self.truth("pack_v", math.fsum(means))
        bat = round((pack * 1e6 - self.bat_offset_cells * self.true_offset_mv * 1e3)
                    / (chip.BAT_GAIN_FACTOR * self.true_gain_uv))
        bat = max(0, min(chip.BAT_MASK, bat))
        regs[BAT_HI], regs[BAT_HI + 1] = bat >> 8, bat & 0xFF
        external = bool(regs[SYS_CTRL1] & TEMP_SEL)
        temps = np.asarray(self.source.temperatures_c(), dtype=float) if external else None
        for i in range(v.ts):
            if temps is not None:
                world_t = float(temps[i]) if i < len(temps) else 25.0
                code = self.ts_encoder.ntc_counts(self.truth(f"ts{i + 1}_c", world_t))
            else:
                code = self.ts_encoder.die_counts(self.truth(f"ts{i + 1}_c", die))
            code = max(0, min(chip.TS_MASK, code + round(ts_noise[i])))
            regs[TS1_HI + 2 * i], regs[TS1_HI + 2 * i + 1] = code >> 8, code & 0xFF
        self.conversions += 1
        self.last_conversion_ns = t_conv
        self.conversion_times.append(t_conv)
        self.last_means_v = means
        self.last_reduced = reduced
        self._last_windows = (self._cyc_start, self._lo_c)
        # OV / UV on the ADC codes of the inputs in use [trip encodings: TI E2E 838739, LibreSolar]
        used = [codes[i - 1] for i in self.cell_inputs]
        ov_thr = chip.OV_TRIP_BASE | (regs[OV_TRIP] << chip.TRIP_SHIFT)
        uv_thr = chip.UV_TRIP_BASE | (regs[UV_TRIP] << chip.TRIP_SHIFT)
        uv_floor = self._uv_floor
        nodelay = bool(regs[SYS_CTRL2] & DELAY_DIS)
        p3 = regs[PROTECT3]
        self._timed("OV", any(c > ov_thr for c in used), t_conv,
                    0 if nodelay else OV_DELAY_S[(p3 >> 4) & 3] * 1_000_000_000, OV, CHG_ON)
        self._timed("UV", any(uv_floor <= c < uv_thr for c in used), t_conv,
                    0 if nodelay else UV_DELAY_S[(p3 >> 6) & 3] * 1_000_000_000, UV, DSG_ON)

    def _check_current(self, t_ns: int, sense_v: float) -> None:
        regs = self.regs
        since = self._since
        ctrl2 = regs[SYS_CTRL2]
        if not ctrl2 & DSG_ON:  # no discharge path: neither comparator can be over
            since["SCD"] = None
            since["OCD"] = None
            return
        p1, p2 = regs[PROTECT1], regs[PROTECT2]
        rsns = p1 >> 7
        nodelay = bool(ctrl2 & DELAY_DIS)
        if sense_v >= SCD_MV[rsns][p1 & 7] * 1e-3:
            self._timed("SCD", True, t_ns,
                        0 if nodelay else SCD_DELAY_US[(p1 >> 3) & 3] * 1000, SCD, DSG_ON)
        else:
            since["SCD"] = None
        if sense_v >= OCD_MV[rsns][p2 & 0x0F] * 1e-3:
            self._timed("OCD", True, t_ns,
                        0 if nodelay else OCD_DELAY_MS[(p2 >> 4) & 7] * 1_000_000, OCD, DSG_ON)
        else:
            since["OCD"] = None

    def _timed(self, key: str, over: bool, t_ns: int, delay_ns: int, stat_bit: int,
               fet_bit: int) -> None:
        """Trip ``key`` once the condition has held for ``delay_ns``."""
        if not over or self.regs[SYS_STAT] & stat_bit:
            self._since[key] = None
            return
        since = self._since[key]
        if since is None:
            since = self._since[key] = t_ns
        if t_ns - since >= delay_ns:
            self.regs[SYS_STAT] |= stat_bit
            self.regs[SYS_CTRL2] &= ~fet_bit
            self._since[key] = None
            self.trips.append((t_ns, key))
            self._update_alert(t_ns)

    # balancing -----------------------------------------------------------------------------
    def _clear_balance(self) -> None:
        for g in range(self.variant.groups):
            self.regs[CELLBAL1 + g] = 0
        self._push_balance()
        self._balance_changed()

    def _balance_changed(self) -> None:
        """CELLBAL changed: the inputs whose slot has not begun take their window anew."""
        if self._adc_cycle:
            self._decide_windows(float(self.t_ns - self._cyc_start))

    def _push_balance(self) -> None:
        if self.source_name and str(self.source_name) not in self.world.parts:
            return  # the pack registers later; it starts with no bleed current
        mask = self.balance_mask
        amps = np.array([self.balance_current_a if mask >> (inp - 1) & 1 else 0.0
                         for inp in self.cell_inputs])
        self.source.set_balance_current(amps)

    # register side effects -------------------------------------------------------------------
    def on_write(self, addr: int, value: int) -> None:
        if addr == SYS_STAT:
            # write 1 to clear; bit 6 reserved
            self.regs[SYS_STAT] &= ~(value & chip.SYS_STAT_CLEARABLE)
            self._update_alert(self.t_ns)
        elif CELLBAL1 <= addr < CELLBAL1 + self.variant.groups:
            if self.regs[SYS_STAT] & DEVICE_XREADY:
                self.regs[addr] = 0  # held clear while XREADY is set (UNVERIFIED)
            self._push_balance()
            self._balance_changed()
        elif addr == SYS_CTRL1:
            self._shut_seq = (self._shut_seq + [value & 0x03])[-3:]
            if self._shut_seq == [0b00, 0b01, 0b10]:
                self.shipped = True
                return
            if value & ADC_EN and not self._adc_on:
                self._adc_on = True
                if self.t_ns == self._cyc_start:  # at a boundary: this cycle converts
                    self._adc_cycle = True
                    self._start_windows()
            elif not value & ADC_EN:
                self._adc_on = False
                self._adc_cycle = False
        elif addr == SYS_CTRL2:
            stat = self.regs[SYS_STAT]
            if self.fet_lockout:
                if stat & OV:
                    self.regs[SYS_CTRL2] &= ~CHG_ON
                if stat & (UV | OCD | SCD):
                    self.regs[SYS_CTRL2] &= ~DSG_ON
            if value & CC_EN or value & CC_ONESHOT:
                if self._cc_next is None:
                    # the CC's windows are the cycles: this one if it starts now, else the next
                    t = self.t_ns
                    start = t if t == self._cyc_start else self._next_b
                    self._cc_from = start
                    self._cc_next = start + ADC_PERIOD_NS
                    self._cc_acc_vs = 0.0
            else:
                self._cc_from = None
                self._cc_next = None

    # I2C with CRC framing ------------------------------------------------------------------
    def i2c_transfer(self, msgs: list[I2cMsg]) -> list[bytes]:
        self.check_alive()
        if self.shipped:
            raise NackError(f"{self.name}: in SHIP mode")
        self._advance(self.t_ns)
        out: list[bytes] = []
        for m in msgs:
            if m.read:
                out.append(self._wire_read(m.addr, m.length))
            elif m.data:
                self._pointer = m.data[0]
                self._wire_write(m.addr, m.data[1:])
        return out

    def _wire_read(self, addr7: int, length: int) -> bytes:
        start = self._pointer
        if not self.crc:
            raw = bytes(self.read_reg(start + i) for i in range(length))
            self._pointer += length
        else:
            n = (length + 1) // 2
            buf = bytearray()
            table = _CRC8
            read_reg = self.read_reg
            for i in range(n):
                b = read_reg(start + i)
                # crc8([(addr7 << 1) | 1, b]) for the first byte, crc8([b]) after it
                buf.append(b)
                buf.append(table[table[((addr7 << 1) | 1) & 0xFF] ^ b] if i == 0 else table[b])
            raw = bytes(buf[:length])
            self._pointer += n
        self.access_log.append((self.t_ns, "r", start, length))
        raw = self.corrupt(raw)
        if self.crc_storm_p > 0.0 and raw and self.rng.random() < self.crc_storm_p:
            buf = bytearray(raw)
            buf[int(self.rng.integers(0, len(buf)))] ^= 1 << int(self.rng.integers(0, 8))
            raw = bytes(buf)
        return raw

    def _wire_write(self, addr7: int, payload: bytes) -> None:
        start = self._pointer
        if not self.crc:
            for i, b in enumerate(payload):
                self.write_reg(start + i, b)
            return
        if len(payload) % 2:
            raise UnexpectedAccess(f"{self.name}: data byte without its CRC at 0x{start:02X}")
        for k in range(0, len(payload), 2):
            b, c = payload[k], payload[k + 1]
            want = crc8([addr7 << 1, start, b] if k == 0 else [b])
            if c != want:
                self.crc_rejects += 1
                raise NackError(f"{self.name}: CRC 0x{c:02X} NACKed at 0x{start + k // 2:02X}"
                                f" (want 0x{want:02X})")
            self.write_reg(start + k // 2, b)


#: contract tolerances from the datasheet's resolution, noise off: half an ADC LSB at the
#: largest trimmed gain (396 uV), BAT 4 x that, half a CC LSB (8.44 uV) over the shunt, and
#: TS one worst-case step of a 382 uV LSB over -40..85 degC (NTC ~0.05 degC, die 0.09/2)
_HALF_LSB_V = 0.5 * (chip.GAIN_BASE_UV + chip.GAIN_CODE_MAX) * 1e-6


def _tolerance(quantity: str, rsense_ohm: float) -> float:
    if quantity.startswith("cell"):
        return _HALF_LSB_V + 1e-9
    if quantity == "pack_v":
        return chip.BAT_GAIN_FACTOR * _HALF_LSB_V + 1e-9
    if quantity == "current_a":
        return 0.5 * chip.CC_LSB_V / rsense_ohm + 1e-9
    return 0.05  # tsN_c


def _contract(variant: str, cells: int, model_params: dict, driver_params: dict,
              quantities: dict) -> ContractSpec:
    rsense = float(model_params.get("rsense_ohm", 0.001))
    return ContractSpec(
        interface="i2c",
        address=chip.I2C_ADDRESS,
        driver_params={"cells": cells, **driver_params},
        model_params={"cells": cells, **model_params},
        quantities=quantities,
        tolerances={q: _tolerance(q, rsense) for q in quantities},
        poll_period_ns=50_000_000,
        settle_ns=50_000_000,  # t_BOOTREADY ~10 ms [LibreSolar, NuttX bq769x0 drivers]
    )


class Bq76920Model(Bq769x0Model):
    compatible = "ti,bq76920"
    VARIANT = "ti,bq76920"
    # E2E-838739 trim bytes (377 uV/LSB, +48 mV), 0.5 mOhm shunt, die temperature
    CONTRACT = _contract(
        "ti,bq76920", 5,
        {"adcgain1": 0x05, "adcgain2": 0x82, "adcoffset": 0x30, "rsense_ohm": 0.0005},
        {"rsense_ohm": 0.0005, "temp_source": "die", "ocd_a": 150, "scd_a": 300,
         "uv_v": 2.0, "ov_v": 4.2},
        {"cell1_v": (2.5, 3.6), "cell5_v": (2.5, 3.6), "pack_v": (12.5, 18.0),
         "current_a": (-50.0, 50.0), "ts1_c": (-20.0, 80.0)})


class Bq76930Model(Bq769x0Model):
    compatible = "ti,bq76930"
    VARIANT = "ti,bq76930"
    # 9 cells on 10 inputs: VC9-VC8 (input 9) shorted by default
    CONTRACT = _contract(
        "ti,bq76930", 9,
        {"gain_uv": 390, "offset_mv": 12},
        {"uv_v": 2.0, "ov_v": 4.2, "ocd_a": 80, "scd_a": 150},
        {"cell1_v": (2.5, 3.6), "cell9_v": (2.5, 3.6), "pack_v": (22.0, 33.0),
         "current_a": (-30.0, 30.0), "ts2_c": (-10.0, 60.0)})


class Bq76940Model(Bq769x0Model):
    compatible = "ti,bq76940"
    VARIANT = "ti,bq76940"
    CONTRACT = _contract(
        "ti,bq76940", 15,
        {},
        {"uv_v": 2.0, "ov_v": 4.2, "ocd_a": 80, "scd_a": 150},
        {"cell1_v": (2.5, 3.6), "cell15_v": (2.5, 3.6), "pack_v": (40.0, 54.0),
         "current_a": (-30.0, 30.0), "ts1_c": (-10.0, 60.0), "ts3_c": (-10.0, 60.0)})
