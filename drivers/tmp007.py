"""TI TMP007 infrared thermopile sensor with integrated math engine, over I2C.

Sources: the Linux driver ``drivers/iio/temperature/tmp007.c`` [LNX-tmp007], the headers
``Adafruit_TMP007.h`` of adafruit/Adafruit_TMP007_Library [ADA-TMP007] and ``TMP007_Defs.h``
of the mbed TMP007 library (os.mbed.com/users/messi1/code/TMP007) [MBED-TMP007], and the
TI TMP007 datasheet SBOS685C [TMP007-DS]. The register facts are in ``chips/tmp007.py``;
this driver decodes, the device model encodes on its own.

Wire format: 16-bit registers, MSB first; a read is pointer byte, repeated start, two bytes;
a write is pointer byte then MSB, LSB [LNX-tmp007]. The register map is a ``RegisterMap`` with
big-endian 2-byte registers over a ``PointerTransport`` (one pointer value per register).

Probe: manufacturer ID (0x1E) must read 0x5449 and device ID (0x1F) 0x0078 [LNX-tmp007].

Configure (what Linux does at probe, [LNX-tmp007]): conversion on (MOD), the conversion
rate code CR from ``conversion_rate_hz`` (4, 2, 1, 0.5 or 0.25 conversions/s = 1..16
averages, [LNX-tmp007], [MBED-TMP007]), transient correction (TC, param
``transient_correction``) and the INT/COMP bit set (param ``comparator_mode``; Linux sets it
and calls it comparator mode), then the status mask/enable register gets the CRT and
data-valid enables (Linux does the same; they route the flags to the ALERT pin).

Reading is a non-blocking state machine: each poll reads the status register; a reading is
ready when CRT (bit 14, conversion ready) is set AND nVF (bit 9) is clear. nVF set means the
data are INVALID (the chip's polarity; Linux tests ``!(status & BIT(9))`` [LNX-tmp007]). Then
TOBJ (0x03) and TDIE (0x01) are read: 14-bit two's complement in bits 15:2,
value = (signed16 >> 2) * 0.03125 degC [TMP007-DS §7.3.7], [LNX-tmp007].

Assumptions (UNVERIFIED, configurable):

* CRT is cleared when the status register is read (the model does that by default). So that
  a chip whose CRT stays set does not yield the same conversion twice, the driver leaves
  the status alone for ``min_gap_fraction`` (default 0.5) of the nominal conversion period
  after each sample.
* The nominal period is 1 / conversion rate (Linux table); the real conversion takes about
  0.26 s per average (no datasheet source found), a little longer, which the ready flag
  absorbs.
* No valid conversion within ``ready_timeout_s`` (default 4 nominal periods + 1 s; Linux
  gives up after 50 x 100 ms = 5 s at the 1 Hz reset rate) is counted as a device error.
* Silent reset: the configuration written here (INT/COMP set) differs from the reset value
  0x1440 [LNX-tmp007], [ADA-TMP007], and the mask register's reset value is taken to be
  0x0000; either readback finds a chip that reset. ``check_config`` compares both (ALRT_F,
  bit 7, is a flag and is ignored).

Stuck value: a thermopile reading that stops changing cannot be told from a steady scene
by itself. Off by default (``stuck_after = 0``). A board where the noise is known to be
several LSB (0.03125 degC) can set ``stuck_after = N``: N identical raw TOBJ words in a row
set ``health.stuck``. The TMP007's noise figure is not in the sources above, so N is the
board's decision. A chip that stops converting is found by the ready timeout instead.

Poll rate: ``default_rate_hz = 8``, twice the fastest conversion rate (4/s, CR = 0), so no
conversion is missed at any CR and a sample is at most 125 ms old when collected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from pydantic import Field, field_validator

from chips.tmp007 import (
    CFG_ALRT_F,
    CFG_CR_SHIFT,
    CFG_INT_COMP,
    CFG_MOD,
    CFG_RST,
    CFG_TC,
    DEVICE_ID,
    MANUFACTURER_ID,
    RATE_TO_CR,
    REG_CONFIG,
    REG_DEVID,
    REG_MANUF,
    REG_MASK,
    REG_STATUS,
    REG_TDIE,
    REG_TOBJ,
    REG_VOBJ,
    ST_CRT,
    ST_NVF,
    TEMP_LSB_C,
    TEMP_SHIFT,
)
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import WrongDeviceError
from hal.regmap import (
    POINTER_STRIDE,
    PointerTransport,
    Reg,
    RegisterMap,
    register_transport,
)


def _word(name: str, pointer: int, **kw: Any) -> Reg:
    return Reg(name, pointer * POINTER_STRIDE, 2, **kw)


# register map [LNX-tmp007], [ADA-TMP007], TI's TMP007 register list
REGS = (
    _word("vobj", REG_VOBJ, access="r", volatile=True, signed=True),
    _word("tdie", REG_TDIE, access="r", volatile=True, signed=True),
    _word("config", REG_CONFIG),
    _word("tobj", REG_TOBJ, access="r", volatile=True, signed=True),
    _word("status", REG_STATUS, access="r", volatile=True),
    _word("status_mask", REG_MASK),
    _word("manufacturer_id", REG_MANUF, access="r"),
    _word("device_id", REG_DEVID, access="r"),
)


def decode_temperature(word: int) -> float:
    """TDIE / TOBJ register word (unsigned or signed 16-bit) -> degC [TMP007-DS §7.3.7]."""
    signed = word - 0x10000 if word >= 0x8000 else word
    return (signed >> TEMP_SHIFT) * TEMP_LSB_C


@dataclass(frozen=True, slots=True)
class Tmp007Sample(Sample):
    object_temperature_c: float
    die_temperature_c: float


class Tmp007(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("ti,tmp007",)
    #: twice the fastest conversion rate (4/s) [LNX-tmp007]
    default_rate_hz: ClassVar[float] = 8.0

    class Params(DriverParams):
        """Board-file params: the conversion rate and the chip's modes."""

        #: conversions per second (one of ``RATE_TO_CR``: 4, 2, 1, 0.5, 0.25)
        conversion_rate_hz: float = 1.0
        #: the chip's transient correction of the object temperature
        transient_correction: bool = True
        #: ALERT in comparator mode (else interrupt mode)
        comparator_mode: bool = True
        #: reads closer together than this fraction of a conversion period are skipped
        min_gap_fraction: float = Field(0.5, ge=0, le=1)
        #: no conversion ready for this long is an error (s; default 4 periods + 1 s)
        ready_timeout_s: float | None = Field(None, gt=0)
        #: identical raw TOBJ words in a row that mark the output stuck (0 = off)
        stuck_after: int = Field(0, ge=0)

        @field_validator("conversion_rate_hz")
        @classmethod
        def _a_chip_rate(cls, v: float) -> float:
            if v not in RATE_TO_CR:
                raise ValueError(f"conversion_rate_hz={v} not in {sorted(RATE_TO_CR)}")
            return v

    def __init__(self, name: str, handle: Any,
                 params: Tmp007.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Tmp007.Params = self.p
        self.rate_hz = p.conversion_rate_hz
        self.cr = RATE_TO_CR[self.rate_hz]
        self.transient_correction = p.transient_correction
        self.comparator_mode = p.comparator_mode
        self.period_ns = int(1e9 / self.rate_hz)
        self.min_gap_ns = int(p.min_gap_fraction * self.period_ns)
        self.ready_timeout_ns = int((4.0 / self.rate_hz + 1.0 if p.ready_timeout_s is None
                                     else p.ready_timeout_s) * 1e9)
        self.stuck_after = p.stuck_after
        self.regmap = RegisterMap(PointerTransport(register_transport(handle)), REGS,
                                  byte_order="big", name=name)
        self._last_raw: int | None = None
        self._same_raw = 0
        #: polls that found CRT clear or the data invalid (not errors)
        self.not_ready_polls = 0
        #: conversions flagged invalid (CRT set with nVF set)
        self.invalid_conversions = 0

    # identity and setup -------------------------------------------------------------------
    def _probe(self) -> None:
        manuf = self.regmap.read("manufacturer_id")
        if manuf != MANUFACTURER_ID:
            raise WrongDeviceError(self.name, "manufacturer_id", MANUFACTURER_ID, manuf)
        dev = self.regmap.read("device_id")
        if dev != DEVICE_ID:
            raise WrongDeviceError(self.name, "device_id", DEVICE_ID, dev)

    def config_word(self) -> int:
        """The configuration register value this driver writes [MBED-TMP007], [LNX-tmp007]."""
        word = CFG_MOD | (self.cr << CFG_CR_SHIFT)
        if self.transient_correction:
            word |= CFG_TC
        if self.comparator_mode:
            word |= CFG_INT_COMP
        return word

    def mask_word(self) -> int:
        """Status mask/enable: conversion-ready and data-valid enables, as Linux does."""
        return ST_CRT | ST_NVF

    def _configure(self) -> None:
        self.regmap.write("config", self.config_word())
        self.regmap.write("status_mask", self.mask_word())

    def _config_ok(self) -> bool:
        cfg = self.regmap.read("config") & ~(CFG_ALRT_F | CFG_RST)
        mask = self.regmap.read("status_mask")
        return cfg == self.config_word() and mask == self.mask_word()

    def soft_reset(self) -> None:
        """Set RST (config bit 15): the chip returns to its reset values [MBED-TMP007]."""
        self.regmap.write("config", CFG_RST)
        self.regmap.invalidate()
        self._restart_cycle(new_wait=True)

    # measure / collect ----------------------------------------------------------------------
    # The chip converts continuously (MOD set): nothing to trigger, so there is no
    # ``_measure``; each poll reads the status until CRT says a conversion is ready. A failed
    # step checks the status again at the next poll (the base's restart).
    def _collect(self, t_ns: int) -> Tmp007Sample | None:
        status = self.regmap.read("status")
        if status & ST_CRT and not status & ST_NVF:
            tobj = self.regmap.read("tobj")
            tdie = self.regmap.read("tdie")
            self._track_stuck(tobj)
            return Tmp007Sample(t_ns=t_ns, object_temperature_c=decode_temperature(tobj),
                                die_temperature_c=decode_temperature(tdie))
        if status & ST_CRT:
            self.invalid_conversions += 1  # conversion done but flagged invalid
        self.not_ready_polls += 1
        if self._ready_timed_out(t_ns, self.ready_timeout_ns):
            raise DriverError(f"{self.name}: no valid conversion for "
                              f"{self.ready_timeout_ns / 1e9:.1f} s (status 0x{status:04X})")
        return None

    def _next_ready(self, t_ns: int) -> int:
        # a chip whose CRT stays set must not yield the same conversion twice
        return t_ns + self.min_gap_ns

    def _track_stuck(self, raw: int) -> None:
        if self.stuck_after <= 0:
            return
        if raw == self._last_raw:
            self._same_raw += 1
        else:
            self._same_raw = 1
            self._last_raw = raw
        self.health.stuck = self._same_raw >= self.stuck_after

    def resolution(self, quantity: str) -> float:
        if quantity in ("object_temperature_c", "die_temperature_c"):
            return TEMP_LSB_C
        raise KeyError(quantity)
